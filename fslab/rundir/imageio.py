"""Image files of a run directory: the one owner of the TIFF, EXR and PNG formats.

Float images are stored twice: ``.exr`` (float32, what the reconstruction
reads) and ``.tif`` (16-bit; floats in [0, 1] scaled to 0..65535, or a
sensor's digital numbers as they are), both uncompressed: the noise of a rendered
or recorded image leaves little to deflate (a 2048 px measurement image: the 16-bit
TIFF 29 % smaller with zlib, the float32 EXR 22 % with ZIP), for 50 and 11 times
the write time. Compressed files written elsewhere are read all the same. PNG is
for 8-bit previews only. A file that cannot be read gives one line naming it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "read_exr",
    "read_image",
    "read_mask",
    "read_tiff",
    "write_exr",
    "write_mask",
    "write_preview",
    "write_tiff",
]


def write_tiff(path: Path, image: NDArray[Any]) -> None:
    """Write an uncompressed 16-bit grayscale TIFF (floats in [0, 1] are scaled to 0..65535)."""
    import tifffile

    if np.issubdtype(image.dtype, np.floating):
        data = np.clip(np.rint(np.nan_to_num(image) * 65535.0), 0, 65535).astype(np.uint16)
    else:
        data = image.astype(np.uint16)
    tifffile.imwrite(path, data)


def read_tiff(path: Path) -> NDArray[Any]:
    """Read a TIFF image as stored.

    Raises
    ------
    ValueError
        ``"PATH: not a readable TIFF image (...)"``.
    """
    import tifffile

    try:
        return np.asarray(tifffile.imread(path))
    except Exception as exc:  # tifffile raises several kinds for damaged files
        raise ValueError(f"{path}: not a readable TIFF image ({_reason(exc)})") from None


def write_exr(path: Path, image: NDArray[Any], channel: str = "Y") -> None:
    """Write one float32 channel to an uncompressed OpenEXR file."""
    import OpenEXR

    header = {"compression": OpenEXR.NO_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, {channel: np.ascontiguousarray(image, dtype=np.float32)}) as f:
        f.write(str(path))


def read_exr(path: Path) -> NDArray[np.float32]:
    """Read the first channel (``Y`` if present) of an OpenEXR file as float32.

    Raises
    ------
    ValueError
        ``"PATH: not a readable EXR image (...)"`` (e.g. a truncated file).
    """
    import OpenEXR

    try:
        with OpenEXR.File(str(path)) as f:
            channels = f.channels()
            key = "Y" if "Y" in channels else next(iter(channels))
            return np.array(channels[key].pixels, dtype=np.float32)
    except Exception as exc:  # OpenEXR raises RuntimeError/OSError/StopIteration
        raise ValueError(f"{path}: not a readable EXR image ({_reason(exc)})") from None


def read_image(path: Path) -> NDArray[Any]:
    """An image by its suffix: ``.exr`` (float32), ``.tif``/``.tiff`` or ``.png`` (as stored)."""
    suffix = path.suffix.lower()
    if suffix == ".exr":
        return read_exr(path)
    if suffix in (".tif", ".tiff"):
        return read_tiff(path)
    if suffix == ".png":
        import cv2

        img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise ValueError(f"{path}: not a readable PNG image")
        return np.asarray(img)
    raise ValueError(f"{path}: unknown image type {suffix!r} (allowed .exr, .tif, .tiff, .png)")


def write_preview(path: Path, image: NDArray[Any]) -> None:
    """An 8-bit PNG of a float image in [0, 1] (NaN as 0)."""
    import cv2

    img = np.nan_to_num(np.array(image, dtype=np.float32), nan=0.0)  # one working copy
    np.clip(img, 0, 1, out=img)
    img *= 255
    cv2.imwrite(str(path), np.rint(img, out=img).astype(np.uint8))


def write_mask(path: Path, mask: NDArray[np.bool_]) -> None:
    """An 8-bit PNG of a boolean mask: 255 where True (pixels to use), 0 elsewhere."""
    import cv2

    cv2.imwrite(str(path), np.where(np.asarray(mask, dtype=bool), 255, 0).astype(np.uint8))


def read_mask(path: Path) -> NDArray[np.bool_]:
    """A mask image (PNG, TIFF, ...; any channel count) as bool: True where non-zero.

    Raises
    ------
    ValueError
        One line naming the file when it cannot be read.
    """
    img = read_image(path)
    if img.ndim == 3:
        img = img.max(axis=2)
    return np.asarray(img > 0)


def _reason(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__
