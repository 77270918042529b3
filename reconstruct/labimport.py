"""A lab's own images into a run directory: ``fslab import SETUP.toml --images DIR -o RUN``.

:func:`import_run` reads a setup file (:mod:`fslab.labsetup`) and the image
files it names, checks everything against the images before anything is
written (missing file, wrong size, wrong bit depth, colour images, target not
found), calibrates every camera that has target images (the pinhole model,
with OpenCV's lens distortion when ``[target].distortion`` asks), and writes a
run directory without truth that ``fslab reconstruct`` reads like a rendered
one. The files keep their numbers: integer images become floats in [0, 1]
(divided by ``2**bits - 1``) for the reconstruction, and their TIFF copies
hold the original digital numbers. A measurement glob that matches several
files, or a multi-page TIFF (a film in one file), with ``[series] frame_rate_hz``,
is a time series: its files, numbered by the last run of digits in their names and
timed by these numbers (every camera must have the same), and their pages are the
frames ``measurement_0000``, ... A vertical camera without
target images takes its scale from the period of a checkerboard backdrop in its
reference image (:mod:`fslab.reconstruct.backdrop_scale`) and its distance.
"""

from __future__ import annotations

import glob
import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fslab.camera import PinholeCamera, tilted_camera
from fslab.labsetup import CameraEntry, LabSetup, read_setup
from fslab.reconstruct.backdrop_scale import MIN_PERIOD_PX, checkerboard_scale, target_scale
from fslab.reconstruct.calibration import (
    CalibrationError,
    PinholeMapping,
    calibrate_target_images,
)
from fslab.reconstruct.fsss.geometry import FSSSGeometry, Layer
from fslab.reconstruct.runinputs import check_mask, mask_file, suspect_mask
from fslab.rundir import (
    MEASUREMENT,
    InterfaceRecord,
    LabRecord,
    Manifest,
    PatternRecord,
    RunWriter,
    SceneRecord,
    calib_image,
    frame_image,
    image_pages,
    read_stored_image,
)
from fslab.sections import CameraSetup, SeriesSettings

__all__ = ["ImportedImage", "import_run", "read_camera_image"]

#: One frame of a measurement: a file, and its page when the file holds several.
Frame = tuple[Path, int | None]
#: Formats whose colour files are often grey written as RGB (an 8-bit BMP or JPEG):
#: read as grey when their channels are equal.
_GREY_AS_COLOUR = (".bmp", ".jpg", ".jpeg")


@dataclass(frozen=True)
class ImportedImage:
    """One image file as the reconstruction reads it.

    Attributes
    ----------
    path : Path
    image : ndarray, float32 (H, W)
        Integer files divided by ``2**bits - 1``; floating-point files as read.
    raw : ndarray (H, W)
        The file's own numbers.
    bits : int
        Bits per pixel (32: floating point).
    page : int or None
        The page of a multi-page TIFF it is (None: the file's one image).
    """

    path: Path
    image: NDArray[np.float32]
    raw: NDArray[Any]
    bits: int
    page: int | None = None

    @property
    def source(self) -> str:
        """The file, and ``#page=K`` for a page of a multi-page TIFF."""
        return str(self.path) if self.page is None else f"{self.path}#page={self.page}"


def _natural_key(path: Path) -> list[Any]:
    """Sort key that orders ``img_2`` before ``img_10`` (digit runs compared as numbers)."""
    return [int(part) if part.isdigit() else part
            for part in re.split(r"(\d+)", path.name)]


def _matches(images_dir: Path, pattern: str, where: str) -> list[Path]:
    """The files ``pattern`` (a name or a glob) names under ``images_dir``, in natural order.

    A file of that very name wins over the glob (``ref[1].tif``).
    """
    if glob.has_magic(pattern) and not (images_dir / pattern).is_file():
        hits = sorted((Path(p) for p in glob.glob(str(images_dir / pattern))
                       if Path(p).is_file()), key=_natural_key)
        if not hits:
            raise ValueError(f"{where}: no file matches {pattern!r} in {str(images_dir)!r}")
        return hits
    p = images_dir / pattern
    if p.is_dir():
        raise ValueError(f"{where}: {str(p)!r} is a folder, not an image file")
    if not p.is_file():
        raise ValueError(f"{where}: file {str(p)!r} not found")
    return [p]


