"""fluidimage's multipass PIV as a second peer, scored like OpenPIV in :mod:`.peer_piv`.

fluidimage (``fluidimage.works.piv.WorkPIV``) runs a coarse-to-fine PIV with
window offset: every pass after the first shifts the two interrogation
windows symmetrically by the rounded displacement of the previous pass
(linearly interpolated onto the new grid) and correlates them without
deforming the images; the sub-pixel fit is applied on the last pass only.
After each pass its ``fix`` step sets outliers to NaN (correlation peak below
``correl_min``, or too far from the mean of the neighbours), and the last
pass is interpolated onto the regular grid of that pass (``deltaxs_final``,
the field it writes out as its result), which fills the rejected vectors.

fluidimage has no image-deformation interpolation to choose; the choice it
offers is how the displacement is carried to the next grid and the final
one: ``multipass.use_tps``.  Its default, ``"last"``, smooths the final field
with a thin-plate spline (``smoothing_coef`` 5) and removes vectors more
than 1.5 px from the smooth field; ``False`` uses linear interpolation
(``scipy.interpolate.griddata``, nearest outside the hull of the vectors)
everywhere.  Between passes ``"last"`` and ``False`` are the same (linear),
so linear is its normal interpolation for the window offsets, and the
thin-plate spline of ``"last"`` only smooths the field it writes out.
:func:`run_fluidimage` uses ``False`` by default, so that the peer is
compared without smoothing, as OpenPIV and fslab are; ``use_tps`` selects the
other modes.

The sub-pixel fit is ``2d_gaussian`` (a least-squares fit of a Gaussian to
the 3 x 3 neighbourhood of the peak) rather than fluidimage's default
``2d_gaussian2``, which first subtracts the smallest of the nine values and so
pulls the peak toward whole pixels: on the synthetic pairs of
:mod:`.peer_piv` (windows 64/32/16 px) ``2d_gaussian`` gives an RMS error of
0.14 px against 0.21 px, and 0.41 px against 0.46 px on a rendered 1024 px
refraction pair.

Its x is along columns, y along rows, and ``deltax``/``deltay`` are positive
toward larger column/row indices (checked by :func:`fluidimage_signs` on a
known shift).  The positions it reports are ``k * step + n / 2``, half a pixel
past the centre ``k * step + (n - 1) / 2`` of the pixels a window of side
``n`` correlates; like OpenPIV it is scored at whichever of the two gives the
lower RMS (``scored_at`` says which).

fluidimage correlates on one thread.  Its interpolations call
``scipy.interpolate.griddata`` (a Delaunay triangulation of the vector
positions) for each component separately; with other work on the CPUs that step took
most of its time and made its wall clock vary far more than OpenPIV's, so
compare best-of-``repeat`` times taken in the same run.
"""

from __future__ import annotations

import contextlib
import io
import warnings
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from fslab.benchmarks.timing import best_time
from fslab.reconstruct.truth import vector_errors

__all__ = ["FluidimageField", "fluidimage_params", "fluidimage_raw", "fluidimage_signs",
           "run_fluidimage"]

FloatArray = npt.NDArray[np.float64]
Truth = Callable[[FloatArray, FloatArray], tuple[FloatArray, FloatArray]]
FluidimageField = tuple[FloatArray, FloatArray, FloatArray, FloatArray, dict[str, Any]]


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Swallow fluidimage's prints (timings, TPS summaries, crop warnings) and warnings."""
    with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
        warnings.simplefilter("ignore")
        yield


