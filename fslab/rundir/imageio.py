"""Image files: the one owner of the TIFF, EXR, PNG, BMP and JPEG formats.

Float images are stored twice: ``.exr`` (float32, what the reconstruction
reads) and ``.tif`` (16-bit; floats in [0, 1] scaled to 0..65535, or a
sensor's digital numbers as they are), both uncompressed: the noise of a rendered
or recorded image leaves little to deflate (a 2048 px measurement image: the 16-bit
TIFF 29 % smaller with zlib, the float32 EXR 22 % with ZIP), for 50 and 11 times
the write time. Compressed files written elsewhere are read all the same. PNG is
for 8-bit previews only. A file that cannot be read gives one line naming it.

A lab's camera files are read in every format labs have (:func:`read_stored_image`):
TIFF of 8 to 16 bits per sample, packed (10-, 12-bit) or compressed (through
``tifffile`` and ``imagecodecs``), and multi-page (a film in one file, one frame a
page: :func:`image_pages`); PNG of 8 or 16 bits; BMP and JPEG (8-bit, the format of
high-speed cameras and of PIV test images); OpenEXR (float). Each with the bits per
sample its file declares: TIFF's ``BitsPerSample``, PNG's ``sBIT`` chunk when present,
else the pixel type's width.

Every image is sized from its file's header before it is decoded (TIFF pages'
shape and type, OpenEXR's data window and channels, the PNG, BMP and JPEG
header as Pillow reads it): one above ``FSLAB_MAX_IMAGE_BYTES``
(:mod:`fslab.limits`) is refused in one line that gives its size, so a small
compressed file that declares a huge image is not decoded.
"""

from __future__ import annotations

import logging
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fslab.limits import check_size

# tifffile logs what it finds wrong in a damaged file as warnings; with no handler set up,
# Python's last-resort handler would print them on stderr above fslab's one-line error
logging.getLogger("tifffile").addHandler(logging.NullHandler())