def _resolve(images_dir: Path, pattern: str, where: str) -> Path:
    """The one file ``pattern`` (a name or a glob) names under ``images_dir``."""
    hits = _matches(images_dir, pattern, where)
    if len(hits) > 1:
        raise ValueError(f"{where}: {pattern!r} matches {len(hits)} files "
                         f"({hits[0].name}, {hits[1].name}, ...): name one file")
    return hits[0]


def _frames(files: list[Path]) -> list[Frame]:
    """The frames in ``files``: each file, or each page of a multi-page TIFF."""
    frames: list[Frame] = []
    for p in files:
        n = image_pages(p)
        frames += [(p, None)] if n == 1 else [(p, k) for k in range(n)]
    return frames


def frame_number(path: Path) -> int | None:
    """A frame file's number: the last run of digits in its stem (``img_0042.tif``: 42).

    None when the stem has no digit.
    """
    runs = re.findall(r"\d+", path.stem)
    return int(runs[-1]) if runs else None


def _numbered(camera: str, files: list[Path]) -> tuple[list[Path], list[int]]:
    """A camera's frame files in the order of their numbers, and the numbers."""
    where = f"cameras.{camera}.measurement"
    numbered: dict[int, Path] = {}
    for p in files:
        n = frame_number(p)
        if n is None and len(files) == 1:
            n = 0  # a series of one frame
        if n is None:
            raise ValueError(f"{where}: {p.name!r} has no frame number (the last run of "
                             "digits in a frame file's name is its number)")
        if n in numbered:
            raise ValueError(f"{where}: {numbered[n].name!r} and {p.name!r} are both frame "
                             f"{n}: one file a frame number")
        numbered[n] = p
    order = sorted(numbered)
    return [numbered[n] for n in order], order


def _gaps(numbers: list[int]) -> list[int]:
    """The numbers missing between the first and the last of ``numbers`` (increasing)."""
    have = set(numbers)
    return [n for n in range(numbers[0], numbers[-1] + 1) if n not in have]


def _measurements(setup: LabSetup, folder: Path
                  ) -> tuple[dict[str, list[Frame]], tuple[int, ...], list[str]]:
    """Each camera's measurement frames (one, or a time series'), their numbers, warnings.

    A measurement glob matching several files, or a multi-page TIFF, is a time
    series; it needs ``[series] frame_rate_hz``. Frame files are numbered by the last
    run of digits in their names, put in that order, and every camera must have the
    same numbers (a frame is the instant all cameras filmed); the pages of films are
    numbered in order, 0, 1, ... (file after file). Numbers missing between the first
    and the last are a warning: the times follow the numbers, so a skipped frame
    shifts no other.
    """
    found = {e.name: _matches(folder, e.measurement, f"cameras.{e.name}.measurement")
             for e in setup.cameras.values() if e.measurement}
    frames = {c: _frames(files) for c, files in found.items()}
    several = [c for c, f in frames.items() if len(f) > 1]
    if setup.frame_rate_hz is None:
        if several:
            c = several[0]
            what = (f"matches {len(found[c])} files ({found[c][0].name}, {found[c][1].name}, "
                    "...)" if len(found[c]) > 1 else
                    f"is a multi-page TIFF of {len(frames[c])} pages")
            raise ValueError(f"cameras.{c}.measurement: {setup.cameras[c].measurement!r} "
                             f"{what}: a time series needs [series] frame_rate_hz (or name "
                             "one single-page file)")
        return frames, (), []
    films = [c for c in frames if len(frames[c]) != len(found[c])]
    numbers: dict[str, list[int]] = {}
    for c, files in found.items():
        if c in films:
            numbers[c] = list(range(len(frames[c])))
        else:
            files, numbers[c] = _numbered(c, files)
            frames[c] = [(p, None) for p in files]
    names = list(numbers)
    first = names[0] if names else ""
    for c in names[1:]:
        if numbers[c] != numbers[first]:
            a, b = numbers[first], numbers[c]
            k = next((k for k, (x, y) in enumerate(zip(a, b, strict=False)) if x != y),
                     min(len(a), len(b)))

            def seen(cam: str, k: int = k) -> str:
                if k >= len(numbers[cam]):
                    return f"{cam} ends after {len(numbers[cam])} frames"
                path, page = frames[cam][k]
                return (f"{cam} has {numbers[cam][k]} ({path.name}"
                        f"{'' if page is None else f'#page={page}'})")

            raise ValueError(f"cameras: the measurement frames differ between cameras at frame "
                             f"{k}: {seen(first)}, {seen(c)}: every camera films every frame, "
                             "under the same number")
    nums = numbers[first] if names else []
    warnings = []
    if nums and (missing := _gaps(nums)):
        shown = ", ".join(str(n) for n in missing[:10]) + (", ..." if len(missing) > 10 else "")
        warnings.append(f"warning: the time series skips {len(missing)} frame number"
                        f"{'s' if len(missing) > 1 else ''} ({shown}) between {nums[0]} and "
                        f"{nums[-1]}: each frame keeps its number's time")
    return frames, tuple(nums), warnings