def fluidimage_params(windows: Sequence[int], overlap: float, use_tps: bool | str = False,
                      method_subpix: str = "2d_gaussian") -> Any:
    """fluidimage ``WorkPIV`` parameters for the given coarse-to-fine windows.

    Parameters
    ----------
    windows : sequence of int
        Square window sides (px) of the passes, coarse to fine, e.g. ``[64, 32, 16]``.
    overlap : float
        Overlap fraction of neighbouring windows (the grid step is
        ``n - round(overlap * n)``, as in OpenPIV).
    use_tps : bool or {"last"}
        fluidimage's ``multipass.use_tps``: ``False`` for linear interpolation
        between passes and onto the final grid, ``"last"`` (fluidimage's default)
        for a thin-plate-spline smoothing of the final field only, ``True`` for
        thin-plate splines after every pass.
    method_subpix : str
        fluidimage's ``piv0.method_subpix``: ``"2d_gaussian"`` (used here),
        ``"2d_gaussian2"`` (fluidimage's default) or ``"centroid"``;
        ``piv0.nsubpix`` is left at its default (a 3 x 3 neighbourhood).

    Returns
    -------
    fluiddyn.util.paramcontainer.ParamContainer
        The parameters; everything not listed above keeps fluidimage's default
        (FFTW correlation, ``fix.correl_min`` 0.2,
        ``fix.threshold_diff_neighbour`` 10 px, no ``displacement_max``).
    """
    from fluidimage.works.piv import WorkPIV

    if not windows:
        raise ValueError("windows must name at least one pass")
    params = WorkPIV.create_default_params()
    params.piv0.shape_crop_im0 = int(windows[0])
    params.piv0.grid.overlap = float(overlap)
    params.multipass.number = len(windows)
    params.multipass.coeff_zoom = [windows[i - 1] // windows[i]
                                   if windows[i - 1] % windows[i] == 0
                                   else windows[i - 1] / windows[i]
                                   for i in range(1, len(windows))]
    params.multipass.use_tps = use_tps
    params.piv0.method_subpix = method_subpix
    return params


def fluidimage_raw(a: FloatArray, b: FloatArray, windows: Sequence[int], overlap: float,
                   use_tps: bool | str = False, method_subpix: str = "2d_gaussian"
                   ) -> FluidimageField:
    """fluidimage's multipass PIV of ``a`` -> ``b``, its final field on its own grid.

    Parameters
    ----------
    a, b : (rows, cols) ndarray
        The image pair.
    windows, overlap, use_tps, method_subpix
        As for :func:`fluidimage_params`.

    Returns
    -------
    x, y : (ny, nx) ndarray
        The positions fluidimage reports for the final grid (columns, rows; px).
    u, v : (ny, nx) ndarray
        Its final displacement there (``deltaxs_final``, ``deltays_final``; px).
    extra : dict
        ``passes`` (passes run), ``windows_px`` (window side of each pass, as
        built), ``replaced`` (vectors of the last pass its ``fix`` rejected, filled
        in the final field), and the raw last-pass vectors before interpolation:
        ``raw_x``, ``raw_y`` (their positions, midway between the two shifted
        windows) and ``raw_u``, ``raw_v`` (NaN where rejected), 1-D.
    """
    from fluidimage.works.piv import WorkPIV

    params = fluidimage_params(windows, overlap, use_tps, method_subpix)
    with _quiet():
        work = WorkPIV(params=params)
        built = [int(w.shape_crop_im0[0]) for w in work.works_piv]
        if built != [int(n) for n in windows] or any(
                w.shape_crop_im0[0] != w.shape_crop_im0[1] for w in work.works_piv):
            raise ValueError(f"fluidimage built windows {built} px, not {list(windows)}")
        result = work.calcul({"arrays": (a, b), "names": ("a", "b")})
    last = result.passes[-1]
    final = work.works_piv[-1]
    shape = (len(final.iyvecs), len(final.ixvecs))
    if not hasattr(last, "deltaxs_final"):  # its final interpolation failed (all NaN)
        last.deltaxs_final = np.full(shape, np.nan).ravel()
        last.deltays_final = np.full(shape, np.nan).ravel()
        last.ixvecs_final, last.iyvecs_final = (g.ravel() for g in np.meshgrid(
            final.ixvecs, final.iyvecs))

    def grid(values: Any) -> FloatArray:
        return np.asarray(values, dtype=np.float64).reshape(shape)

    extra: dict[str, Any] = {
        "passes": len(result.passes), "windows_px": built, "replaced": len(last.errors),
        "raw_x": np.asarray(last.xs, dtype=np.float64),
        "raw_y": np.asarray(last.ys, dtype=np.float64),
        "raw_u": np.asarray(last.deltaxs, dtype=np.float64),
        "raw_v": np.asarray(last.deltays, dtype=np.float64),
    }
    return (grid(last.ixvecs_final), grid(last.iyvecs_final), grid(last.deltaxs_final),
            grid(last.deltays_final), extra)


