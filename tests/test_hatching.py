"""hatching: GPU against its CPU twin, tone response, anti-aliasing, strokes that stick."""

from __future__ import annotations

import numpy as np
import pytest
from node_harness import assert_twins_agree, random_gbuffer, run_cpu, run_gpu

from npr_post.nodes.hatching import stroke_coverage
from npr_post.nodes.noise import gradient_noise


@pytest.mark.parametrize("seed,size", [(0, (67, 43)), (1, (45, 81))])
@pytest.mark.parametrize("params", [{}, {"frequency": 20.0, "noise_amount": 1.5, "seed": 9, "angle": -30.0}])
def test_gpu_matches_cpu_twin(device, seed, size, params):
    g = random_gbuffer(*size, seed=seed)
    assert_twins_agree(run_gpu(device, g, "hatching", params)["color"], run_cpu(g, "hatching", params)["color"],
                       "hatching")


def _flat(ndotl, size=64):
    """A flat, fully covered patch with UVs across it and one tone."""
    g = random_gbuffer(size, size, seed=2, background_share=0.0)
    g.ndotl[:] = ndotl
    rows, cols = np.mgrid[0:size, 0:size].astype(np.float32)
    g.uv[:] = np.stack([cols / size, rows / size], axis=-1)  # planar: the same stroke pitch everywhere
    return g


def _ink(device, g, **params):
    params = {"noise_amount": 0.0, "frequency": 12.0, "ink_color": (0.0, 0.0, 0.0), **params}
    return 1.0 - run_gpu(device, g, "hatching", params)["color"][..., 0]  # white paper, black ink


def test_ink_falls_as_the_surface_brightens(device):
    inks = [_ink(device, _flat(x)).mean() for x in (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)]
    assert all(a > b for a, b in zip(inks, inks[1:])), inks
    assert inks[-1] < 1e-6  # fully lit: no strokes


def test_crossing_strokes_only_in_the_darkest_tones(device):
    dark = _ink(device, _flat(0.1), cross_tone=0.35).mean()
    no_cross = _ink(device, _flat(0.1), cross_tone=0.0).mean()
    assert dark > no_cross + 0.1
    mid = _ink(device, _flat(0.5), cross_tone=0.35).mean()
    assert mid == pytest.approx(_ink(device, _flat(0.5), cross_tone=0.0).mean(), abs=1e-6)


def test_strokes_below_a_pixel_fade_to_their_mean_instead_of_aliasing(device):
    # 900 strokes across 64 pixels: far above Nyquist. Box-filtered, every pixel shows the
    # mean ink (the stroke width); point-sampled, pixels would flicker between 0 and 1.
    ink = _ink(device, _flat(0.0), frequency=900.0, cross_tone=0.0, stroke_width=0.5)
    assert np.abs(ink[2:-2, 2:-2] - 0.5).max() < 0.05


def test_filtered_pulse_train_is_exact_for_hand_made_cases():
    s = np.array([0.0, 0.5, 0.25], dtype=np.float32)
    width = np.array([0.5, 0.5, 0.5], dtype=np.float32)
    # A filter much narrower than the stroke: inside (centre) 1, in the gap 0, on the edge ½.
    tiny = np.full(3, 1e-3, dtype=np.float32)
    np.testing.assert_allclose(stroke_coverage(s, width, tiny), [1.0, 0.0, 0.5], atol=1e-3)
    # A filter one period wide sees exactly the stroke's share of the period.
    np.testing.assert_allclose(stroke_coverage(s, width, np.ones(3, np.float32)), [0.5, 0.5, 0.5], atol=1e-5)


def test_noise_is_seeded_and_smooth():
    points = np.random.default_rng(0).uniform(-5, 5, (1000, 3)).astype(np.float32)
    a, b = gradient_noise(points, 1), gradient_noise(points, 2)
    assert np.abs(a).max() <= 1.5 and a.std() > 0.1
    assert not np.allclose(a, b)
    np.testing.assert_array_equal(a, gradient_noise(points, 1))
    step = gradient_noise(points + np.float32(1e-3), 1) - a
    assert np.abs(step).max() < 0.01  # continuous


def test_strokes_stay_on_the_surface_when_the_camera_moves(device):
    """Two views of spot with the same world-space light: surface points seen in both
    (matched by Pref) carry the same strokes; a screen-space pattern would not."""
    from npr_post import load_mesh, orbit_camera, render_gbuffer

    mesh = load_mesh("spot")
    centre, radius = mesh.bounding_sphere()
    world_light = np.array([0.2, 1.0, 0.3]) / np.linalg.norm([0.2, 1.0, 0.3])
    views = []
    for azimuth in (200.0, 215.0):
        camera = orbit_camera(centre, radius, size=(256, 256), azimuth=azimuth)
        light = camera.world_to_camera[:3, :3] @ world_light
        g = render_gbuffer(mesh, camera, light)
        color = run_gpu(device, g, "hatching", {"frequency": 40.0})["color"]
        views.append((g, 1.0 - color[..., 0]))
    (ga, ink_a), (gb, ink_b) = views
    def interior(g):
        covered = g.coverage == 1
        return covered & np.roll(covered, 2, 0) & np.roll(covered, -2, 1)

    pa, pb = ga.pref[interior(ga)], gb.pref[interior(gb)]
    ia, ib = ink_a[interior(ga)], ink_b[interior(gb)]
    # Nearest surface point of view B for a sample of view A's pixels.
    sample = np.random.default_rng(0).choice(len(pa), 400, replace=False)
    distance = np.linalg.norm(pa[sample, None, :] - pb[None, :, :], axis=-1)
    nearest = distance.argmin(axis=1)
    close = distance[np.arange(len(sample)), nearest] < 0.003 * radius
    assert close.sum() > 100
    agree = np.mean((ia[sample][close] > 0.5) == (ib[nearest][close] > 0.5))
    assert agree > 0.85, agree


def test_nan_and_inf_never_produce_nan(device):
    g = random_gbuffer(6, 2, seed=4, background_share=0.0)
    g.ndotl[0] = [np.nan, np.inf, -np.inf, 0.3, 0.3, 0.3]
    g.uv[0, 3] = [np.nan, np.inf]
    g.pref[0, 4] = [np.inf, np.nan, -np.inf]
    g.uv[0, 5] = [1e30, -1e30]
    for color in (run_gpu(device, g, "hatching")["color"], run_cpu(g, "hatching")["color"]):
        assert np.isfinite(color).all()