def read_camera_image(path: Path, *, bit_depth: int | None = None,
                      page: int | None = None) -> ImportedImage:
    """Read one camera image and check its type.

    TIFF (8 to 16 bits, packed or compressed, one page of a multi-page file), PNG (8 or
    16 bits), BMP and JPEG (8 bits), EXR (float): :func:`fslab.rundir.read_stored_image`.
    A colour BMP or JPEG whose channels are all equal (grey written as RGB) is read as
    grey; other colour images are refused.

    Parameters
    ----------
    path : Path
    bit_depth : int, optional
        Bits the camera uses (1..16); the file must hold them (its ``BitsPerSample``,
        PNG ``sBIT``, else its pixel type) and no value may exceed
        ``2**bit_depth - 1``. None: the bits the file declares.
    page : int, optional
        The page of a multi-page TIFF (None: a file of one image).

    Raises
    ------
    ValueError
        One line naming the file: unreadable, colour, an unsupported pixel
        type, blank (one value everywhere), several pages where one image is
        wanted, or a bit depth that does not match.
    """
    if page is None and (n := image_pages(path)) > 1:
        raise ValueError(f"{path}: a multi-page TIFF of {n} pages; only a measurement may be "
                         "a film (one frame a page): name a single-page file")
    stored = read_stored_image(path, 0 if page is None else page)
    raw = stored.pixels
    if raw.ndim == 3 and raw.shape[2] == 1:
        raw = raw[:, :, 0]
    if (raw.ndim == 3 and raw.shape[2] == 3 and path.suffix.lower() in _GREY_AS_COLOUR
            and (raw[:, :, 1:] == raw[:, :, :1]).all()):
        raw = np.ascontiguousarray(raw[:, :, 0])
    if raw.ndim != 2:
        raise ValueError(f"{path}: a {raw.shape[2] if raw.ndim == 3 else raw.ndim}-channel "
                         "image; fslab needs single-channel (grayscale) camera images")
    if raw.size and raw.min() == raw.max():
        # every camera image (target, reference, measurement) must show its dots
        raise ValueError(f"{path}: every pixel is {raw.flat[0]}: a blank frame (no light, a "
                         "capped lens?) shows no pattern")
    if np.issubdtype(raw.dtype, np.floating):
        if bit_depth is not None:
            raise ValueError(f"{path}: floating-point pixels, but the setup says "
                             f"[images].bit_depth = {bit_depth}")
        img = raw.astype(np.float32)
        if not np.isfinite(img).all():
            raise ValueError(f"{path}: has NaN or infinite pixels")
        return ImportedImage(path, img, raw, 32, page)
    if raw.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"{path}: pixel type {raw.dtype} is not supported (8- or 16-bit "
                         "unsigned integers, or floating point)")
    held = min(stored.bits, 8 * raw.dtype.itemsize)
    bits = held if bit_depth is None else bit_depth
    if bits > held:
        raise ValueError(f"{path}: is {held}-bit, but the setup says [images].bit_depth = "
                         f"{bits}")
    top = int(raw.max())
    if top > 2**bits - 1:
        wrong = "wrong [images].bit_depth?" if bit_depth is not None else \
            "the file declares fewer bits than it holds"
        raise ValueError(f"{path}: has values up to {top}, above {bits}-bit "
                         f"({2**bits - 1}): {wrong}")
    img = (raw.astype(np.float32) / np.float32(2**bits - 1)).astype(np.float32)
    return ImportedImage(path, img, raw, bits, page)


