"""Dense optical flow (OpenCV): per-pixel displacements of a random-dot backdrop.

OpenCV's flow between the reference and the measurement image gives, at every
reference pixel ``q``, the displacement ``d`` with ``reference(q) ~ measurement(q + d)``:
the project's ``d = p - q`` given at the reference point. It is resampled onto the grid
of the pairs' midpoints (:func:`fslab.reconstruct.displacements.to_midpoints`), the
convention of the PIV and the truth, so the engines compare pixel by pixel.

Two of OpenCV's methods:

- ``"dis"``: Dense Inverse Search (Kroeger et al., ECCV 2016): patches matched by inverse
  compositional gradient descent on an image pyramid, then a variational refinement.
  It takes 8-bit images.
- ``"farneback"``: Farnebäck's polynomial expansion (SCIA 2003), on float images.

Both images are first normalised by their own local mean and RMS contrast
(:func:`~fslab.reconstruct.displacements.flat_field`, over ``FLAT_FIELD_SUPPORTS``
patches or windows), so that a gain or an offset between them, global or smooth, does
not break the flow's brightness constancy nor its checks, then scaled by one common
range (their 0.1 and 99.9 percentiles) to 0..255, the intensities OpenCV's
regularisations are tuned for (Farnebäck returns no flow at all on images of 0..1).

Validity: a pixel is masked where the flow back from the measurement does not return
to it (forward-backward consistency beyond ``max_round_trip_px``: rays that cross,
features that appear or vanish), where the measurement moved back by the flow does not
match the reference (``max_residual``: both directions consistently matched the wrong
dots), where the flow leads out of the image, and where the caller's ``mask`` excludes
it; each reason's count is a warning line and the result's ``masked``.

Pure numpy/OpenCV; no I/O.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
import numpy.typing as npt

from fslab import validate as v
from fslab.reconstruct.displacements import (
    DisplacementField,
    flat_field,
    grid_lines,
    image_pair,
    mismatch,
    on_grid,
    pixel_grid,
    remap,
    to_midpoints,
)

F32 = npt.NDArray[np.float32]
FloatArray = npt.NDArray[np.float64]

__all__ = ["FlowResult", "FlowSettings", "flow"]

FlowMethod = Literal["dis", "farneback"]
#: The flat-field normalisation's RMS radius, in DIS patches (Farnebäck windows): many
#: of them, so that the contrast the field changes within one is not normalised away.
FLAT_FIELD_SUPPORTS = 4.0


@dataclass(frozen=True)
class FlowSettings:
    """OpenCV's dense optical flow, as fslab runs it (frozen, validated).

    Parameters
    ----------
    method : {"dis", "farneback"}
    patch_px : int
        DIS: patch size (4..64 px; OpenCV's medium preset: 8).
    stride_px : int
        DIS: patch stride (1..patch_px; medium: 3).
    finest_scale : int
        DIS: finest pyramid level (0: full resolution; medium: 1, which halves the
        resolution of the patch search).
    descent_iterations : int
        DIS: gradient descent iterations per patch (medium: 25).
    variational_iterations : int
        DIS: variational refinement iterations (medium: 5; 0 switches it off).
    window_px : int
        Farnebäck: averaging window (5..101 px).
    levels : int
        Farnebäck: pyramid levels (0..10).
    max_round_trip_px : float
        Largest distance (px) the flow back from the measurement may land from where
        the flow started (0.05..10).
    max_residual : float
        Largest local RMS difference between the reference and the measurement moved
        back by the flow, over the reference's local RMS contrast (0 < r <= 2), that is
        trusted: a flow that matched the wrong dots does not explain the pair.
    step_px : int
        Return every ``step_px``-th pixel's displacement along each axis (1..64).
    """

    method: FlowMethod = "dis"
    patch_px: int = 8
    stride_px: int = 3
    finest_scale: int = 0
    descent_iterations: int = 25
    variational_iterations: int = 5
    window_px: int = 15
    levels: int = 5
    max_round_trip_px: float = 0.5
    max_residual: float = 0.5
    step_px: int = 4

    def __post_init__(self) -> None:
        c = "flow"
        v.choice(f"{c}.method", self.method, ("dis", "farneback"))
        v.store(self, "patch_px", v.integer(f"{c}.patch_px", self.patch_px, ge=4, le=64))
        v.store(self, "stride_px", v.integer(f"{c}.stride_px", self.stride_px, ge=1,
                                             le=self.patch_px))
        v.store(self, "finest_scale", v.integer(f"{c}.finest_scale", self.finest_scale, ge=0,
                                                le=6))
        v.store(self, "descent_iterations", v.integer(
            f"{c}.descent_iterations", self.descent_iterations, ge=1, le=1000))
        v.store(self, "variational_iterations", v.integer(
            f"{c}.variational_iterations", self.variational_iterations, ge=0, le=100))
        v.store(self, "window_px", v.integer(f"{c}.window_px", self.window_px, ge=5, le=101))
        v.store(self, "levels", v.integer(f"{c}.levels", self.levels, ge=0, le=10))
        v.store(self, "max_round_trip_px", v.real(
            f"{c}.max_round_trip_px", self.max_round_trip_px, unit="px", ge=0.05, le=10))
        v.store(self, "max_residual", v.real(f"{c}.max_residual", self.max_residual, gt=0,
                                             le=2))
        v.store(self, "step_px", v.integer(f"{c}.step_px", self.step_px, ge=1, le=64))


@dataclass(frozen=True, kw_only=True)
class FlowResult(DisplacementField):
    """A dense optical flow field on every ``step_px``-th pixel (arrays read-only).

    Attributes
    ----------
    x_px, y_px, u_px, v_px, valid
        As :class:`~fslab.reconstruct.displacements.DisplacementField`.
    round_trip_px : (ny, nx) float64
        How far the flow back from the measurement lands from where it started.
    settings : FlowSettings
    """

    round_trip_px: FloatArray
    settings: FlowSettings

    @property
    def support_px(self) -> tuple[int, int]:
        """DIS's patch, Farnebäck's window."""
        return support_of(self.settings)

    def quality_fields(self) -> dict[str, npt.NDArray[np.generic]]:
        """The forward-backward round trip."""
        return {"round_trip_px": self.round_trip_px}


def support_of(s: FlowSettings) -> tuple[int, int]:
    """The image region one displacement depends on: DIS's patch, Farnebäck's window."""
    k = s.patch_px if s.method == "dis" else s.window_px
    return (k, k)


def _dense(a: F32, b: F32, s: FlowSettings) -> F32:
    """OpenCV's flow from ``a`` to ``b``: ``a(q) ~ b(q + flow(q))``, shape (ny, nx, 2)."""
    # both on one 0..255 scale (OpenCV's regularisations assume 8-bit intensities)
    lo, hi = np.percentile(np.concatenate([a.ravel(), b.ravel()]), [0.1, 99.9])
    scale = 255.0 / max(float(hi - lo), 1e-12)
    a255 = np.clip((a - lo) * scale, 0, 255).astype(np.float32)
    b255 = np.clip((b - lo) * scale, 0, 255).astype(np.float32)
    if s.method == "farneback":
        return np.asarray(cv2.calcOpticalFlowFarneback(
            a255, b255, None, 0.5, s.levels, s.window_px, 3, 5, 1.1, 0), dtype=np.float32)
    a8, b8 = np.rint(a255).astype(np.uint8), np.rint(b255).astype(np.uint8)
    dis = cv2.DISOpticalFlow_create(  # type: ignore[attr-defined]
        cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    dis.setPatchSize(s.patch_px)
    dis.setPatchStride(s.stride_px)
    dis.setFinestScale(s.finest_scale)
    dis.setGradientDescentIterations(s.descent_iterations)
    dis.setVariationalRefinementIterations(s.variational_iterations)
    return np.asarray(dis.calc(a8, b8, None), dtype=np.float32)


def flow(reference: npt.ArrayLike, measurement: npt.ArrayLike,
         settings: FlowSettings | None = None, *, mask: npt.ArrayLike | None = None
         ) -> FlowResult:
    """Per-pixel displacements of the backdrop between two images by optical flow.

    Parameters
    ----------
    reference, measurement : (ny, nx) arrays
    settings : FlowSettings, optional
    mask : (ny, nx) bool array, optional
        Pixels to return (True); the flow uses the whole image.

    Returns
    -------
    FlowResult
    """
    s = settings or FlowSettings()
    ref, meas, keep = image_pair("flow", reference, measurement, mask, min_px=16)
    ny, nx = ref.shape
    sigma = FLAT_FIELD_SUPPORTS * max(support_of(s))
    ref, meas = flat_field(ref, sigma), flat_field(meas, sigma)
    fwd = _dense(ref, meas, s)
    back = _dense(meas, ref, s)
    xs, ys = pixel_grid((ny, nx))
    px, py = xs + fwd[..., 0], ys + fwd[..., 1]
    trip = np.hypot(fwd[..., 0] + remap(np.ascontiguousarray(back[..., 0]), px, py),
                    fwd[..., 1] + remap(np.ascontiguousarray(back[..., 1]), px, py))
    inside = (px >= 0) & (px <= nx - 1) & (py >= 0) & (py <= ny - 1)
    returns = trip <= s.max_round_trip_px
    good = inside & returns
    # the field must explain the pair: the measurement moved back by it onto the reference
    back_moved = cv2.remap(meas, px, py, interpolation=cv2.INTER_CUBIC,
                           borderMode=cv2.BORDER_REFLECT)
    residual = mismatch(ref, np.asarray(back_moved, np.float32), good, 0.5 * max(support_of(s)))
    explained = residual <= s.max_residual
    good &= explained
    u_mid, w_mid, valid = to_midpoints(np.ascontiguousarray(fwd[..., 0]),
                                       np.ascontiguousarray(fwd[..., 1]), good, at="reference",
                                       step_px=s.step_px)
    lines = grid_lines(ref.shape, s.step_px)
    on = np.ix_(*lines)
    grid = on_grid(u_mid, w_mid, valid & keep[on], lines)
    masked = {"outside": int(np.count_nonzero(keep & ~inside)),
              "round_trip": int(np.count_nonzero(keep & inside & ~returns)),
              "unexplained": int(np.count_nonzero(keep & inside & returns & ~explained)),
              "mask": int(np.count_nonzero(~keep))}
    whys = {"outside": "flow out of the image and are masked",
            "round_trip": f"do not come back within {s.max_round_trip_px:g} px by the flow "
                          "back (rays that cross, dots that appear or vanish) and are masked",
            "unexplained": "are not explained by the flow found there (the measurement "
                           "moved back does not match the reference) and are masked"}
    n_keep = max(1, int(np.count_nonzero(keep)))
    for key, why in whys.items():
        if masked[key]:
            warnings.warn(f"flow: {masked[key]} px ({100 * masked[key] / n_keep:.1f} %) {why}",
                          RuntimeWarning, stacklevel=2)
    return FlowResult(**grid, round_trip_px=trip[on].astype(np.float64), settings=s,
                      masked=masked)
