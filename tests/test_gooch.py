"""gooch: GPU against its CPU twin, warm lit side, NaN and Inf."""

from __future__ import annotations

import numpy as np
import pytest
from node_harness import assert_twins_agree, random_gbuffer, run_cpu, run_gpu


@pytest.mark.parametrize("seed,size", [(0, (67, 43)), (2, (51, 77))])
@pytest.mark.parametrize("params", [{}, {"specular": 0.0}, {"shininess": 5.0, "diffuse_color": (0.8, 0.2, 0.1)}])
def test_gpu_matches_cpu_twin(device, seed, size, params):
    g = random_gbuffer(*size, seed=seed)
    assert_twins_agree(run_gpu(device, g, "gooch", params)["color"], run_cpu(g, "gooch", params)["color"], "gooch")


def test_lit_side_is_warm_and_dark_side_cool(device):
    g = random_gbuffer(2, 1, seed=1, background_share=0.0)
    g.ndotl[0] = [1.0, -1.0]
    color = run_gpu(device, g, "gooch", {"specular": 0.0})["color"][0]
    np.testing.assert_array_equal(color[:, 3], 1.0)  # fully covered: premultiplied = straight
    lit, dark = color[:, :3]
    assert lit[0] > lit[2] and lit[1] > lit[2]  # yellow: red and green over blue
    assert dark[2] > dark[0] and dark[2] > dark[1]  # blue
    # Exactly k_warm and k_cool at N·L = ±1 with the RenderMan defaults.
    np.testing.assert_allclose(lit, [0.3 + 0.5 * 0.55, 0.3 + 0.5 * 0.55, 0.5 * 0.55], atol=1e-6)
    np.testing.assert_allclose(dark, [0.25 * 0.55, 0.25 * 0.55, 0.55 + 0.25 * 0.55], atol=1e-6)


def test_highlight_peaks_at_the_mirror_direction(device):
    g = random_gbuffer(64, 64, seed=4, background_share=0.0)
    with_spec = run_gpu(device, g, "gooch")["color"]
    without = run_gpu(device, g, "gooch", {"specular": 0.0})["color"]
    highlight = (with_spec - without)[..., :3].sum(axis=-1)
    assert (highlight >= 0).all() and highlight.max() > 0.1
    assert np.all(highlight[g.ndotl <= 0] == 0)  # no highlight on the unlit side
    # Phong peaks where R = V, i.e. where N is the half-vector of L and V.
    from npr_post.core.gbuffer import Frame, view_vectors

    view = view_vectors(Frame.of(g))
    row, col = np.unravel_index(np.argmax(highlight), highlight.shape)
    half = g.light / np.linalg.norm(g.light) + view[row, col]
    half /= np.linalg.norm(half)
    assert np.degrees(np.arccos(np.clip(g.normal[row, col] @ half, -1, 1))) < 8


def test_no_highlight_where_n_dot_l_is_exactly_0_even_backlit(device):
    """R = 2(N·L)N − L is −L at N·L = 0: with the light straight behind the subject, R = V there,
    so only the "where N·L > 0" rule keeps the terminator dark. Just past it, the highlight is full."""
    from npr_post.core.gbuffer import Frame, view_vectors

    for x in (0.0, 1e-3):
        g = random_gbuffer(1, 1, seed=3, background_share=0.0)
        view = view_vectors(Frame.of(g))[0, 0].astype(np.float64)
        g.light = -view.astype(np.float32)  # away from the camera
        g.ndotl[0, 0] = x
        t = (1 + x) / 2  # the RenderMan defaults: k_warm = (0.3, 0.3, 0) + 0.5 kd, k_cool = (0, 0, 0.55) + 0.25 kd
        shade = t * (np.array([0.3, 0.3, 0.0]) + 0.5 * 0.55) + (1 - t) * (np.array([0.0, 0.0, 0.55]) + 0.25 * 0.55)
        n = g.normal[0, 0] / np.linalg.norm(g.normal[0, 0])
        highlight = 0.5 * (1 + 2 * x * (n @ view)) ** 32 if x > 0 else 0.0  # R·V = V·V + 2x N·V
        for color in (run_gpu(device, g, "gooch")["color"][0, 0], run_cpu(g, "gooch")["color"][0, 0]):
            np.testing.assert_allclose(color[:3], shade + highlight, atol=1e-4)
    assert highlight > 0.45


def test_nan_and_inf_never_produce_nan(device):
    g = random_gbuffer(4, 1, seed=2, background_share=0.0)
    g.ndotl[0] = [np.nan, np.inf, 0.5, 0.5]
    g.normal[0, 2] = [np.nan, 0, np.inf]
    g.normal[0, 3] = [np.inf, -np.inf, np.inf]
    for color in (run_gpu(device, g, "gooch")["color"], run_cpu(g, "gooch")["color"]):
        assert np.isfinite(color).all()


def test_the_albedo_input_replaces_diffuse_color_per_pixel(device):
    g = random_gbuffer(37, 23, seed=9)
    inputs = {"normal": "gbuffer.normal", "ndotl": "gbuffer.ndotl", "view": "gbuffer.view",
              "coverage": "gbuffer.coverage", "albedo": "gbuffer.albedo"}
    params = {"specular": 0.0}
    assert_twins_agree(run_gpu(device, g, "gooch", params, inputs)["color"],
                       run_cpu(g, "gooch", params, inputs)["color"], "gooch")
    # A foreign albedo below 0, infinite or NaN: clamped to [0, 1e30] on both sides, finite.
    g.coverage[0, :3] = 1.0
    g.albedo[0, :3] = [[-0.5, -0.5, -0.5], [np.inf, 0.5, 0.5], [np.nan, -np.inf, 0.5]]
    colors = [run_gpu(device, g, "gooch", params, inputs)["color"], run_cpu(g, "gooch", params, inputs)["color"]]
    assert_twins_agree(*colors, "gooch")
    assert all(np.isfinite(color).all() for color in colors)
