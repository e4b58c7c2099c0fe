"""The generic executor on the GPU: pool reuse, program cache, one upload, no read-back between nodes."""

from __future__ import annotations

import moderngl
import numpy as np
import pytest
from node_harness import random_gbuffer
from test_pipeline import gooch_chain

from npr_post.nodes import load_pipeline, parse_pipeline
from npr_post.gpu.stylizer import Stylizer


@pytest.mark.parametrize("fuse,peak", [(False, 2), (True, 1)])
def test_pool_peak_matches_the_plan_and_textures_are_reused(device, fuse, peak):
    """Unfused, a chain of five nodes holds two textures at once (the plan's own count);
    fused into one shader it writes only the last node's colour."""
    pipeline = parse_pipeline(gooch_chain(5))
    stylizer = Stylizer(device, fuse=fuse)
    pool = device.pool
    with stylizer.upload(random_gbuffer(33, 21, seed=1)) as gpu:
        held = pool.live  # the uploaded G-buffer's own textures
        pool.peak = held
        stylizer.run(pipeline, gpu)
        assert pool.peak - held == peak
        if not fuse:
            assert peak == pipeline.plan().peak_live_textures()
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


class _GlObjects:
    """Counts GL objects made and released through moderngl itself (not our bookkeeping)."""

    MAKERS = ("texture", "external_texture", "renderbuffer", "depth_renderbuffer", "framebuffer", "buffer",
              "vertex_array", "program")

    def __init__(self, monkeypatch):
        import moderngl

        self.live: set[int] = set()
        for name in self.MAKERS:
            original = getattr(moderngl.Context, name)

            def make(ctx, *args, _original=original, **kwargs):
                obj = _original(ctx, *args, **kwargs)
                self.live.add(id(obj))
                return obj

            monkeypatch.setattr(moderngl.Context, name, make)
        for cls in (moderngl.Texture, moderngl.Renderbuffer, moderngl.Framebuffer, moderngl.Buffer,
                    moderngl.VertexArray, moderngl.Program):
            original = cls.release

            def release(obj, _original=original):
                self.live.discard(id(obj))
                return _original(obj)

            monkeypatch.setattr(cls, "release", release)


def _spot_frame(stylizer, pipeline):
    from npr_post import load_mesh, orbit_camera

    mesh = load_mesh("spot")
    with stylizer.render(mesh, orbit_camera(*mesh.bounding_sphere(), size=(40, 32), azimuth=215),
                         silhouette_width="2", samples=2, albedo="albedo" in pipeline.sources()) as gpu:
        return stylizer.run(pipeline, gpu)


def test_a_device_leaves_no_gl_object_behind_after_normal_and_failing_runs(ctx, monkeypatch):
    from npr_post.gpu.device import GpuDevice
    from npr_post.gpu.executor import Executor

    objects = _GlObjects(monkeypatch)
    device = GpuDevice(ctx)
    stylizer = Stylizer(device)
    _spot_frame(stylizer, load_pipeline("comic_textured"))  # the albedo pass, textures, the resolve
    pipeline = load_pipeline("comic")
    _spot_frame(stylizer, pipeline)
    assert device.pool.live == 0
    original, calls = Executor._draw, []

    def failing_draw(self, *args):
        calls.append(1)
        if len(calls) == 3:  # mid-pipeline: earlier nodes' outputs are checked out
            raise RuntimeError("injected GPU failure")
        return original(self, *args)

    monkeypatch.setattr(Executor, "_draw", failing_draw)
    try:
        _spot_frame(stylizer, pipeline)
    except RuntimeError as exc:
        assert "injected" in str(exc)
    else:
        raise AssertionError("the injected failure did not surface")
    assert device.pool.live == 0  # nothing stays checked out after the failure
    assert ctx.front_face == "ccw"  # GL state restored (moderngl reads back no other state)
    names = [texture.glo for texture in device.pool._all if isinstance(texture, moderngl.Texture)]
    assert names and all(gl_is_texture(name) for name in names)
    device.close()
    assert not objects.live, f"{len(objects.live)} GL objects outlived their device"
    # The pool's textures are made through ctypes (new_texture): moderngl's release leaves the GL
    # objects alive, so the pool must delete them itself.
    assert not any(gl_is_texture(name) for name in names)


