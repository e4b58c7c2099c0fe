"""A whole frame against the naive pipeline a design card describes ("A", ../shared/baselines).

Both draw the baselines' UV sphere (100k or 1M triangles) from the same camera at 1080p in the
same process and the same OpenGL context, in interleaved rounds with their order rotated; the
ratio is the median of the per-round ratios, so drift on a shared machine hits both alike.

    ours: mesh → G-buffer (+ silhouette pass when the pipeline reads it) → the pipeline's
          colour output read back, as `Stylizer.render` + `Stylizer.run` do;
    A:    G-buffer of four RGBA32F targets, six full-screen passes, RGBA8 read-back.

What A does and does not do (../shared/baselines/README.md): A computes toon, Gooch and
hatching and mixes them (more shading than any one of our pipelines), but draws simpler
lines: no geometric silhouette pass, no log-depth soft thresholds or normal angles, no id
edges, fixed 3-px lines, no sRGB encoding, no pipeline graph or texture pool. Our read-back
is the colour output as 8-bit sRGB computed in the last shader, as the PNG path does (A reads RGBA8
too; --read float reads float32 RGBA).

    python benchmarks/bench_frame.py [--triangles 100000] [--pipelines comic,technical,sketch]
                                     [--rounds 12] [--stages]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import parse_size  # noqa: E402

from npr_post.core.camera import orbit_camera  # noqa: E402
from npr_post.core.units import line_width_pixels  # noqa: E402
from npr_post.gpu.context import describe  # noqa: E402
from npr_post.gpu.stylizer import Stylizer  # noqa: E402
from npr_post.io.mesh import mesh_from_arrays  # noqa: E402
from npr_post.nodes import load_pipeline  # noqa: E402

BASELINES = Path(os.environ.get("NPR_POST_BASELINES", Path(__file__).resolve().parents[2] / "shared" / "baselines"))


def import_baselines():
    if not (BASELINES / "naive.py").is_file():
        sys.exit(f"skipped: the baselines are not at {BASELINES} (set NPR_POST_BASELINES)")
    sys.path.insert(0, str(BASELINES))
    import naive

    return naive


def sphere(naive, triangles: int):
    """The baselines' sphere as our Mesh, and our camera with the baselines' framing."""
    vertices, faces, _ = naive.uv_sphere(triangles)
    mesh = mesh_from_arrays(vertices[:, :3], faces, normals=vertices[:, 3:6], uvs=vertices[:, 6:8], name="sphere")
    return mesh


def interleaved(functions: dict, rounds: int) -> dict[str, list[float]]:
    """{name: [ms per round]}; two warm-up rounds (a mesh's contour candidates are built on its
    second frame), the order rotated every round."""
    names = list(functions)
    for _ in range(2):
        for name in names:
            functions[name]()
    samples = {name: [] for name in names}
    for index in range(rounds):
        order = names[index % len(names):] + names[:index % len(names)]
        for name in order:
            start = time.perf_counter()
            functions[name]()
            samples[name].append((time.perf_counter() - start) * 1e3)
    return samples


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="1920x1080")
    parser.add_argument("--triangles", type=int, default=100_000)
    parser.add_argument("--pipelines", default="comic,technical,sketch")
    parser.add_argument("--rounds", type=int, default=12)
    parser.add_argument("--stages", action="store_true", help="also time each stage with ctx.finish() between")
    parser.add_argument("--read", choices=("rgba8", "float"), default="rgba8",
                        help="read the colour back as 8-bit sRGB (what a PNG stores, as A reads RGBA8) or float")
    args = parser.parse_args()
    naive = import_baselines()
    size = parse_size(args.size)

    stylizer = Stylizer()
    ctx = stylizer.ctx
    print(describe(ctx), f"| load average {os.getloadavg()[0]:.2f} | {os.cpu_count()} CPUs")
    baseline = naive.NaivePipeline(ctx, size=size, triangles=args.triangles)
    mesh = sphere(naive, args.triangles)
    gpu_mesh = stylizer.upload_mesh(mesh)  # once, as A uploads its sphere once
    camera = orbit_camera([0, 0, 0], 1.0, size=size, azimuth=0, elevation=0, distance=3, fov_y=40)
    light = (1.0, 1.0, 1.0)

    encoded = {"color"} if args.read == "rgba8" else set()

    def ours(pipeline):
        width = "2" if "silhouette" in pipeline.sources() else None

        def frame():
            with stylizer.render(gpu_mesh, camera, light, width) as gpu:
                stylizer.run(pipeline, gpu, names={"color"}, encoded=encoded)
        return frame

    def ours_gbuffer():
        with stylizer.render(gpu_mesh, camera, light, None):
            ctx.finish()

    functions = {"A frame": baseline.frame, "A G-buffer": baseline.gbuffer_only, "our G-buffer": ours_gbuffer}
    for name in args.pipelines.split(","):
        functions[name] = ours(load_pipeline(name))
    samples = interleaved(functions, args.rounds)
    print(f"\n{size[0]}x{size[1]}, {mesh.triangle_count:,} triangles, {args.rounds} interleaved rounds; "
          "median ms (min-max); ratio = median of per-round ratios")
    for name, values in samples.items():
        against = "A G-buffer" if name == "our G-buffer" else "A frame"
        ratio = statistics.median(o / a for o, a in zip(values, samples[against]))
        tail = "" if name.startswith("A ") else f"   {ratio:.2f} x {against}"
        print(f"  {name:<14} {statistics.median(values):8.1f} ({min(values):.1f}-{max(values):.1f}){tail}")

    if args.stages:
        print("\nA's stages (ms):", {k: round(v, 1) for k, v in baseline.frame_staged().items()})
        for name in args.pipelines.split(","):
            print(f"{name} stages (ms):", {k: round(v, 1) for k, v in stage_times(stylizer, mesh, camera, light,
                                                                               load_pipeline(name)).items()})
    gpu_mesh.release()
    baseline.release()


def stage_times(stylizer, mesh, camera, light, pipeline) -> dict[str, float]:
    """One frame with ctx.finish() after each stage (a little above the frame's own time)."""
    ctx = stylizer.ctx
    gpass = stylizer.device.gbuffer_pass
    times: dict[str, float] = {}
    with gpass.upload(mesh) as gpu_mesh:
        for _ in range(3):  # the first round compiles, the second builds the contour candidates
            ctx.finish()
            start = time.perf_counter()
            gpu = gpass.draw(gpu_mesh, camera, light, None)
            ctx.finish()
            times["gbuffer"] = (time.perf_counter() - start) * 1e3
            gpu.release()
            if "silhouette" in pipeline.sources():
                start = time.perf_counter()
                gpu = gpass.draw(gpu_mesh, camera, light, line_width_pixels("2", camera.height))
                ctx.finish()
                times["gbuffer + silhouette"] = (time.perf_counter() - start) * 1e3
            else:
                gpu = gpass.draw(gpu_mesh, camera, light, None)
            with gpu:
                with stylizer.executor.run(pipeline.plan(), gpu, timings=times):
                    pass
                start = time.perf_counter()
                stylizer.run(pipeline, gpu, names={"color"})
                times["whole run + read-back"] = (time.perf_counter() - start) * 1e3
    return times


if __name__ == "__main__":
    main()
