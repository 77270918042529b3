"""``truth/``: the exact surface and, per camera, where each pixel's central ray lands.

Written by the renderer from a float64 trace of the analytic surface (never
from the images); read by the scoring. See ``docs/run-directory.md`` for the
conventions: pixel centres at integer coordinates, ``disp_px = p - q``
sampled at the measurement pixel ``p``.
"""

from __future__ import annotations

import zipfile
import zlib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

__all__ = ["CameraTruth", "HeightTruth", "Landing", "NpzArrays", "TruthError", "read_npz",
           "write_npz"]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
Landing = Literal["interface", "flat", "flatref"]


class TruthError(ValueError):
    """A truth file that is missing or incomplete (one line naming it)."""


#: zlib level of the ``.npz`` members that are compressed (level 1 writes 1024 px camera
#: truth in 2.7 s against 4.5 s at numpy's level 6, for 4 % more bytes).
NPZ_COMPRESSLEVEL = 1

#: A member is deflated only where a sample of it shrinks below this fraction.  Float64
#: landings and displacements deflate to 0.62-0.87 of their size, at about 18 s of zlib per
#: 2048 px stereo case; they are stored.  Masks deflate to about 0.01 and a height grid
#: outside its footprint (NaN) to 0.04; they are compressed.
NPZ_DEFLATE_BELOW = 0.5

#: The sample: this many blocks of ``_SAMPLE_BLOCK`` bytes spread over the array.
_SAMPLE_BLOCKS = 16
_SAMPLE_BLOCK = 1 << 16


def _deflates(array: NDArray[Any]) -> bool:
    """Whether deflating an array at NPZ_COMPRESSLEVEL saves enough, judged on a sample of
    its bytes."""
    data = np.ascontiguousarray(array).reshape(-1).view(np.uint8)
    if data.size <= _SAMPLE_BLOCKS * _SAMPLE_BLOCK:
        sample = data.tobytes()
    else:
        starts = np.linspace(0, data.size - _SAMPLE_BLOCK, _SAMPLE_BLOCKS).astype(np.int64)
        sample = b"".join(data[s:s + _SAMPLE_BLOCK].tobytes() for s in starts)
    return len(zlib.compress(sample, NPZ_COMPRESSLEVEL)) < NPZ_DEFLATE_BELOW * max(len(sample), 1)


def write_npz(path: Path, arrays: dict[str, NDArray[Any]]) -> None:
    """Write arrays to an ``.npz`` that :func:`numpy.load` reads (no pickles).

    Each member is deflated or stored, whichever :func:`_deflates` says: float truth
    hardly compresses and would spend most of the write in zlib.
    """
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED,
                         compresslevel=NPZ_COMPRESSLEVEL) as archive:
        for name, array in arrays.items():
            arr = np.asanyarray(array)
            archive.compression = zipfile.ZIP_DEFLATED if _deflates(arr) else zipfile.ZIP_STORED
            with archive.open(f"{name}.npy", "w", force_zip64=True) as f:
                np.lib.format.write_array(f, arr, allow_pickle=False)


def read_npz(path: Path, required: tuple[str, ...] = ()) -> dict[str, NDArray[Any]]:
    """Arrays of an ``.npz`` file; one line naming it when it is missing or lacks a key."""
    if not path.is_file():
        raise TruthError(f"no file {path}")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
        raise TruthError(f"{path}: not a readable .npz file ({exc})") from None
    missing = [k for k in required if k not in arrays]
    if missing:
        raise TruthError(f"{path}: missing array {missing[0]!r}")
    return arrays


class NpzArrays(Mapping[str, NDArray[Any]]):
    """The arrays of one or more ``.npz`` files, each read on first use and then kept.

    Opening lists the files' arrays without decompressing any; ``arrays[name]`` reads
    that one.  A name in a later file replaces the same name in an earlier one (a time
    series frame's arrays over the arrays its frames share).  A camera's truth at
    2048 px holds about 450 MB of arrays, of which a reconstruction reads a few.
    """

    def __init__(self, *paths: Path) -> None:
        self._where: dict[str, Path] = {}
        self._loaded: dict[str, NDArray[Any]] = {}
        for path in paths:
            if not path.is_file():
                raise TruthError(f"no file {path}")
            try:
                with zipfile.ZipFile(path) as archive:
                    names = [n.removesuffix(".npy") for n in archive.namelist()
                             if n.endswith(".npy")]
            except (OSError, zipfile.BadZipFile) as exc:
                raise TruthError(f"{path}: not a readable .npz file ({exc})") from None
            self._where.update(dict.fromkeys(names, path))

    def __getitem__(self, name: str) -> NDArray[Any]:
        if name not in self._loaded:
            path = self._where[name]
            try:
                with np.load(path, allow_pickle=False) as data:
                    self._loaded[name] = data[name]
            except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
                raise TruthError(f"{path}: array {name!r} is not readable ({exc})") from None
        return self._loaded[name]

    def __contains__(self, name: object) -> bool:
        return name in self._where  # without reading it (Mapping's would)

    def __iter__(self) -> Iterator[str]:
        return iter(self._where)

    def __len__(self) -> int:
        return len(self._where)

    @property
    def loaded(self) -> frozenset[str]:
        """The names read so far."""
        return frozenset(self._loaded)


