"""Physical mode's path tracer: Mitsuba's ``path`` integrator for fslab's scenes, with every
ray that leaves a surface started *along* its own direction.

Mitsuba's integrators continue a path with ``SurfaceInteraction.spawn_ray``, which moves the
new ray's origin off the surface along the normal by ``(1 + max|p|) * RayEpsilon``
(``RayEpsilon`` = 1500 float32 epsilons, 8.9e-5; ``p`` in the scene's units, millimetres
here: 1.9 µm at the centre of a 20 mm block, 4.5 µm at 50 mm off the axis). A ray refracted
into a solid then starts that much below the interface and reaches the pattern short by that
offset times the tangent of its refracted angle: through the 20 mm block at 10° (tan 0.117)
the measurement image moved by 0.004 to 0.010 px against the geometric tracer's from the
field's centre to its edge (0.05 mm/px), and the stereo level came out +5.5 µm high. fslab's
geometric tracer (:mod:`fslab.render.tracer`) already starts its rays along the ray; this
integrator does so with the same :func:`~fslab.render.tracer.spawn_along` (the same offset,
divided by the cosine to the normal, so the ray clears the surface by as much as
``spawn_ray``'s would), and otherwise does what ``path`` does in these scenes: at each
dielectric face the Fresnel choice between reflection and refraction, the emitted radiance
where a path meets the pattern, up to ``max_depth`` interactions. It leaves out the emitter
sampling and the multiple importance sampling of ``path``, which weigh only the pattern
panel's black diffuse face (reflectance 0, the only non-delta BSDF of an fslab scene) and so
add nothing, and its Russian roulette, which only changes the noise.
"""

from __future__ import annotations

from typing import Any

from fslab.render.backend import mitsuba
from fslab.render.tracer import spawn_along

__all__ = ["path_integrator"]

#: The integrator class of each Mitsuba variant (:func:`_integrator_class`).
_CLASSES: dict[str, type] = {}


def _emitted(scene: Any, si: Any, active: Any) -> Any:
    """The radiance the pattern emits toward the path at ``si`` (0 off the pattern); a
    ``scalar_*`` variant's interaction has no emitter (None) there, a vectorised one's a null
    entry."""
    emitter = si.emitter(scene)
    return mitsuba().Spectrum(0.0) if emitter is None else emitter.eval(si, active)


def _scattered(ctx: Any, si: Any, ray: Any, sampler: Any, active: Any) -> tuple[Any, Any]:
    """The BSDF sample at ``si`` and its weight (0 where the path ends: a ``scalar_*``
    variant's interaction that missed every surface has no shape to ask for a BSDF)."""
    mi = mitsuba()
    import drjit as dr

    sample_1, sample_2 = sampler.next_1d(active), sampler.next_2d(active)
    if not dr.is_jit_v(mi.Float) and not (active and si.is_valid()):
        return mi.BSDFSample3f(), mi.Spectrum(0.0)
    return si.bsdf(ray).sample(ctx, si, sample_1, sample_2, active)


def _integrator_class() -> type:
    """The path tracer's class for the current Mitsuba variant (its base class is the
    variant's ``SamplingIntegrator``)."""
    mi = mitsuba()
    variant = str(mi.variant())
    if variant not in _CLASSES:
        import drjit as dr

        class AlongRayPath(mi.SamplingIntegrator):  # type: ignore[name-defined]
            def __init__(self, props: Any) -> None:
                super().__init__(props)
                self.max_depth = int(props.get("max_depth", 16))

            @dr.syntax
            def sample(self, scene: Any, sampler: Any, ray_: Any, medium: Any = None,
                       active: Any = True) -> tuple[Any, Any, list[Any]]:
                # dr.syntax compiles this body again without the enclosing scope
                mi = mitsuba()
                import drjit as dr

                ctx = mi.BSDFContext()
                ray = mi.Ray3f(ray_)
                radiance = mi.Spectrum(0.0)
                throughput = mi.Spectrum(1.0)
                depth = mi.UInt32(0)
                alive = mi.Bool(active)
                while dr.hint(alive, max_iterations=self.max_depth, label="fslab path"):
                    si = scene.ray_intersect(ray, alive)
                    radiance += throughput * _emitted(scene, si, alive)
                    depth += mi.UInt32(si.is_valid())
                    alive &= si.is_valid() & (depth < self.max_depth)
                    bs, weight = _scattered(ctx, si, ray, sampler, alive)
                    throughput *= weight
                    alive &= dr.max(mi.unpolarized_spectrum(throughput)) > 0
                    ray = spawn_along(si, si.to_world(bs.wo))
                return radiance, depth > 0, []

            def to_string(self) -> str:
                return f"AlongRayPath[max_depth={self.max_depth}]"

        _CLASSES[variant] = AlongRayPath
    return _CLASSES[variant]


def path_integrator(max_depth: int) -> Any:
    """Physical mode's integrator: Mitsuba's path tracer with rays spawned along the ray.

    Parameters
    ----------
    max_depth : int
        Most surface interactions of a path, the pattern's included (``path``'s meaning: 1
        sees only the pattern directly).

    Returns
    -------
    mitsuba.SamplingIntegrator
        For ``mitsuba.render(scene, integrator=...)`` in the current variant.
    """
    if max_depth < 1:
        raise ValueError(f"path_integrator: max_depth must be >= 1; got {max_depth}")
    props = mitsuba().Properties()
    props["max_depth"] = int(max_depth)
    return _integrator_class()(props)