def _mask(entry: CameraEntry, images_dir: Path, shape: tuple[int, int]
          ) -> NDArray[np.bool_] | None:
    return _region(entry, images_dir, shape, entry.mask, entry.mask_polygon_px,
                   ("mask", "mask_polygon_px"))


def _still(entry: CameraEntry, images_dir: Path, shape: tuple[int, int]
           ) -> NDArray[np.bool_] | None:
    """The camera's region not under the interface (``still_mask``, ``still_polygon_px``)."""
    return _region(entry, images_dir, shape, entry.still_mask, entry.still_polygon_px,
                   ("still_mask", "still_polygon_px"))


def _region(entry: CameraEntry, images_dir: Path, shape: tuple[int, int], file: str | None,
            polygon: tuple[tuple[float, float], ...], fields: tuple[str, str]
            ) -> NDArray[np.bool_] | None:
    """A region of a camera's pixels given as an image file or a polygon (None: neither)."""
    where = f"cameras.{entry.name}"
    if file is not None:
        p = _resolve(images_dir, file, f"{where}.{fields[0]}")
        sense = entry.mask_sense if fields[0] == "mask" else "keep"
        return mask_file(p, shape, f"{where}.{fields[0]}: {p}", sense=str(sense))
    if polygon:
        import cv2

        canvas = np.zeros(shape, dtype=np.uint8)
        pts = np.rint(np.asarray(polygon)).astype(np.int32)
        cv2.fillPoly(canvas, [pts], 1)
        mask = canvas.astype(bool)
        check_mask(mask, shape, f"{where}.{fields[1]}")
        return mask
    return None


def _camera_setup(cameras: dict[str, PinholeCamera], setup: LabSetup) -> CameraSetup:
    """The scene's ``[cameras]`` section, consistent with the first camera's scale."""
    first = cameras.get("vertical") or next(iter(cameras.values()))
    entry = setup.cameras[first.name]
    pitch_um = entry.pixel_pitch_um or 10.0
    distance = float(np.clip(np.linalg.norm(first.centre_mm), 100.0, 1e5))
    image_mm = first.fx_px * pitch_um * 1e-3
    focal = image_mm * distance / (image_mm + distance)
    angles = tuple(cameras[n].angle_deg if n in cameras else a
                   for n, a in (("left", -10.0), ("right", 10.0)))
    return CameraSetup(distance_mm=distance, focal_length_mm=min(focal, 0.49 * distance),
                       pixel_pitch_um=pitch_um,
                       resolution_px=max(first.width_px, first.height_px),
                       stereo_angles_deg=(float(np.clip(angles[0], -60, 60)),
                                          float(np.clip(angles[1], -60, 60))),
                       vertical="vertical" in cameras)


