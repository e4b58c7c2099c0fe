"""Fusion: per-pixel chains run as one generated shader, with the same results as one pass per node."""

from __future__ import annotations

import numpy as np
import pytest
from helpers import lines_pipeline
from node_harness import assert_twins_agree, random_gbuffer, spot_gbuffer
from test_pipeline import gooch_chain

from npr_post.graph.fusion import plan_passes
from npr_post.graph.pipeline import bundled_pipelines
from npr_post.gpu.stylizer import Stylizer
from npr_post.nodes import load_pipeline, parse_pipeline


def labels(pipeline, fuse=True):
    return [p.label for p in plan_passes(pipeline.plan(), fuse)]


def test_comic_runs_three_full_screen_passes():
    """Sobel's gradient and its horizontal widening read neighbours, so each needs the one
    before in a texture: three passes, the fewest its neighbourhood reads allow. The core
    (thresholds) reads the gradient at its pixel and shares the gradient's shader; the vertical
    widening, toon and composite all read at the pixel and share the third. Unfused, the same
    plan takes six passes. In a sweep the gradient stays alone (a kept pass reads no parameter)
    and the x widening computes the core of its taps itself."""
    pipeline = load_pipeline("comic")
    assert labels(pipeline) == ["edges.sobel_edges_gradient + edges.sobel_edges_core", "edges.sobel_edges_widen_x",
                                "edges.sobel_edges + toon + composite"]
    assert len(labels(pipeline, fuse=False)) == 6
    assert labels(parse_pipeline(lines_pipeline())) == labels(pipeline)
    swept = [p.label for p in plan_passes(pipeline.plan(), sweep=True)]
    assert swept == ["edges.sobel_edges_gradient", *labels(pipeline)[1:]]
    # Where the widening reads few taps (the default width at 1080p: 2 each side) the core is left
    # to it as well; from 3 taps each side (the 2×2-sampled 1080p frame) it is computed once.
    assert [p.label for p in plan_passes(pipeline.plan(), height=1080)] == swept
    assert [p.label for p in plan_passes(pipeline.plan(), height=2160)] == labels(pipeline)


def test_fused_values_stay_in_registers_unless_read_later_or_output():
    passes = plan_passes(load_pipeline("comic").plan())
    last = passes[-1]
    assert [key for key, _ in last.writes] == ["edges.edges", "edges.edge_type", "composite.color"]
    assert "toon.color" not in [key for p in passes for key, _ in p.writes]  # read only inside its shader
    assert [key for key, _ in passes[0].writes] == ["edges/gradient", "edges/core"]
    # The gradient's depths set the vertical widening's width by depth, so it lives to the last pass.
    assert passes[1].release == ["edges/core"] and sorted(passes[2].release) == ["edges/gradient", "edges/partial"]
    cleaned = plan_passes(parse_pipeline(lines_pipeline(min_length=4.0)).plan())
    assert "toon.color" not in [key for p in cleaned for key, _ in p.writes]


def test_a_chain_of_per_pixel_nodes_is_one_pass():
    assert len(labels(parse_pipeline(gooch_chain(6)))) == 1
    assert len(labels(parse_pipeline(gooch_chain(6)), fuse=False)) == 7


def test_a_long_chain_is_cut_into_passes_of_at_most_max_fused_steps(device):
    """Found by trying: a chain of 900 composites fused into one shader that llvmpipe compiled
    for minutes in 24 GB; 1990 of them (under the file's 2000-table limit) overflowed Python's
    recursion in Pipeline.only. A 40-node chain is cut into ceil(40/16) passes, every full one
    the same program, and gives what the unfused plan gives; a 1990-node chain plans."""
    from npr_post.graph.fusion import MAX_FUSED_STEPS

    pipeline = parse_pipeline(gooch_chain(39))  # gooch, 38 composites and `out`: 40 nodes
    passes = plan_passes(pipeline.plan())
    assert [len(p.steps) for p in passes] == [16, 16, 8] and MAX_FUSED_STEPS == 16
    fused, unfused = _both(device, pipeline, random_gbuffer(23, 17, seed=5))
    assert_twins_agree(fused["color"], unfused["color"], "composite")
    deep = parse_pipeline(gooch_chain(1989))
    cut = deep.only(["color"])
    assert len(cut.nodes) == 1990 and len(plan_passes(cut.plan())) == 125


def _both(device, pipeline, gbuffer):
    fused, unfused = Stylizer(device, fuse=True), Stylizer(device, fuse=False)
    with fused.upload(gbuffer) as gpu:
        a = fused.run(pipeline, gpu)
        b = unfused.run(pipeline, gpu)
    return a, b


def _type_of(pipeline, output):
    ref = pipeline.outputs[output]
    return pipeline.nodes[ref.node].type.name, ref.socket


@pytest.mark.parametrize("name", sorted(bundled_pipelines()))
def test_fused_equals_unfused_for_every_bundled_pipeline(device, name):
    pipeline = load_pipeline(name)
    fused, unfused = _both(device, pipeline, spot_gbuffer(device))
    for output in pipeline.outputs:
        type_name, socket = _type_of(pipeline, output)
        assert_twins_agree(fused[output], unfused[output], type_name, socket)


