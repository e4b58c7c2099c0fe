"""highlights: GPU against its CPU twin, and the rim and the band against a sphere's geometry."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import sphere_mesh, write_obj
from node_harness import assert_twins_agree, random_gbuffer, run_cpu, run_gpu

from npr_post.nodes import parse_pipeline


@pytest.mark.parametrize("seed,size", [(0, (67, 43)), (1, (31, 90))])
@pytest.mark.parametrize("params", [{}, {"antialias": False}, {"rim_width": 0.6, "rim_softness": 0.0},
                                    {"spec_size": 0.4, "spec_softness": 0.2, "rim_width": 0.0},
                                    {"rim_color": (0.2, 0.4, 1.0), "rim_strength": 2.0, "spec_color": (1, 0.9, 0.5)}])
def test_gpu_matches_cpu_twin(device, seed, size, params):
    g = random_gbuffer(*size, seed=seed)
    assert_twins_agree(run_gpu(device, g, "highlights", params)["color"], run_cpu(g, "highlights", params)["color"],
                       "highlights")


def test_off_leaves_the_base_as_it_was(device):
    g = random_gbuffer(40, 30, seed=2)
    color = run_gpu(device, g, "highlights", {"rim_width": 0.0, "spec_size": 0.0})["color"]
    np.testing.assert_array_equal(color, g.beauty)


def test_nan_and_inf_stay_finite(device):
    g = random_gbuffer(24, 16, seed=4)
    g.normal[2, :5] = [np.nan, np.inf, 0.0]  # NaN and Inf normals
    g.normal[3, :5] = 0.0  # all-zero normals
    g.beauty[4, :3] = np.nan
    for color in (run_gpu(device, g, "highlights")["color"], run_cpu(g, "highlights")["color"]):
        assert np.isfinite(color).all()


PIPELINE = """
[pipeline]
name = "rim and band"
outputs = { color = "hl.color" }

[nodes.dark]
type = "toon"
inputs = { ndotl = "gbuffer.ndotl" }
params = { base_color = [0.0, 0.0, 0.0], ambient = 0.0 }

[nodes.hl]
type = "highlights"
inputs = { base = "dark.color", normal = "gbuffer.normal", view = "gbuffer.view" }

[nodes.hl.params]
rim_width = %(rim)s
rim_softness = 0.0
rim_strength = 1.0
rim_color = [1.0, 0.0, 0.0]
spec_size = %(spec)s
spec_softness = 0.0
spec_color = [0.0, 1.0, 0.0]
antialias = false
"""


@pytest.mark.parametrize("rim,spec", [(0.3, 0.05), (0.5, 0.2)])
def test_rim_and_band_areas_on_a_sphere(device, tmp_path, rim, spec):
    """Orthographic sphere lit from the camera (L = V = +Z, so H = V): the rim is where
    N·V ≤ rim, a ring of area share rim² of the disc; the band is where N·H ≥ 1 − spec, a disc
    of share 1 − (1 − spec)² (N·V = √(1 − ρ²/R²) at distance ρ from the centre)."""
    import npr_post
    from npr_post.gpu.stylizer import Stylizer

    vertices, faces = sphere_mesh((0.0, 0.0, 0.0), 1.0, subdivisions=6)
    write_obj(tmp_path / "sphere.obj", vertices, faces, normals=vertices)  # a unit sphere's normals: exact
    mesh = npr_post.load_mesh(tmp_path / "sphere.obj")
    camera = npr_post.orbit_camera((0.0, 0.0, 0.0), 1.0, size=(400, 400), azimuth=0, elevation=0,
                                   projection="orthographic", ortho_height=2.2)
    stylizer = Stylizer(device)
    with stylizer.render(mesh, camera, light=(0.0, 0.0, 1.0)) as gpu:
        color = stylizer.run(parse_pipeline(PIPELINE % {"rim": rim, "spec": spec}), gpu)["color"]
    covered = color[..., 3] > 0.99
    red = covered & (color[..., 0] > 0.5)
    green = covered & (color[..., 1] > 0.5)
    disc = covered.sum()
    assert red.sum() / disc == pytest.approx(rim ** 2, rel=0.05, abs=0.005)
    assert green.sum() / disc == pytest.approx(1 - (1 - spec) ** 2, rel=0.05, abs=0.003)
    rows, cols = np.nonzero(green)
    centre = (np.array(color.shape[:2]) - 1) / 2
    assert np.abs([rows.mean() - centre[0], cols.mean() - centre[1]]).max() < 1.5  # the band faces the light


def test_the_antialiased_band_is_as_soft_at_every_sample_count(device, tmp_path):
    """antialias softens the band's edge by its derivative, over an output pixel whatever
    --samples is: a supersample's derivative is scaled by N (NPR_DERIVATIVE_SCALE) before the
    N × N supersamples are averaged. The band's partly green ring on the sphere above (spec_size
    0.2, softness 0) then holds as many pixels at N = 2 and 3 as at 1 (584 and 580 against 588
    here; unscaled, 876 and 924)."""
    import npr_post
    from npr_post.gpu.stylizer import Stylizer

    vertices, faces = sphere_mesh((0.0, 0.0, 0.0), 1.0, subdivisions=6)
    write_obj(tmp_path / "sphere.obj", vertices, faces, normals=vertices)
    mesh = npr_post.load_mesh(tmp_path / "sphere.obj")
    camera = npr_post.orbit_camera((0.0, 0.0, 0.0), 1.0, size=(400, 400), azimuth=0, elevation=0,
                                   projection="orthographic", ortho_height=2.2)
    pipeline = parse_pipeline((PIPELINE % {"rim": 0.3, "spec": 0.2}).replace("antialias = false", "antialias = true"))
    stylizer = Stylizer(device)
    ring = {}
    for samples in (1, 2, 3):
        with stylizer.render(mesh, camera, light=(0.0, 0.0, 1.0), samples=samples) as gpu:
            color = stylizer.run(pipeline, gpu)["color"]
        green, covered = color[..., 1], color[..., 3] > 0.999
        ring[samples] = int(((green > 0.05) & (green < 0.95) & covered).sum())
    assert ring[1] > 400  # (a ring of about 2π · 0.6 · 182 px)
    for samples in (2, 3):
        assert ring[samples] == pytest.approx(ring[1], rel=0.1), ring