def _backdrop_camera(entry: CameraEntry, imgs: dict[str, ImportedImage], setup: LabSetup
                     ) -> tuple[PinholeCamera, dict[str, Any]]:
    """A vertical camera from its distance and the checkerboard's period in its reference.

    The period is measured in the ``reference`` image (the pattern as it is) or else in
    the ``flat_reference``: the flat stack makes the pattern look closer by the
    apparent-depth shift D, magnified by 1 / (1 - D/L) with respect to the pattern
    plane (:attr:`fslab.reconstruct.fsss.geometry.FSSSGeometry.apparent_depth_shift_mm`),
    so its scale is multiplied by 1 - D/L. The pinhole at the distance L above the
    pattern has the focal length (px) the scale times L.
    """
    where = f"cameras.{entry.name}"
    distance = entry.distance_mm
    if distance is None:  # the caller's condition
        raise ValueError(f"{where}: the backdrop's scale needs distance_mm")
    if entry.angle_deg != 0:
        raise ValueError(f"{where}.angle_deg={entry.angle_deg:g}: a scale from the backdrop is "
                         "for a vertical camera (angle_deg = 0); a tilted camera needs target "
                         "images, or focal_length_mm and pixel_pitch_um")
    name = "reference" if "reference" in imgs else "flat_reference"
    if name not in imgs:
        raise ValueError(f"{where}: a scale from the backdrop needs a reference or "
                         "flat_reference image of the checkerboard")
    period_mm = setup.pattern.period_mm
    if period_mm is None:  # a checkerboard has one (PatternEntry)
        raise ValueError("[pattern]: a checkerboard needs period_mm")
    try:
        found = checkerboard_scale(imgs[name].image, period_mm)
    except ValueError as exc:
        raise ValueError(f"{where}.{name} ({imgs[name].path}): {exc}") from None
    depth_factor = 1.0
    if name == "flat_reference":
        stack = setup.stack
        depth_factor = 1.0 - FSSSGeometry(
            mean_height_mm=setup.mean_height_mm - stack.base_z_mm, index_liquid=stack.index,
            index_above=stack.index_above,
            layers_below=tuple(Layer(t, n) for t, n in stack.layers_below()),
            camera_distance_mm=distance).apparent_depth_shift_mm / distance
    px_per_mm = found.px_per_mm * depth_factor
    cam = _vertical_pinhole(entry, px_per_mm, distance, imgs[name].image.shape)
    record = {"px_per_mm": px_per_mm, "image": name, "period_mm": period_mm,
              "period_px": list(found.period_px), "sides_deg": found.sides_deg,
              "anisotropy_pct": found.anisotropy_pct, "depth_factor": depth_factor,
              "distance_mm": distance}
    return cam, record


def _vertical_pinhole(entry: CameraEntry, px_per_mm: float, distance_mm: float,
                      shape: tuple[int, int]) -> PinholeCamera:
    """A pinhole ``distance_mm`` above the pattern, looking down, of the scale ``px_per_mm``."""
    h, w = shape
    pitch_um = entry.pixel_pitch_um or 10.0  # a pinhole in px does not depend on it
    return tilted_camera(entry.name, angle_deg=0.0, distance_mm=distance_mm,
                         image_distance_mm=px_per_mm * distance_mm * pitch_um * 1e-3,
                         pixel_pitch_um=pitch_um, width_px=w, height_px=h)


def _target_camera(entry: CameraEntry, folder: Path, setup: LabSetup, shape: tuple[int, int]
                   ) -> tuple[PinholeCamera, dict[str, Any]]:
    """A vertical camera from its distance and one target image on the pattern plane."""
    where = f"cameras.{entry.name}.scale_target"
    if entry.scale_target is None or entry.distance_mm is None:  # CameraEntry checks both
        raise ValueError(f"{where}: needs the target image and distance_mm")
    path = _resolve(folder, entry.scale_target, where)
    img = read_camera_image(path, bit_depth=setup.bit_depth)
    if img.image.shape != shape:
        raise ValueError(f"{where}: {path} is {img.image.shape[1]}x{img.image.shape[0]} px, "
                         f"the camera's images {shape[1]}x{shape[0]} px: one camera, one size")
    try:
        found = target_scale(img.image, setup.calibration, origin_px=entry.target_origin_px,
                             x_point_px=entry.target_x_px)
    except CalibrationError as exc:
        raise ValueError(f"{where} ({path}): {exc}") from None
    cam = _vertical_pinhole(entry, found.px_per_mm, entry.distance_mm, shape)
    record = {"px_per_mm": found.px_per_mm, "image": "scale_target", "file": str(path),
              "points": found.points, "residual_rms_px": found.residual_rms_px,
              "anisotropy_pct": found.anisotropy_pct, "distance_mm": entry.distance_mm}
    return cam, record


