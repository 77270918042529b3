"""Reading and writing a whole run directory: :func:`load_run`, :class:`Run`, :class:`RunWriter`."""

from __future__ import annotations

import dataclasses
import shutil
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fslab.camera import PinholeCamera
from fslab.rundir.atomic import clean_stale, make_parent, new_partial, replace_dir
from fslab.rundir.imageio import (
    read_exr,
    read_mask,
    read_tiff,
    write_exr,
    write_mask,
    write_preview,
    write_tiff,
)
from fslab.rundir.jsonio import read_json, write_json
from fslab.rundir.layout import (
    FORMAT_NAME,
    HEIGHT_TRUTH,
    MANIFEST,
    MEASUREMENT,
    frame_image,
    frame_truth_name,
    image_path,
    mask_path,
    recon_dir,
    scene_path,
    still_mask_path,
    truth_path,
)
from fslab.rundir.manifest import Manifest, ManifestError, SceneRecord
from fslab.rundir.results import ReconResult, read_result
from fslab.rundir.truth import CameraTruth, HeightTruth, TruthError, read_npz, write_npz
from fslab.sections import SeriesSettings

__all__ = ["Run", "RunWriter", "is_run", "load_run"]


def is_run(path: Path) -> bool:
    """Whether ``path`` is a folder whose ``manifest.json`` says it is an fslab run."""
    try:
        data = read_json(path / MANIFEST, "manifest")
    except ValueError:
        return False
    return data.get("format") == FORMAT_NAME or data.get("fslab_run") == 1


@dataclass(frozen=True)
class Run:
    """A run directory read back; images, truth and results load on demand.

    A time series (``manifest.series``) is read one frame at a time: :meth:`at_frame`
    gives the run as frame k sees it, whose ``"measurement"`` image, truth and scene
    are those of that frame.

    Attributes
    ----------
    path : Path
    manifest : Manifest
    frame : int or None
        The frame of a time series this view shows (None: the run itself).
    """

    path: Path
    manifest: Manifest
    frame: int | None = None

    @property
    def series(self) -> SeriesSettings | None:
        """The time series of the run, or None when it has one measurement."""
        return self.manifest.series

    def at_frame(self, frame: int) -> Run:
        """The run as frame ``frame`` of its time series sees it.

        Raises
        ------
        ValueError
            If the run is not a time series, or has no such frame.
        """
        if self.series is None:
            raise ValueError(f"run {self.path} is not a time series (it has one measurement)")
        if not 0 <= frame < self.series.frames:
            raise ValueError(f"run {self.path}: no frame {frame} (frames 0.."
                             f"{self.series.frames - 1})")
        return dataclasses.replace(self, frame=frame)

    @property
    def time_s(self) -> float | None:
        """The instant of this view's frame (s), None for a run that is not a time series."""
        if self.series is None or self.frame is None:
            return None
        return self.series.times_s()[self.frame]

    @property
    def scene(self) -> SceneRecord:
        """The resolved scene (a frame's: with the interface at the frame's instant)."""
        scene = self.manifest.scene
        t = self.time_s
        if t is None or "time_s" not in scene.interface.params:
            return scene
        interface = dataclasses.replace(scene.interface,
                                        params={**scene.interface.params, "time_s": t})
        return dataclasses.replace(scene, interface=interface)

    @property
    def cameras(self) -> Mapping[str, PinholeCamera]:
        """The run's cameras by name."""
        return self.manifest.cameras

    @property
    def has_truth(self) -> bool:
        """Whether the run carries the exact surface and correspondences."""
        return self.manifest.has_truth

    def _name(self, name: str) -> str:
        """The stored name of image ``name`` (``"measurement"``: this frame's)."""
        if name != MEASUREMENT or self.series is None:
            return name
        if self.frame is None:
            raise ValueError(f"run {self.path} is a time series of {self.series.frames} "
                             "frames: read a frame's measurement through Run.at_frame(k)")
        return frame_image(self.frame)

    def image(self, camera: str, name: str, *, fmt: str = "exr") -> NDArray[Any]:
        """Image ``name`` of ``camera`` (``fmt`` "exr": float32, "tif": as stored)."""
        p = image_path(self.path, camera, self._name(name), fmt)
        if not p.is_file():
            raise ValueError(f"run {self.path}: no image {camera}/{p.name}")
        return read_exr(p) if fmt == "exr" else read_tiff(p)

    def has_image(self, camera: str, name: str, *, fmt: str = "exr") -> bool:
        """Whether the run holds image ``name`` of ``camera``."""
        return image_path(self.path, camera, self._name(name), fmt).is_file()

    def mask(self, camera: str) -> NDArray[np.bool_] | None:
        """The user's mask of ``camera`` (True: pixels to use), or None when it has none."""
        p = mask_path(self.path, camera)
        return read_mask(p) if p.is_file() else None

    def still_mask(self, camera: str) -> NDArray[np.bool_] | None:
        """The region of ``camera`` its setup marks as not under the interface (True), or
        None when it has none."""
        p = still_mask_path(self.path, camera)
        return read_mask(p) if p.is_file() else None

    def _frame_name(self, name: str) -> str | None:
        """``name``'s truth file of this frame (None: the run is not a time series)."""
        if self.series is None:
            return None
        if self.frame is None:
            raise TruthError(f"run {self.path} is a time series: its truth is per frame "
                             "(Run.at_frame(k))")
        return frame_truth_name(name, self.frame)

    def truth(self, camera: str) -> CameraTruth:
        """The exact per-pixel truth of ``camera`` (of this frame, in a time series).

        Raises
        ------
        ValueError
            If the run has no truth (a lab's own images), or the file is missing.
        """
        paths = [truth_path(self.path, camera)]
        frame = self._frame_name(camera)
        if frame is not None:
            paths.append(truth_path(self.path, frame))
        for p in paths:
            self._need_truth(p)
        return CameraTruth.from_files(*paths)

    def height_truth(self) -> HeightTruth:
        """The analytic interface elevation on the object grid (of this frame)."""
        p = truth_path(self.path, self._frame_name(HEIGHT_TRUTH) or HEIGHT_TRUTH)
        self._need_truth(p)
        return HeightTruth.from_arrays(read_npz(p), p)

    def _need_truth(self, p: Path) -> None:
        if not self.has_truth:
            raise TruthError(f"run {self.path} has no truth (its images are not rendered)")
        if not p.is_file():
            raise TruthError(f"run {self.path}: no truth file {p.relative_to(self.path)}")

    def recon_dir(self, method: str) -> Path:
        """``recon/<method>/`` of this run."""
        return recon_dir(self.path, method)

    def result(self, method: str) -> ReconResult:
        """The last reconstruction of ``method`` (``recon/<method>/result.json``)."""
        return read_result(self.recon_dir(method))


