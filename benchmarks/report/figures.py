"""The report's figures: copies of the runs' figures, 3-D / contour maps, the fig. 5.16 panel."""

from __future__ import annotations

import io
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from fslab.benchmarks.suite import SuiteResult
from fslab.rundir import HeightMaps
from fslab.rundir.layout import recon_dir

__all__ = ["case_figures", "save_figure"]


def save_figure(fig: Any, path: Path, dpi: int = 90) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    path.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, dpi=dpi, format="png")
    return _compact_png(buf, path)


def _maps3d(x: Any, y: Any, h: Any, true: Any, path: Path, title: str) -> Path:
    """3-D view and contour map of a reconstructed height, contour of the exact one (fig. 5.15)."""
    from matplotlib.figure import Figure

    h = np.asarray(h, dtype=np.float64)
    true = np.asarray(true, dtype=np.float64)
    fig = Figure(figsize=(15, 4.6))
    fig.subplots_adjust(left=0.02, right=0.97, bottom=0.12, top=0.86, wspace=0.4)
    ax = fig.add_subplot(1, 3, 1, projection="3d")
    xx, yy = np.meshgrid(x, y)
    step = max(1, int(np.ceil(max(h.shape) / 40)))  # at most ~40 x 40 facets
    ax.plot_surface(xx[::step, ::step], yy[::step, ::step], h[::step, ::step], cmap="viridis",
                    linewidth=0, antialiased=False)
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_zlabel("h [mm]")
    ax.set_title("reconstructed h (3-D)")
    finite = np.concatenate([h[np.isfinite(h)], true[np.isfinite(true)]])
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    levels = np.linspace(lo, hi if hi > lo else lo + 1e-6, 21)
    ok = np.isfinite(h)
    for k, (data, name) in enumerate(((h, "reconstructed h (contours)"),
                                      (true, "exact h (contours)"))):
        a = fig.add_subplot(1, 3, k + 2)
        if np.isfinite(data).any():
            cs = a.contourf(x, y, data, levels=levels, cmap="viridis")
            fig.colorbar(cs, ax=a, label="h [mm]")
        _frame_map(a, x, y, ok, name)  # both panels over the reconstructed region
    fig.suptitle(title)
    return save_figure(fig, path)