def _scale_warnings(entry: CameraEntry, scale: dict[str, Any],
                    nominal: PinholeCamera | None) -> list[str]:
    """What may be wrong with a scale measured at import, one line each."""
    out = []
    if "period_px" in scale and min(scale["period_px"]) < MIN_PERIOD_PX:
        out.append(f"the checkerboard's period is {min(scale['period_px']):.2f} px, under "
                   f"{MIN_PERIOD_PX:g} px: its harmonics alias onto the carriers and bias the "
                   "scale (up to 0.2 % at 6.5 px)")
    # a tilt of 8 deg about one side shortens the other by 1 % (cos 8 deg)
    if abs(scale["anisotropy_pct"]) > 1.0:
        what = ("the checkerboard's period differs" if "period_px" in scale else
                "the target's scale differs")
        out.append(f"{what} by {scale['anisotropy_pct']:+.2f} % between its two directions: "
                   "the camera does not look square-on (a tilt of 8 deg makes 1 %)")
    if nominal is not None:
        ratio = 1.0 / (nominal.mm_per_px() * scale["px_per_mm"])
        if abs(ratio - 1.0) > 0.02:
            out.append(f"the nominal camera (focal_length_mm, pixel_pitch_um) has a scale "
                       f"{100 * (ratio - 1):+.1f} % off the measured one, which is used")
    return out


def _points_in_view(entry: CameraEntry, width_px: int, height_px: int) -> None:
    """Refuse a hand-given target point outside the camera's images.

    A point outside gives the target dot nearest to it, on the image's edge: the origin,
    and with it the whole camera, would be shifted by pitches and perhaps mirrored.
    """
    for name, point in (("target_origin_px", entry.target_origin_px),
                        ("target_x_px", entry.target_x_px)):
        if point is None:
            continue
        u, v = point
        if not (-0.5 <= u <= width_px - 0.5 and -0.5 <= v <= height_px - 0.5):
            raise ValueError(f"cameras.{entry.name}.{name}=[{u:g}, {v:g}] is outside its "
                             f"images ({width_px} x {height_px} px: u in -0.5.."
                             f"{width_px - 0.5:g}, v in -0.5..{height_px - 0.5:g})")


def _interface(setup: LabSetup) -> InterfaceRecord:
    params = dict(setup.interface)
    kind = str(params.pop("kind"))
    return InterfaceRecord(kind=kind, mean_height_mm=setup.mean_height_mm,
                           footprint_mean_mm=setup.mean_height_mm, params=params)


