"""The bundled drawing pipelines (hatching, pencil, ink, watercolor) as a whole: a shifted
G-buffer gives the shifted picture, and the default ink and paper are neutral."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest
from helpers import gbuffer_window, interior

from npr_post.gpu.stylizer import Stylizer
from npr_post.nodes import load_pipeline

SIZE, MARGIN = 192, 8
# The sheet stays put while the drawing moves, as a real sheet does (paper.py): for the shift
# test its grain is turned off, so only what is drawn on it can move.
FLAT_PAPER = ["paper.grain_amount=0", "paper.fibres=0", "paper.tooth=0"]
SHIFTED = {"hatching": [], "pencil": FLAT_PAPER, "ink": FLAT_PAPER, "watercolor": FLAT_PAPER}


@lru_cache(maxsize=None)
def _spot(size):
    from npr_post import load_mesh, orbit_camera, render_gbuffer

    mesh = load_mesh("spot")
    return render_gbuffer(mesh, orbit_camera(*mesh.bounding_sphere(), size=(size, size), azimuth=215.0))


def _window(g, dy, dx):
    """The SIZE × SIZE window of g starting at (MARGIN + dy, MARGIN + dx)."""
    return gbuffer_window(g, MARGIN + dy, MARGIN + dx, SIZE)


def _colour(device, pipeline, g):
    stylizer = Stylizer(device)
    with stylizer.upload(g) as gpu:
        return stylizer.run(pipeline, gpu, names={"color"})["color"]


@pytest.mark.parametrize("name", sorted(SHIFTED))
@pytest.mark.parametrize("dy,dx", [(0, 1), (3, 2)])
def test_a_shifted_gbuffer_gives_the_shifted_picture(device, name, dy, dx):
    """≥ 99.5 % of pixels within 0.02, 3 px away from the border and the coverage edge."""
    pipeline = load_pipeline(name, SHIFTED[name])
    g = _spot(SIZE + 2 * MARGIN)
    base = _colour(device, pipeline, _window(g, 0, 0))
    moved = _colour(device, pipeline, _window(g, dy, dx))
    a, b = base[dy:, dx:], moved[:SIZE - dy, :SIZE - dx]  # moved[r, c] is base[r + dy, c + dx]
    inside = interior(_window(g, 0, 0).coverage[dy:, dx:])
    close = (np.abs(a - b).max(axis=-1) <= 0.02)[inside]
    assert close.mean() >= 0.995, close.mean()


@pytest.mark.parametrize("name", ["hatching", "pencil", "ink"])
def test_the_darkest_tone_and_the_paper_are_neutral_by_default(device, name):
    g = _spot(128)
    color = _colour(device, load_pipeline(name), g)
    alpha = np.maximum(color[..., 3:], 1e-6)
    rgb = color[..., :3] / alpha
    darkest = rgb[(g.ndotl <= -0.2) & (g.coverage >= 1)]
    assert len(darkest) > 50
    for part in (darkest, rgb[g.coverage == 0]):
        mean = part.mean(axis=0)
        assert abs(mean[0] - mean[1]) <= 0.01 and abs(mean[1] - mean[2]) <= 0.01, mean
