"""One pair's displacements by whichever engine a method's settings choose.

FS-SS and Stereo-PIV-SS both call :func:`displacements` with the engine's settings:
:class:`~fslab.reconstruct.piv.PIVSettings`, :class:`~fslab.reconstruct.fcd.FCDSettings` or
:class:`~fslab.reconstruct.flow.FlowSettings` (:func:`engine_settings` picks them from the
method's ``engine``, ``fcd`` and ``flow`` fields). The engine's warnings (every region it
dropped, with its count and reason) are recorded in the field it returns, and
:func:`engine_diagnostics` gives what a run's ``result.json`` keeps of them.
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from fslab.reconstruct.displacements import DisplacementField, with_prior
from fslab.reconstruct.fcd import FCDResult, FCDSettings, fcd
from fslab.reconstruct.flow import FlowResult, FlowSettings, flow
from fslab.reconstruct.piv import PIVResult, PIVSettings, piv

if TYPE_CHECKING:
    from fslab.reconstruct.run_settings import RunSettingsBase

__all__ = ["EngineSettings", "displacements", "engine_diagnostics", "engine_settings"]

EngineSettings = PIVSettings | FCDSettings | FlowSettings


def engine_settings(settings: RunSettingsBase, piv_settings: PIVSettings) -> EngineSettings:
    """The settings of the engine a method's run settings choose: their ``fcd`` or
    ``flow`` for ``engine = "fcd"`` or ``"flow"``, else ``piv_settings`` (PIV's, which
    the method builds from its windows and validation)."""
    own: dict[str, EngineSettings] = {"fcd": settings.fcd, "flow": settings.flow}
    return own.get(settings.engine, piv_settings)


def _name(engine: EngineSettings) -> str:
    return ("piv" if isinstance(engine, PIVSettings) else
            "fcd" if isinstance(engine, FCDSettings) else "flow")


def displacements(engine: EngineSettings, reference: NDArray[Any], measurement: NDArray[Any],
                  *, mask: NDArray[np.bool_] | None = None, progress: bool = False,
                  prior_px: tuple[float, float] = (0.0, 0.0)) -> DisplacementField:
    """The displacements of one pair by the engine ``engine`` configures.

    FCD and the flow run on the pair brought together by ``prior_px``
    (:func:`~fslab.reconstruct.displacements.with_prior`: their limits are small
    displacements); PIV's coarse passes find a whole shift themselves. The engine's
    warnings are not shown but recorded, one line each, in the result's ``warnings``
    (its ``masked`` counts, for PIV the vectors not valid and those replaced).

    Raises
    ------
    ValueError
        When the engine returns no valid displacement at all: one line, the engine's
        warnings (what it dropped and what would keep more) in it.
    """
    run: Callable[[], DisplacementField]
    if isinstance(engine, PIVSettings):
        piv_settings = engine

        def run() -> DisplacementField:
            return piv(reference, measurement, settings=piv_settings, mask=mask,
                       progress=progress)
    else:
        ref = np.asarray(reference, np.float32)
        meas = np.asarray(measurement, np.float32)
        if isinstance(engine, FCDSettings):
            fcd_settings = engine

            def run() -> DisplacementField:
                return with_prior(lambda a, b, m: fcd(a, b, fcd_settings, mask=m), ref, meas,
                                  mask, prior_px, subpixel=True)
        else:
            flow_settings = engine

            def run() -> DisplacementField:
                return with_prior(lambda a, b, m: flow(a, b, flow_settings, mask=m), ref,
                                  meas, mask, prior_px)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = run()
    said = tuple(dict.fromkeys(str(w.message).splitlines()[0] for w in caught))
    masked = res.masked
    if isinstance(res, PIVResult):
        # a vector centred outside the caller's mask was not asked for: not a drop
        inside = _at_vectors(res, mask)
        masked = {"invalid": int(np.count_nonzero(~res.valid & inside)),
                  "outside_mask": int(np.count_nonzero(~inside)),
                  "replaced": int(np.count_nonzero(res.replaced))}
        if masked["invalid"]:
            said = (*said, f"piv: {masked['invalid']} of {int(inside.sum())} vectors "
                    f"{'inside the mask ' if mask is not None else ''}are not valid "
                    "(windows without enough pattern in both images, or outliers of "
                    "the median test) and are masked")
    if not res.valid.any():
        raise ValueError(f"{_name(engine)}: no valid displacement"
                         + (f" ({'; '.join(said)})" if said else ""))
    return dataclasses.replace(res, masked=masked, warnings=said)


def _at_vectors(res: DisplacementField, mask: NDArray[np.bool_] | None) -> NDArray[np.bool_]:
    """Which of the field's points ``mask`` keeps (at the pixel nearest each; all without
    a mask)."""
    if mask is None:
        return np.ones(res.valid.shape, bool)
    m = np.asarray(mask, bool)
    rows = np.clip(np.rint(res.y_px).astype(int), 0, m.shape[0] - 1)
    cols = np.clip(np.rint(res.x_px).astype(int), 0, m.shape[1] - 1)
    return np.asarray(m[np.ix_(rows, cols)], bool)


def engine_diagnostics(res: DisplacementField, mask: NDArray[np.bool_] | None = None
                       ) -> dict[str, Any]:
    """What a run's ``result.json`` keeps of an engine's field: its masked counts, its
    warnings, the share of valid points (``valid_pct``, of the grid's points that
    ``mask`` keeps) and, for FCD, the band-pass it used."""
    inside = _at_vectors(res, mask)
    share = float(np.count_nonzero(res.valid & inside)) / max(1, int(np.count_nonzero(inside)))
    out: dict[str, Any] = {"valid_pct": 100.0 * share,
                           "masked": dict(res.masked), "warnings": list(res.warnings)}
    if isinstance(res, FCDResult):
        out.update(engine="fcd", filter_radius=res.filter_radius,
                   filter_radius_auto=res.settings.filter_radius is None,
                   kernel_px=res.kernel_px, period_px=res.period_px,
                   carriers=[list(k) for k in res.carriers])
    elif isinstance(res, FlowResult):
        out["engine"] = "flow"
    elif isinstance(res, PIVResult):
        out["engine"] = "piv"
    return out
