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
files, with ``[series] frame_rate_hz``, is a time series: its files, in natural
order (``img_2`` before ``img_10``), are the frames ``measurement_0000``, ...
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

from fslab.camera import PinholeCamera
from fslab.labsetup import CameraEntry, LabSetup, read_setup
from fslab.reconstruct.calibration import PinholeMapping, calibrate_target_images
from fslab.reconstruct.runinputs import check_mask, mask_file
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
    read_image,
)
from fslab.sections import CameraSetup, SeriesSettings

__all__ = ["ImportedImage", "import_run", "read_camera_image"]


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
    """

    path: Path
    image: NDArray[np.float32]
    raw: NDArray[Any]
    bits: int


def _natural_key(path: Path) -> list[Any]:
    """Sort key that orders ``img_2`` before ``img_10`` (digit runs compared as numbers)."""
    return [int(part) if part.isdigit() else part
            for part in re.split(r"(\d+)", path.name)]


def _matches(images_dir: Path, pattern: str, where: str) -> list[Path]:
    """The files ``pattern`` (a name or a glob) names under ``images_dir``, in natural order."""
    if glob.has_magic(pattern):
        hits = sorted((Path(p) for p in glob.glob(str(images_dir / pattern))
                       if Path(p).is_file()), key=_natural_key)
        if not hits:
            raise ValueError(f"{where}: no file matches {pattern!r} in {str(images_dir)!r}")
        return hits
    p = images_dir / pattern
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


def _measurements(setup: LabSetup, folder: Path) -> dict[str, list[Path]]:
    """Each camera's measurement files: one, or the frames of a time series.

    A measurement glob matching several files is a time series; it needs
    ``[series] frame_rate_hz``, and every camera must have as many frames.
    """
    found = {e.name: _matches(folder, e.measurement, f"cameras.{e.name}.measurement")
             for e in setup.cameras.values() if e.measurement}
    several = [c for c, files in found.items() if len(files) > 1]
    if setup.frame_rate_hz is None:
        if several:
            c = several[0]
            raise ValueError(f"cameras.{c}.measurement: {setup.cameras[c].measurement!r} "
                             f"matches {len(found[c])} files ({found[c][0].name}, "
                             f"{found[c][1].name}, ...): a time series needs [series] "
                             "frame_rate_hz (or name one file)")
        return found
    counts = {c: len(files) for c, files in found.items()}
    if len(set(counts.values())) > 1:
        raise ValueError("cameras: the measurement frames differ in number between cameras ("
                         + ", ".join(f"{c}: {n}" for c, n in counts.items())
                         + "): every camera films every frame")
    return found


def read_camera_image(path: Path, *, bit_depth: int | None = None) -> ImportedImage:
    """Read one camera image (TIFF 8/16-bit, PNG 8/16-bit, EXR) and check its type.

    Parameters
    ----------
    path : Path
    bit_depth : int, optional
        Bits the camera uses (1..16); the file's type must hold them and no
        value may exceed ``2**bit_depth - 1``. None: the file's type.

    Raises
    ------
    ValueError
        One line naming the file: unreadable, colour, an unsupported pixel
        type, or a bit depth that does not match.
    """
    raw = read_image(path)
    if raw.ndim == 3 and raw.shape[2] == 1:
        raw = raw[:, :, 0]
    if raw.ndim != 2:
        raise ValueError(f"{path}: a {raw.shape[2] if raw.ndim == 3 else raw.ndim}-channel "
                         "image; fslab needs single-channel (grayscale) camera images")
    if np.issubdtype(raw.dtype, np.floating):
        if bit_depth is not None:
            raise ValueError(f"{path}: floating-point pixels, but the setup says "
                             f"[images].bit_depth = {bit_depth}")
        img = raw.astype(np.float32)
        if not np.isfinite(img).all():
            raise ValueError(f"{path}: has NaN or infinite pixels")
        return ImportedImage(path, img, raw, 32)
    if raw.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"{path}: pixel type {raw.dtype} is not supported (8- or 16-bit "
                         "unsigned integers, or floating point)")
    held = 8 * raw.dtype.itemsize
    bits = held if bit_depth is None else bit_depth
    if bits > held:
        raise ValueError(f"{path}: is {held}-bit, but the setup says [images].bit_depth = "
                         f"{bits}")
    top = int(raw.max())
    if top > 2**bits - 1:
        raise ValueError(f"{path}: has values up to {top}, above {bits}-bit "
                         f"({2**bits - 1}): wrong [images].bit_depth?")
    img = (raw.astype(np.float32) / np.float32(2**bits - 1)).astype(np.float32)
    return ImportedImage(path, img, raw, bits)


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
        return mask_file(p, shape, f"{where}.{fields[0]}: {p}")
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
    from tqdm import tqdm

    say = report or (lambda _line: None)
    setup = read_setup(setup_file)
    folder = Path(images_dir)
    if not folder.is_dir():
        raise ValueError(f"--images {str(folder)!r}: not a folder")
    measured = _measurements(setup, folder)
    series_files = setup.frame_rate_hz is not None
    jobs: list[tuple[str, str, Path]] = []  # camera, image name, file
    for entry in setup.cameras.values():
        for k, pattern in enumerate(entry.calibration):
            jobs.append((entry.name, calib_image(k),
                         _resolve(folder, pattern, f"cameras.{entry.name}.calibration[{k}]")))
        for role, pattern in entry.images.items():
            if role == MEASUREMENT:
                files = measured[entry.name]
                jobs += ([(entry.name, frame_image(k), p) for k, p in enumerate(files)]
                         if series_files else [(entry.name, role, files[0])])
            else:
                jobs.append((entry.name, role,
                             _resolve(folder, pattern, f"cameras.{entry.name}.{role}")))
    read: dict[str, dict[str, ImportedImage]] = {c: {} for c in setup.cameras}
    for cam, name, path in tqdm(jobs, desc="import", unit="image", disable=not progress,
                                leave=False):
        read[cam][name] = read_camera_image(path, bit_depth=setup.bit_depth)
    cameras: dict[str, PinholeCamera] = {}
    source: dict[str, str] = {}
    rms: dict[str, float] = {}
    masks: dict[str, NDArray[np.bool_]] = {}
    stills: dict[str, NDArray[np.bool_]] = {}
    bits: dict[str, int] = {}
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
        else:
            if nominal is None:
                raise ValueError(f"cameras.{entry.name}: no calibration target images and no "
                                 "nominal camera (distance_mm, focal_length_mm, "
                                 "pixel_pitch_um): fslab cannot tell its scale")
            cameras[entry.name] = nominal
            source[entry.name] = "nominal"
            say(f"camera {entry.name!r}: no target images: the nominal camera of the setup "
                f"({nominal.mm_per_px():.4g} mm/px)")
        mask = _mask(entry, folder, shape)
        if mask is not None:
            masks[entry.name] = mask
        still = _still(entry, folder, shape)
        if still is not None:
            stills[entry.name] = still
    names = sorted({n for imgs in read.values() for n in imgs},
                   key=lambda n: (not n.startswith("calib_"), n))
    scene = SceneRecord(
        name=setup.name, description=setup.description, interface=_interface(setup),
        stack=setup.stack, pattern=PatternRecord("random_dots", dict(setup.pattern)),
        calibration=setup.calibration, cameras=_camera_setup(cameras, setup))
    lab = LabRecord(
        setup_file=str(setup_file),
        sources={c: {n: str(im.path) for n, im in imgs.items()} for c, imgs in read.items()},
        bit_depth=bits,
        target_points_px={e.name: {k: p for k, p in (("origin", e.target_origin_px),
                                                     ("x_point", e.target_x_px))
                                   if p is not None}
                          for e in setup.cameras.values() if e.target_origin_px is not None},
        piv=setup.piv, masks=tuple(masks), camera_source=source, calibration_rms_px=rms)
    series = None
    if setup.frame_rate_hz is not None and measured:
        series = SeriesSettings(frames=len(next(iter(measured.values()))),
                                frame_rate_hz=setup.frame_rate_hz, start_s=setup.start_s)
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