def _fig516(fsss: HeightMaps, stereo: HeightMaps, path: Path, title: str) -> Path:
    """FS-SS height beside the stereo pseudo vectors dz, dx, dy (thesis fig. 5.16)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11, 9))
    fig.subplots_adjust(left=0.07, right=0.96, bottom=0.06, top=0.92, wspace=0.3, hspace=0.3)
    panels = (("FS-SS height h [mm]", fsss.x_mm, fsss.y_mm,
               np.where(fsss.fields["mask"], fsss.elevation_mm["fsss"], np.nan)),
              ("Stereo dz [mm]", stereo.x_mm, stereo.y_mm, stereo.fields["dz_mm"]),
              ("Stereo dx [mm]", stereo.x_mm, stereo.y_mm, stereo.fields["dx_mm"]),
              ("Stereo dy [mm]", stereo.x_mm, stereo.y_mm, stereo.fields["dy_mm"]))
    for k, (name, x, y, data) in enumerate(panels):
        a = fig.add_subplot(2, 2, k + 1)
        d = np.asarray(data, dtype=np.float64)
        ok = np.isfinite(d)
        if ok.any():
            cs = a.contourf(x, y, d, levels=20, cmap="RdBu_r")
            fig.colorbar(cs, ax=a)
        _frame_map(a, x, y, ok, name)
    fig.suptitle(title)
    return save_figure(fig, path)


def _frame_map(a: Any, x: Any, y: Any, ok: Any, name: str) -> None:
    """Title, mm labels, equal aspect, limits cropped to the finite region ``ok``."""
    if ok.any():
        xs = np.asarray(x)[np.flatnonzero(ok.any(axis=0))]
        ys = np.asarray(y)[np.flatnonzero(ok.any(axis=1))]
        a.set_xlim(float(xs.min()), float(xs.max()))
        a.set_ylim(float(ys.min()), float(ys.max()))
    a.set_title(name)
    a.set_xlabel("x [mm]")
    a.set_ylabel("y [mm]")
    a.set_aspect("equal")


#: Figures in the report are at most this wide (px).
_MAX_WIDTH_PX = 1100


def _compact_png(src: Path | io.BytesIO, dst: Path) -> Path:
    """Write a PNG at most :data:`_MAX_WIDTH_PX` wide as a 256-colour palette image.

    Plots survive the palette; the report stays a few MB. Without Pillow the
    file is copied as it is.
    """
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        from PIL import Image

        with Image.open(src) as im:
            rgb = im.convert("RGB")
            if rgb.width > _MAX_WIDTH_PX:
                h = round(rgb.height * _MAX_WIDTH_PX / rgb.width)
                rgb = rgb.resize((_MAX_WIDTH_PX, h), Image.Resampling.BILINEAR,
                                 reducing_gap=2.0)
            rgb.quantize(colors=256, method=Image.Quantize.FASTOCTREE).save(dst)
    except (ImportError, OSError, ValueError):
        if isinstance(src, io.BytesIO):
            dst.write_bytes(src.getvalue())
        else:
            shutil.copyfile(src, dst)
    return dst


#: Side of the native-resolution crop shown of each measurement image (px).
_CROP_PX = 384


def _central_crop_png(src: Path, dst: Path, size_px: int = _CROP_PX) -> Path:
    """Write the central ``size_px`` square of a preview at full resolution, as grey.

    Random dots do not compress: a whole 2048 px preview, downsampled, is a grey
    blur of ~1 MB, while a crop at native resolution shows the dots and their
    distortion in ~100 kB. Without Pillow the file is copied as it is.
    """
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        from PIL import Image

        with Image.open(src) as im:
            grey = im.convert("L")
            w, h = grey.size
            side = min(size_px, w, h)
            left, top = (w - side) // 2, (h - side) // 2
            grey.crop((left, top, left + side, top + side)).save(dst, optimize=True)
    except (ImportError, OSError, ValueError):
        shutil.copyfile(src, dst)
    return dst


_RECON_FIGURES = {
    "fsss": (("profiles.png", "FS-SS: sections X0, Y0 and mean profiles vs exact"),
             ("height_error.png", "FS-SS: height, exact and error maps")),
    "stereo": (("pseudo_vectors.png", "Stereo: dx, dy, dz pseudo-vector contours"),
               ("profiles_dz.png", "Stereo dz: sections and mean profiles vs exact"),
               ("height_error_dz.png", "Stereo dz: height, exact and error maps"),
               ("profiles_slope.png", "Stereo slope: sections and mean profiles vs exact"),
               ("height_error_slope.png", "Stereo slope: height, exact and error maps")),
}


def case_figures(result: SuiteResult, out: Path, *,
                 make: bool) -> dict[str, list[tuple[str, Path]]]:
    """Per case: (caption, file under ``out/figures``) in report order."""
    figs: dict[str, list[tuple[str, Path]]] = {}
    root = out / "figures"
    for c in result.cases:
        rows = [r for r in result.rows if r["case"] == c.name]
        run_dir = next((Path(r["run_dir"]) for r in rows if r.get("run_dir")), None)
        ok = {str(r["method"]) for r in rows if r.get("status") == "ok"}
        items: list[tuple[str, Path]] = []
        if run_dir is None:
            figs[c.name] = items
            continue
        dst = root / c.name
        cam = "vertical" if "fsss" in c.spec.methods else "left"
        prev = run_dir / "previews" / f"{cam}_measurement.png"
        if prev.is_file():
            items.append((f"{cam} camera, measurement image (central {_CROP_PX} px at full "
                          "resolution)",
                          _central_crop_png(prev, dst / f"{cam}_measurement.png")))
        loaded: dict[str, HeightMaps] = {}
        for method in ("fsss", "stereo"):
            if method not in ok:
                continue
            rdir = recon_dir(run_dir, method)
            for name, caption in _RECON_FIGURES[method]:
                if (rdir / name).is_file():
                    items.append((caption, _compact_png(rdir / name, dst / f"{method}_{name}")))
            if not (make and (rdir / HeightMaps.FILE).is_file()):
                continue
            try:
                maps = loaded[method] = HeightMaps.read(rdir)
                mask = maps.fields.get("mask")
                for est, h in maps.elevation_mm.items():
                    if maps.true_mm is None:
                        continue
                    label = method if est == method else f"{method}/{est}"
                    if mask is not None:
                        h = np.where(mask, h, np.nan)
                    name = label.replace("/", "_")
                    p = _maps3d(maps.x_mm, maps.y_mm, h, maps.true_mm,
                                dst / f"{name}_maps3d.png", f"{label}, {c.name}: {c.title}")
                    items.append((f"{label}: 3-D and contour maps, reconstructed vs exact", p))
            except Exception as exc:
                items.append((f"{method}: figure failed ({type(exc).__name__}: {exc})", Path()))
        if make and "fsss" in loaded and "stereo" in loaded:
            try:
                p = _fig516(loaded["fsss"], loaded["stereo"], dst / "fig516_fsss_vs_dxdydz.png",
                            f"{c.name}: FS-SS height vs Stereo-PIV-SS dz, dx, dy (fig. 5.16)")
                items.append(("FS-SS height beside stereo dz, dx, dy (as thesis fig. 5.16)", p))
            except Exception as exc:
                items.append((f"fig. 5.16 failed ({type(exc).__name__}: {exc})", Path()))
        figs[c.name] = items
    return figs