def gl_is_texture(name: int) -> bool:
    import ctypes
    import ctypes.util

    library = ctypes.CDLL(ctypes.util.find_library("GL"))
    library.glIsTexture.argtypes, library.glIsTexture.restype = [ctypes.c_uint], ctypes.c_ubyte
    return bool(library.glIsTexture(name))


def test_two_runs_without_a_release_keep_both_outputs_and_leak_nothing(device):
    pipeline = parse_pipeline(gooch_chain(2))
    stylizer = Stylizer(device)
    with stylizer.upload(random_gbuffer(20, 10, seed=7)) as gpu:
        held = device.pool.live
        first = stylizer.executor.run(pipeline.plan(), gpu)
        second = stylizer.executor.run(pipeline.plan(), gpu)
        assert first["color"].texture is not second["color"].texture  # the first was not overwritten
        first.release()
        second.release()
        assert device.pool.live == held


def test_a_failing_gbuffer_pass_returns_its_targets_and_restores_state(device, monkeypatch):
    from npr_post import load_mesh, orbit_camera
    from npr_post.gpu.silhouette_pass import SilhouettePass

    def failing(self, *args, **options):
        self.ctx.front_face = "cw"  # as if it died halfway through its own state changes
        raise RuntimeError("injected silhouette failure")

    monkeypatch.setattr(SilhouettePass, "draw", failing)
    mesh = load_mesh("spot")
    held = device.pool.live
    try:
        Stylizer(device).render(mesh, orbit_camera(*mesh.bounding_sphere(), size=(24, 24)), silhouette_width="2")
    except RuntimeError:
        pass
    else:
        raise AssertionError("the injected failure did not surface")
    assert device.pool.live == held
    assert device.ctx.front_face == "ccw"


def test_unchanged_passes_are_kept_and_only_those_downstream_of_a_change_run(device, monkeypatch):
    """reusing_unchanged_passes (serve): a toon change redraws only the last pass of comic, a
    threshold change the widening passes too, never the gradients (kept apart from their core
    in a sweep, which the x widening computes); every image equals a run without the cache, and
    the cache keeps one result per pass, all returned when the block ends."""
    from npr_post.tools.serve_schema import apply_settings

    stylizer = Stylizer(device)
    executor = stylizer.executor
    gpu = stylizer.upload(random_gbuffer(40, 30, seed=7))
    base = load_pipeline("comic")
    drawn = []
    draw = executor._draw
    monkeypatch.setattr(executor, "_draw", lambda gpu_pass, *a: (drawn.append(gpu_pass.label), draw(gpu_pass, *a)))
    changes = [({}, 3), ({"toon.ambient": 0.5}, 1), ({"toon.ambient": 0.5}, 1), ({"edges.depth_threshold": 0.02}, 2),
               ({"edges.line_width": 4.0, "toon.levels": 2}, 2), ({}, 2), ({"composite.line_color": [1, 0, 0]}, 1)]
    live = device.pool.live
    try:
        settings = {}
        fresh = []
        for change, _ in changes:
            settings = {**settings, **change} if change else {}
            fresh.append(stylizer.run(apply_settings(base, settings), gpu, names={"color", "edges"}))
        settings = {}
        with executor.reusing_unchanged_passes():
            for (change, passes), expected in zip(changes, fresh):
                settings = {**settings, **change} if change else {}
                drawn.clear()
                images = stylizer.run(apply_settings(base, settings), gpu, names={"color", "edges"})
                assert len(drawn) == passes, (change, drawn)
                for name in expected:
                    np.testing.assert_array_equal(images[name], expected[name])
                assert device.pool.live <= live + 2  # the gradient and the widened partial, once each
        assert device.pool.live == live
    finally:
        gpu.release()
        stylizer.close()


