"""toon: GPU against its CPU twin, band boundaries, NaN and Inf."""

from __future__ import annotations

import numpy as np
import pytest
from node_harness import assert_twins_agree, random_gbuffer, run_cpu, run_gpu

from npr_post.nodes.toon import TOON


@pytest.mark.parametrize("seed,size", [(0, (67, 43)), (1, (31, 90))])
@pytest.mark.parametrize("params", [{}, {"levels": 3, "feather": 0.3, "shadow_color": (0.1, 0.1, 0.4)},
                                    {"antialias": True}])
def test_gpu_matches_cpu_twin(device, seed, size, params):
    g = random_gbuffer(*size, seed=seed)
    assert_twins_agree(run_gpu(device, g, "toon", params)["color"], run_cpu(g, "toon", params)["color"], "toon")


def _single_row(values):
    g = random_gbuffer(len(values), 1, seed=3, background_share=0.0)
    g.ndotl[0, :] = np.asarray(values, dtype=np.float32)
    return g


def test_band_boundaries_are_exact(device):
    values = [0.0, 0.25, 0.5, 0.75, 1.0, -0.5, 0.2499, 0.7501]
    g = _single_row(values)
    params = {"levels": 4, "ambient": 0.0, "base_color": (1.0, 1.0, 1.0)}
    expected = np.array([0.0, 0.25, 0.5, 0.75, 1.0, 0.0, 0.0, 0.75], dtype=np.float32)
    for color in (run_gpu(device, g, "toon", params)["color"], run_cpu(g, "toon", params)["color"]):
        np.testing.assert_array_equal(color[0, :, 0], expected)


def test_slides_formula_with_defaults(device):
    g = random_gbuffer(40, 30, seed=5)
    params = TOON.defaults()
    x = np.maximum(g.ndotl, 0)
    expected = np.asarray(params["base_color"]) * (params["ambient"] + (1 - params["ambient"])
                                                   * (np.floor(x * params["levels"]) / params["levels"]))[..., None]
    coverage = g.coverage[..., None]
    expected = np.concatenate([expected * coverage, coverage], axis=-1)  # premultiplied RGBA
    assert_twins_agree(run_gpu(device, g, "toon")["color"], expected.astype(np.float32), "toon")


def test_nan_and_inf_never_produce_nan(device):
    g = _single_row([np.nan, np.inf, -np.inf, 0.5])
    params = {"ambient": 0.2, "base_color": (1.0, 1.0, 1.0), "levels": 5}
    for color in (run_gpu(device, g, "toon", params)["color"], run_cpu(g, "toon", params)["color"]):
        assert np.isfinite(color).all()
        np.testing.assert_allclose(color[0, :, 0], [0.2, 1.0, 0.2, 0.2 + 0.8 * 0.4], atol=1e-6)


def test_antialias_softens_band_edges_over_about_a_pixel(device):
    # A horizontal ramp of N·L: with antialias the step between bands spans about one pixel.
    g = random_gbuffer(128, 4, seed=1, background_share=0.0)
    g.ndotl[:] = np.linspace(0.05, 0.95, 128, dtype=np.float32)
    params = {"levels": 4, "ambient": 0.0, "base_color": (1.0, 1.0, 1.0)}
    hard = run_gpu(device, g, "toon", params)["color"][1, :, 0]
    soft = run_gpu(device, g, "toon", {**params, "antialias": True})["color"][1, :, 0]
    assert len(np.unique(hard)) == 4  # the exact formula: four flat bands
    between = (soft > 0.001) & (np.abs(soft[:, None] - np.unique(hard)[None]).min(axis=1) > 1e-3)
    assert 3 <= between.sum() <= 12  # a pixel or so at each of the three edges
    assert np.all(np.diff(soft) >= -1e-6)  # still monotonic


