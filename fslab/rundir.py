"""The run directory: the contract between rendering and reconstruction.

Layout::

    OUT/
      manifest.json          scene as resolved, cameras, versions, seeds, timings
      images/<camera>/       <name>.tif (16-bit) and <name>.exr (float32)
                             names: calib_z0, calib_z1, reference,
                             flat_reference, measurement
      truth/height.npz       x_mm (nx,), y_mm (ny,), height_mm (ny, nx): the
                             analytic interface on the object grid
      truth/<camera>.npz     per pixel (H, W[, k]): landing_mm, landing_flat_mm,
                             surface_mm, disp_px, valid, tir, outside, caustic
      recon/<method>/        written by the reconstruction

A run is written into a hidden sibling directory and moved into place in one
``os.replace`` after ``manifest.json`` is written, so a failed or interrupted
render never leaves a directory that looks complete. :func:`load_run` reads a
run back; it never imports Mitsuba, so it serves real camera images as well.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fslab.camera import PinholeCamera

__all__ = [
    "IMAGE_NAMES",
    "Run",
    "RunWriter",
    "atomic_dir",
    "json_default",
    "load_run",
    "read_exr",
    "read_tiff",
    "replace_dir",
    "write_exr",
    "write_tiff",
]

IMAGE_NAMES = ("calib_z0", "calib_z1", "reference", "flat_reference", "measurement")
MANIFEST = "manifest.json"


def write_tiff(path: Path, image: NDArray[Any]) -> None:
    """Write a 16-bit grayscale TIFF (floats in [0, 1] are scaled to 0..65535)."""
    import tifffile

    if np.issubdtype(image.dtype, np.floating):
        data = np.clip(np.rint(np.nan_to_num(image) * 65535.0), 0, 65535).astype(np.uint16)
    else:
        data = image.astype(np.uint16)
    tifffile.imwrite(path, data, compression="zlib")


def read_tiff(path: Path) -> NDArray[Any]:
    """Read a TIFF image as stored."""
    import tifffile

    return np.asarray(tifffile.imread(path))


def write_exr(path: Path, image: NDArray[Any], channel: str = "Y") -> None:
    """Write one float32 channel to an OpenEXR file (ZIP compressed)."""
    import OpenEXR

    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, {channel: np.ascontiguousarray(image, dtype=np.float32)}) as f:
        f.write(str(path))


def read_exr(path: Path) -> NDArray[np.float32]:
    """Read the first channel of an OpenEXR file."""
    import OpenEXR

    with OpenEXR.File(str(path)) as f:
        channels = f.channels()
        key = "Y" if "Y" in channels else next(iter(channels))
        return np.array(channels[key].pixels, dtype=np.float32)


def replace_dir(tmp: Path, final: Path) -> Path:
    """Move the finished directory ``tmp`` to ``final``, replacing what was there.

    The old directory is first renamed aside, so ``final`` is at every moment
    either the old complete directory or the new one.
    """
    if final.exists():
        old = final.with_name(f".{final.name}.old-{os.getpid()}")
        os.replace(final, old)
        os.replace(tmp, final)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, final)
    return final


@contextmanager
def atomic_dir(final: str | Path) -> Iterator[Path]:
    """Write a directory atomically: yields a hidden temporary sibling of ``final``.

    On normal exit it replaces ``final`` (:func:`replace_dir`); on an exception
    it is removed and ``final`` is untouched.
    """
    target = Path(final)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.partial-", dir=target.parent))
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    replace_dir(tmp, target)


class RunWriter:
    """Write a run directory atomically.

    Use as a context manager; nothing appears at ``out_dir`` unless the block
    finishes and :meth:`commit` was called.

    Parameters
    ----------
    out_dir : Path
        Final location of the run.
    overwrite : bool
        Replace an existing run at ``out_dir``. Without it an existing
        directory is an error (nothing is touched).
    """

    def __init__(self, out_dir: str | Path, *, overwrite: bool = False) -> None:
        self.out_dir = Path(out_dir).resolve()
        if self.out_dir.exists() and not overwrite:
            raise ValueError(
                f"-o {str(out_dir)!r} already exists: choose a new directory or pass --overwrite"
            )
        self.overwrite = overwrite
        self.out_dir.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = Path(tempfile.mkdtemp(prefix=f".{self.out_dir.name}.partial-",
                                         dir=self.out_dir.parent))
        self._committed = False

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
        d = self.tmp / "images" / camera
        d.mkdir(parents=True, exist_ok=True)
        write_exr(d / f"{name}.exr", image)
        write_tiff(d / f"{name}.tif", image if tiff_image is None else tiff_image)

    def preview(self, camera: str, name: str, image: NDArray[Any]) -> None:
        """Store an 8-bit PNG preview under ``previews/``."""
        import cv2

        d = self.tmp / "previews"
        d.mkdir(parents=True, exist_ok=True)
        img = np.clip(np.nan_to_num(image.astype(np.float64)), 0, 1)
        cv2.imwrite(str(d / f"{camera}_{name}.png"), np.rint(img * 255).astype(np.uint8))

    def truth(self, name: str, **arrays: NDArray[Any]) -> None:
        """Store ``truth/<name>.npz`` (compressed)."""
        d = self.tmp / "truth"
        d.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(d / f"{name}.npz", allow_pickle=False, **arrays)

    def path(self, *parts: str) -> Path:
        """A path inside the (temporary) run directory, parents created."""
        p = self.tmp.joinpath(*parts)
        p.parent.mkdir(parents=True, exist_ok=True)
        return p

    def commit(self, manifest: dict[str, Any]) -> Path:
        """Write ``manifest.json`` and move the run into place."""
        (self.tmp / MANIFEST).write_text(json.dumps(manifest, indent=2, default=json_default))
        if self.out_dir.exists() and not self.overwrite:
            raise ValueError(f"{self.out_dir} appeared while rendering; not overwritten")
        replace_dir(self.tmp, self.out_dir)
        self._committed = True
        return self.out_dir


def json_default(obj: Any) -> Any:
    """``json.dumps`` fallback for numpy scalars and arrays and paths."""
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


@dataclass(frozen=True)
class Run:
    """A run directory read back (images and truth load on demand).

    Attributes
    ----------
    path : Path
    manifest : dict
    cameras : dict of str to PinholeCamera
    """

    path: Path
    manifest: dict[str, Any]
    cameras: dict[str, PinholeCamera] = field(default_factory=dict)

    def image(self, camera: str, name: str, *, fmt: str = "exr") -> NDArray[Any]:
        """Image ``name`` of ``camera`` (``fmt`` "exr": float32, "tif": as stored)."""
        p = self.path / "images" / camera / f"{name}.{fmt}"
        if not p.is_file():
            raise ValueError(f"run {self.path}: no image {camera}/{name}.{fmt}")
        return read_exr(p) if fmt == "exr" else read_tiff(p)

    def truth(self, name: str) -> dict[str, NDArray[Any]]:
        """Truth arrays ``truth/<name>.npz`` (a camera name, or ``"height"``)."""
        p = self.path / "truth" / f"{name}.npz"
        if not p.is_file():
            raise ValueError(f"run {self.path}: no truth file truth/{name}.npz")
        with np.load(p) as data:
            return {k: data[k] for k in data.files}

    @property
    def scene(self) -> dict[str, Any]:
        """The resolved scene description."""
        return dict(self.manifest["scene"])


def load_run(path: str | Path) -> Run:
    """Read a run directory written by ``fslab render``.

    Raises
    ------
    ValueError
        If ``path`` is not a complete run (no ``manifest.json``).
    """
    p = Path(path)
    mf = p / MANIFEST
    if not mf.is_file():
        raise ValueError(f"{str(p)!r} is not a complete fslab run (no {MANIFEST})")
    manifest = json.loads(mf.read_text())
    cameras = {
        name: PinholeCamera.from_dict(data) for name, data in manifest.get("cameras", {}).items()
    }
    return Run(path=p, manifest=manifest, cameras=cameras)