def test_programs_compiled_per_parameter_value_are_bounded_and_recompiled_when_needed(ctx):
    """kuwahara compiles its radius in: a sweep over radii makes a program per value. The device
    keeps at most `evictable_limit` of the executor's programs, releases the least recently used,
    and compiles one again when it is asked for again, with the same result."""
    from npr_post.gpu.device import GpuDevice

    device = GpuDevice(ctx)
    device.evictable_limit = 3
    stylizer = Stylizer(device)
    g = random_gbuffer(40, 24, seed=3)
    text = ('[pipeline]\noutputs = { color = "k.color" }\n[nodes.t]\ntype = "toon"\n'
            'inputs = { ndotl = "gbuffer.ndotl" }\n[nodes.k]\ntype = "kuwahara"\ninputs = { color = "t.color" }\n'
            'params = { radius = %s }\n')
    with stylizer.upload(g) as gpu:
        first = stylizer.run(parse_pipeline(text % 40.0), gpu, names={"color"})["color"]
        baseline = device.program_count
        for radius in (50.0, 60.0, 70.0, 80.0, 90.0):  # 2.5 … 4.5 px at H = 24: five programs
            stylizer.run(parse_pipeline(text % radius), gpu, names={"color"})
            assert device.program_count <= baseline + 2, device.program_count
        again = stylizer.run(parse_pipeline(text % 40.0), gpu, names={"color"})["color"]
    np.testing.assert_array_equal(first, again)
    stylizer.close()
    device.close()


def test_a_host_pass_is_kept_too_when_nothing_before_it_changed(device, monkeypatch):
    """serve's cache with clean_strokes' host pass: a toon change neither reads the lines back
    nor labels them again, a threshold change does; the images equal uncached runs."""
    from helpers import lines_pipeline

    from npr_post.tools.serve_schema import apply_settings

    stylizer = Stylizer(device)
    executor = stylizer.executor
    base = parse_pipeline(lines_pipeline(min_length=4.0, normal_threshold=15.0))
    hosted = []
    run_host = executor._run_host
    monkeypatch.setattr(executor, "_run_host", lambda step, *a: (hosted.append(step.node.name), run_host(step, *a)))
    with stylizer.upload(random_gbuffer(48, 36, seed=3)) as gpu:
        changes = [({}, 1), ({"toon.ambient": 0.5}, 0), ({"edges.depth_threshold": 0.02}, 1)]
        fresh, settings = [], {}
        for change, _ in changes:
            settings = {**settings, **change}
            fresh.append(stylizer.run(apply_settings(base, settings), gpu, names={"color"})["color"])
        settings = {}
        with executor.reusing_unchanged_passes():
            for (change, host_runs), expected in zip(changes, fresh):
                settings = {**settings, **change}
                hosted.clear()
                color = stylizer.run(apply_settings(base, settings), gpu, names={"color"})["color"]
                assert len(hosted) == host_runs, (change, hosted)
                np.testing.assert_array_equal(color, expected)


def test_the_wait_before_a_read_back_lets_other_threads_run(ctx, device):
    """wait_for_gpu (read_value's wait) must not hold the GIL, or a sequence's reader thread
    cannot decode the next frame while llvmpipe renders. The same slow draw is waited for once
    with moderngl's finish (which holds the GIL) and once with wait_for_gpu, while a thread
    counts; it must count several times further during the second (measured: about 100×)."""
    import threading

    from npr_post.gpu.context import wait_for_gpu

    program = ctx.program(
        vertex_shader="#version 450 core\nvoid main() { vec2 p = vec2((gl_VertexID << 1) & 2, gl_VertexID & 2);"
                      " gl_Position = vec4(p * 2.0 - 1.0, 0.0, 1.0); }",
        fragment_shader="#version 450 core\nuniform int n;\nout vec4 c;\nvoid main() { vec4 a = vec4(0.0);"
                        " for (int i = 0; i < n; ++i) a += sin(gl_FragCoord.xyxy * float(i)); c = a; }")
    vao = ctx.vertex_array(program, [])
    target = ctx.texture((256, 256), 4, dtype="f4")
    framebuffer = ctx.framebuffer([target])
    count, stop = [0], threading.Event()

    def spin():
        while not stop.is_set():
            count[0] += 1

    spinner = threading.Thread(target=spin)
    spinner.start()
    try:
        framebuffer.use()
        program["n"].value = 3000
        counted = []
        for wait in (lambda: ctx.finish(), lambda: wait_for_gpu(ctx)):
            vao.render(vertices=3)
            before = count[0]
            wait()
            counted.append(count[0] - before)
    finally:
        stop.set()
        spinner.join()
        device.bind_idle_framebuffer()  # a bound framebuffer released is GL_INVALID_OPERATION later
        for thing in (framebuffer, target, vao, program):
            thing.release()
    assert counted[1] > 5 * max(counted[0], 1000), counted


