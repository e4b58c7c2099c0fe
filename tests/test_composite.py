"""composite: GPU against its CPU twin and exact hand-made cases."""

from __future__ import annotations

import numpy as np
from node_harness import assert_twins_agree, random_gbuffer, run_cpu, run_gpu

PARAMS = {"line_color": (0.1, 0.2, 0.3), "background": (0.9, 0.8, 0.7), "background_alpha": 0.0}


def test_gpu_matches_cpu_twin(device):
    g = random_gbuffer(53, 41, seed=7)
    g.ndotl[:] = np.clip(g.ndotl, 0, 1)  # used as the line mask
    assert_twins_agree(run_gpu(device, g, "composite", PARAMS)["color"], run_cpu(g, "composite", PARAMS)["color"],
                       "composite")


def test_exact_cases(device):
    g = random_gbuffer(4, 1, seed=1, background_share=0.0)
    g.coverage[0] = [1, 0, 1, 0]
    g.ndotl[0] = [0, 0, 1, 0.5]  # lines
    g.pref[0] = [0.5, 0.4, 0.3]  # base colour
    for color in (run_gpu(device, g, "composite", PARAMS)["color"][0], run_cpu(g, "composite", PARAMS)["color"][0]):
        np.testing.assert_allclose(color[0], [0.5, 0.4, 0.3, 1.0], atol=1e-6)  # surface
        np.testing.assert_allclose(color[1], [0.9, 0.8, 0.7, 0.0], atol=1e-6)  # background, transparent
        np.testing.assert_allclose(color[2], [0.1, 0.2, 0.3, 1.0], atol=1e-6)  # a line on the surface
        np.testing.assert_allclose(color[3], [0.5, 0.5, 0.5, 0.5], atol=1e-6)  # half a line off the surface


def test_unconnected_lines_and_default_coverage(device):
    g = random_gbuffer(9, 7, seed=3)
    inputs = {"base": "gbuffer.pref"}  # lines: none; coverage: gbuffer.coverage by default
    color = run_gpu(device, g, "composite", PARAMS, inputs)["color"]
    np.testing.assert_array_equal(color[..., 3], g.coverage)


def test_nan_and_inf_never_produce_nan(device):
    g = random_gbuffer(3, 1, seed=1, background_share=0.0)
    g.pref[0] = [[np.nan, 1, 1], [np.inf, -np.inf, 0], [1, 1, 1]]
    g.coverage[0] = [1, 0, np.nan]
    g.ndotl[0] = [np.nan, np.inf, 0]
    for color in (run_gpu(device, g, "composite", PARAMS)["color"], run_cpu(g, "composite", PARAMS)["color"]):
        assert np.isfinite(color).all()
