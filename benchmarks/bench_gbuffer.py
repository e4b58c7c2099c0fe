"""G-buffer pass timings at 1080p, against a naive baseline run in the same process.

    python benchmarks/bench_gbuffer.py [--size 1920x1080] [--runs 20]

Meshes: tori of about 100k and 1M triangles (self-occluding, like a real model).
The baseline is the classic prototype: four RGBA32F targets, all cleared every
frame, one draw. Reported apart: context creation, shader compilation (program
link plus the first draw's JIT), the pass itself (draw + finish) and the read
back to numpy. Timings are medians over the runs after warm-up, with the
interquartile range as the spread.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import summary, timed, timed_pair  # noqa: E402

import numpy as np  # noqa: E402

from npr_post.core.camera import orbit_camera  # noqa: E402
from npr_post.gpu.device import GpuDevice  # noqa: E402
from npr_post.gpu.textures import read_gbuffer_back  # noqa: E402
from npr_post.gpu.context import describe, get_context  # noqa: E402
from npr_post.io.mesh import mesh_from_arrays  # noqa: E402

# The prototype: the obvious vertex stage (camera-space position, normal, rest position,
# UV and id all passed on) and four RGBA32F outputs.
BASELINE_VERT = """
#version 450 core
uniform mat4 world_to_camera; uniform mat4 camera_to_clip;
in vec3 in_position; in vec3 in_rest; in vec3 in_normal; in vec2 in_uv; in float in_id;
out vec3 v_position; out vec3 v_normal; out vec3 v_rest; out vec2 v_uv; flat out float v_id;
void main() {
    vec4 p = world_to_camera * vec4(in_position, 1.0);
    v_position = p.xyz; v_normal = mat3(world_to_camera) * in_normal; v_rest = in_rest; v_uv = in_uv; v_id = in_id;
    gl_Position = camera_to_clip * p;
}
"""

BASELINE_FRAG = """
#version 450 core
uniform vec3 light;
in vec3 v_position; in vec3 v_normal; in vec3 v_rest; in vec2 v_uv; flat in float v_id;
layout(location = 0) out vec4 o0; layout(location = 1) out vec4 o1;
layout(location = 2) out vec4 o2; layout(location = 3) out vec4 o3;
void main() {
    vec3 n = normalize(v_normal);
    if (!gl_FrontFacing) n = -n;
    o0 = vec4(n, 1.0); o1 = vec4(-v_position.z, dot(n, light), v_id, 1.0);
    o2 = vec4(v_uv, 0.0, 1.0); o3 = vec4(v_rest, 1.0);
}
"""


def torus(triangles: int):
    """A torus (R = 1, r = 0.35) with about `triangles` triangles."""
    n = int(math.sqrt(triangles / 2))
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, n, endpoint=False), np.linspace(0, 2 * np.pi, n, endpoint=False),
                       indexing="ij")
    radius = 1.0 + 0.35 * np.cos(v)
    vertices = np.stack([radius * np.cos(u), 0.35 * np.sin(v), radius * np.sin(u)], axis=-1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    a, b = i * n + j, ((i + 1) % n) * n + j
    c, d = ((i + 1) % n) * n + (j + 1) % n, i * n + (j + 1) % n
    # Quad by quad, row by row: the locality of a typical exporter's output.
    faces = np.stack([np.stack([a, b, c], -1), np.stack([a, c, d], -1)], axis=2).reshape(-1, 3)
    return mesh_from_arrays(vertices, faces, uvs=np.stack([u, v], -1).reshape(-1, 2) / (2 * np.pi), name="torus")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="1920x1080")
    parser.add_argument("--runs", type=int, default=20)
    args = parser.parse_args()
    width, height = (int(x) for x in args.size.split("x"))

    start = time.perf_counter()
    ctx = get_context()
    print(f"context creation      {(time.perf_counter() - start) * 1e3:7.1f} ms   {describe(ctx)}")

    meshes = [torus(100_000), torus(1_000_000)]
    start = time.perf_counter()
    device = GpuDevice(ctx)
    gpass = device.gbuffer_pass
    link_ms = (time.perf_counter() - start) * 1e3
    gpu_meshes = [gpass.upload(mesh) for mesh in meshes]
    camera = orbit_camera(*meshes[0].bounding_sphere(), size=(width, height), elevation=35.0)
    start = time.perf_counter()
    gpass.draw(gpu_meshes[0], camera).release()
    ctx.finish()
    print(f"shader compilation    {link_ms:7.1f} ms link + {(time.perf_counter() - start) * 1e3:.1f} ms first draw "
          "(JIT, target allocation)")

    baseline = ctx.program(vertex_shader=BASELINE_VERT, fragment_shader=BASELINE_FRAG)
    baseline_targets = [ctx.texture((width, height), 4, dtype="f4") for _ in range(4)]
    baseline_fbo = ctx.framebuffer(color_attachments=baseline_targets,
                                   depth_attachment=ctx.depth_renderbuffer((width, height)))
    from npr_post.core.camera import GL_FLIP_Y  # the same matrices as the real pass
    from npr_post.gpu.gbuffer_pass import gl_matrix

    baseline["world_to_camera"].write(gl_matrix(camera.world_to_camera))
    baseline["camera_to_clip"].write(gl_matrix(GL_FLIP_Y @ camera.camera_to_ndc))
    baseline["light"].value = (0.577, 0.577, 0.577)

    print(f"\nG-buffer pass at {width}x{height}, {args.runs} runs after 3 warm-ups (median, IQR)")
    for mesh, gpu_mesh in zip(meshes, gpu_meshes):
        vao = ctx.vertex_array(baseline, [(gpu_mesh.buffers[0], "3f 3f 3f 2f 1f", "in_position", "in_rest",
                                           "in_normal", "in_uv", "in_id")],
                               index_buffer=gpu_mesh.buffers[1], index_element_size=4)

        def run_baseline():
            baseline_fbo.use()
            baseline_fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
            ctx.enable_only(ctx.DEPTH_TEST)
            vao.render()
            ctx.finish()

        def run_pass():
            gpass.draw(gpu_mesh, camera).release()  # released targets are reused by the next draw
            ctx.finish()

        base, ours = timed_pair(run_baseline, run_pass, args.runs)
        drawn = gpass.draw(gpu_mesh, camera)
        readback = timed(lambda: read_gbuffer_back(drawn), max(5, args.runs // 4), warmup=1)
        drawn.release()
        ratio = statistics.median(b / o for b, o in zip(base, ours))
        print(f"{mesh.triangle_count:>9,} triangles  baseline {summary(base)}  npr_post {summary(ours)}  "
              f"speed-up x{ratio:.2f} (median of paired ratios)  read back {summary(readback)}")
        vao.release()
    assert ctx.error == "GL_NO_ERROR", ctx.error


if __name__ == "__main__":
    main()