EXTRA_ROLES = ("silhouette", "silhouette_proximity", "beauty", "albedo")


@pytest.mark.parametrize("case,name,outputs,encoded", [(0, "comic", None, {"color"}), (1, "ink", None, set()),
                                                       (2, "technical", {"edges"}, set())])
def test_reserving_allocates_what_the_upload_and_run_take_and_no_more(device, case, name, outputs, encoded):
    """Stylizer.reserve allocates the textures a run would (the run then allocates nothing), and
    exactly as many as a run that reserved nothing makes itself: counted on two image sizes no
    other test (or case) uses, so the session's pool holds none of either."""
    pipeline = load_pipeline(name)
    stylizer = Stylizer(device)
    pool = device.pool

    def upload_and_run(gbuffer):
        with stylizer.upload(gbuffer) as gpu:
            stylizer.run(pipeline, gpu, names=outputs, encoded=encoded)

    plain = random_gbuffer(53 + case, 37, seed=11)
    before = pool.created
    upload_and_run(plain)
    made_by_a_run = pool.created - before

    reserved = random_gbuffer(59 + case, 41, seed=11)
    roles = {role for role in EXTRA_ROLES if getattr(reserved, role) is not None}
    before = pool.created
    stylizer.reserve(pipeline, reserved.size, outputs, encoded, upload_roles=roles)
    assert pool.created - before == made_by_a_run > 3
    after_reserve = pool.created
    upload_and_run(reserved)
    assert pool.created == after_reserve


def test_reserving_a_size_the_context_refuses_allocates_nothing(device):
    created = device.pool.created
    Stylizer(device).reserve(load_pipeline("comic"), (1 << 20, 8), upload_roles=set())
    Stylizer(device).reserve(load_pipeline("comic"), (4096, 4096), render={"samples": 8, "silhouette": True})
    assert device.pool.created == created


@pytest.mark.parametrize("case,name,samples,albedo", [(0, "comic", 2, False), (1, "technical", 1, False),
                                                      (2, "comic_textured", 3, True)])
def test_reserving_a_mesh_render_allocates_what_render_and_run_take_and_no_more(device, case, name, samples, albedo):
    """The same for a mesh drawn at N×N samples (the G-buffer pass, the area pass, the run at
    N× and the resolved outputs), on sizes no other test uses."""
    from npr_post import load_mesh, orbit_camera

    pipeline = load_pipeline(name)
    stylizer = Stylizer(device)
    pool = device.pool
    mesh = load_mesh("spot")
    assert ("albedo" in pipeline.sources()) == albedo

    def render_and_run(size):
        camera = orbit_camera(*mesh.bounding_sphere(), size=size, azimuth=215)
        with stylizer.render(mesh, camera, silhouette_width="2", samples=samples, albedo=albedo) as gpu:
            stylizer.run(pipeline, gpu, encoded={"color"})

    before = pool.created
    render_and_run((31 + case, 29))
    made_by_a_run = pool.created - before
    before = pool.created
    size = (37 + case, 23)
    stylizer.reserve(pipeline, size, encoded={"color"},
                     render={"samples": samples, "silhouette": True, "albedo": albedo})
    assert pool.created - before == made_by_a_run > 5
    reserved = pool.created
    render_and_run(size)
    assert pool.created == reserved


