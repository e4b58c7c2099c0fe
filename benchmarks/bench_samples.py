"""The cost of --samples N at 1080p for `comic` on spot, against doing it by hand in the same
process: render at N× the size with one sample, read the colour back (into one array made once,
the cheapest way: a fresh array a round costs its page faults) and downscale it with
cv2.resize(INTER_AREA) — the issue's baseline, which skips the encoding to straight-alpha sRGB
8-bit that the built-in path does on the GPU — and the same followed by that encoding in numpy
(`encode_srgb8`), which does the built-in path's output work. Both skip the area pass the
built-in path runs for N > 1 (a 4x-multisampled coverage draw); the built-in path resolves on
the GPU and reads back the output size only. Both draw their passes inside the bbox
(npr_post.core.bbox). For N > 1 the built-in path runs a second time without the mesh's screen
box: its area pass and every pass drawn over the whole image (the lever that box is). The mesh
is uploaded once and shared by every variant.

    python benchmarks/bench_samples.py [--size 1920x1080] [--rounds 3] [--min-samples 1] [--max-samples 4]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import parse_size  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from npr_post import Stylizer, load_mesh, load_pipeline, orbit_camera  # noqa: E402
from npr_post.gpu.context import describe  # noqa: E402
from npr_post.io.images import encode_srgb8  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="1920x1080")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--min-samples", type=int, default=1)
    parser.add_argument("--max-samples", type=int, default=4)
    args = parser.parse_args()
    width, height = parse_size(args.size)
    stylizer = Stylizer()
    print(describe(stylizer.ctx), f"| load average {os.getloadavg()[0]:.2f}")
    mesh = load_mesh("spot")
    camera = orbit_camera(*mesh.bounding_sphere(), size=(width, height), azimuth=215)
    pipeline = load_pipeline("comic")
    gpu_mesh = stylizer.upload_mesh(mesh)
    unboxed = stylizer.upload_mesh(mesh)
    unboxed.box_points = None  # no screen box: the area pass and the bbox cover the whole image

    def built_in(n, uploaded=gpu_mesh):
        def run():
            with stylizer.render(uploaded, camera, silhouette_width="2", samples=n) as gpu:
                stylizer.run(pipeline, gpu, names={"color"}, encoded={"color"})
        return run

    def by_hand(n, encode):
        big = replace(camera, width=width * n, height=height * n)
        # Read into one array made once: a fresh (N·H, N·W, 4) float32 array a round is above
        # glibc's mmap threshold, and its first touch (page faults) cost 100–350 ms at N = 2.
        colour = np.empty((big.height, big.width, 4), dtype=np.float32)
        plan = pipeline.only(["color"]).plan()

        def run():
            with stylizer.render(gpu_mesh, big, silhouette_width="2") as gpu:
                with stylizer.executor.run(plan, gpu) as outputs:
                    texture = outputs["color"].texture
                    assert texture.components == 4 and outputs["color"].swizzle == "xyzw"
                    texture.read_into(colour)
            small = cv2.resize(colour, (width, height), interpolation=cv2.INTER_AREA)
            if encode:
                encode_srgb8(small)
        return run

    print(f"\n{width}x{height}, comic on spot, {args.rounds} interleaved rounds after a warm-up; median ms")
    base = None
    for n in range(args.min_samples, args.max_samples + 1):
        functions = {"built-in": built_in(n), "by hand": by_hand(n, False), "+ encode": by_hand(n, True)}
        if n > 1:
            functions["unboxed"] = built_in(n, unboxed)
        for function in functions.values():
            function()
        samples = {name: [] for name in functions}
        for index in range(args.rounds):
            for name in (list(functions) if index % 2 == 0 else list(functions)[::-1]):
                start = time.perf_counter()
                functions[name]()
                samples[name].append((time.perf_counter() - start) * 1e3)
        ours, hand, encoded = (statistics.median(samples[name]) for name in ("built-in", "by hand", "+ encode"))
        base = base or ours
        ratio, ratio_encoded = (statistics.median(a / b for a, b in zip(samples["built-in"], samples[name]))
                                for name in ("by hand", "+ encode"))
        print(f"  --samples {n}: built-in {ours:6.0f} ({ours / base:4.1f} x N={args.min_samples})   "
              f"render {n}x + INTER_AREA "
              f"{hand:6.0f} (ratio {ratio:.2f})   + encode_srgb8 {encoded:6.0f} (ratio {ratio_encoded:.2f})")
        if "unboxed" in samples:
            boxed = statistics.median(a / b for a, b in zip(samples["built-in"], samples["unboxed"]))
            print(f"               without the mesh's box (every pass over the whole image) {statistics.median(samples['unboxed']):6.0f}"
                  f" (the box's time / this: {boxed:.2f})")
    gpu_mesh.release()
    unboxed.release()


if __name__ == "__main__":
    main()
