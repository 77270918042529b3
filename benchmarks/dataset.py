"""Data-set export for learning methods: images, exact truth and parameters per sample.

One sample per rendered case (a run directory). Layout of a data set ``DS``::

    DS/README.md            this layout, with the sizes of this data set
    DS/dataset.json         version, sample count, array names/shapes/dtypes,
                            sizes (bytes), conventions, cameras, images
    DS/index.csv            one row per sample: id, case, split (train/val/test,
                            fixed by a hash of the case name: 80/10/10), file,
                            bytes, and the sweep parameters as columns
    DS/samples/<id>.npz     one compressed NumPy archive per sample:

      image.<cam>.<name>             (H, W) float32 in [0, 1] (the EXR), or
                                     uint16 (the 16-bit TIFF) with image_dtype="uint16";
                                     names: reference, flat_reference, measurement
                                     (+ calib_z0, calib_z1 with include_calibration)
      truth.height_mm                (ny, nx) float32: analytic interface height above the
                                     pattern (z = 0) on the object grid
      truth.x_mm, truth.y_mm         (nx,), (ny,) float64: object grid axes, mm
      truth.<cam>.disp_px            (H, W, 2) float32: exact displacement p - q (px, (u, v)
                                     = (column, row)) of the measurement pixel p from the
                                     reference pixel q that sees the same pattern point,
                                     sampled at p (reference -> measurement image)
      truth.<cam>.disp_flatref_px    (H, W, 2) float32: the same for the flat interface at
                                     the mean height (reference -> flat_reference)
      truth.<cam>.valid              (H, W) bool: the pixel's ray crosses the interface's top
                                     face (no total reflection, no caustic, inside the slab)
      truth.<cam>.surface_height_mm  (H, W) float32: height of the interface where the
                                     pixel's central ray crosses it (pixel-aligned truth)
      truth.<cam>.surface_xy_mm      (H, W, 2) float32: (x, y) of that crossing, mm
      camera.<cam>.K                 (3, 3) float64 intrinsics (px; pixel (0, 0) = centre of
                                     the top-left pixel)
      camera.<cam>.R_world_to_camera (3, 3) float64
      camera.<cam>.centre_mm         (3,) float64 pinhole position (world, mm; z up,
                                     pattern at z = 0)
      meta                           0-d str: JSON with id, case, params, the resolved scene

Sizes (measured): a 192 x 192 px case with the vertical camera and the stereo
pair (3 images each) is 3.05 MB compressed (``benchmarks/sweeps/orientation.toml``:
21 samples, 64 MB); per camera about 0.24 MB of images and 0.75 MB of truth
(``disp_px``, ``disp_flatref_px`` and ``surface_xy_mm`` are float32 fields that
compress to ~60 %; heights and masks compress to almost nothing). Sizes scale
with the pixel count: a 2048 px case is ~110 times larger. :func:`export_dataset`
reports the exact sizes and writes them to ``dataset.json`` and ``README.md``.

Read it back with :func:`load_dataset`::

    ds = load_dataset("DS")
    s = ds[0]                                # Sample
    s.images["left"]["measurement"]          # (H, W)
    s.truth["left"]["disp_px"]               # (H, W, 2)
    s.height_mm, s.params["hp_over_lambda"]
    train = [ds[i] for i in ds.split("train")]
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from fslab.benchmarks.sweep.table import csv_text
from fslab.rundir import atomic_dir, is_run

__all__ = [
    "DATASET_VERSION",
    "Dataset",
    "DatasetInfo",
    "Sample",
    "check_export_target",
    "export_dataset",
    "export_sweep_dataset",
    "load_dataset",
]

DATASET_VERSION = 1
DEFAULT_IMAGES = ("reference", "flat_reference", "measurement")
CALIBRATION_IMAGES = ("calib_z0", "calib_z1")
ImageDtype = Literal["float32", "uint16"]
_SPLITS = ("train", "val", "test")


@dataclass(frozen=True)
class DatasetInfo:
    """What :func:`export_dataset` wrote.

    Attributes
    ----------
    path : Path
    n_samples : int
    bytes_total : int
        All files of the data set.
    bytes_per_sample : float
        Mean size of a sample archive.
    skipped : tuple of str
        Runs that could not be exported (with the reason).
    """

    path: Path
    n_samples: int
    bytes_total: int
    bytes_per_sample: float
    skipped: tuple[str, ...] = ()


@dataclass(frozen=True)
class Sample:
    """One sample read back by :class:`Dataset`.

    Attributes
    ----------
    id : str
    case : str
    params : dict
        Sweep parameters (axis values, fields set, constants).
    scene : dict
        The resolved scene (as in the run's manifest).
    images : dict of str to dict of str to ndarray
        ``images[camera][name]``, (H, W).
    height_mm, x_mm, y_mm : ndarray
        Truth height (ny, nx) on the object grid and its axes (mm).
    truth : dict of str to dict of str to ndarray
        Per camera: ``disp_px``, ``disp_flatref_px``, ``valid``,
        ``surface_height_mm``, ``surface_xy_mm`` (see the module docstring).
    cameras : dict of str to dict of str to ndarray
        Per camera: ``K``, ``R_world_to_camera``, ``centre_mm``.
    """

    id: str
    case: str
    params: dict[str, Any]
    scene: dict[str, Any]
    images: dict[str, dict[str, NDArray[Any]]]
    height_mm: NDArray[np.float32]
    x_mm: NDArray[np.float64]
    y_mm: NDArray[np.float64]
    truth: dict[str, dict[str, NDArray[Any]]]
    cameras: dict[str, dict[str, NDArray[np.float64]]]


@dataclass(frozen=True)
class Dataset:
    """A data set on disk (samples load on access).

    Attributes
    ----------
    path : Path
    meta : dict
        ``dataset.json``.
    index : tuple of dict
        ``index.csv`` rows (typed).
    """

    path: Path
    meta: dict[str, Any]
    index: tuple[dict[str, Any], ...]

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i: int) -> Sample:
        row = self.index[i]
        return _read_sample(self.path / str(row["file"]))

    def __iter__(self) -> Iterator[Sample]:
        for i in range(len(self)):
            yield self[i]

    def split(self, name: str) -> list[int]:
        """Indices of the samples in split ``name`` ("train", "val" or "test")."""
        if name not in _SPLITS:
            raise ValueError(f"split={name!r}: allowed {', '.join(_SPLITS)}")
        return [i for i, r in enumerate(self.index) if r["split"] == name]


def _split_of(case: str) -> str:
    bucket = int(hashlib.sha1(case.encode()).hexdigest()[:8], 16) % 10
    return "train" if bucket < 8 else ("val" if bucket == 8 else "test")


def _sample_arrays(run_dir: Path, sample_id: str, case: str, params: Mapping[str, Any],
                   images: Sequence[str], cameras: Sequence[str] | None,
                   image_dtype: ImageDtype) -> dict[str, NDArray[Any]]:
    from fslab.rundir import load_run
    from fslab.rundir.layout import image_path

    run = load_run(run_dir)
    cams = [c for c in run.cameras if cameras is None or c in cameras]
    if not cams:
        raise ValueError(f"no camera of {list(cameras or [])} in the run (has "
                         f"{', '.join(run.cameras)})")
    arrays: dict[str, NDArray[Any]] = {}
    names_out: dict[str, list[str]] = {}
    for cam in cams:
        names_out[cam] = []
        for name in images:
            if not image_path(run.path, cam, name).is_file():
                continue
            img = (run.image(cam, name) if image_dtype == "float32"
                   else run.image(cam, name, fmt="tif").astype(np.uint16))
            arrays[f"image.{cam}.{name}"] = np.asarray(img, dtype=image_dtype)
            names_out[cam].append(name)
        t = run.truth(cam)
        arrays[f"truth.{cam}.disp_px"] = t.disp_px.astype(np.float32)
        arrays[f"truth.{cam}.disp_flatref_px"] = t.disp_flatref_px.astype(np.float32)
        arrays[f"truth.{cam}.valid"] = t.valid.astype(bool)
        arrays[f"truth.{cam}.surface_height_mm"] = t.surface_mm[..., 2].astype(np.float32)
        arrays[f"truth.{cam}.surface_xy_mm"] = t.surface_mm[..., :2].astype(np.float32)
        c = run.cameras[cam]
        arrays[f"camera.{cam}.K"] = c.intrinsics.astype(np.float64)
        arrays[f"camera.{cam}.R_world_to_camera"] = np.asarray(c.rotation, np.float64)
        arrays[f"camera.{cam}.centre_mm"] = np.asarray(c.centre_mm, np.float64)
    h = run.height_truth()
    arrays["truth.height_mm"] = h.height_mm.astype(np.float32)
    arrays["truth.x_mm"] = h.x_mm.astype(np.float64)
    arrays["truth.y_mm"] = h.y_mm.astype(np.float64)
    meta = {"id": sample_id, "case": case, "params": dict(params),
            "scene": run.scene.to_dict(),
            "cameras": cams, "images": names_out, "run_dir": str(run.path)}
    arrays["meta"] = np.asarray(json.dumps(meta, default=str))
    return arrays


def _read_sample(path: Path) -> Sample:
    with np.load(path, allow_pickle=False) as d:
        data = {k: d[k] for k in d.files}
    meta = json.loads(str(data.pop("meta")))
    images: dict[str, dict[str, NDArray[Any]]] = {}
    truth: dict[str, dict[str, NDArray[Any]]] = {}
    cameras: dict[str, dict[str, NDArray[np.float64]]] = {}
    for key, value in data.items():
        kind, _, rest = key.partition(".")
        if kind == "image":
            cam, _, name = rest.partition(".")
            images.setdefault(cam, {})[name] = value
        elif kind == "camera":
            cam, _, name = rest.partition(".")
            cameras.setdefault(cam, {})[name] = value
        elif kind == "truth" and "." in rest:
            cam, _, name = rest.partition(".")
            truth.setdefault(cam, {})[name] = value
    return Sample(id=meta["id"], case=meta["case"], params=meta["params"], scene=meta["scene"],
                  images=images, height_mm=data["truth.height_mm"], x_mm=data["truth.x_mm"],
                  y_mm=data["truth.y_mm"], truth=truth, cameras=cameras)


def _readme(meta: Mapping[str, Any]) -> str:
    lines = [
        f"# fslab data set ({meta['n_samples']} samples)",
        "",
        f"Written {meta['created']} by `fslab.benchmarks.dataset.export_dataset` "
        f"(layout version {meta['version']}). Load it with:",
        "",
        "```python",
        "from fslab.benchmarks.dataset import load_dataset",
        f'ds = load_dataset("{meta["name"]}")',
        "s = ds[0]; s.images, s.truth, s.height_mm, s.params",
        "```",
        "",
        f"Size: {meta['bytes_total'] / 1e6:.2f} MB in all, "
        f"{meta['bytes_per_sample'] / 1e6:.3f} MB per sample (compressed .npz). "
        f"Splits: {meta['splits']}.",
        "",
        "## Arrays of a sample (`samples/<id>.npz`; shapes of the first sample)",
        "",
        "| key | shape | dtype |",
        "|---|---|---|",
    ]
    for key, info in meta["arrays"].items():
        lines.append(f"| `{key}` | {tuple(info['shape'])} | {info['dtype']} |")
    lines += ["", "## Conventions", ""]
    lines += [f"- `{k}`: {v}" for k, v in meta["conventions"].items()]
    lines += ["", "`index.csv`: one row per sample (id, case, split, file, bytes, parameters).",
              ""]
    return "\n".join(lines)


_CONVENTIONS = {
    "units": "mm and degrees; z up, pattern plane z = 0, origin at the centre of the field",
    "image": "float32 radiance in [0, 1] (EXR) or uint16 digital numbers (TIFF); "
             "row = v, column = u",
    "disp_px": "p - q in px, (u, v): measurement pixel p minus the reference pixel q seeing "
               "the same pattern point, sampled at p",
    "disp_flatref_px": "the same for the flat interface at the mean height (reference -> "
                       "flat_reference)",
    "height_mm": "analytic interface height above the pattern on the object grid (x_mm, y_mm)",
    "surface_height_mm": "interface height at each pixel's central-ray crossing",
    "valid": "pixel ray crosses the interface top face; no TIR, no caustic",
}


def check_export_target(out: Path, overwrite: bool) -> None:
    """Refuse, in one line, to replace anything but an fslab data set (or an empty folder)."""
    if not (out.exists() or out.is_symlink()):
        return
    if not out.is_dir() or out.is_symlink():
        raise ValueError(f"data set folder {str(out)!r} is a file: choose another path")
    if not any(out.iterdir()):
        return
    if not (out / "dataset.json").is_file():
        raise ValueError(f"data set folder {str(out)!r} exists and is not an fslab data set "
                         "(no dataset.json): not touched; choose a new or empty folder")
    if not overwrite:
        raise ValueError(f"data set folder {str(out)!r} holds a data set already: choose a "
                         "new folder, or replace it (overwrite=True)")


def export_dataset(
    runs: Sequence[tuple[str | Path, Mapping[str, Any]]],
    out: str | Path,
    *,
    images: Sequence[str] = DEFAULT_IMAGES,
    include_calibration: bool = False,
    cameras: Sequence[str] | None = None,
    image_dtype: ImageDtype = "float32",
    overwrite: bool = False,
    progress: bool = True,
    report: Callable[[str], None] | None = None,
) -> DatasetInfo:
    """Export run directories as a learning data set (layout: module docstring).

    Parameters
    ----------
    runs : sequence of (run directory, params)
        The runs and the parameters to store with each (e.g. a sweep case's
        ``params``; ``"case"`` in params names the sample's case).
    out : str or Path
        Data-set directory to create (written atomically).
    images : sequence of str
        Image names to include where the run has them.
    include_calibration : bool
        Also the calibration-target images.
    cameras : sequence of str, optional
        Subset of cameras (default all of each run).
    image_dtype : {"float32", "uint16"}
    overwrite : bool
        Replace an existing data set there. Anything else at ``out`` (a file,
        a folder that is not an fslab data set) is never replaced.
    progress : bool
        tqdm bar.
    report : callable, optional
        Called with one line for each stale partial copy removed.

    Returns
    -------
    DatasetInfo

    Raises
    ------
    ValueError
        One line when ``out`` cannot be written or holds something else.
    """
    if image_dtype not in ("float32", "uint16"):
        raise ValueError(f"image_dtype={image_dtype!r}: allowed 'float32', 'uint16'")
    out = Path(out)
    check_export_target(out, overwrite)
    names = list(images) + (list(CALIBRATION_IMAGES) if include_calibration else [])
    from fslab.progress import progress_bar

    with atomic_dir(out, report=report) as tmp:
        (tmp / "samples").mkdir()
        index: list[dict[str, Any]] = []
        skipped: list[str] = []
        arrays_info: dict[str, dict[str, Any]] = {}
        for k, (run_dir, params) in enumerate(progress_bar(list(runs), desc="data set",
                                                           unit="sample", enabled=progress)):
            case = str(params.get("case", Path(run_dir).name))
            sample_id = f"s{k:06d}"
            try:
                arrays = _sample_arrays(Path(run_dir), sample_id, case, params, names,
                                        cameras, image_dtype)
            except (ValueError, OSError, KeyError) as exc:
                skipped.append(f"{run_dir}: {type(exc).__name__}: {exc}".splitlines()[0])
                continue
            path = tmp / "samples" / f"{sample_id}.npz"
            np.savez_compressed(path, allow_pickle=False, **arrays)
            if not arrays_info:
                arrays_info = {key: {"shape": list(a.shape), "dtype": str(a.dtype)}
                               for key, a in arrays.items()}
            index.append({"id": sample_id, "case": case, "split": _split_of(case),
                          "file": f"samples/{sample_id}.npz", "bytes": path.stat().st_size,
                          **{key: v for key, v in params.items() if key != "case"}})
        (tmp / "index.csv").write_text(csv_text(index))
        sample_bytes = sum(int(r["bytes"]) for r in index)
        meta: dict[str, Any] = {
            "version": DATASET_VERSION, "name": out.name, "n_samples": len(index),
            "created": time.strftime("%Y-%m-%dT%H:%M:%S"), "image_dtype": image_dtype,
            "images": names, "arrays": arrays_info, "conventions": _CONVENTIONS,
            "splits": {s: sum(1 for r in index if r["split"] == s) for s in _SPLITS},
            "bytes_per_sample": sample_bytes / len(index) if index else 0.0,
            "bytes_total": 0, "skipped": skipped,
        }
        (tmp / "dataset.json").write_text(json.dumps(meta, indent=2))
        (tmp / "README.md").write_text(_readme(meta))
        total = sum(p.stat().st_size for p in tmp.rglob("*") if p.is_file())
        meta["bytes_total"] = total
        (tmp / "dataset.json").write_text(json.dumps(meta, indent=2))
        (tmp / "README.md").write_text(_readme(meta))
    return DatasetInfo(path=out, n_samples=len(index), bytes_total=total,
                       bytes_per_sample=float(meta["bytes_per_sample"]), skipped=tuple(skipped))


def export_sweep_dataset(sweep_out: str | Path, out: str | Path, **kwargs: Any) -> DatasetInfo:
    """Export every rendered case of a sweep output directory (``OUT/cases/*.json``).

    Cases whose render failed are left out; ``kwargs`` go to :func:`export_dataset`.
    """
    cases_dir = Path(sweep_out) / "cases"
    if not cases_dir.is_dir():
        raise ValueError(f"{str(sweep_out)!r}: not a sweep output directory (no cases/)")
    runs: list[tuple[tuple[int, str], Path, dict[str, Any]]] = []
    for f in sorted(cases_dir.glob("*.json")):
        rec = json.loads(f.read_text())
        run_dir = next((r.get("run_dir") for r in rec.get("rows", []) if r.get("run_dir")), None)
        if not run_dir or not is_run(Path(run_dir)):
            continue
        params = {"case": rec["case"], **rec.get("params", {})}
        runs.append(((int(params.get("index", 0)), rec["case"]), Path(run_dir), params))
    runs.sort(key=lambda item: item[0])
    return export_dataset([(p, params) for _, p, params in runs], out, **kwargs)


def load_dataset(path: str | Path) -> Dataset:
    """Open a data set written by :func:`export_dataset`.

    Raises
    ------
    ValueError
        If ``path`` is not a data set (no ``dataset.json``) or of another version.
    """
    p = Path(path)
    meta_path = p / "dataset.json"
    if not meta_path.is_file():
        raise ValueError(f"{str(p)!r}: not a data set (no dataset.json)")
    meta = json.loads(meta_path.read_text())
    if meta.get("version") != DATASET_VERSION:
        raise ValueError(f"{str(p)!r}: data set version {meta.get('version')!r}; this loader "
                         f"reads version {DATASET_VERSION}")
    from fslab.benchmarks.sweep import read_table

    index = tuple(read_table(p / "index.csv")) if meta["n_samples"] else ()
    return Dataset(path=p, meta=meta, index=index)
