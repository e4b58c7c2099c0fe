"""composite: the over operator on premultiplied RGBA — GPU against its twin, hand-computed
cases, and the outline over black, grey and white plates (no halo)."""

from __future__ import annotations

import numpy as np
import pytest
from node_harness import assert_twins_agree, random_gbuffer, run_cpu, run_gpu

PARAMS = {"line_color": (0.1, 0.2, 0.3), "background": (0.9, 0.8, 0.7), "background_alpha": 0.0}
INPUTS = {"base": "gbuffer.beauty", "lines": "gbuffer.ndotl"}


def test_gpu_matches_cpu_twin(device):
    g = random_gbuffer(53, 41, seed=7)
    g.ndotl[:] = np.clip(g.ndotl, 0, 1)  # used as the line mask
    for background_alpha in (0.0, 0.6):
        params = {**PARAMS, "background_alpha": background_alpha}
        assert_twins_agree(run_gpu(device, g, "composite", params, INPUTS)["color"],
                           run_cpu(g, "composite", params, INPUTS)["color"], "composite")


def _row(surfaces, lines):
    g = random_gbuffer(len(lines), 1, seed=1, background_share=0.0)
    g.beauty[0] = surfaces
    g.ndotl[0] = lines
    return g


# Worked out on paper: out = L + (1 − l)(S + (1 − S.a) B), L = (line·l, l), B = (bg·b, b).
HAND = [
    # surface S (premultiplied)  line l   b    → out (premultiplied)
    ((0.5, 0.4, 0.3, 1.0), 0.0, 0.0, (0.5, 0.4, 0.3, 1.0)),      # the surface alone
    ((0.0, 0.0, 0.0, 0.0), 0.0, 0.0, (0.0, 0.0, 0.0, 0.0)),      # nothing: transparent
    ((0.5, 0.4, 0.3, 1.0), 1.0, 0.0, (0.1, 0.2, 0.3, 1.0)),      # a full line on the surface
    ((0.0, 0.0, 0.0, 0.0), 0.5, 0.0, (0.05, 0.1, 0.15, 0.5)),    # half a line off it: line colour, alpha 0.5
    ((0.25, 0.2, 0.15, 0.5), 0.5, 1.0, (0.4, 0.4, 0.4, 1.0)),    # half surface, half line, opaque background
    ((0.0, 0.0, 0.0, 0.0), 0.0, 0.5, (0.45, 0.4, 0.35, 0.5)),    # the background at half alpha
    # A foreign beauty's alpha past [0, 1] counts as its end (S.a 1.5 would weigh B by −0.5):
    ((0.5, 0.4, 0.3, 1.5), 0.0, 1.0, (0.5, 0.4, 0.3, 1.0)),
    ((0.5, 0.4, 0.3, -0.5), 0.0, 1.0, (1.4, 1.2, 1.0, 1.0)),
]


@pytest.mark.parametrize("surface,line,background_alpha,expected", HAND)
def test_hand_computed_over(device, surface, line, background_alpha, expected):
    g = _row([surface], [line])
    params = {**PARAMS, "background_alpha": background_alpha}
    for color in (run_gpu(device, g, "composite", params, INPUTS)["color"][0, 0],
                  run_cpu(g, "composite", params, INPUTS)["color"][0, 0]):
        np.testing.assert_allclose(color, expected, atol=1e-6)


def test_unconnected_lines_pass_the_surface_through(device):
    g = random_gbuffer(9, 7, seed=3)
    color = run_gpu(device, g, "composite", PARAMS, {"base": "gbuffer.beauty"})["color"]
    np.testing.assert_allclose(color, g.beauty, atol=1e-6)


def test_nan_and_inf_never_produce_nan(device):
    g = _row([(np.nan, 1, 1, 1), (np.inf, -np.inf, 0, 0.5), (1, 1, 1, np.nan)], [np.nan, np.inf, 0])
    for color in (run_gpu(device, g, "composite", PARAMS, INPUTS)["color"],
                  run_cpu(g, "composite", PARAMS, INPUTS)["color"]):
        assert np.isfinite(color).all()


@pytest.fixture(scope="module")
def comic_on_spot():
    """spot through the bundled comic pipeline (premultiplied colour) and its coverage."""
    from npr_post import Stylizer, load_mesh, load_pipeline, orbit_camera

    stylizer = Stylizer()
    mesh = load_mesh("spot")
    with stylizer.render(mesh, orbit_camera(*mesh.bounding_sphere(), size=(256, 256), azimuth=215),
                         silhouette_width="2") as gpu:
        color = stylizer.run(load_pipeline("comic"), gpu, names={"color"})["color"]
        coverage = stylizer.coverage(gpu)
    return color, coverage


def test_outline_off_the_surface_is_the_line_colour(ctx, comic_on_spot):
    """The halo check: a line pixel off the surface, un-premultiplied, is the line colour
    (black), never a mix with the white background colour."""
    color, coverage = comic_on_spot
    line_only = (coverage == 0) & (color[..., 3] > 0.02)
    assert line_only.sum() > 100  # the outline really reaches past the surface
    straight = color[..., :3][line_only] / color[..., 3:4][line_only]
    assert np.abs(straight).max() <= 2 / 255


@pytest.mark.parametrize("plate", [0.0, 0.5, 1.0])
def test_over_a_plate_nothing_is_lighter_than_what_covers_it(ctx, comic_on_spot, plate):
    """Over black, grey and white plates: a pixel of the outline off the surface is never
    lighter than the plate (black lines can only darken it), and over black it is never
    lighter than the brightest surface colour (0.9) the toon bands use."""
    color, coverage = comic_on_spot
    over = color[..., :3] + (1.0 - color[..., 3:4]) * plate  # premultiplied over the plate
    line_only = (coverage == 0) & (color[..., 3] > 0.02)
    assert over[line_only].max() <= plate + 1e-6
    if plate == 0.0:
        assert over.max() <= 0.9 + 1e-5