def test_the_albedo_input_replaces_base_color_per_pixel(device):
    g = random_gbuffer(41, 29, seed=8)
    inputs = {"ndotl": "gbuffer.ndotl", "coverage": "gbuffer.coverage", "albedo": "gbuffer.albedo"}
    gpu = run_gpu(device, g, "toon", {"levels": 3}, inputs)["color"]
    assert_twins_agree(gpu, run_cpu(g, "toon", {"levels": 3}, inputs)["color"], "toon")
    # lit = ambient + (1 − ambient)·q with a black shadow colour: colour / albedo is the same grey lit
    covered = g.coverage > 0
    ratio = gpu[..., :3][covered] / np.maximum(g.albedo[covered], 1e-6)
    np.testing.assert_allclose(ratio, ratio[:, :1].repeat(3, axis=1), rtol=1e-4)
    # unconnected, the input is base_color: today's output exactly
    plain = run_gpu(device, g, "toon", {"levels": 3})["color"]
    with_param = run_gpu(device, g, "toon", {"levels": 3},
                         {"ndotl": "gbuffer.ndotl", "coverage": "gbuffer.coverage"})["color"]
    np.testing.assert_array_equal(plain, with_param)
    # A foreign albedo below 0, infinite or NaN: clamped to [0, 1e30] on both sides (Inf·0 would
    # be NaN), so the colour is finite, and a negative albedo shades as black does.
    g.coverage[0, :4] = 1.0
    g.albedo[0, :4] = [[-0.5, -0.5, -0.5], [np.inf, 0.5, 0.5], [np.nan, 0.5, 0.5], [-np.inf, 1.0, 0.0]]
    colors = [run_gpu(device, g, "toon", {"levels": 3}, inputs)["color"],
              run_cpu(g, "toon", {"levels": 3}, inputs)["color"]]
    assert_twins_agree(*colors, "toon")
    for color in colors:
        assert np.isfinite(color).all()
        np.testing.assert_array_equal(color[0, 0, :3], 0.0)
        assert color[0, 2, 0] == 0.0 and color[0, 3, 0] == 0.0


RAMP = [[0.0, 0.1, 0.1, 0.3], [0.4, 0.8, 0.4, 0.2], [0.6, 1.0, 0.9, 0.7]]


@pytest.mark.parametrize("constant", [False, True])
@pytest.mark.parametrize("antialias", [False, True])
def test_colour_ramp_gpu_matches_twin(device, constant, antialias):
    g = random_gbuffer(67, 43, seed=2)
    params = {"ramp": tuple(map(tuple, RAMP)), "ramp_constant": constant, "base_color": (1.0, 1.0, 1.0),
              "antialias": antialias}
    assert_twins_agree(run_gpu(device, g, "toon", params)["color"], run_cpu(g, "toon", params)["color"], "toon")


def test_colour_ramp_by_hand(device):
    """N·L 0.2 lies halfway between the stops at 0 and 0.4; 0.5 halfway between 0.4 and 0.6;
    0.9 past the last stop; −0.3 clamps to 0. Constant holds the stop below."""
    g = _single_row([0.2, 0.5, 0.9, -0.3])
    ramp = tuple(map(tuple, RAMP))
    linear = [[0.45, 0.25, 0.25], [0.9, 0.65, 0.45], [1.0, 0.9, 0.7], [0.1, 0.1, 0.3]]
    held = [[0.1, 0.1, 0.3], [0.8, 0.4, 0.2], [1.0, 0.9, 0.7], [0.1, 0.1, 0.3]]
    for constant, expected in ((False, linear), (True, held)):
        params = {"ramp": ramp, "ramp_constant": constant, "base_color": (1.0, 1.0, 1.0)}
        for color in (run_gpu(device, g, "toon", params)["color"], run_cpu(g, "toon", params)["color"]):
            np.testing.assert_allclose(color[0, :, :3], expected, atol=1e-6)
    # The base colour (or the albedo) multiplies the ramp.
    color = run_gpu(device, g, "toon", {"ramp": ramp, "base_color": (0.5, 1.0, 0.0)})["color"]
    np.testing.assert_allclose(color[0, 0, :3], [0.225, 0.25, 0.0], atol=1e-6)


