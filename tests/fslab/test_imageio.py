"""The image files labs have, each written by its own writer and read back as stored.

Every case writes a small image with the format's usual writer (OpenCV for BMP,
JPEG and PNG, ``tifffile`` for TIFF: packed bits, compression, pages) and checks
that :func:`fslab.rundir.read_stored_image` returns the same numbers and the bits
per sample the file declares.
"""

from __future__ import annotations

import re
import struct
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest
import tifffile

from fslab.rundir import image_pages, read_image, read_stored_image, read_stored_pages

OPENPIV_DATA = Path(__import__("openpiv").__file__).parent / "data"


def _grey(rng: np.random.Generator, bits: int, shape: tuple[int, int] = (48, 64)) -> np.ndarray:
    dtype = np.uint8 if bits <= 8 else np.uint16
    return rng.integers(0, 2**bits, shape).astype(dtype)


@pytest.mark.parametrize("bits", [10, 12, 14])
def test_packed_tiff_declares_its_bits(tmp_path: Path, rng: np.random.Generator,
                                       bits: int) -> None:
    data = _grey(rng, bits)
    path = tmp_path / f"packed{bits}.tif"
    tifffile.imwrite(path, data, bitspersample=bits)  # packed: `bits` bits a sample
    assert path.stat().st_size < data.nbytes  # it is packed, not 16 bits a sample
    stored = read_stored_image(path)
    assert stored.bits == bits
    np.testing.assert_array_equal(stored.pixels, data)


@pytest.mark.parametrize("compression", ["zlib", "lzw", "zstd", "jpeg2000"])
def test_compressed_tiff(tmp_path: Path, rng: np.random.Generator, compression: str) -> None:
    data = _grey(rng, 16)
    path = tmp_path / f"{compression}.tif"
    tifffile.imwrite(path, data, compression=compression)  # lossless for all four
    stored = read_stored_image(path)
    assert stored.bits == 16
    np.testing.assert_array_equal(stored.pixels, data)


def test_multi_page_tiff_is_read_page_by_page(tmp_path: Path,
                                              rng: np.random.Generator) -> None:
    film = np.stack([_grey(rng, 12) for _ in range(5)])
    path = tmp_path / "film.tif"
    tifffile.imwrite(path, film, photometric="minisblack", bitspersample=12)
    assert image_pages(path) == 5
    pages = read_stored_pages(path)
    assert [p.bits for p in pages] == [12] * 5
    for k in range(5):
        np.testing.assert_array_equal(pages[k].pixels, film[k])
    np.testing.assert_array_equal(read_stored_image(path, 3).pixels, film[3])
    # frames appended one at a time (a camera's recorder) are pages too
    appended = tmp_path / "appended.tif"
    for frame in film[:3]:
        tifffile.imwrite(appended, frame, append=True)
    assert image_pages(appended) == 3
    with pytest.raises(ValueError, match=r"film\.tif: has 5 page\(s\), not a page 7"):
        read_stored_image(path, 7)


@pytest.mark.parametrize(("suffix", "bits"), [(".bmp", 8), (".png", 8), (".png", 16)])
def test_lossless_opencv_formats(tmp_path: Path, rng: np.random.Generator, suffix: str,
                                 bits: int) -> None:
    data = _grey(rng, bits)
    path = tmp_path / f"img{bits}{suffix}"
    assert cv2.imwrite(str(path), data)
    stored = read_stored_image(path)
    assert stored.bits == bits and stored.pixels.dtype == data.dtype
    np.testing.assert_array_equal(stored.pixels, data)
    assert image_pages(path) == 1


def test_jpeg_is_read_as_opencv_decodes_it(tmp_path: Path, rng: np.random.Generator) -> None:
    data = _grey(rng, 8)
    path = tmp_path / "img.jpg"
    assert cv2.imwrite(str(path), data, [cv2.IMWRITE_JPEG_QUALITY, 95])
    stored = read_stored_image(path)
    assert stored.bits == 8 and stored.pixels.shape == data.shape
    np.testing.assert_array_equal(stored.pixels, cv2.imread(str(path), cv2.IMREAD_UNCHANGED))


