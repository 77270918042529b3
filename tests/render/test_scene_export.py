"""The Mitsuba scene export: XML, PLY and EXR files that reload into the run's images."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from fslab.render.backend import mitsuba
from fslab.render.mitsuba_scene import mesh_parts
from fslab.render.path_tracer import path_integrator
from fslab.render.run import render_run
from fslab.render.scene import Scene, scene_from_dict
from fslab.render.scene_export import SceneExport, scene_xml
from fslab.render.sensor import apply_sensor
from fslab.render.tracer import render_geometric
from fslab.rundir import Run, load_run
from tests.render._scenes import small_scene_dict

WAVE = {"kind": "cosine", "mean_height_mm": 5.0, "amplitude_mm": 0.5, "wavelength_mm": 10.0}
CAMERAS = ["vertical", "right"]


def _scene(interface: dict[str, Any], mode: str, lens: str = "pinhole") -> Scene:
    """48 px (0.4 mm/px), 2 spp, a 24 mm footprint and a coarse mesh: a run in about a second."""
    data = small_scene_dict(interface, resolution=48, spp=2)
    data["stack"]["footprint_mm"] = [24.0, 24.0]
    data["render"].update({"mode": mode, "mesh_tolerance_mm": 1e-3})
    data["cameras"]["lens"] = lens
    return scene_from_dict(data)


def _render(scene: Scene, out: Path, images: list[str]) -> tuple[Run, Scene]:
    render_run(scene, out, cameras=CAMERAS, images=images, progress=False, previews=False,
               check_mesh=False, export_scene=True)
    return load_run(out), scene


@pytest.fixture(scope="module")
def wave_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Run, Scene]:
    out = tmp_path_factory.mktemp("export") / "wave"
    return _render(_scene(WAVE, "geometric"), out, ["calib_z1", "reference", "measurement"])


@pytest.fixture(scope="module")
def physical_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Run, Scene]:
    out = tmp_path_factory.mktemp("export") / "physical"
    scene = _scene({"kind": "flat", "height_mm": 5.0}, "physical", lens="thinlens")
    return _render(scene, out, ["calib_z0", "reference", "flat_reference", "measurement"])


def _load(run: Run, camera: str, image: str) -> Any:
    return mitsuba().load_file(str(run.path / "scene" / camera / f"{image}.xml"))


def _geometric(run: Run, scene: Scene, camera: str, image: str) -> np.ndarray:
    """The XML's scene traced as the run traced the image (the settings its comment names)."""
    r = scene.render
    xml = (run.path / "scene" / camera / f"{image}.xml").read_text()
    start = re.search(r"each ray started on\s+z = ([-+0-9.e]+) mm", xml)
    assert start is not None, "the comment names where the rays start"
    traced = re.search(r"with the pattern radiance of\s+(\S+\.exr)\s+in place", xml)
    if traced is None:
        mi_scene = _load(run, camera, image)
    else:  # under a solid the file holds the radiance raised by n^2 for the path tracer
        body = xml.split("-->", 1)[1]
        texture = re.search(r'"(\.\./textures/[^"]+\.exr)"', body)
        assert texture is not None and texture.group(1) != traced.group(1)
        body = body.replace(texture.group(1), traced.group(1))
        mi_scene = mitsuba().load_string(body.replace('"../', f'"{run.path / "scene"}/'))
    tol = re.search(r"landing_tolerance_px = ([0-9.e-]+):", xml)
    return render_geometric(mi_scene, run.cameras[camera], spp=r.spp,
                            seed=r.seed, max_depth=r.max_depth,
                            start_z_mm=float(start.group(1)),
                            landing_tolerance_px=float(tol.group(1)) if tol else 0.0)["image"]


def test_geometric_scenes_reload_to_the_runs_images(wave_run: tuple[Run, Scene]) -> None:
    run, scene = wave_run
    for camera in CAMERAS:
        xml = (run.path / "scene" / camera / "measurement.xml").read_text()
        assert '<sensor type="perspective" id="sensor">' in xml  # the pinhole
        for image in ("calib_z1", "reference"):
            # no mesh: the same floats in, the same trace: bit for bit
            assert np.array_equal(_geometric(run, scene, camera, image),
                                  run.image(camera, image)), (camera, image)
        got = _geometric(run, scene, camera, "measurement")
        want = run.image(camera, "measurement")
        assert want.std() > 0.1  # a dot image, not a blank
        # Through the wave mesh the vertex normals differ by up to one float32 ulp
        # (Mitsuba's PLY loader normalises them again: see the next test). That turns a
        # refracted ray by < 1.2e-7 rad, moving it < 6e-7 mm on the pattern 5 mm below,
        # which the float32 landing point (1 ulp = 1.9e-6 mm at 20 mm) rounds to a few
        # ulps. The bilinear texture changes by at most 1 per texel (0.1 mm), so 5 ulps
        # (1e-5 mm) change a pixel by at most 1e-4 (seen: 2.4e-5). A wrong index pair,
        # a missing or moved mesh or a flipped texture changes pixels by 1e-3 to 1.
        assert scene.texel_mm == pytest.approx(0.1)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-4)