@pytest.mark.parametrize("seed", range(4))
def test_fused_equals_unfused_on_random_chains_of_per_pixel_nodes(device, seed):
    """Random DAGs of toon, gooch and composite nodes reading the G-buffer and each other."""
    rng = np.random.default_rng(seed)
    lines = ["[pipeline]", 'outputs = { color = "c3.color", extra = "n1.color" }']
    vectors, colours = ["gbuffer.normal", "gbuffer.pref"], ["gbuffer.beauty", "gbuffer.beauty"]
    for index in range(4):
        kind = rng.choice(["toon", "gooch"])
        name = f"n{index}"
        if kind == "toon":
            lines += [f"[nodes.{name}]", 'type = "toon"', 'inputs = { ndotl = "gbuffer.ndotl" }',
                      f"params = {{ levels = {int(rng.integers(2, 7))}, antialias = {str(bool(seed % 2)).lower()} }}"]
        else:
            lines += [f"[nodes.{name}]", 'type = "gooch"',
                      f'inputs = {{ normal = "{rng.choice(vectors)}", ndotl = "gbuffer.ndotl", view = "gbuffer.view" }}']
        colours.append(f"{name}.color")
    for index in range(4):  # composites over shading nodes, the beauty and each other
        lines += [f"[nodes.c{index}]", 'type = "composite"',
                  f'inputs = {{ base = "{rng.choice(colours)}", lines = "gbuffer.ndotl" }}']
        colours.append(f"c{index}.color")
    pipeline = parse_pipeline("\n".join(lines))
    assert len(plan_passes(pipeline.plan())) == 1
    fused, unfused = _both(device, pipeline, random_gbuffer(47, 31, seed=seed))
    assert_twins_agree(fused["color"], unfused["color"], "composite")
    np.testing.assert_allclose(fused["extra"], unfused["extra"], atol=1e-5)


@pytest.mark.parametrize("name", sorted(bundled_pipelines()))
def test_colour_encoded_in_the_last_shader_matches_the_cpu_encoder(device, name):
    """PNG colour is sRGB-encoded and quantised on the GPU; the bytes must be what the CPU
    encoder (npr_post.io.images.encode_srgb8) makes of the float output."""
    from npr_post.io.images import encode_srgb8

    pipeline = load_pipeline(name)
    stylizer = Stylizer(device)
    with stylizer.upload(spot_gbuffer(device, (120, 90))) as gpu:
        floats = stylizer.run(pipeline, gpu, names={"color"})["color"]
        encoded = stylizer.run(pipeline, gpu, names={"color"}, encoded={"color"})["color"]
    assert encoded.dtype == np.uint8 and encoded.shape == (90, 120, 4)
    difference = np.abs(encoded.astype(int) - encode_srgb8(floats).astype(int))
    assert difference.max() <= 1 and (difference > 0).mean() <= 0.001  # llvmpipe: identical




def test_a_host_pass_is_a_pass_of_its_own_and_toon_moves_to_its_reader():
    """clean_strokes' labelling runs on the host: nothing joins it, and toon, which reads only
    the G-buffer, is computed in its reader's pass (after the host pass), not written to a
    texture before it."""
    pipeline = parse_pipeline(lines_pipeline(min_length=6.0, normal_threshold=15.0))
    assert labels(pipeline) == ["edges.sobel_edges_gradient + edges.sobel_edges_core", "edges.sobel_edges_widen_x",
                                "edges.sobel_edges", "clean.clean_strokes_keep", "clean.clean_strokes + toon + composite"]
    assert "toon.color" not in [key for p in plan_passes(pipeline.plan()) for key, _ in p.writes]
    unfused = labels(pipeline, fuse=False)
    assert len(unfused) == 8 and unfused.index("clean.clean_strokes") == unfused.index("clean.clean_strokes_keep") + 1


def test_the_core_computed_once_or_at_every_tap_gives_the_same_lines(device):
    """comic with lines wide enough that its core joins the gradients' shader (reach 4 at 240
    px high), against the same lines with the core left to the widening (a sweep) and against
    one pass per node pass: the same outputs, within the tolerance table."""
    pipeline = load_pipeline("comic", ["edges.line_width=20"])
    gbuffer = spot_gbuffer(device, size=(120, 240))
    assert "edges.sobel_edges_gradient + edges.sobel_edges_core" in [
        p.label for p in plan_passes(pipeline.plan(), height=240)]
    fused, unfused = _both(device, pipeline, gbuffer)
    stylizer = Stylizer(device)
    with stylizer.upload(gbuffer) as gpu, stylizer.executor.reusing_parameter_free_passes():
        swept = stylizer.run(pipeline, gpu)
    for output in pipeline.outputs:
        type_name, socket = _type_of(pipeline, output)
        assert_twins_agree(fused[output], unfused[output], type_name, socket)
        assert_twins_agree(swept[output], fused[output], type_name, socket)
    assert fused["edges"].max() > 0.5


def test_fused_equals_unfused_with_a_host_pass(device):
    pipeline = parse_pipeline(lines_pipeline(min_length=6.0, normal_threshold=15.0))
    fused, unfused = _both(device, pipeline, spot_gbuffer(device))
    assert_twins_agree(fused["color"], unfused["color"], "composite")