def load_run(path: str | Path) -> Run:
    """Read a run directory written by ``fslab render`` (any format this fslab knows).

    Raises
    ------
    ValueError
        One line: not a complete run (no ``manifest.json``), a manifest that is
        not JSON, lacks what a run needs, or was written by a newer fslab.
    """
    p = Path(path)
    mf = p / MANIFEST
    if not mf.is_file():
        raise ValueError(f"{str(p)!r} is not a complete fslab run (no {MANIFEST})")
    try:
        data = read_json(mf, "manifest")
    except ValueError as exc:
        raise ManifestError(str(exc)) from None
    return Run(path=p, manifest=Manifest.from_dict(data, source=str(mf)))


class RunWriter:
    """Write a run directory atomically.

    Use as a context manager; nothing appears at ``out_dir`` unless the block
    finishes and :meth:`commit` was called. Only a folder that is an fslab run
    (or an empty folder) is ever replaced: anything else at ``out_dir`` is
    refused with one line, and nothing of it is touched.

    Parameters
    ----------
    out_dir : Path
        Final location of the run.
    overwrite : bool
        Replace an existing run at ``out_dir``.
    report : callable, optional
        Called with one line for each stale partial copy removed (left by an
        interrupted earlier render into the same place).
    """

    def __init__(self, out_dir: str | Path, *, overwrite: bool = False,
                 report: Callable[[str], None] | None = None) -> None:
        self.out_dir = Path(out_dir).resolve()
        self._check_target(str(out_dir), overwrite)
        make_parent(self.out_dir)
        for stale in clean_stale(self.out_dir):
            if report is not None:
                report(f"removed {stale}, left by an interrupted earlier render")
        self.overwrite = overwrite
        self.tmp = new_partial(self.out_dir)
        self._committed = False

    def _check_target(self, shown: str, overwrite: bool) -> None:
        out = self.out_dir
        if not (out.exists() or out.is_symlink()):
            return
        if not out.is_dir() or out.is_symlink():
            raise ValueError(f"-o {shown!r} is a file, not a run directory: choose another path")
        if not any(out.iterdir()):
            return  # an empty folder: nothing to lose
        if not is_run(out):
            raise ValueError(f"-o {shown!r} exists and is not an fslab run (no fslab "
                             f"{MANIFEST}): not touched; choose a new directory")
        if not overwrite:
            raise ValueError(f"-o {shown!r} already exists: choose a new directory or pass "
                             "--overwrite")

    def __enter__(self) -> RunWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if not self._committed:
            shutil.rmtree(self.tmp, ignore_errors=True)

    def image(self, camera: str, name: str, image: NDArray[Any], *,
              tiff_image: NDArray[Any] | None = None) -> None:
        """Store ``images/<camera>/<name>.exr`` (float) and ``.tif`` (16-bit).

        ``tiff_image`` (integer digital numbers) replaces the scaled float for
        the TIFF when given (physical mode).
        """
        exr = image_path(self.tmp, camera, name, "exr")
        exr.parent.mkdir(parents=True, exist_ok=True)
        write_exr(exr, image)
        write_tiff(image_path(self.tmp, camera, name, "tif"),
                   image if tiff_image is None else tiff_image)

    def mask(self, camera: str, mask: NDArray[np.bool_]) -> None:
        """Store ``masks/<camera>.png`` (True: pixels to use)."""
        p = mask_path(self.tmp, camera)
        p.parent.mkdir(parents=True, exist_ok=True)
        write_mask(p, mask)

    def still_mask(self, camera: str, mask: NDArray[np.bool_]) -> None:
        """Store ``masks/still/<camera>.png`` (True: the region not under the interface)."""
        p = still_mask_path(self.tmp, camera)
        p.parent.mkdir(parents=True, exist_ok=True)
        write_mask(p, mask)

    def preview(self, camera: str, name: str, image: NDArray[Any]) -> None:
        """Store an 8-bit PNG preview under ``previews/``."""
        d = self.tmp / "previews"
        d.mkdir(parents=True, exist_ok=True)
        write_preview(d / f"{camera}_{name}.png", image)

    def scene_file(self, name: str, data: bytes) -> None:
        """Store ``scene/<name>``: one file of the Mitsuba scene export (XML, PLY, EXR)."""
        p = scene_path(self.tmp, name)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(data)

    def camera_truth(self, camera: str, truth: CameraTruth, *, frame: int | None = None
                     ) -> None:
        """Store ``truth/<camera>.npz``; of a time series' frame, ``truth/<camera>_0007.npz``.

        A frame's file holds what changes with the frame; ``truth/<camera>.npz``
        then holds what every frame shares (written with the first frame stored).
        """
        if frame is None:
            self._truth(camera, truth.to_arrays())
            return
        if not truth_path(self.tmp, camera).is_file():
            self._truth(camera, truth.shared_arrays())
        self._truth(frame_truth_name(camera, frame), truth.frame_arrays())

    def height_truth(self, truth: HeightTruth, *, frame: int | None = None) -> None:
        """Store ``truth/height.npz`` (of a time series' frame: ``truth/height_0007.npz``)."""
        name = HEIGHT_TRUTH if frame is None else frame_truth_name(HEIGHT_TRUTH, frame)
        self._truth(name, truth.to_arrays())

    def _truth(self, name: str, arrays: dict[str, NDArray[Any]]) -> None:
        p = truth_path(self.tmp, name)
        p.parent.mkdir(parents=True, exist_ok=True)
        write_npz(p, arrays)

    def commit(self, manifest: Manifest) -> Path:
        """Write ``manifest.json`` and move the run into place."""
        write_json(self.tmp / MANIFEST, manifest.to_dict())
        self._check_target(str(self.out_dir), self.overwrite)  # again: it may have appeared
        replace_dir(self.tmp, self.out_dir)
        self._committed = True
        return self.out_dir
