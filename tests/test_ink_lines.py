"""ink_lines: GPU against its CPU twin, the brush's exact profile, pressure along a line, darker
crossings, wobble, and the surface noise carried off the surface."""

from __future__ import annotations

import numpy as np
import pytest
from node_harness import assert_twins_agree, random_gbuffer, run_cpu, run_gpu

from npr_post.nodes.noise import gradient_noise

H = 96  # image height: W = width · 96 / 480 pixels


@pytest.mark.parametrize("seed", [0, 2])
@pytest.mark.parametrize("params", [{}, {"wobble": 3.0, "width": 4.0, "pressure": 0.3, "seed": 5, "fill_reach": 2.0}])
def test_gpu_matches_cpu_twin(device, seed, params):
    g = random_gbuffer(67, 43, seed=seed)
    assert_twins_agree(run_gpu(device, g, "ink_lines", params)["lines"], run_cpu(g, "ink_lines", params)["lines"],
                       "ink_lines")


def _canvas(width=160, along=None):
    """A fully covered H × width G-buffer with no lines (beauty carries edge_type in these tests)
    and a rest position that runs along x."""
    g = random_gbuffer(width, H, seed=1, background_share=0.0)
    g.beauty[:] = 0
    cols = np.arange(width, dtype=np.float32)
    g.pref[:] = 0
    g.pref[..., 0] = (cols * np.float32(0.05) if along is None else along)[None, :]
    return g


def _ink(device, g, **params):
    return run_gpu(device, g, "ink_lines", params)["lines"]


def test_a_thin_line_grows_by_the_round_brush_exactly(device):
    g = _canvas()
    g.beauty[H // 2, :, 0] = 1  # a one-pixel silhouette line along x
    width = 10.0  # W = 2 px: ρ = 1 with no pressure
    lines = _ink(device, g, width=width, pressure=0.0, opacity=1.0)
    # Beside the line, pixel distance |i|: clamp(ρ + 1 − |i|, 0, 1) with ρ = ½ · 10 · 96 / 480 = 1.
    column = lines[:, 80]
    expected = np.clip(1 + 1 - np.abs(np.arange(H) - H // 2), 0, 1)
    np.testing.assert_allclose(column, expected, atol=1e-6)


def test_a_wide_line_grows_by_the_round_brush_up_to_sixteen_pixels_a_side(device):
    """width 30 at H = 400 with no pressure: ρ = ½ · 30 · 400 / 480 = 12.5 px, under the 16-px cap,
    so a one-pixel line's profile is clamp(ρ + 1 − |i|, 0, 1): full to 12 px, 0.5 at 13, none at 14."""
    height = 400
    g = random_gbuffer(24, height, seed=1, background_share=0.0)
    g.beauty[:] = 0
    g.beauty[height // 2, :, 0] = 1
    lines = _ink(device, g, width=30.0, pressure=0.0, opacity=1.0)
    distance = np.abs(np.arange(height) - height // 2)
    np.testing.assert_allclose(lines[:, 12], np.clip(12.5 + 1 - distance, 0, 1), atol=1e-6)


def _width_along(lines, opacity):
    return lines.sum(axis=0) / opacity


def test_pressure_swells_and_thins_the_line_with_the_surface_noise(device):
    g = _canvas()
    g.beauty[H // 2, :, 0] = 1
    even = _width_along(_ink(device, g, width=15.0, pressure=0.0, opacity=1.0), 1.0)[10:-10]
    pressed = _width_along(_ink(device, g, width=15.0, pressure=1.0, opacity=1.0, noise_scale=1.0), 1.0)[10:-10]
    assert even.std() < 1e-5
    assert pressed.std() > 0.5, pressed.std()
    # Wider where the noise of the rest position is higher (computed here on its own).
    cols = np.arange(160, dtype=np.float32)[10:-10]
    nu = gradient_noise(np.stack([cols * np.float32(0.05), np.zeros_like(cols), np.zeros_like(cols)], -1), 3)
    assert np.corrcoef(nu, pressed)[0, 1] > 0.9


def test_crossing_lines_of_two_families_are_darker_and_contours_do_not_double(device):
    g = _canvas(96)
    g.beauty[48, :, 0] = 1  # a silhouette along x
    g.beauty[:, 48, 2] = 1  # a crease along y
    g.beauty[48, 10:30, 1] = 1  # a depth line lying on the silhouette
    lines = _ink(device, g, width=0.0, opacity=0.8)
    assert lines[48, 70] == pytest.approx(0.8, abs=1e-6)  # the silhouette alone
    assert lines[20, 48] == pytest.approx(0.8, abs=1e-6)  # the crease alone
    assert lines[48, 48] == pytest.approx(1 - 0.2 * 0.2, abs=1e-6)  # where they cross
    assert lines[48, 20] == pytest.approx(0.8, abs=1e-6)  # a contour drawn twice is one contour


def test_wobble_moves_the_line_off_its_place_and_none_keeps_it(device):
    g = _canvas()
    g.beauty[H // 2, :, 0] = 1
    rows = np.arange(H, dtype=np.float32)[:, None]

    def centre(lines):
        return (lines * rows).sum(axis=0) / lines.sum(axis=0)

    still = centre(_ink(device, g, width=5.0, pressure=0.0))
    moved = centre(_ink(device, g, width=5.0, pressure=0.0, wobble=12.0, wobble_scale=1.0))
    np.testing.assert_allclose(still, H // 2, atol=1e-4)
    assert np.abs(moved - H // 2).max() > 0.5


def test_off_the_surface_a_line_takes_the_noise_of_the_nearest_surface(device):
    """A line just outside the surface swells as the surface beside it does: the same widths as
    when the whole canvas is surface."""
    g = _canvas()
    g.beauty[H // 2, :, 0] = 1
    params = dict(width=15.0, pressure=1.0, noise_scale=1.0, opacity=1.0, fill_reach=100.0)  # 20 px
    covered = _width_along(_ink(device, g, **params), 1.0)
    g.coverage[H // 2 - 8:, :] = 0  # the line now runs 8 px outside the surface edge
    outside = _width_along(_ink(device, g, **params), 1.0)
    np.testing.assert_allclose(outside, covered, atol=1e-4)
    g.coverage[:] = 0  # and with no surface in reach: the mean width
    far = _width_along(_ink(device, g, **params), 1.0)
    assert far.std() < 1e-5


def test_nan_and_inf_never_produce_nan(device):
    g = random_gbuffer(6, 3, seed=4, background_share=0.0)
    g.beauty[0] = [[np.nan, 0, 0, 1], [np.inf, 0, 0, 1], [0, -np.inf, 0, 1], [0, 0, 0, np.nan],
                   [0, 0, 0, np.inf], [1e30, 1e30, 1e30, 1]]
    g.pref[1, 2] = [np.nan, np.inf, -np.inf]
    for lines in (run_gpu(device, g, "ink_lines", {"wobble": 2.0})["lines"],
                  run_cpu(g, "ink_lines", {"wobble": 2.0})["lines"]):
        assert np.isfinite(lines).all()
