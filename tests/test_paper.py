"""paper: GPU against its CPU twin, a sheet that does not depend on the resolution, neutral by
default, and pencil that catches on the grain."""

from __future__ import annotations

import numpy as np
import pytest
from node_harness import assert_twins_agree, random_gbuffer, run_cpu, run_gpu

from npr_post.nodes.paper import paper_layers, sheet_position


@pytest.mark.parametrize("seed", [0, 3])
@pytest.mark.parametrize("params", [{}, {"grain_size": 1.0, "fibre_size": 3.0, "tooth": 1.0, "seed": 11},
                                    {"sheet": False}])
def test_gpu_matches_cpu_twin(device, seed, params):
    g = random_gbuffer(67, 43, seed=seed)
    assert_twins_agree(run_gpu(device, g, "paper", params)["color"], run_cpu(g, "paper", params)["color"], "paper")


def _blank_sheet(device, size, **params):
    g = random_gbuffer(size, size, seed=0, background_share=0.0)
    g.beauty[:] = 0  # nothing drawn
    return run_gpu(device, g, "paper", params)["color"]


def _centroid_cycles_per_height(luminance):
    """Spectral centroid of the sheet's power spectrum, in cycles per image height."""
    h = luminance.shape[0]
    power = np.abs(np.fft.fft2(luminance - luminance.mean())) ** 2
    fy, fx = np.meshgrid(np.fft.fftfreq(h), np.fft.fftfreq(luminance.shape[1]), indexing="ij")
    radius = np.hypot(fx, fy) * h
    return float((power * radius).sum() / power.sum())


def test_the_sheet_is_the_same_at_any_resolution(device):
    """Mean and standard deviation at 512² and 2048² agree within 5 %, and the dominant spatial
    frequency is the same number of cycles per image height (measured: mean and deviation within
    0.1 %, spectral centroid 50.0 and 51.2 cycles per height)."""
    small, large = (_blank_sheet(device, n)[..., 0] for n in (512, 2048))
    assert large.mean() == pytest.approx(small.mean(), rel=0.05)
    assert large.std() == pytest.approx(small.std(), rel=0.05)
    assert _centroid_cycles_per_height(large) == pytest.approx(_centroid_cycles_per_height(small), rel=0.1)
    # …and the grain's scale follows grain_size: half the size, twice the frequency.
    fine = _blank_sheet(device, 512, grain_size=2.0, fibres=0.0)[..., 0]
    coarse = _blank_sheet(device, 512, grain_size=4.0, fibres=0.0)[..., 0]
    ratio = _centroid_cycles_per_height(fine) / _centroid_cycles_per_height(coarse)
    assert 1.6 < ratio < 2.4, ratio


def test_the_default_sheet_is_neutral_and_opaque(device):
    sheet = _blank_sheet(device, 128)
    mean = sheet[..., :3].reshape(-1, 3).mean(axis=0)
    assert abs(mean[0] - mean[1]) <= 0.01 and abs(mean[1] - mean[2]) <= 0.01
    assert (sheet[..., 3] == 1).all()
    assert 0.8 < mean[0] < 1.0 and sheet[..., 0].std() > 0.01  # a grained sheet, not flat grey


def test_pencil_catches_on_the_ridges_and_skips_the_valleys(device):
    size = 256
    g = random_gbuffer(size, size, seed=0, background_share=0.0)
    g.beauty[:] = (0.5, 0.5, 0.5, 1.0)  # an even mid-grey wash
    params = {"tooth": 1.0, "grain_amount": 0.0, "fibres": 0.0, "paper_color": (1.0, 1.0, 1.0)}
    out = run_gpu(device, g, "paper", params)["color"][..., 0]
    grain, _ = paper_layers(sheet_position(size, size), {"seed": 7, "grain_size": 4.0, "fibre_size": 16.0})
    ridges, valleys = grain > np.quantile(grain, 0.8), grain < np.quantile(grain, 0.2)
    # k = 0.5 taken away, times catch = grain: 1 − 0.5·grain, by hand.
    np.testing.assert_allclose(out, 1 - 0.5 * grain, atol=1e-4)
    assert out[ridges].mean() < out[valleys].mean() - 0.15
    # No tooth: the wash is even.
    even = run_gpu(device, g, "paper", {**params, "tooth": 0.0})["color"][..., 0]
    np.testing.assert_allclose(even, 0.5, atol=1e-6)


def test_without_the_sheet_ink_skips_to_white_on_the_surface_and_to_the_plate_beside_it(device):
    size = 128
    g = random_gbuffer(size, size, seed=2, background_share=0.3)
    straight = np.array([0.2, 0.5, 0.1], np.float32)
    s = g.coverage[..., None]
    line = 0.6 * (s == 0)  # a black line at 0.6 beside the surface (the outline's outer half)
    g.beauty = np.concatenate([straight * s, s + line], axis=-1).astype(np.float32)
    flat_white = {"paper_color": (1.0, 1.0, 1.0), "grain_amount": 0.0, "fibres": 0.0, "tooth": 0.8}
    alone = run_gpu(device, g, "paper", {**flat_white, "sheet": False})["color"]
    on_sheet = run_gpu(device, g, "paper", flat_white)["color"]
    grain, _ = paper_layers(sheet_position(size, size), {"seed": 7, "grain_size": 4.0, "fibre_size": 16.0})
    c = (1 - 0.8 * (1 - grain))[..., None]
    # By hand: on the surface the alpha stays and the colour moves toward white, 1 − c·(1 − colour)
    # of it; beside it the line keeps its black and loses alpha, 0.6·c.
    expected = np.where(s > 0, np.concatenate([s - c * (s - straight * s), s], axis=-1),
                        np.concatenate([np.zeros_like(straight * s), line * c], axis=-1))
    np.testing.assert_allclose(alone, expected, atol=1e-5)
    # Over a white plate it is the drawing on a white, flat sheet.
    np.testing.assert_allclose(alone[..., :3] + 1 - alone[..., 3:], on_sheet[..., :3], atol=1e-5)


def test_nan_and_inf_never_produce_nan(device):
    g = random_gbuffer(6, 2, seed=4, background_share=0.0)
    g.beauty[0] = [[np.nan, 0, 0, 1], [np.inf, 0, 0, 1], [0, -np.inf, 0, 1], [0, 0, 0, np.nan],
                   [0, 0, 0, np.inf], [1e30, 1e30, 1e30, 1]]
    for sheet in (True, False):
        for color in (run_gpu(device, g, "paper", {"sheet": sheet})["color"],
                      run_cpu(g, "paper", {"sheet": sheet})["color"]):
            assert np.isfinite(color).all()
