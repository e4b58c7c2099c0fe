"""The generic executor on the GPU: pool reuse, program cache, one upload, no read-back between nodes."""

from __future__ import annotations

import numpy as np
from node_harness import random_gbuffer
from test_pipeline import gooch_chain

from npr_post.nodes import load_pipeline, parse_pipeline
from npr_post.gpu.stylizer import Stylizer


def test_pool_peak_matches_the_plan_and_textures_are_reused(device):
    pipeline = parse_pipeline(gooch_chain(5))
    stylizer = Stylizer(device)
    pool = device.pool
    with stylizer.upload(random_gbuffer(33, 21, seed=1)) as gpu:
        held = pool.live  # the uploaded G-buffer's own textures
        pool.peak = held
        stylizer.run(pipeline, gpu)
        assert pool.peak - held == pipeline.plan().peak_live_textures() == 2
        created = pool.created
        stylizer.run(pipeline, gpu)
        assert pool.created == created  # a second run allocates nothing
        assert pool.live == held


def test_programs_compile_once_per_process(device):
    stylizer = Stylizer(device)
    gpu = stylizer.upload(random_gbuffer(16, 16, seed=2))
    try:
        stylizer.run(load_pipeline("toon"), gpu)
        compiled = device.program_count
        stylizer.run(load_pipeline("toon", ["toon.levels=3"]), gpu)  # parameters are uniforms
        assert device.program_count == compiled
    finally:
        gpu.release()
        stylizer.close()


def test_nothing_is_read_back_between_nodes(device, monkeypatch):
    import moderngl

    reads = []
    for name in ("read", "read_into"):
        original = getattr(moderngl.Texture, name)

        def counting(self, *args, _original=original, **kwargs):
            reads.append(self.components)
            return _original(self, *args, **kwargs)

        monkeypatch.setattr(moderngl.Texture, name, counting)
    stylizer = Stylizer(device)
    gpu = stylizer.upload(random_gbuffer(16, 12, seed=3))
    try:
        images = stylizer.run(parse_pipeline(gooch_chain(3)), gpu)
        assert reads == [4] and images["color"].shape == (12, 16, 4)  # the one output, once
    finally:
        gpu.release()
        stylizer.close()


def test_a_sweep_compiles_nothing_and_allocates_nothing_after_its_first_setting(device):
    from npr_post.tools.tune import parse_sweeps, run_sweeps

    stylizer = Stylizer(device)
    gpu = stylizer.upload(random_gbuffer(40, 30, seed=5))
    pipeline = load_pipeline("comic")
    reference = np.zeros((30, 40), np.float32)
    try:
        one = parse_sweeps(["edges.depth_threshold=0.1"], pipeline)
        run_sweeps(stylizer, pipeline, gpu, one, reference, "mask")
        programs, created = device.program_count, stylizer.executor.pool.created
        many = parse_sweeps(["edges.depth_threshold=0.01:1:5:log", "edges.normal_threshold=20,60"], pipeline)
        result = run_sweeps(stylizer, pipeline, gpu, many, reference, "mask")
        assert len(result.rows) == 10
        assert device.program_count == programs
        assert stylizer.executor.pool.created == created
    finally:
        gpu.release()
        stylizer.close()


def test_mesh_input_renders_straight_into_the_graph(device):
    from npr_post import load_mesh, orbit_camera

    mesh = load_mesh("spot")
    stylizer = Stylizer(device)
    with stylizer.render(mesh, orbit_camera(*mesh.bounding_sphere(), size=(48, 40), azimuth=215)) as gpu:
        color = stylizer.run(load_pipeline("toon"), gpu)["color"]
        coverage = stylizer.coverage(gpu)
    np.testing.assert_array_equal(color[..., 3], coverage)
    assert 0.1 < coverage.mean() < 0.8