@dataclass(frozen=True, eq=False)
class CameraTruth:
    """Exact per-pixel truth of one camera (all arrays (H, W[, k]), float64 or bool).

    Attributes
    ----------
    landing_mm : (H, W, 2)
        Where the pixel's central ray lands on the pattern plane z = 0, through
        the interface (NaN where it does not get there).
    landing_flat_mm : (H, W, 2)
        The same without any interface (what the reference image sees).
    landing_flatref_mm : (H, W, 2)
        The same through a flat interface at the footprint-mean height (what
        the FS-SS flat reference image sees).
    surface_mm : (H, W, 3)
        Where the ray crosses the interface.
    disp_px : (H, W, 2)
        ``p - q``: the measurement pixel minus the reference pixel that sees the
        same pattern point, sampled at the measurement pixel ``p``.
    disp_flatref_px : (H, W, 2)
        The same against the flat-interface reference.
    valid, tir, outside, caustic : (H, W) bool
        Usable pixels; total internal reflection; ray leaves the slab or misses
        the pattern; rays cross (the pixel-to-pattern map folds).
    """

    landing_mm: FloatArray
    landing_flat_mm: FloatArray
    landing_flatref_mm: FloatArray
    surface_mm: FloatArray
    disp_px: FloatArray
    disp_flatref_px: FloatArray
    valid: BoolArray
    tir: BoolArray
    outside: BoolArray
    caustic: BoolArray

    def landing(self, through: Landing) -> FloatArray:
        """Landing points through the ``"interface"``, without one (``"flat"``), or the flat one."""
        name = {"interface": "landing_mm", "flat": "landing_flat_mm",
                "flatref": "landing_flatref_mm"}[through]
        landing: FloatArray = getattr(self, name)  # only that one is read from the file
        return landing

    #: The arrays every frame of a time series shares (they do not see the interface).
    SHARED_BY_FRAMES = ("landing_flat_mm", "landing_flatref_mm")

    def to_arrays(self) -> dict[str, NDArray[Any]]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def shared_arrays(self) -> dict[str, NDArray[Any]]:
        """The arrays that do not change from frame to frame (:attr:`SHARED_BY_FRAMES`)."""
        return {n: getattr(self, n) for n in self.SHARED_BY_FRAMES}

    def frame_arrays(self) -> dict[str, NDArray[Any]]:
        """The arrays of one frame: all but :attr:`SHARED_BY_FRAMES`."""
        return {k: a for k, a in self.to_arrays().items() if k not in self.SHARED_BY_FRAMES}

    @classmethod
    def _require(cls, arrays: Mapping[str, NDArray[Any]], source: Path) -> list[str]:
        """The truth's array names; one line naming ``source`` when ``arrays`` lacks one."""
        names = [f.name for f in fields(cls)]
        missing = [n for n in names if n not in arrays]
        if missing:
            raise TruthError(f"{source}: missing array {missing[0]!r}")
        return names

    @classmethod
    def from_arrays(cls, arrays: dict[str, NDArray[Any]], source: Path) -> CameraTruth:
        return cls(**{n: arrays[n] for n in cls._require(arrays, source)})

    @classmethod
    def from_files(cls, *paths: Path) -> CameraTruth:
        """The truth stored in ``paths`` (a later file's arrays over an earlier one's), each
        array read from its file on first use (:class:`NpzArrays`).

        Raises
        ------
        TruthError
            A file is missing or unreadable, or the files lack one of the arrays.
        """
        arrays = NpzArrays(*paths)
        cls._require(arrays, paths[-1])
        return _LazyCameraTruth(arrays)


class _LazyCameraTruth(CameraTruth):
    """A :class:`CameraTruth` whose arrays come from an :class:`NpzArrays` on first use."""

    _arrays: NpzArrays

    def __init__(self, arrays: NpzArrays) -> None:
        object.__setattr__(self, "_arrays", arrays)

    def __getattr__(self, name: str) -> Any:
        # Called only for what is not set yet: an array before its first use.
        if name in _CAMERA_ARRAYS:
            value = self._arrays[name]
            object.__setattr__(self, name, value)
            return value
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")


_CAMERA_ARRAYS = frozenset(f.name for f in fields(CameraTruth))


@dataclass(frozen=True, eq=False)
class HeightTruth:
    """The analytic elevation on the object grid: ``height_mm[i, j]`` at ``(x_mm[j], y_mm[i])``."""

    x_mm: FloatArray
    y_mm: FloatArray
    height_mm: NDArray[np.floating]

    def to_arrays(self) -> dict[str, NDArray[Any]]:
        return {"x_mm": self.x_mm, "y_mm": self.y_mm, "height_mm": self.height_mm}

    @classmethod
    def from_arrays(cls, arrays: dict[str, NDArray[Any]], source: Path) -> HeightTruth:
        for n in ("x_mm", "y_mm", "height_mm"):
            if n not in arrays:
                raise TruthError(f"{source}: missing array {n!r}")
        return cls(arrays["x_mm"], arrays["y_mm"], arrays["height_mm"])