__all__ = [
    "CAMERA_SUFFIXES",
    "StoredImage",
    "image_pages",
    "read_exr",
    "read_image",
    "read_mask",
    "read_stored_image",
    "read_stored_pages",
    "read_tiff",
    "stored_bytes",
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
        with tifffile.TiffFile(path) as tif:
            series = tif.series[0]
            _check_bytes(path, tuple(series.shape), np.dtype(series.dtype))
            return np.asarray(series.asarray())
    except ValueError as exc:
        if str(exc).startswith(str(path)):
            raise
        raise ValueError(f"{path}: not a readable TIFF image ({_reason(exc)})") from None
    except Exception as exc:  # tifffile raises several kinds for damaged files
        raise ValueError(f"{path}: not a readable TIFF image ({_reason(exc)})") from None


def _check_bytes(path: Path, shape: tuple[int, ...], dtype: np.dtype[Any]) -> int:
    """The bytes of a decoded ``shape`` image of ``dtype``, if within ``FSLAB_MAX_IMAGE_BYTES``."""
    nbytes = int(np.prod(shape, dtype=object)) * dtype.itemsize
    dims = " x ".join(str(int(n)) for n in shape)
    return check_size(f"{path}: a {dims} {dtype.name} image", nbytes, "FSLAB_MAX_IMAGE_BYTES")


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
        with OpenEXR.File(str(path), header_only=True) as f:
            (x0, y0), (x1, y1) = (tuple(c) for c in f.header()["dataWindow"])
            n_channels = max(len(f.channels()), 1)
    except Exception as exc:  # OpenEXR raises RuntimeError/OSError/StopIteration
        raise ValueError(f"{path}: not a readable EXR image ({_reason(exc)})") from None
    # every channel is decoded, each as float32 at most
    _check_bytes(path, (int(y1) - int(y0) + 1, int(x1) - int(x0) + 1, n_channels),
                 np.dtype(np.float32))
    try:
        with OpenEXR.File(str(path)) as f:
            channels = f.channels()
            key = "Y" if "Y" in channels else next(iter(channels))
            return np.array(channels[key].pixels, dtype=np.float32)
    except Exception as exc:  # OpenEXR raises RuntimeError/OSError/StopIteration
        raise ValueError(f"{path}: not a readable EXR image ({_reason(exc)})") from None


#: Image file suffixes :func:`read_image` and :func:`read_stored_image` read.
CAMERA_SUFFIXES = (".tif", ".tiff", ".png", ".bmp", ".jpg", ".jpeg", ".exr")
_CV2_SUFFIXES = (".png", ".bmp", ".jpg", ".jpeg")


@dataclass(frozen=True)
class StoredImage:
    """One image (one page of a multi-page TIFF) as its file stores it.

    Attributes
    ----------
    pixels : ndarray (H, W) or (H, W, C)
        The file's own numbers (a colour BMP, JPEG or PNG in OpenCV's BGR order).
    bits : int
        Bits per sample the file declares: TIFF ``BitsPerSample`` (a packed 12-bit
        TIFF: 12), PNG ``sBIT`` if present, else the pixel type's width (32 or 64 for
        floating point).
    """

    pixels: NDArray[Any]
    bits: int


def read_image(path: Path) -> NDArray[Any]:
    """An image by its suffix: ``.exr`` (float32), else (TIFF, PNG, BMP, JPEG) as stored.

    A multi-page TIFF comes as its pages stacked (see :func:`read_stored_pages`).
    """
    suffix = path.suffix.lower()
    if suffix == ".exr":
        return read_exr(path)
    if suffix in (".tif", ".tiff"):
        return read_tiff(path)
    if suffix in _CV2_SUFFIXES:
        return _read_cv2(path)
    raise ValueError(f"{path}: unknown image type {suffix!r} (allowed "
                     f"{', '.join(CAMERA_SUFFIXES)})")


def image_pages(path: Path) -> int:
    """How many images the file holds: a multi-page TIFF's pages, else 1.

    Raises
    ------
    ValueError
        One line naming the file when it cannot be read.
    """
    if path.suffix.lower() not in (".tif", ".tiff"):
        return 1
    import tifffile

    try:
        with tifffile.TiffFile(path) as tif:
            return len(tif.pages)
    except Exception as exc:  # tifffile raises several kinds for damaged files
        raise ValueError(f"{path}: not a readable TIFF image ({_reason(exc)})") from None


def read_stored_image(path: Path, page: int = 0) -> StoredImage:
    """One image of a file (``page`` of a multi-page TIFF) and the bits it declares.

    Raises
    ------
    ValueError
        One line naming the file: unreadable, an unknown suffix, no such page.
    """
    suffix = path.suffix.lower()
    if suffix in (".tif", ".tiff"):
        pages = read_stored_pages(path, (page,))
        return pages[0]
    if page != 0:
        raise ValueError(f"{path}: has one image, not a page {page}")
    if suffix == ".exr":
        img = read_exr(path)
        return StoredImage(img, 8 * img.dtype.itemsize)
    img = read_image(path)
    bits = 8 * img.dtype.itemsize
    if suffix == ".png":
        bits = _png_significant_bits(path) or bits
    return StoredImage(img, bits)


def read_stored_pages(path: Path, pages: tuple[int, ...] | None = None
                      ) -> tuple[StoredImage, ...]:
    """The pages of a TIFF file (all, or those listed), each with its ``BitsPerSample``.

    Raises
    ------
    ValueError
        One line naming the file: unreadable, or no such page.
    """
    import tifffile

    try:
        with tifffile.TiffFile(path) as tif:
            n = len(tif.pages)
            if n == 0:
                raise ValueError(f"{path}: not a readable TIFF image (it holds no image)")
            wanted = range(n) if pages is None else pages
            for k in wanted:
                if not 0 <= k < n:
                    raise ValueError(f"{path}: has {n} page(s), not a page {k}")
            # sized from the pages' headers before any is decoded: each, then all together
            total = sum(_check_bytes(path, tuple(tif.pages[k].shape),
                                     np.dtype(tif.pages[k].dtype)) for k in wanted)
            check_size(f"{path}: {len(wanted)} pages", total, "FSLAB_MAX_IMAGE_BYTES")
            out = []
            for k in wanted:
                tiff_page = tif.pages[k]
                bits = int(getattr(tiff_page, "bitspersample", 0))
                data = np.asarray(tiff_page.asarray())
                if data.ndim == 3 and str(getattr(tiff_page, "axes", "")).startswith("S"):
                    # planar configuration (one plane per sample): samples last, as the rest
                    data = np.moveaxis(data, 0, -1)
                out.append(StoredImage(data, bits or 8 * data.dtype.itemsize))
            return tuple(out)
    except ValueError as exc:
        if str(exc).startswith(str(path)):
            raise
        raise ValueError(f"{path}: not a readable TIFF image ({_reason(exc)})") from None
    except Exception as exc:  # tifffile raises several kinds for damaged files
        raise ValueError(f"{path}: not a readable TIFF image ({_reason(exc)})") from None


def stored_bytes(path: Path) -> int:
    """The bytes a PNG, BMP or JPEG file decodes to, from its header (Pillow, not decoded).

    Raises
    ------
    ValueError
        One line naming the file when its header cannot be read.
    """
    from PIL import BmpImagePlugin, JpegImagePlugin, PngImagePlugin

    kinds: dict[str, Any] = {
        ".png": PngImagePlugin.PngImageFile, ".bmp": BmpImagePlugin.BmpImageFile,
        ".jpg": JpegImagePlugin.JpegImageFile, ".jpeg": JpegImagePlugin.JpegImageFile}
    kind = kinds[path.suffix.lower()]
    try:
        # the plugin class reads the header only, and skips Pillow's own pixel cap
        with kind(str(path)) as im:
            width, height = im.size
            bands = len(im.getbands())
            args = im.tile[0].args if im.tile else ""
            raw = args if isinstance(args, str) else str(args[0]) if args else ""
            wide = "16" in im.mode or "16" in raw
            depth = 4 if im.mode in ("I", "F") else 2 if wide else 1
    except Exception as exc:  # Pillow raises SyntaxError/OSError/ValueError for bad headers
        raise ValueError(f"{path}: not a readable {path.suffix.lstrip('.').upper()} image "
                         f"({_reason(exc)})") from None
    shape = (height, width) if bands == 1 else (height, width, bands)
    return _check_bytes(path, shape, np.dtype(f"u{depth}"))


def _read_cv2(path: Path) -> NDArray[Any]:
    import cv2

    stored_bytes(path)  # sized from the header before decoding
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ValueError(f"{path}: not a readable {path.suffix.lstrip('.').upper()} image")
    return np.asarray(img)


def _png_significant_bits(path: Path) -> int | None:
    """The ``sBIT`` chunk's significant bits (the largest over the channels), if any.

    PNG stores 8 or 16 bits per sample; a camera of 10 or 12 bits says so in ``sBIT``,
    which comes before the image data. Neither OpenCV nor Pillow reports it.
    """
    with path.open("rb") as f:
        if f.read(8) != b"\x89PNG\r\n\x1a\n":
            return None
        while True:
            head = f.read(8)
            if len(head) < 8:
                return None
            length, kind = struct.unpack(">I4s", head)
            if kind in (b"IDAT", b"IEND"):
                return None
            data = f.read(length)
            f.seek(4, 1)  # the chunk's CRC
            if kind == b"sBIT" and data:
                return max(data)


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
