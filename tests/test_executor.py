"""The generic executor on the GPU: pool reuse, program cache, one upload, no read-back between nodes."""

from __future__ import annotations

import numpy as np
from node_harness import random_gbuffer
from test_pipeline import gooch_chain

from npr_post import executor as executor_module
from npr_post.pipeline import load_pipeline, parse_pipeline
from npr_post.stylize import Stylizer


def test_pool_peak_matches_the_plan_and_textures_are_reused(ctx):
    pipeline = parse_pipeline(gooch_chain(5))
    stylizer = Stylizer(ctx)
    gpu = stylizer.upload(random_gbuffer(33, 21, seed=1))
    try:
        stylizer.run(pipeline, gpu)
        pool = stylizer.executor.pool
        assert pool.peak == pipeline.plan().peak_live_textures() == 2
        created = pool.created
        stylizer.run(pipeline, gpu)
        assert pool.created == created  # a second run allocates nothing
        assert pool.live == 0
    finally:
        gpu.release()
        stylizer.close()


def test_programs_compile_once_per_process(ctx):
    stylizer = Stylizer(ctx)
    gpu = stylizer.upload(random_gbuffer(16, 16, seed=2))
    try:
        stylizer.run(load_pipeline("toon"), gpu)
        compiled = len(executor_module._programs)
        stylizer.run(load_pipeline("toon", ["toon.levels=3"]), gpu)  # parameters are uniforms
        assert len(executor_module._programs) == compiled
    finally:
        gpu.release()
        stylizer.close()


def test_nothing_is_read_back_between_nodes(ctx, monkeypatch):
    reads = []
    stylizer = Stylizer(ctx)
    gpu = stylizer.upload(random_gbuffer(16, 12, seed=3))
    original = executor_module.read_value

    def counting(value, fmt):
        reads.append(fmt)
        return original(value, fmt)

    monkeypatch.setattr("npr_post.stylize.read_value", counting)
    try:
        images = stylizer.run(parse_pipeline(gooch_chain(3)), gpu)
        assert reads == ["vec4"] and images["color"].shape == (12, 16, 4)
    finally:
        gpu.release()
        stylizer.close()


def test_mesh_input_renders_straight_into_the_graph(ctx):
    from npr_post import load_mesh, orbit_camera

    mesh = load_mesh("spot")
    stylizer = Stylizer(ctx)
    try:
        gpu = stylizer.render(mesh, orbit_camera(*mesh.bounding_sphere(), size=(48, 40), azimuth=215))
        color = stylizer.run(load_pipeline("toon"), gpu)["color"]
        coverage = stylizer.coverage(gpu)
        np.testing.assert_array_equal(color[..., 3], coverage)
        assert 0.1 < coverage.mean() < 0.8
    finally:
        stylizer.close()