def _with_sbit(png: bytes, bits: int) -> bytes:
    """The PNG with an ``sBIT`` chunk after its header (what a 12-bit camera writes)."""
    chunk = b"sBIT" + bytes([bits])
    sbit = struct.pack(">I", 1) + chunk + struct.pack(">I", zlib.crc32(chunk))
    end_of_ihdr = 8 + 8 + 13 + 4  # signature, IHDR length and type, its data, its CRC
    return png[:end_of_ihdr] + sbit + png[end_of_ihdr:]


def test_png_significant_bits(tmp_path: Path, rng: np.random.Generator) -> None:
    data = _grey(rng, 12)
    ok, buf = cv2.imencode(".png", data)
    assert ok
    path = tmp_path / "sbit.png"
    path.write_bytes(_with_sbit(buf.tobytes(), 12))
    stored = read_stored_image(path)
    assert stored.bits == 12
    np.testing.assert_array_equal(stored.pixels, data)  # OpenCV skips the chunk


def test_unknown_and_damaged_files_are_one_line(tmp_path: Path) -> None:
    gif = tmp_path / "a.gif"
    gif.write_bytes(b"GIF89a")
    with pytest.raises(ValueError, match=r"a\.gif: unknown image type '\.gif' \(allowed "):
        read_stored_image(gif)
    for name in ("bad.tif", "bad.bmp", "bad.jpg"):
        (tmp_path / name).write_bytes(b"not an image")
        with pytest.raises(ValueError, match=re.escape(f"{name}: not a readable")):
            read_stored_image(tmp_path / name)


@pytest.mark.parametrize("path", sorted(OPENPIV_DATA.glob("test1/*.bmp"))
                         + sorted(OPENPIV_DATA.glob("test4/*.tif")), ids=lambda p: p.name)
def test_openpiv_test_images(path: Path) -> None:
    """OpenPIV's shipped image pairs read as OpenCV reads them (8-bit grey)."""
    stored = read_stored_image(path)
    assert stored.bits == 8
    expected = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(stored.pixels, expected)
    np.testing.assert_array_equal(read_image(path), expected)


def test_damaged_tiff_is_one_line_without_tifffile_warnings(
        tmp_path: Path, rng: np.random.Generator, capfd: pytest.CaptureFixture[str]) -> None:
    """A TIFF header pointing nowhere, and one whose strips do not match its declared size:
    the error names the file, and tifffile's own warnings do not reach stderr."""
    bad = tmp_path / "bad.tif"
    bad.write_bytes(b"II*\x00garbage" * 10)  # the first page's offset lies past the end
    with pytest.raises(ValueError, match=re.escape(f"{bad}: not a readable TIFF image (it "
                                                   "holds no image)")):
        read_stored_image(bad)
    big = tmp_path / "big.tif"
    tifffile.imwrite(big, _grey(rng, 16), compression="zlib")
    with tifffile.TiffFile(big) as tif:
        tags = [tif.pages[0].tags[k] for k in ("ImageWidth", "ImageLength")]
        where = [(t.valueoffset, "<H" if int(t.dtype) == 3 else "<I") for t in tags]
    data = bytearray(big.read_bytes())
    for offset, fmt in where:
        struct.pack_into(fmt, data, offset, 60000)
    big.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=re.escape(f"{big}: a 60000 x 60000 uint16 image")):
        read_stored_image(big)
    assert capfd.readouterr().err == ""


def test_planar_tiff_has_its_samples_last(tmp_path: Path, rng: np.random.Generator) -> None:
    """A planar RGB TIFF (one plane per sample) reads as (rows, cols, 3), as a contiguous one."""
    rgb = np.stack([_grey(rng, 8) for _ in range(3)], axis=-1)
    path = tmp_path / "planar.tif"
    tifffile.imwrite(path, np.moveaxis(rgb, -1, 0), photometric="rgb", planarconfig="separate")
    np.testing.assert_array_equal(read_stored_image(path).pixels, rgb)
