"""``manifest.json``'s ``lab`` record: where a run of a lab's own images came from.

A run built by ``fslab import`` from a setup file and camera images has no
truth; its manifest records what the reconstruction needs beyond the scene:
the files each image came from, their bit depth, the target points given by
hand, the PIV validation the setup asks for, which cameras have a mask, and
how each camera in the manifest was obtained (calibrated from the target
images, scaled by the period of a checkerboard backdrop or by one target
image, or the setup's
nominal camera).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

from fslab.sections import PIVValidation
from fslab.validate import real_pair

__all__ = ["LabRecord"]


@dataclass(frozen=True)
class LabRecord:
    """What a run of a lab's own images records about them.

    Parameters
    ----------
    setup_file : str
        The setup file the run was imported with.
    sources : mapping of str to mapping of str to str
        Per camera, per image name: the file it was read from (``FILE#page=K``: page
        K, from 0, of a multi-page TIFF).
    bit_depth : mapping of str to int
        Per camera: bits per pixel of its files (32: floating point).
    target_points_px : mapping of str to mapping of str to (float, float)
        Per camera: ``origin`` and ``x_point``, the target's origin dot and a
        point along its +x axis in the image, given by hand (targets without
        markers).
    piv : PIVValidation
        The setup's ``[piv]``: the PIV's window sequence and validation (the
        reconstruction's default).
    masks : tuple of str
        Cameras with a mask (``masks/<camera>.png``).
    camera_source : mapping of str to str
        Per camera: ``"calibrated"`` (the pinhole fitted to its target images,
        lens distortion left out), ``"backdrop"`` (a vertical pinhole at the
        setup's distance, scaled by the checkerboard's period in its reference
        image), ``"scale_target"`` (the same, scaled by one target image on the
        pattern plane) or ``"nominal"`` (from the setup's angle, distance, focal length
        and pixel pitch).
    calibration_rms_px : mapping of str to float
        Per calibrated camera: the RMS reprojection residual at import.
    measured_scale : mapping of str to mapping
        Per camera scaled by the backdrop or a target image: ``px_per_mm`` (on the
        pattern plane), ``image`` (the image it was measured in: ``reference``,
        ``flat_reference`` or ``scale_target``), ``anisotropy_pct``, ``distance_mm``;
        from the backdrop ``period_mm``, ``period_px`` (along the squares' two
        sides, as seen), ``sides_deg`` and ``depth_factor`` (1 - D/L for a flat
        reference, else 1); from a target image ``file``, ``points`` and
        ``residual_rms_px`` (of the affine map).
    """

    setup_file: str
    sources: Mapping[str, Mapping[str, str]] = field(default_factory=dict)
    bit_depth: Mapping[str, int] = field(default_factory=dict)
    target_points_px: Mapping[str, Mapping[str, tuple[float, float]]] = field(
        default_factory=dict)
    piv: PIVValidation = field(default_factory=PIVValidation)
    masks: tuple[str, ...] = ()
    camera_source: Mapping[str, str] = field(default_factory=dict)
    calibration_rms_px: Mapping[str, float] = field(default_factory=dict)
    measured_scale: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)

    def target_point(self, camera: str, which: str) -> tuple[float, float] | None:
        """The hand-given ``"origin"`` or ``"x_point"`` of ``camera`` (px), or None."""
        return self.target_points_px.get(camera, {}).get(which)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> LabRecord:
        """Read the record (``ValueError`` with one line when a field is wrong)."""
        if not isinstance(data, Mapping):
            raise ValueError(f"lab: expected a table, got {type(data).__name__}")
        points = {str(c): {str(k): real_pair(f"lab.target_points_px.{c}.{k}", p, unit="px",
                                             names="(u, v)")
                           for k, p in dict(t).items()}
                  for c, t in dict(data.get("target_points_px", {})).items()}
        piv = dict(data.get("piv", {}))
        return cls(
            setup_file=str(data.get("setup_file", "")),
            sources={str(c): {str(n): str(f) for n, f in dict(t).items()}
                     for c, t in dict(data.get("sources", {})).items()},
            bit_depth={str(c): int(b) for c, b in dict(data.get("bit_depth", {})).items()},
            target_points_px=points,
            piv=PIVValidation(**piv),
            masks=tuple(str(c) for c in data.get("masks", ())),
            camera_source={str(c): str(s)
                           for c, s in dict(data.get("camera_source", {})).items()},
            calibration_rms_px={str(c): float(r) for c, r in
                                dict(data.get("calibration_rms_px", {})).items()},
            measured_scale={str(c): dict(t)
                            for c, t in dict(data.get("measured_scale", {})).items()},
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready mapping."""
        return {
            "setup_file": self.setup_file,
            "sources": {c: dict(t) for c, t in self.sources.items()},
            "bit_depth": dict(self.bit_depth),
            "target_points_px": {c: {k: list(p) for k, p in t.items()}
                                 for c, t in self.target_points_px.items()},
            "piv": asdict(self.piv),
            "masks": list(self.masks),
            "camera_source": dict(self.camera_source),
            "calibration_rms_px": dict(self.calibration_rms_px),
            "measured_scale": {c: dict(t) for c, t in self.measured_scale.items()},
        }
