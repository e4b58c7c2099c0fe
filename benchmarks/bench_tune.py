"""Tuning throughput: settings per second at 1080p, against one plain stylize run in the same process.

    python benchmarks/bench_tune.py [--size 1920x1080] [--settings 40]

A sweep of `edges.depth_threshold` × `edges.normal_threshold` over spot's G-buffer, scored
against the silhouette. Per setting it reruns only what the edges output needs — the edge
node's threshold-and-widen pass; the parameter-free gradient pass runs once — plus the
read-back and the score. The baseline is one full `comic` run (all nodes, colour read back).
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import parse_size, spot_on_gpu, summary, timed  # noqa: E402

from npr_post.gpu.textures import read_value  # noqa: E402
from npr_post.nodes import load_pipeline  # noqa: E402
from npr_post.tools.tune import parse_sweeps, run_sweeps  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="1920x1080")
    parser.add_argument("--settings", type=int, default=40)
    args = parser.parse_args()
    width, height = parse_size(args.size)
    ctx, stylizer, gpu, _, _ = spot_on_gpu((width, height), "1px")
    reference = read_value(gpu.complete().roles["silhouette"], "float")  # (filled outside its box first)
    pipeline = load_pipeline("comic")

    full = timed(lambda: stylizer.run(pipeline, gpu, names={"color"}), 5, warmup=1)
    print(f"\nat {width}x{height}")
    print(f"{'one comic stylize run (baseline)':<40}{summary(full)}")

    columns = max(1, int(math.sqrt(args.settings / 2)))
    rows = max(1, args.settings // columns)
    sweeps = parse_sweeps([f"edges.depth_threshold=0.02:0.4:{rows}:log", f"edges.normal_threshold=20:80:{columns}"],
                          pipeline)
    run_sweeps(stylizer, pipeline, gpu, sweeps[:1], reference, "silhouette", drop_silhouette=True)  # compile
    start = time.perf_counter()
    result = run_sweeps(stylizer, pipeline, gpu, sweeps, reference, "silhouette", drop_silhouette=True)
    seconds = time.perf_counter() - start
    per_setting = [row["total_ms"] for row in result.rows]
    count = len(result.rows)
    print(f"{'per tuning setting (edges + score)':<40}{summary(per_setting)}")
    print(f"{count} settings in {seconds:.2f} s: {count / seconds:.1f} settings/s; "
          f"one setting costs {statistics.median(per_setting) / statistics.median(full):.2f} of a stylize run")
    stylizer.close()


if __name__ == "__main__":
    main()