@pytest.fixture(scope="module")
def geometric_128(tmp_path_factory: pytest.TempPathFactory) -> tuple[Run, Scene]:
    """128 px (0.15 mm/px: 0.4 mm dots 2.7 px wide) at the default 16 spp: resolved enough
    that 16 samples a pixel estimate its mean well (about a second to render)."""
    data = small_scene_dict(WAVE, resolution=128, spp=16)
    data["stack"]["footprint_mm"] = [24.0, 24.0]
    data["render"]["mesh_tolerance_mm"] = 1e-3
    assert scene_from_dict(data).render.mode == "geometric"
    out = tmp_path_factory.mktemp("export") / "geometric_128"
    return _render(scene_from_dict(data), out, ["reference", "measurement"])


def test_stock_mitsuba_renders_geometric_scenes_like_fslab(
        geometric_128: tuple[Run, Scene]) -> None:
    """``mitsuba.render`` of a geometric-mode XML gives the run's image: the same dots and,
    through the solid, the brightness less only the Fresnel loss that geometric mode omits.

    Mitsuba's dielectric divides the radiance by n^2 where a ray leaves the solid, so the
    export raises the radiance under the solid by n^2 (without it: 1 / 2.25 = 0.44 of the
    brightness).
    """
    mi = mitsuba()
    run, scene = geometric_128
    n = scene.stack.index
    # Fresnel transmittance of the one air/solid face, unpolarised, at normal incidence
    # (0.96 for n = 1.5); up to 30 deg incidence (the camera's 10 deg plus the wave's
    # slopes of up to 17 deg) it falls by less than 0.003, and the mean over 128^2 pixels
    # of 16 samples each carries about 1e-3 of sampling noise: 0.005.
    fresnel_t = 1.0 - ((n - 1.0) / (n + 1.0)) ** 2
    for camera in CAMERAS:
        for image, want_ratio in (("reference", 1.0), ("measurement", fresnel_t)):
            xml = (run.path / "scene" / camera / f"{image}.xml").read_text()
            assert '<sampler type="multijitter" name="sampler">' in xml
            got = np.asarray(mi.render(_load(run, camera, image))).reshape(128, 128)
            want = run.image(camera, image)
            assert want.std() > 0.1  # a dot image, not a blank
            # Both estimate each pixel's box-filtered mean from 16 samples (fslab's fixed
            # R2 pattern, Mitsuba's jittered strata): their difference is the two
            # estimates' aliasing, measured 0.9975 through the wave, 0.9992 without;
            # a texture flipped or moved by one dot, or a wrong camera, gives < 0.5.
            corr = np.corrcoef(got.ravel(), want.ravel())[0, 1]
            assert corr >= 0.99, (camera, image, corr)
            ratio = got.mean() / want.mean()
            assert ratio == pytest.approx(want_ratio, abs=0.005), (camera, image, ratio)


def test_geometric_texture_under_the_solid_is_raised_by_n2(
        geometric_128: tuple[Run, Scene]) -> None:
    """The measurement's XML holds the pattern times n^2 under the solid's footprint and the
    pattern itself outside; its comment names the texture fslab's tracer saw."""
    mi = mitsuba()
    run, scene = geometric_128
    root = run.path / "scene"
    xml = (root / "right" / "measurement.xml").read_text()
    assert '"../textures/measurement/pattern.exr"' in xml.split("-->")[1]
    assert re.search(r"with the pattern radiance of\s+\.\./textures/reference/pattern\.exr",
                     xml.split("-->")[0])
    traced = np.squeeze(np.asarray(mi.Bitmap(str(root / "textures/reference/pattern.exr"))))
    held = np.squeeze(np.asarray(mi.Bitmap(str(root / "textures/measurement/pattern.exr"))))
    ny, nx = traced.shape
    size_x, size_y = scene.pattern.size_mm
    x = (np.arange(nx) + 0.5) * size_x / nx - size_x / 2
    y = (np.arange(ny) + 0.5) * size_y / ny - size_y / 2
    fx, fy = scene.stack.footprint_mm
    inside = (np.abs(y)[:, None] <= fy / 2) & (np.abs(x)[None, :] <= fx / 2)
    assert 0 < inside.sum() < inside.size and traced[inside].std() > 0.1
    np.testing.assert_array_equal(held[inside], traced[inside] * np.float32(scene.stack.index**2))
    np.testing.assert_array_equal(held[~inside], traced[~inside])