@pytest.mark.parametrize("name, samples", [("comic", 1), ("comic", None), ("comic_textured", 2)])
def test_stylizing_a_mesh_allocates_nothing_after_the_reservation(device, tmp_path, monkeypatch, name, samples):
    """The whole path (tools.stylize on spot): what load_input reserves while the mesh loads is
    all the render and the run take. The size is one no other test uses, so the pool holds
    none of it before."""
    from npr_post.tools.inputs import CameraOptions
    from npr_post.tools.stylize import stylize

    pool = device.pool
    after_reserve = []
    real = Stylizer.reserve

    def spy(self, *args, **kwargs):
        before = pool.created
        real(self, *args, **kwargs)
        after_reserve.append((before, pool.created))

    monkeypatch.setattr(Stylizer, "reserve", spy)
    stylize("spot", load_pipeline(name), {"color": tmp_path / "out.png"},
            CameraOptions(size=(203, 117), samples=samples), device=device)
    (before, reserved), = after_reserve
    assert reserved > before  # it did allocate ahead
    assert pool.created == reserved, "the render or the run allocated what the reservation left out"


@pytest.mark.parametrize("software", [True, False])
def test_each_draw_waits_first_only_on_a_cpu_rasteriser(device, monkeypatch, software):
    """On llvmpipe a draw that samples the last pass's target waits for it inside moderngl's
    call, which holds the GIL; the executor and the fill wait first, through ctypes, once per
    draw call. On a GPU a draw is only queued: no wait (it would stall the pipeline)."""
    import npr_post.gpu.device as device_module
    from npr_post.gpu.executor import Executor

    assert device.software == ("llvmpipe" in device.ctx.info["GL_RENDERER"].lower())
    waits, draws = [], []
    monkeypatch.setattr(device_module, "wait_for_gpu", lambda ctx: waits.append(ctx))
    original = Executor._draw
    monkeypatch.setattr(Executor, "_draw", lambda self, *a, **k: (draws.append(1), original(self, *a, **k)))
    monkeypatch.setattr(device, "software", software)
    stylizer = Stylizer(device, fuse=False)
    with stylizer.upload(random_gbuffer(40, 30, seed=3)) as gpu:
        stylizer.run(load_pipeline("comic"), gpu)
    assert len(draws) >= 3
    assert len(waits) >= len(draws) if software else waits == []


@pytest.mark.parametrize("through_ctypes", [True, False])
@pytest.mark.parametrize("components, stored", [(1, 1), (4, 4), (3, 4)])
def test_write_texels_writes_the_box_and_only_it(ctx, monkeypatch, through_ctypes, components, stored):
    """context.write_texels: the texels of the box from the array as it is (GL reads the
    rectangle with the array's row length, through ctypes; or moderngl's write of a copy
    where no libGL loads), the rest of the texture untouched. RGB into RGBA: alpha 1."""
    import npr_post.gpu.context as context

    if not through_ctypes:
        monkeypatch.setattr(context, "_gl_library", lambda: False)
    elif not context._gl_library():
        pytest.skip("no libGL loads here: the ctypes path cannot run")
    width, height = 37, 23
    texture = ctx.texture((width, height), stored, dtype="f4")
    texture.write(np.full((height, width, stored), 7.0, np.float32))
    array = np.random.default_rng(4).random((height, width, components), dtype=np.float32)
    box = (5, 3, 20, 11)
    context.write_texels(texture, array if components > 1 else array[..., 0].copy(), box)
    back = np.frombuffer(texture.read(), np.float32).reshape(height, width, stored)
    x, y, w, h = box
    expected = np.full((height, width, stored), 7.0, np.float32)
    expected[y:y + h, x:x + w, :components] = array[y:y + h, x:x + w]
    expected[y:y + h, x:x + w, components:] = 1.0
    np.testing.assert_array_equal(back, expected)
    texture.release()


def test_write_texels_refuses_an_array_of_another_size(ctx):
    """(GL would read past the array's end.)"""
    from npr_post.gpu.context import write_texels

    texture = ctx.texture((8, 6), 4, dtype="f4")
    for wrong in (np.zeros((6, 8, 2), np.float32), np.zeros((6, 7, 4), np.float32), np.zeros((6, 8, 4), np.float16),
                  np.zeros((6, 8, 3), np.float16)):
        with pytest.raises(ValueError, match="texture"):
            write_texels(texture, wrong, (0, 0, 4, 4))
    texture.release()
    texture = ctx.texture((8, 6), 1, dtype="f4")  # RGB fills only an RGBA texture
    with pytest.raises(ValueError, match="texture"):
        write_texels(texture, np.zeros((6, 8, 3), np.float32), (0, 0, 4, 4))
    texture.release()
