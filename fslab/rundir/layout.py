"""Names and places inside a run directory (one definition of each).

See ``docs/run-directory.md`` for the whole format.
"""

from __future__ import annotations

from pathlib import Path

from fslab.validate import file_name

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "FORMAT_VERSION_STILL",
    "HEIGHT_TRUTH",
    "IMAGE_NAMES",
    "MANIFEST",
    "MEASUREMENT",
    "RESULT",
    "SCENE_DIR",
    "calib_image",
    "frame_image",
    "frame_truth_name",
    "image_path",
    "mask_path",
    "recon_dir",
    "scene_path",
    "still_mask_path",
    "truth_path",
]

#: ``manifest.json``'s ``format`` field: what marks a folder as an fslab run.
FORMAT_NAME = "fslab-run"
#: Version of the format written by this fslab (``manifest.json``'s ``format_version``).
#: 1: the first format (``"fslab_run": 1``); 2: adds ``scaling`` and ``has_truth``,
#: per-camera PIV statistics and ``recon/<method>/result.json``; 3: a time series
#: (``series``, frame images and truths). A run that is not a time series is written
#: as format 2, which an fslab without time series still reads.
FORMAT_VERSION = 3
#: The format a run without a time series is written in.
FORMAT_VERSION_STILL = 2

MANIFEST = "manifest.json"
#: The images each camera may have, in render order.
IMAGE_NAMES = ("calib_z0", "calib_z1", "reference", "flat_reference", "measurement")
#: The image of the deformed interface (a time series has one per frame: :func:`frame_image`).
MEASUREMENT = "measurement"
#: Name of the height truth (``truth/height.npz``) beside the per-camera truths.
HEIGHT_TRUTH = "height"
#: A reconstruction's record inside ``recon/<method>/``.
RESULT = "result.json"
#: The folder of the rendered scene as Mitsuba 3 files (``fslab render --export-scene``).
SCENE_DIR = "scene"


def _plain(what: str, name: str) -> str:
    """``name`` if it names one file or folder inside the run (no separator, no ``..``):
    every name a run's paths are made of (cameras, images, methods) passes through here."""
    return file_name(f"run directory: {what} name", name)


def image_path(run: Path, camera: str, name: str, fmt: str = "exr") -> Path:
    """``images/<camera>/<name>.<fmt>``."""
    return run / "images" / _plain("camera", camera) / f"{_plain('image', name)}.{fmt}"


def calib_image(plane: int) -> str:
    """Name of the calibration-target image on plane ``plane`` (0, 1, ...): ``calib_z<k>``."""
    return f"calib_z{plane}"


def frame_image(frame: int) -> str:
    """Name of the measurement image of frame ``frame`` of a time series: ``measurement_0007``."""
    return f"{MEASUREMENT}_{frame:04d}"


def frame_truth_name(name: str, frame: int) -> str:
    """Name of frame ``frame``'s truth of a camera or of the height: ``<name>_0007``."""
    return f"{name}_{frame:04d}"


def mask_path(run: Path, camera: str) -> Path:
    """``masks/<camera>.png``: the user's mask of a camera (non-zero: pixels to use)."""
    return run / "masks" / f"{_plain('camera', camera)}.png"


def still_mask_path(run: Path, camera: str) -> Path:
    """``masks/still/<camera>.png``: a camera's region not under the interface (non-zero:
    pixels whose displacement is the camera's or the backdrop's motion only)."""
    return run / "masks" / "still" / f"{_plain('camera', camera)}.png"


def truth_path(run: Path, name: str) -> Path:
    """``truth/<name>.npz`` (a camera's truth, or :data:`HEIGHT_TRUTH`)."""
    return run / "truth" / f"{_plain('truth', name)}.npz"


def recon_dir(run: Path, method: str) -> Path:
    """``recon/<method>/``: written by a reconstruction."""
    return run / "recon" / _plain("method", method)


def scene_path(run: Path, name: str) -> Path:
    """``scene/<name>``: a file of the Mitsuba scene export (``name`` may hold folders).

    Raises
    ------
    ValueError
        A ``name`` that is absolute or climbs out of ``scene/`` with ``..``.
    """
    rel = Path(name)
    if rel.is_absolute() or ".." in rel.parts or not rel.parts:
        raise ValueError(f"scene file {name!r}: must be a relative path inside {SCENE_DIR}/")
    return run / SCENE_DIR / rel