@pytest.mark.parametrize("value, fragment", [
    ([[0.5, 0, 0, 0], [0.2, 1, 1, 1]], "must rise"),
    ([[0.0, 0, 0, 2.0]], "out of range"),
    ([[0.0, 0, 0]], "expected a ramp"),
    ([[i / 10, 0, 0, 0] for i in range(9)], "expected a ramp"),
    ("red", "expected a ramp"),
])
def test_bad_ramps_are_pipeline_errors(value, fragment):
    import tomli_w

    from npr_post.graph.pipeline import PipelineError
    from npr_post.nodes import parse_pipeline

    ramp = tomli_w.dumps({"v": value})[4:].strip()  # the value as TOML
    text = ('[pipeline]\nname = "r"\noutputs = { color = "toon.color" }\n[nodes.toon]\ntype = "toon"\n'
            f'inputs = {{ ndotl = "gbuffer.ndotl" }}\nparams = {{ ramp = {ramp} }}\n')
    with pytest.raises(PipelineError, match=fragment):
        parse_pipeline(text)


def test_a_ramp_survives_the_pipeline_writer():
    from npr_post.graph.writer import pipeline_hash, pipeline_toml
    from npr_post.nodes import load_pipeline, parse_pipeline

    pipeline = load_pipeline("toon", [f"toon.ramp={RAMP}"])
    again = parse_pipeline(pipeline_toml(pipeline))
    assert again.nodes["toon"].params["ramp"] == tuple(map(tuple, RAMP))
    assert pipeline_hash(again) == pipeline_hash(pipeline)


def test_two_toon_nodes_in_one_pass_one_with_a_ramp(device):
    """The toon GLSL is compiled once per pass: with the ramp code in for one node, the other's
    bands must stay bands (each step checks its own ramp)."""
    from npr_post.gpu.stylizer import Stylizer
    from npr_post.nodes import parse_pipeline

    text = f"""
[pipeline]
name = "two"
outputs = {{ a = "a.color", b = "b.color" }}
[nodes.a]
type = "toon"
inputs = {{ ndotl = "gbuffer.ndotl" }}
params = {{ levels = 3 }}
[nodes.b]
type = "toon"
inputs = {{ ndotl = "gbuffer.ndotl" }}
params = {{ ramp = {RAMP}, base_color = [1.0, 1.0, 1.0] }}
"""
    pipeline = parse_pipeline(text)
    stylizer = Stylizer(device)
    assert len(stylizer.executor.passes(pipeline.plan())) == 1  # fused: one shader for both
    g = random_gbuffer(40, 30, seed=6)
    with stylizer.upload(g) as gpu:
        out = stylizer.run(pipeline, gpu)
    ramp = {"ramp": tuple(map(tuple, RAMP)), "base_color": (1.0, 1.0, 1.0)}
    assert_twins_agree(out["a"], run_cpu(g, "toon", {"levels": 3})["color"], "toon")
    assert_twins_agree(out["b"], run_cpu(g, "toon", ramp)["color"], "toon")


def test_an_antialiased_constant_ramp_blends_its_steps_over_about_a_pixel(device):
    g = random_gbuffer(128, 4, seed=1, background_share=0.0)
    g.ndotl[:] = np.linspace(0.05, 0.95, 128, dtype=np.float32)
    params = {"ramp": tuple(map(tuple, RAMP)), "ramp_constant": True, "base_color": (1.0, 1.0, 1.0)}
    hard = run_gpu(device, g, "toon", params)["color"][1, :, 0]
    soft = run_gpu(device, g, "toon", {**params, "antialias": True})["color"][1, :, 0]
    levels = np.unique(hard)
    assert len(levels) == 3  # three flat steps
    between = np.abs(soft[:, None] - levels[None]).min(axis=1) > 1e-3
    assert 2 <= between.sum() <= 8  # a pixel or so at each of the two steps
