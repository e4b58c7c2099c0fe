"""Node and pipeline timings at 1080p, from a G-buffer already on the GPU, and end to end.

    python benchmarks/bench_nodes.py [--size 1920x1080] [--runs 15] [--only ink,paper,...]

Reported as medians with the interquartile range, after warm-up (so program
compilation is excluded and reported apart):
  - each node type alone (a one-node pipeline fed from the G-buffer),
  - each bundled pipeline (G-buffer on the GPU → colour output on the GPU),
  - the same plus the read-back of the colour output,
  - both sides of check-edges (the GPU edge node and its OpenCV twin),
  - end to end: read a G-buffer EXR, upload, run, read back, write the PNG.
The baseline in the same process is a trivial full-screen pass that fetches one
RGBA32F texture and writes one (the floor any node pays on this machine).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import parse_size, spot_on_gpu, summary, timed  # noqa: E402

from npr_post.core.errors import InputError  # noqa: E402
from npr_post.io.gbuffer_file import read_gbuffer, write_gbuffer  # noqa: E402
from npr_post.gpu.stylizer import render_gbuffer  # noqa: E402
from npr_post.io.images import write_output  # noqa: E402
from npr_post.nodes import REGISTRY  # noqa: E402
from npr_post.graph.pipeline import bundled_pipelines  # noqa: E402
from npr_post.nodes import load_pipeline, parse_pipeline  # noqa: E402

TRIVIAL = """
#version 450 core
in vec2 uv;
uniform sampler2D source;
out vec4 color;
void main() { color = texture(source, uv) * 0.5; }
"""


def single_node(type_name: str):
    """The node alone on its declared example wiring (NodeType.example). spot's render has no
    beauty (a foreign file's role): a colour input wired to it reads a toon node's colour instead,
    timed as its own pass before the node's (a sampled input starts a new pass)."""
    text = REGISTRY[type_name].example_toml()
    if '"gbuffer.beauty"' not in text:
        return parse_pipeline(text)
    return parse_pipeline(text.replace('"gbuffer.beauty"', '"shade.color"')
                          + '\n[nodes.shade]\ntype = "toon"\ninputs = { ndotl = "gbuffer.ndotl" }\n')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="1920x1080")
    parser.add_argument("--runs", type=int, default=15)
    parser.add_argument("--only", default="", help="comma-separated node types and pipelines to time (the "
                        "trivial pass too; check-edges only when comic is named)")
    args = parser.parse_args()
    only = {name for name in args.only.split(",") if name}

    def wanted(name: str) -> bool:
        return not only or name in only
    width, height = parse_size(args.size)
    ctx, stylizer, gpu, mesh, camera = spot_on_gpu((width, height), "2")

    from npr_post.core.resources import shader_source

    trivial = ctx.program(vertex_shader=shader_source("fullscreen.vert"), fragment_shader=TRIVIAL)
    trivial["clip_depth"].value = 0.0
    trivial_vao = ctx.vertex_array(trivial, [])
    target = ctx.texture((width, height), 4, dtype="f4")
    target_fbo = ctx.framebuffer([target])
    source = gpu.roles["normal"].texture

    def trivial_pass():
        target_fbo.use()
        source.use(0)
        trivial_vao.render(vertices=3)
        ctx.finish()

    base = timed(trivial_pass, args.runs)
    floor = statistics.median(base)
    print(f"\nat {width}x{height}, {args.runs} runs (median, IQR); ratio = time / trivial pass")
    print(f"{'trivial pass (1 RGBA32F in, 1 out)':<44}{summary(base)}")

    def gpu_only(pipeline):
        def run():
            with stylizer.executor.run(pipeline.plan(), gpu):
                ctx.finish()
        return run

    def skipped(pipeline) -> str | None:
        """Why a pipeline cannot run on the rendered G-buffer (a role only a foreign file has)."""
        try:
            gpu_only(pipeline)()
        except InputError as error:
            return str(error)
        return None

    for type_name in filter(wanted, REGISTRY):
        pipeline = single_node(type_name)
        start = time.perf_counter()
        if (reason := skipped(pipeline)) is not None:
            print(f"{'node ' + type_name:<44}skipped: {reason}")
            continue
        first = (time.perf_counter() - start) * 1e3
        samples = timed(gpu_only(pipeline), args.runs)
        label = 'node ' + type_name + (' (after toon)' if 'shade' in pipeline.nodes else '')
        print(f"{label:<44}{summary(samples)}  x{statistics.median(samples) / floor:.1f}"
              f"  (first run with compilation {first:.0f} ms)")

    for name in filter(wanted, bundled_pipelines()):
        pipeline = load_pipeline(name)
        if (reason := skipped(pipeline)) is not None:
            print(f"{'pipeline ' + name:<44}skipped: {reason}")
            continue
        samples = timed(gpu_only(pipeline), args.runs)
        readback = timed(lambda: stylizer.run(pipeline, gpu, names={"color"}), args.runs)
        print(f"{'pipeline ' + name + ' (GPU only)':<44}{summary(samples)}  x{statistics.median(samples) / floor:.1f}")
        print(f"{'pipeline ' + name + ' + read-back':<44}{summary(readback)}")

    from npr_post.tools.check_edges import check_edges

    samples_gpu, samples_cpu = [], []
    for _ in range(max(3, args.runs // 3) if wanted("comic") else 0):
        report, _, _ = check_edges(stylizer, load_pipeline("comic"), gpu)
        samples_gpu.append(report["gpu_ms"])
        samples_cpu.append(report["cpu_ms"])
    if samples_gpu:
        print(f"{'check-edges: GPU edge node + read-back':<44}{summary(samples_gpu)}")
        print(f"{'check-edges: OpenCV twin (cv2.Sobel + widen)':<44}{summary(samples_cpu)}  f1 {report['f1']:.4f}")

    with tempfile.TemporaryDirectory() as folder:
        exr = Path(folder) / "spot.exr"
        write_gbuffer(render_gbuffer(mesh, camera, device=stylizer.device), exr)
        for name in filter(wanted, bundled_pipelines()):
            pipeline = load_pipeline(name)
            if skipped(pipeline) is not None:
                continue

            def end_to_end():
                gbuffer = read_gbuffer(exr)
                uploaded = stylizer.upload(gbuffer)
                images = stylizer.run(pipeline, uploaded, names={"color"})
                write_output(Path(folder) / "out.png", images["color"], pipeline.output_format("color"), color=True)
                uploaded.release()

            samples = timed(end_to_end, max(3, args.runs // 3), warmup=1)
            print(f"{'end to end EXR -> ' + name + ' -> PNG':<44}{summary(samples)}")
    stylizer.close()
    assert ctx.error == "GL_NO_ERROR", ctx.error


if __name__ == "__main__":
    main()