def test_meshes_are_the_rendered_meshes(wave_run: tuple[Run, Scene]) -> None:
    import trimesh

    mi = mitsuba()
    run, scene = wave_run
    parts = mesh_parts(scene.interface, scene.stack, tolerance_mm=scene.render.mesh_tolerance_mm)
    assert run.manifest.mesh["cosine"]["top_vertices"] == len(parts[0][0].vertices_mm)
    # optimize=False: Mitsuba would merge the meshes sharing a BSDF into one shape
    xml = run.path / "scene" / "vertical" / "measurement.xml"
    shapes = {s.id(): s for s in mi.load_file(str(xml), optimize=False).shapes()}
    for i, (part, bsdf) in enumerate(parts):
        ply = run.path / "scene" / "meshes" / "measurement" / f"mesh_{i}_{part.name}.ply"
        mesh = trimesh.load(ply, process=False)
        assert len(mesh.vertices) == len(part.vertices_mm) and len(mesh.faces) == len(part.faces)
        np.testing.assert_array_equal(mesh.faces, part.faces)
        np.testing.assert_array_equal(mesh.vertices, part.vertices_mm.astype(np.float32))
        np.testing.assert_array_equal(mesh.vertex_normals, part.normals.astype(np.float32))
        # what Mitsuba makes of the file: the rendered positions, faces and BSDF exactly,
        # the normals renormalised in float32 (one ulp at most)
        params = mi.traverse(shapes[f"mesh_{i}_{part.name}"])
        positions = np.asarray(params["vertex_positions"]).reshape(-1, 3)
        np.testing.assert_array_equal(positions, part.vertices_mm.astype(np.float32))
        np.testing.assert_array_equal(np.asarray(params["faces"]).reshape(-1, 3), part.faces)
        normals = np.asarray(params["vertex_normals"]).reshape(-1, 3)
        assert np.abs(normals - part.normals.astype(np.float32)).max() <= np.spacing(
            np.float32(1.0))
        assert bsdf == {"type": "dielectric", "int_ior": 1.5, "ext_ior": 1.0}
    text = xml.read_text()
    # every outer index is 1, not Mitsuba's default 1.000277
    assert text.count('<float name="ext_ior" value="1.0" />') == len(parts)


def test_physical_scenes_reload_to_the_runs_images(physical_run: tuple[Run, Scene]) -> None:
    """Physical mode's path tracer (the one the comment names) on the XML, through the
    sensor model, gives the run's images.

    A flat slab's normals are exact in float32, so this holds bit for bit, meshes included:
    the thin-lens sensor, its seed, the integrator's depth and the radiance raised by n^2
    inside the solid.
    """
    mi = mitsuba()
    run, scene = physical_run
    levels = 2**scene.sensor.bit_depth - 1
    for ci, camera in enumerate(CAMERAS):
        for ji, image in enumerate(run.manifest.images):
            stream = ci * 16 + ji  # the render order, as each XML's comment says
            path = run.path / "scene" / camera / f"{image}.xml"
            comment = path.read_text().split("-->")[0]
            assert f"seed={scene.render.seed + stream})" in comment
            assert f"stream={stream})" in comment
            depth = re.search(r"path_integrator\((\d+)\)", comment)
            assert depth is not None, "the comment names physical mode's integrator"
            radiance = np.asarray(mi.render(_load(run, camera, image),
                                            integrator=path_integrator(int(depth.group(1))),
                                            seed=scene.render.seed + stream))
            dn = apply_sensor(radiance.reshape(48, 48), scene.sensor, stream=stream)
            assert np.array_equal(dn.astype(np.float32) / levels, run.image(camera, image)), (
                camera, image)
            assert np.array_equal(dn, run.image(camera, image, fmt="tif"))


def test_shared_meshes_and_textures_are_written_once(physical_run: tuple[Run, Scene]) -> None:
    run, _ = physical_run
    root = run.path / "scene"
    files = sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file())
    images = ["calib_z0", "reference", "flat_reference", "measurement"]
    assert files == sorted(
        [f"{c}/{i}.xml" for c in CAMERAS for i in images]
        + ["meshes/flat_reference/mesh_0_top.ply", "meshes/flat_reference/mesh_1_walls.ply",
           # the pattern, and under the solid the pattern radiance times n^2
           "textures/calib_z0/pattern.exr", "textures/reference/pattern.exr",
           "textures/flat_reference/pattern.exr"])
    xml = (root / "right" / "measurement.xml").read_text()
    # a flat interface at the mean height: the flat reference's mesh serves the measurement
    assert '"../meshes/flat_reference/mesh_0_top.ply"' in xml
    assert '"../textures/flat_reference/pattern.exr"' in xml
    assert '<sensor type="thinlens" id="sensor">' in xml
    assert '<float name="aperture_radius" value="9.090909090909092" />' in xml  # f / 2N
    assert '<integer name="max_depth" value="16" />' in xml  # render.max_depth + 4


