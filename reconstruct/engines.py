"""One pair's displacements by whichever engine a method's settings choose.

FS-SS and Stereo-PIV-SS both call :func:`displacements` with the engine's settings:
:class:`~fslab.reconstruct.piv.PIVSettings`, :class:`~fslab.reconstruct.fcd.FCDSettings` or
:class:`~fslab.reconstruct.flow.FlowSettings` (:func:`engine_settings` picks them from the
method's ``engine``, ``fcd`` and ``flow`` fields).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from fslab.reconstruct.displacements import DisplacementField, with_prior
from fslab.reconstruct.fcd import FCDSettings, fcd
from fslab.reconstruct.flow import FlowSettings, flow
from fslab.reconstruct.piv import PIVSettings, piv

__all__ = ["EngineSettings", "displacements", "engine_settings"]

EngineSettings = PIVSettings | FCDSettings | FlowSettings


def engine_settings(settings: Any, piv_settings: PIVSettings) -> EngineSettings:
    """The settings of the engine a method's run settings choose: their ``fcd`` or
    ``flow`` for ``engine = "fcd"`` or ``"flow"``, else ``piv_settings`` (PIV's, which
    the method builds from its windows and validation)."""
    chosen: EngineSettings = {"fcd": settings.fcd, "flow": settings.flow}.get(
        settings.engine, piv_settings)
    return chosen


def displacements(engine: EngineSettings, reference: NDArray[Any], measurement: NDArray[Any],
                  *, mask: NDArray[np.bool_] | None = None, progress: bool = False,
                  prior_px: tuple[float, float] = (0.0, 0.0)) -> DisplacementField:
    """The displacements of one pair by the engine ``engine`` configures.

    FCD and the flow run on the pair brought together by ``prior_px``
    (:func:`~fslab.reconstruct.displacements.with_prior`: their limits are small
    displacements); PIV's coarse passes find a whole shift themselves.
    """
    if isinstance(engine, PIVSettings):
        return piv(reference, measurement, settings=engine, mask=mask, progress=progress)
    ref = np.asarray(reference, np.float32)
    meas = np.asarray(measurement, np.float32)
    if isinstance(engine, FCDSettings):
        fcd_settings = engine
        return with_prior(lambda a, b, m: fcd(a, b, fcd_settings, mask=m), ref, meas, mask,
                          prior_px)
    flow_settings = engine
    return with_prior(lambda a, b, m: flow(a, b, flow_settings, mask=m), ref, meas, mask,
                      prior_px)