def import_run(
    setup_file: str | Path,
    images_dir: str | Path,
    out_dir: str | Path,
    *,
    overwrite: bool = False,
    progress: bool = True,
    report: Callable[[str], None] | None = None,
) -> Path:
    """Build a run directory from a lab's setup file and image files.

    Everything is read and checked first (every file, its type and size, and
    every camera's calibration); only then is the run written, atomically, so
    a failed import leaves nothing behind.

    Parameters
    ----------
    setup_file : str or Path
        The setup file (``docs/setup-file.md``).
    images_dir : str or Path
        Folder the setup's file names and globs are relative to.
    out_dir : str or Path
        The run directory to write.
    overwrite : bool
        Replace an existing run at ``out_dir``.
    progress : bool
        Show a progress bar while reading.
    report : callable, optional
        Called with one line per camera (its calibration residual, or that
        it has none).

    Returns
    -------
    Path
        The run directory.

    Raises
    ------
    ValueError
        One line: a bad setup field, a missing or wrong file, a target that
        is not found (:class:`fslab.reconstruct.calibration.CalibrationError`).
    """
    from fslab.progress import progress_bar

    say = report or (lambda _line: None)
    setup = read_setup(setup_file)
    folder = Path(images_dir)
    if not folder.is_dir():
        raise ValueError(f"--images {str(folder)!r}: not a folder")
    measured, numbers, series_warnings = _measurements(setup, folder)
    for line in series_warnings:
        say(line)
    series_files = setup.frame_rate_hz is not None
    jobs: list[tuple[str, str, Frame]] = []  # camera, image name, file and page
    for entry in setup.cameras.values():
        for k, pattern in enumerate(entry.calibration):
            jobs.append((entry.name, calib_image(k), (_resolve(
                folder, pattern, f"cameras.{entry.name}.calibration[{k}]"), None)))
        for role, pattern in entry.images.items():
            if role == MEASUREMENT:
                frames = measured[entry.name]
                jobs += ([(entry.name, frame_image(k), f) for k, f in enumerate(frames)]
                         if series_files else [(entry.name, role, frames[0])])
            else:
                jobs.append((entry.name, role,
                             (_resolve(folder, pattern, f"cameras.{entry.name}.{role}"), None)))
    read: dict[str, dict[str, ImportedImage]] = {c: {} for c in setup.cameras}
    for cam, name, (path, page) in progress_bar(jobs, desc="import", unit="image",
                                                enabled=progress, leave=False):
        read[cam][name] = read_camera_image(path, bit_depth=setup.bit_depth, page=page)
    cameras: dict[str, PinholeCamera] = {}
    source: dict[str, str] = {}
    rms: dict[str, float] = {}
    masks: dict[str, NDArray[np.bool_]] = {}
    stills: dict[str, NDArray[np.bool_]] = {}
    bits: dict[str, int] = {}
    scales: dict[str, dict[str, Any]] = {}
    for entry in setup.cameras.values():
        imgs = read[entry.name]
        shapes = {n: im.image.shape for n, im in imgs.items()}
        first_name, shape = next(iter(shapes.items()))
        for n, s in shapes.items():
            if s != shape:
                raise ValueError(f"cameras.{entry.name}: {imgs[n].path} is {s[1]}x{s[0]} px, "
                                 f"{imgs[first_name].path} is {shape[1]}x{shape[0]} px: all "
                                 "images of a camera must have one size")
        depths = {im.bits for im in imgs.values()}
        if len(depths) > 1:
            raise ValueError(f"cameras.{entry.name}: its files mix bit depths "
                             f"{sorted(depths)}: all images of a camera must have one type")
        bits[entry.name] = depths.pop()
        h, w = shape
        nominal = entry.nominal_camera(w, h)
        if entry.calibration or entry.scale_target is not None:
            _points_in_view(entry, w, h)
        if entry.calibration:
            planes = [imgs[calib_image(k)] for k in range(len(entry.calibration))]
            res = calibrate_target_images(
                [p.image for p in planes], setup.calibration, model="pinhole", name=entry.name,
                mm_per_px=None if nominal is None else nominal.mm_per_px(),
                origin_px=entry.target_origin_px, x_point_px=entry.target_x_px,
                labels=[str(p.path) for p in planes])
            if not isinstance(res.mapping, PinholeMapping):  # calibrated as a pinhole above
                raise TypeError(f"camera {entry.name!r}: expected a pinhole calibration")
            cam = res.mapping.camera
            cameras[entry.name] = cam
            source[entry.name] = "calibrated"
            rms[entry.name] = res.residual_rms_px
            say(f"camera {entry.name!r}: calibrated on {len(res.planes)} planes, "
                f"{sum(len(p.match) for p in res.planes)} target points, residual "
                f"{res.residual_rms_px:.3f} px RMS, view {cam.angle_deg:+.2f} deg from the "
                "vertical")
            if abs(entry.angle_deg - cam.angle_deg) > 5.0:
                say(f"camera {entry.name!r}: warning: calibrated at {cam.angle_deg:+.1f} deg, "
                    f"the setup says {entry.angle_deg:+.1f} deg: check angle_deg or the "
                    "target images")
        elif entry.scale_target is not None or (
                setup.pattern.kind == "checkerboard" and entry.distance_mm is not None
                and (entry.angle_deg == 0 or nominal is None)):
            # a vertical camera scaled by what it sees: one target image, or the backdrop
            if entry.scale_target is not None:
                cam, scale = _target_camera(entry, folder, setup, shape)
                source[entry.name] = "scale_target"
                found = (f"no target planes: scale {scale['px_per_mm']:.5g} px/mm on the "
                         f"pattern plane from {scale['points']} target points in "
                         f"{scale['file']} (affine residual {scale['residual_rms_px']:.3f} px "
                         "RMS)")
            else:
                cam, scale = _backdrop_camera(entry, imgs, setup)
                source[entry.name] = "backdrop"
                found = (f"no target images: scale {scale['px_per_mm']:.5g} px/mm on the "
                         f"pattern plane from the checkerboard's period in its "
                         f"{scale['image']} ({scale['period_px'][0]:.4f} x "
                         f"{scale['period_px'][1]:.4f} px)")
            cameras[entry.name] = cam
            scales[entry.name] = scale
            say(f"camera {entry.name!r}: {found}, focal length {cam.fx_px:.6g} px at "
                f"{entry.distance_mm:g} mm")
            for line in _scale_warnings(entry, scale, nominal):
                say(f"camera {entry.name!r}: warning: {line}")
        else:
            if nominal is None:
                backdrop = ("; or distance_mm with a [pattern] kind = 'checkerboard' and "
                            "period_mm, or with a scale_target image"
                            if entry.angle_deg == 0 else "")
                raise ValueError(f"cameras.{entry.name}: no calibration target images and no "
                                 "nominal camera (distance_mm, focal_length_mm, "
                                 f"pixel_pitch_um){backdrop}: fslab cannot tell its scale")
            cameras[entry.name] = nominal
            source[entry.name] = "nominal"
            say(f"camera {entry.name!r}: no target images: the nominal camera of the setup "
                f"({nominal.mm_per_px():.4g} mm/px)")
        mask = _mask(entry, folder, shape)
        if mask is not None:
            masks[entry.name] = mask
            if entry.mask is not None:
                for line in suspect_mask(mask, f"cameras.{entry.name}.mask", str(entry.mask_sense)):
                    say(f"camera {entry.name!r}: warning: {line}")
        still = _still(entry, folder, shape)
        if still is not None:
            stills[entry.name] = still
    names = sorted({n for imgs in read.values() for n in imgs},
                   key=lambda n: (not n.startswith("calib_"), n))
    scene = SceneRecord(
        name=setup.name, description=setup.description, interface=_interface(setup),
        stack=setup.stack,
        pattern=PatternRecord(setup.pattern.record_kind, setup.pattern.params),
        calibration=setup.calibration, cameras=_camera_setup(cameras, setup))
    lab = LabRecord(
        setup_file=str(setup_file),
        sources={c: {n: im.source for n, im in imgs.items()} for c, imgs in read.items()},
        bit_depth=bits,
        target_points_px={e.name: {k: p for k, p in (("origin", e.target_origin_px),
                                                     ("x_point", e.target_x_px))
                                   if p is not None}
                          for e in setup.cameras.values() if e.target_origin_px is not None},
        piv=setup.piv, masks=tuple(masks), camera_source=source, calibration_rms_px=rms,
        measured_scale=scales)
    series = None
    if setup.frame_rate_hz is not None and measured:
        series = SeriesSettings(frames=len(next(iter(measured.values()))),
                                frame_rate_hz=setup.frame_rate_hz, start_s=setup.start_s,
                                numbers=numbers)
    manifest = Manifest(scene=scene, cameras=cameras, images=tuple(names), has_truth=False,
                        mode="lab", lab=lab, series=series)
    with RunWriter(out_dir, overwrite=overwrite, report=report) as writer:
        for cam, imgs in read.items():
            for name, im in imgs.items():
                writer.image(cam, name, im.image,
                             tiff_image=None if im.bits == 32 else im.raw)
                writer.preview(cam, name, _preview(im.image))
        for cam, mask in masks.items():
            writer.mask(cam, mask)
        for cam, still in stills.items():
            writer.still_mask(cam, still)
        return writer.commit(manifest)


def _preview(image: NDArray[np.float32]) -> NDArray[np.float32]:
    """The image stretched to its 0.5-99.5 % range, for an 8-bit preview."""
    lo, hi = np.percentile(image, [0.5, 99.5])
    scale = float(hi - lo) if math.isfinite(float(hi - lo)) and hi > lo else 1.0
    return ((image - lo) / scale).astype(np.float32)
