"""Content-addressed store of rendered images: each distinct image is rendered once.

An image's key is the digest of its *recipe*: everything it is made from (the
camera, the backdrop as printed, the interface's meshes and the stack when the
image looks through one, the render and sensor settings, the noise stream where
noise enters) plus the digest of the rendering code and the renderer's versions.
Two runs that ask for an image with the same recipe get the same bytes: the
cache hands back the float32 image (and the digital numbers of physical mode)
exactly as they were rendered, so a reused image is bit-identical to a new one.

The suite and the sweeps share one cache per runs folder (``<runs>/.image-cache``):
the calibration targets and the no-interface reference depend only on the
cameras, the target and the pattern, and the flat reference on the interface
only through the footprint-mean level, so most cases of a suite find them
there. Each entry is ``<key>.npz`` (the arrays, uncompressed) beside
``<key>.json`` (its recipe, for a person reading the folder). What images and
truth are made from is kept the same way under ``arrays/`` (``<key>.npy``):
the backdrops' rasters, the flat reference's trace of
each camera, so that a case whose images are new still finds the pattern
rasterised and the flat trace done, and what a run checks of its meshes (each
mesh's error against the analytic surface, each camera's mesh check), so that a
case whose measurement is the same image does not check it again. Deleting the
folder is always safe.

Processes that render at the same time take a lock per key, so an image two
cases need at once is rendered by the first and read by the second.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fslab.render.backend import renderer_versions
from fslab.rundir.atomic import atomic_file

__all__ = ["ARRAY_FOLDER", "CACHE_FOLDER", "CachedImage", "ImageCache", "code_digest",
           "recipe_key"]

#: Where a runs folder keeps its cache.
CACHE_FOLDER = ".image-cache"

#: The cache's subfolder of arrays that images and truth are made from.
ARRAY_FOLDER = "arrays"

#: Bumped when the entries' layout changes.
_LAYOUT = 1


@dataclass(frozen=True)
class CachedImage:
    """One image as the renderer returned it."""

    image: NDArray[np.float32]
    dn: NDArray[np.uint16] | None


@lru_cache(maxsize=1)
def code_digest() -> str:
    """Digest of the code that turns a recipe into an image.

    Every module of :mod:`fslab.render`, and the camera model and the settings it
    reads; any edit there gives new keys (an old entry is never reused by new code).
    """
    import fslab.camera
    import fslab.render
    import fslab.sections

    files = sorted(Path(fslab.render.__file__).parent.rglob("*.py"))
    files += [Path(fslab.camera.__file__), Path(fslab.sections.__file__)]
    h = hashlib.sha256()
    root = Path(fslab.render.__file__).parent
    for f in files:
        name = f.relative_to(root).as_posix() if f.is_relative_to(root) else f.name
        h.update(name.encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


def _canonical(recipe: dict[str, Any]) -> str:
    return json.dumps(recipe, sort_keys=True, separators=(",", ":"), allow_nan=True)


def recipe_key(recipe: dict[str, Any]) -> str:
    """The key of ``recipe`` (a JSON-ready dict): 32 hex digits.

    The code digest, the layout and the renderer's versions are added here, so
    callers describe the image only.
    """
    full = {"image": recipe, "code": code_digest(), "layout": _LAYOUT,
            "versions": renderer_versions()}
    return hashlib.sha256(_canonical(full).encode()).hexdigest()[:32]


def _write_atomic(path: Path, data: bytes) -> None:
    with atomic_file(path) as tmp:
        tmp.write_bytes(data)


class ImageCache:
    """A folder of rendered images, each under the key of its recipe.

    Parameters
    ----------
    folder : str or Path
        Created if missing.

    Attributes
    ----------
    hits, misses : int
        Lookups answered from the folder, and not (this object's).
    """

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.hits = 0
        self.misses = 0

    def _path(self, key: str, suffix: str) -> Path:
        return self.folder / f"{key}{suffix}"

    def _array_path(self, key: str, suffix: str) -> Path:
        return self.folder / ARRAY_FOLDER / f"{key}{suffix}"

    def load_array(self, key: str) -> NDArray[Any] | None:
        """The array stored under ``key``, or None (a damaged entry counts as missing).

        It is read into memory, not mapped: the process's heap, which keeps freed memory
        (:mod:`fslab.heap`), takes it where a freed array was, so a peak is no higher
        than with the array computed.
        """
        try:
            return np.load(self._array_path(key, ".npy"), allow_pickle=False)
        except (OSError, ValueError, EOFError):
            return None

    def store_array(self, key: str, array: NDArray[Any], recipe: dict[str, Any]) -> None:
        """Keep ``array`` under ``key``; written atomically (streamed: no copy in memory)."""
        _write_atomic(self._array_path(key, ".json"), json.dumps(recipe, indent=1).encode())
        with atomic_file(self._array_path(key, ".npy")) as tmp, open(tmp, "wb") as f:
            np.save(f, np.asarray(array), allow_pickle=False)

    def arrays(self, recipe: dict[str, Any], names: Sequence[str],
               make: Callable[[], Mapping[str, NDArray[Any]]]
               ) -> tuple[dict[str, NDArray[Any]], bool]:
        """The arrays ``names`` made from ``recipe``: from the folder when it holds them all,
        else ``make()``'s, kept there (under the recipe's lock, so that two processes make
        them once). Returns them and whether they came from the folder."""
        keys = {name: recipe_key({**recipe, "array": name}) for name in names}
        with self.claim(keys[names[0]]):
            kept = {name: self.load_array(key) for name, key in keys.items()}
            if all(a is not None for a in kept.values()):
                return {name: a for name, a in kept.items() if a is not None}, True
            made = make()
            for name, key in keys.items():
                self.store_array(key, made[name], {**recipe, "array": name})
        return {name: made[name] for name in names}, False

    def load(self, key: str) -> CachedImage | None:
        """The image stored under ``key``, or None (a damaged entry counts as missing)."""
        path = self._path(key, ".npz")
        try:
            with np.load(path, allow_pickle=False) as data:
                image = np.asarray(data["image"])
                dn = np.asarray(data["dn"]) if "dn" in data.files else None
        except (OSError, ValueError, KeyError, EOFError):
            self.misses += 1
            return None
        self.hits += 1
        return CachedImage(image=image, dn=dn)

    def store(self, key: str, image: NDArray[np.float32], dn: NDArray[np.uint16] | None,
              recipe: dict[str, Any]) -> None:
        """Keep ``image`` (and ``dn``) under ``key``; written atomically."""
        arrays: dict[str, NDArray[Any]] = {"image": np.ascontiguousarray(image)}
        if dn is not None:
            arrays["dn"] = np.ascontiguousarray(dn)
        data = io.BytesIO()
        np.savez(data, allow_pickle=False, **arrays)
        # the arrays last: an entry is there once its .npz is
        _write_atomic(self._path(key, ".json"), json.dumps(recipe, indent=1).encode())
        _write_atomic(self._path(key, ".npz"), data.getvalue())

    @contextlib.contextmanager
    def claim(self, key: str) -> Iterator[None]:
        """Hold the key's lock: another process asking for it waits until this one is done."""
        try:
            import fcntl
        except ImportError:  # no POSIX locks: two processes may render the same image
            yield
            return
        with open(self._path(key, ".lock"), "a") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(lock, fcntl.LOCK_UN)
