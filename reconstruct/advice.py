"""What a reconstruction can tell the user about its inputs before trusting its output.

Shared by every method: the pattern's dots against the pixel size, the PIV
window against the wave (:mod:`fslab.resolution` holds the rules). Each
warning is one line; the methods put them in ``result.json`` and the command
line prints them on stderr.
"""

from __future__ import annotations

from fslab.resolution import dot_warning, window_px, window_warning
from fslab.rundir import SceneRecord

__all__ = ["default_window", "input_warnings", "wave_axis", "wavelength_mm"]


def wavelength_mm(scene: SceneRecord) -> float | None:
    """The interface's wavelength when it is a wave (cosine or circular ripple), else None."""
    if scene.interface.wave is not None:
        return scene.interface.wavelength_mm
    return None


def wave_axis(scene: SceneRecord) -> int | None:
    """The image axis a plane wave varies along: 0 (rows: OrY), 1 (columns: OrX), else None.

    The vertical camera sees +x along its columns and y along its rows.
    """
    if scene.interface.wave != "plane":
        return None
    angle = (scene.interface.orientation_deg or 0.0) % 180.0
    if abs(angle - 90.0) < 1e-6:
        return 0
    if angle < 1e-6 or abs(angle - 180.0) < 1e-6:
        return 1
    return None


def default_window(scene: SceneRecord, mm_per_px: float, *,
                   reference_px: tuple[int, int] = (36, 36)) -> tuple[int, int]:
    """A PIV window (rows, cols) with the reference footprint on the pattern at this pixel size.

    ``reference_px`` is (along the wave, across it) in reference-camera pixels;
    the side along a wave is also kept short against the wavelength
    (:func:`fslab.resolution.window_px`).
    """
    lam = wavelength_mm(scene)
    along = window_px(reference_px[0], mm_per_px, wavelength_mm=lam)
    axis = wave_axis(scene)
    if axis is None:  # no direction: square, short against any wavelength
        return (along, along)
    across = window_px(reference_px[1], mm_per_px)
    return (along, across) if axis == 0 else (across, along)


def input_warnings(scene: SceneRecord, mm_per_px: float, window: tuple[int, int]
                   ) -> tuple[str, ...]:
    """One line per input the method cannot use well: undersampled dots, too long windows."""
    out = []
    dot = scene.pattern.number("dot_diameter_mm") if scene.pattern.kind == "random_dots" else None
    if dot is not None:
        w = dot_warning(dot, mm_per_px)
        if w:
            out.append(w)
    axis = wave_axis(scene)
    along = window[axis] if axis is not None else max(window)
    w = window_warning(along, mm_per_px, wavelength_mm(scene))
    if w:
        out.append(w)
    return tuple(out)