def fluidimage_signs() -> tuple[float, float]:
    """Signs that turn fluidimage's (deltax, deltay) into (+columns, +rows).

    Measured on a random image shifted by a known whole number of pixels
    (+2 rows, +3 columns, periodic); also warms fluidimage up (FFTW plans,
    compiled kernels).

    Returns
    -------
    sign_u, sign_v : float
        ``+1.0`` or ``-1.0`` each.
    """
    rng = np.random.default_rng(0)
    a = rng.random((128, 128))
    b = np.roll(a, (2, 3), axis=(0, 1))
    _, _, u, v, _ = fluidimage_raw(a, b, [32], 0.5)
    mu, mv = float(np.nanmedian(u)), float(np.nanmedian(v))
    if abs(abs(mu) - 3.0) > 0.1 or abs(abs(mv) - 2.0) > 0.1:
        raise RuntimeError(f"fluidimage found ({mu:.3f}, {mv:.3f}) px on a known (3, 2) px shift")
    return float(np.sign(mu)), float(np.sign(mv))


def run_fluidimage(a: FloatArray, b: FloatArray, windows: list[int], overlap: float,
                   truth: Truth, repeat: int = 1, use_tps: bool | str = False,
                   method_subpix: str = "2d_gaussian") -> dict[str, Any]:
    """Accuracy and speed of fluidimage's multipass PIV on one pair, as ``run_openpiv``.

    Parameters
    ----------
    a, b : (rows, cols) float64 ndarray
        The image pair.
    windows : list of int
        Window sides (px) of the passes, coarse to fine.
    overlap : float
        Overlap fraction of neighbouring windows.
    truth : callable
        ``truth(x, y) -> (u, v)``, the exact displacement (px, midpoint
        convention) at pixel positions ``x`` (columns) and ``y`` (rows).
    repeat : int
        Time this many runs and keep the fastest, after a warm-up (the sign
        check and the same windows on a corner of the pair, so that the FFTW
        plans of every window size exist before the clock starts).
    use_tps : bool or {"last"}
        fluidimage's ``multipass.use_tps`` (see :func:`fluidimage_params`).
    method_subpix : str
        fluidimage's ``piv0.method_subpix`` (see :func:`fluidimage_params`).

    Returns
    -------
    dict
        :func:`fslab.reconstruct.truth.vector_errors` of the final field at
        the positions that give the lower RMS, with ``scored_at`` naming them,
        ``n_scored`` (vectors scored), ``n_vectors`` (vectors of the final
        grid), ``seconds`` (best wall clock of one :func:`fluidimage_raw` call:
        building the work, the passes and the final interpolation),
        ``vectors_per_s``, ``passes``,
        ``replaced`` (last-pass vectors its ``fix`` step rejected), ``use_tps``,
        and ``raw_last_pass``, the same errors of the last pass's own vectors
        before interpolation, at the same choice of position.
    """
    su, sv = fluidimage_signs()
    corner = min(a.shape[0], a.shape[1], 4 * max(windows))
    fluidimage_raw(a[:corner, :corner], b[:corner, :corner], windows, overlap, use_tps,
                   method_subpix)
    (x, y, u, v, extra), dt = best_time(
        lambda: fluidimage_raw(a, b, windows, overlap, use_tps, method_subpix), repeat)
    u, v = su * u, sv * v
    best: dict[str, Any] | None = None
    for name, shift in (("window centre (k*step+(n-1)/2)", -0.5),
                        ("fluidimage's x, y", 0.0)):
        ut, vt = truth(x + shift, y + shift)
        e: dict[str, Any] = dict(vector_errors(u, v, ut, vt))
        e["scored_at"] = name
        rut, rvt = truth(extra["raw_x"] + shift, extra["raw_y"] + shift)
        e["raw_last_pass"] = vector_errors(su * extra["raw_u"], sv * extra["raw_v"], rut, rvt)
        if best is None or e.get("rms_px", np.inf) < best.get("rms_px", np.inf):
            best = e
    assert best is not None
    best.update(n_scored=best["n_vectors"], n_vectors=int(u.size), seconds=dt,
                vectors_per_s=u.size / dt, passes=int(extra["passes"]),
                replaced=int(extra["replaced"]), use_tps=use_tps,
                method_subpix=method_subpix)
    return best