def test_tank_layers_reload_exactly(tmp_path: Path) -> None:
    """The tank's five meshes and three index pairs: the XML traces to the run's image."""
    data = small_scene_dict({"kind": "flat", "height_mm": 17.9}, index=1.33, resolution=48,
                            spp=2)
    data["stack"] = {"kind": "tank", "index": 1.33, "air_gap_mm": 7.6, "glass_thickness_mm": 5.0,
                     "glass_index": 1.52, "footprint_mm": [40.0, 40.0]}
    run, scene = _render(scene_from_dict(data), tmp_path / "tank", ["measurement"])
    xml = (run.path / "scene" / "right" / "measurement.xml").read_text()
    assert xml.count('<shape type="ply"') == 5
    assert '<float name="int_ior" value="1.52" />' in xml
    for camera in CAMERAS:
        assert np.array_equal(_geometric(run, scene, camera, "measurement"),
                              run.image(camera, "measurement"))


def test_scene_xml_writes_values_and_refuses_unknown_ones() -> None:
    text = scene_xml({"type": "scene", "light": {
        "type": "rectangle", "to_world": np.diag([2.0, 3.0, 1.0, 1.0]), "flip_normals": True,
        "emitter": {"type": "area", "radiance": {"type": "uniform", "value": 0.1}},
    }}, comment="a note")
    assert text.startswith('<?xml version="1.0" encoding="utf-8"?>\n<!--\na note\n-->\n')
    assert '<shape type="rectangle" id="light">' in text
    assert '<matrix value="2.0 0.0 0.0 0.0 0.0 3.0 0.0 0.0 0.0 0.0 1.0 0.0 0.0 0.0 0.0 1.0" />' \
        in text
    assert '<boolean name="flip_normals" value="true" />' in text
    assert '<emitter type="area" name="emitter">' in text
    assert '<float name="value" value="0.1" />' in text
    mi = mitsuba()
    scene = mi.load_string(text)
    assert len(scene.shapes()) == 1 and len(scene.emitters()) == 1
    with pytest.raises(ValueError, match=r"light\.emitter: plugin type 'spot'"):
        scene_xml({"type": "scene", "light": {"type": "rectangle",
                                              "emitter": {"type": "spot"}}})
    with pytest.raises(ValueError, match=r"light\.to_world: a list"):
        scene_xml({"type": "scene", "light": {"type": "rectangle", "to_world": [1, 2]}})
    with pytest.raises(ValueError, match="'--'"):
        scene_xml({"type": "scene"}, comment="fslab render --export-scene")


def test_export_refuses_two_scenes_of_one_name() -> None:
    written: dict[str, bytes] = {}
    export = SceneExport(written.__setitem__)
    export.add("vertical", "reference", {"type": "scene"})
    with pytest.raises(ValueError, match=r"vertical/reference\.xml written twice"):
        export.add("vertical", "reference", {"type": "scene"})
    assert list(written) == ["vertical/reference.xml"] == export.files


def test_cli_export_scene_reaches_render_run(tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    import fslab.render.run as run_mod
    from fslab.cli import main

    seen: dict[str, Any] = {}

    def fake_render_run(scene: Scene, out: Path, **kwargs: Any) -> Path:
        seen.update(kwargs)
        return Path(out)

    monkeypatch.setattr(run_mod, "render_run", fake_render_run)
    args = ["render", "plexiglas_wave_orx", "-o", str(tmp_path / "run"), "-q"]
    assert main([*args, "--export-scene"]) == 0 and seen["export_scene"] is True
    assert main(args) == 0 and seen["export_scene"] is False


def test_a_distorting_lens_is_not_exported(tmp_path: Path) -> None:
    """A Mitsuba perspective sensor has no distortion: the export refuses, nothing written."""
    data = small_scene_dict(WAVE, resolution=48, spp=2)
    data["imperfections"] = {"lens_distortion": {"right": [0.4, 0.0]}}
    with pytest.raises(ValueError, match="no lens distortion"):
        render_run(scene_from_dict(data), tmp_path / "run", cameras=CAMERAS, progress=False,
                   export_scene=True)
    assert not (tmp_path / "run").exists()
