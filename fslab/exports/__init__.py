"""Exports of a reconstruction in the formats PIV and surface-measurement users exchange.

One module per format, each the only writer of its format: :mod:`.openpiv_text`
(OpenPIV's tab-separated vector columns), :mod:`.matlab` (a MATLAB ``.mat`` file) and
:mod:`.netcdf` (NetCDF with units and coordinates, through xarray). They read what
``fslab reconstruct`` wrote in ``RUN/recon/<method>/`` (:class:`Reconstruction`) and
write into a folder of the user's choice (:mod:`.folder`: new, empty or an earlier
export's, all files at once); nothing in the run directory changes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from fslab.choices import EXPORT_FORMATS
from fslab.rundir.results import HeightMaps, ResultError, VectorField

__all__ = ["FORMATS", "Reconstruction", "export", "export_series", "load_reconstruction"]

#: Export formats by name, in the order they are written.
FORMATS = EXPORT_FORMATS


@dataclass(frozen=True)
class Reconstruction:
    """What one method's reconstruction of a run holds: heights and vectors per camera.

    Parameters
    ----------
    method : str
        ``fsss`` or ``stereo``.
    scene : str
        The scene name (for file attributes).
    heights : HeightMaps
    vectors : tuple of VectorField
        One per camera, in name order.
    folder : Path or None
        The folder it was read from (the files' ``source``), None if built in memory.
    """

    method: str
    scene: str
    heights: HeightMaps
    vectors: tuple[VectorField, ...]
    folder: Path | None = None

    @property
    def grid_plane(self) -> str | None:
        """Which plane the heights' ``x_mm``, ``y_mm`` are on (``height.npz``'s
        ``grid_plane``: ``"interface"`` or ``"pattern"``), or None where it is not recorded."""
        value = self.heights.fields.get("grid_plane")
        return None if value is None else str(value)


def load_reconstruction(recon_dir: str | Path, method: str, scene: str) -> Reconstruction:
    """Read ``height.npz`` and every ``vectors_<camera>.npz`` of a reconstruction folder.

    Raises
    ------
    ResultError
        If the folder holds no reconstruction.
    """
    folder = Path(recon_dir)
    if not (folder / HeightMaps.FILE).is_file():
        raise ResultError(f"{folder}: no {HeightMaps.FILE}: run `fslab reconstruct` first")
    cameras = sorted(p.name[len("vectors_"):-len(".npz")] for p in folder.glob("vectors_*.npz"))
    return Reconstruction(method=method, scene=scene, heights=HeightMaps.read(folder),
                          vectors=tuple(VectorField.read(folder, c) for c in cameras),
                          folder=folder)


def _write(rec: Reconstruction, folder: Path, formats: Sequence[str], suffix: str,
           command: str) -> list[Path]:
    """Write the formats' files into ``folder`` (the staging folder of an export)."""
    from fslab.exports import matlab, netcdf, openpiv_text

    written: list[Path] = []
    if "txt" in formats:
        written += [openpiv_text.write(vf, folder / f"{rec.method}_vectors_{vf.camera}"
                                       f"{suffix}.txt", grid_plane=rec.grid_plane)
                    for vf in rec.vectors]
    if "mat" in formats:
        written.append(matlab.write(rec, folder / f"{rec.method}{suffix}.mat"))
    if "nc" in formats:
        written.append(netcdf.write(rec, folder / f"{rec.method}{suffix}.nc", command))
    return written


def _check_formats(formats: Sequence[str]) -> None:
    unknown = [f for f in formats if f not in FORMATS]
    if unknown:
        raise ValueError(f"export format {unknown[0]!r}: choose from {', '.join(FORMATS)}")


def export(rec: Reconstruction, out_dir: str | Path, formats: Sequence[str] = FORMATS, *,
           suffix: str = "", overwrite: bool = False,
           command: str = "fslab.exports.export") -> list[Path]:
    """Write a reconstruction in the given formats into ``out_dir``; returns the files.

    File names start with the method: ``<method>_vectors_<camera>.txt`` (one per
    camera), ``<method>.mat``, ``<method>.nc``; ``suffix`` is appended to each
    name (a frame of a time series: ``_0007``). ``out_dir`` must be new, empty or an
    earlier export's folder; the files land together or not at all
    (:class:`~fslab.rundir.outfolder.StagedOutput`). ``command`` is recorded in the
    NetCDF file's ``history``.

    Raises
    ------
    ValueError
        For an unknown format, or an ``out_dir`` that is refused (one line).
    """
    from fslab.rundir.outfolder import StagedOutput

    _check_formats(formats)
    with StagedOutput(out_dir, overwrite=overwrite) as folder:
        return folder.commit(_write(rec, folder.tmp, formats, suffix, command))


def export_series(recon_dir: str | Path, method: str, scene: str, out_dir: str | Path,
                  formats: Sequence[str] = FORMATS, *, overwrite: bool = False,
                  command: str = "fslab.exports.export_series") -> list[Path]:
    """Write a time series' reconstruction: each frame as :func:`export` does (names ending
    in the frame, ``_0007``), and with ``nc`` also ``<method>_series.nc``: every frame's
    heights on the dimensions (time, y, x). All files land together, as :func:`export`'s.

    Raises
    ------
    ResultError
        If the folder holds no time-series reconstruction.
    ValueError
        For an unknown format, or an ``out_dir`` that is refused (one line).
    """
    from fslab.exports import netcdf
    from fslab.rundir.outfolder import StagedOutput
    from fslab.rundir.series import HeightSeries, frame_dir

    _check_formats(formats)
    folder = Path(recon_dir)
    if not (folder / HeightSeries.FILE).is_file():
        raise ResultError(f"{folder}: no {HeightSeries.FILE}: run `fslab reconstruct` first")
    cube = HeightSeries.read(folder)
    with StagedOutput(out_dir, overwrite=overwrite) as out:
        written: list[Path] = []
        plane: str | None = None
        for k in cube.frame:
            rec = load_reconstruction(frame_dir(folder, int(k)), method, scene)
            plane = rec.grid_plane
            written += _write(rec, out.tmp, [f for f in formats if f != "nc"],
                              f"_{int(k):04d}", command)
        if "nc" in formats:
            written.append(netcdf.write_series(cube, method, scene,
                                               out.tmp / f"{method}_series.nc", command,
                                               plane))
        return out.commit(written)
