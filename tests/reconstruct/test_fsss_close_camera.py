"""FS-SS of a close camera over a deep stack, end to end (256 px, rendered).

A tank filmed from 0.8 m: air 57 mm, acrylic 12 mm (n = 1.49), water 43 mm, a 2.2 mm
checkerboard at 7 px, a circular ripple of 9.4 mm and 0.02 mm; 0.314 mm/px over 80 mm.
The camera sees the interface 14 % smaller than the pattern plane (1 - 112/800), and the
rays cross the stack at up to 0.07 rad.
"""

from __future__ import annotations

import pytest

from fslab.reconstruct.fcd import FCDSettings
from fslab.reconstruct.fsss_run import FSSSRunSettings, reconstruct_fsss
from fslab.render.run import render_run
from fslab.render.scene import scene_from_dict

pytestmark = pytest.mark.slow  # a 256 px render shared by the module: about 20 s

FILM = {
    "name": "close_film",
    "interface": {"kind": "circular_ripple", "mean_height_mm": 112.0, "amplitude_mm": 0.02,
                  "wavelength_mm": 9.4},
    "stack": {"kind": "tank", "index": 1.33, "air_gap_mm": 57.0, "glass_thickness_mm": 12.0,
              "glass_index": 1.49, "footprint_mm": [400.0, 400.0]},
    "pattern": {"kind": "checkerboard", "period_mm": 2.2, "size_mm": [400.0, 400.0]},
    "cameras": {"distance_mm": 800.0, "focal_length_mm": 36.8, "resolution_px": 256},
    "render": {"spp": 4},
}


@pytest.fixture(scope="module")
def film(tmp_path_factory):
    out = tmp_path_factory.mktemp("close") / "film"
    render_run(scene_from_dict(FILM), out, cameras=["vertical"],
               images=["flat_reference", "measurement"], progress=False, check_mesh=False)
    return out


def test_close_camera_from_the_exact_displacement(film) -> None:
    """FS-SS's own error: the exact displacement at FCD's vectors.

    With the corrected nodes at the sample nodes' numbers (taken as interface positions)
    this read +1.92 % in amplitude and +1.35 % in wavelength: the outer nodes' rays land
    off the field. On the interface: -0.14 %, +0.05 % (the same at 4 and 16 spp). What is
    left is the integration rule's fourth-order error at FCD's 3 px spacing (kappa step =
    0.54 on the interface, about -0.1 %).
    """
    res = reconstruct_fsss(film, FSSSRunSettings(engine="fcd", fcd=FCDSettings(),
                                                 displacement="truth"),
                           progress=False, figures=False)
    m = res.estimators["fsss"].metrics
    assert res.diagnostics.grid_plane == "interface"
    assert m.correlation_sign == 1
    assert abs(m.amplitude_error_rel_pct) < 0.5
    assert abs(m.wavelength_error_rel_pct) < 0.2


def test_close_camera_with_fcd(film) -> None:
    """The whole chain with every default but the engine: FCD's displacement gain (0.99,
    docs/engines.md) on top of FS-SS's. Measured -0.41 % in amplitude, +0.24 % in
    wavelength (4 spp; -0.56 %, +0.11 % at 16 spp); the nodes at the sample positions read
    +1.71 %, +1.53 % (+1.50 %, +1.42 %)."""
    res = reconstruct_fsss(film, FSSSRunSettings(engine="fcd"), progress=False,
                           figures=False)
    m = res.estimators["fsss"].metrics
    assert abs(m.amplitude_error_rel_pct) < 1.2
    assert abs(m.wavelength_error_rel_pct) < 0.5


@pytest.fixture(scope="module")
def dim_film(tmp_path_factory):
    """The same film as its 8-bit camera took it: the measurement half as bright."""
    out = tmp_path_factory.mktemp("close") / "dim"
    scene = {**FILM, "imperfections": {"measurement_gain_pct": -50.0, "sensor_bits": 8}}
    render_run(scene_from_dict(scene), out, cameras=["vertical"],
               images=["flat_reference", "measurement"], progress=False, check_mesh=False)
    return out


def test_a_dim_8_bit_film_with_every_default(film, dim_film) -> None:
    """Half as bright and 8-bit, FCD with every default keeps what the clean film keeps:
    its checks see each image's own local contrast, and the 8-bit levels add noise, not a
    bias. Measured at 256 px: 74.2 % valid either way (a band-pass kernel of 7 px at each
    edge is 22 % of so small an image; 93.5 % at 512 px, benchmarks/scripts/real_film.py),
    amplitude -0.408 % clean, -0.411 % dim; before the flat-field normalisation the dim
    film had no valid pixel. The bars: the same valid share to a point, the amplitude to
    0.1 % (FCD's noise here is a few thousandths of a percent)."""
    clean = reconstruct_fsss(film, FSSSRunSettings(engine="fcd"), progress=False,
                             figures=False)
    dim = reconstruct_fsss(dim_film, FSSSRunSettings(engine="fcd"), progress=False,
                           figures=False)
    v_clean = clean.diagnostics.engine["valid_pct"]
    v_dim = dim.diagnostics.engine["valid_pct"]
    assert v_dim > 70.0 and abs(v_dim - v_clean) < 1.0, (v_clean, v_dim)
    assert dim.diagnostics.engine["filter_radius_auto"]
    a_clean = clean.estimators["fsss"].metrics.amplitude_error_rel_pct
    a_dim = dim.estimators["fsss"].metrics.amplitude_error_rel_pct
    assert abs(a_dim) < 1.2 and abs(a_dim - a_clean) < 0.1, (a_clean, a_dim)
