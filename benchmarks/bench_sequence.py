"""A shot, not a frame: a 24-frame 1080p G-buffer sequence through `comic`, four ways.

  sequence   one `npr-post stylize gb.####.exr -p comic -o c.####.png --force` process
  per-frame  one `npr-post stylize gb.NNNN.exr …` process per frame (what a shot cost before)
  workers    the sequence with `--workers 2`
  dask       the sequence with `--scheduler` on a 2-worker LocalCluster (started before, not timed)
  floor      in this process: decode each EXR (OpenEXR, every channel, on its thread pool as
             npr_post does) and encode and write the PNG the sequence wrote for it (OpenCV) —
             no GPU work, no start-up, no copies

Every way writes the same frames (checked byte for byte against the sequence's). Rounds are
interleaved; medians over rounds and the median of per-round ratios. Then where the time of
one frame goes (the sequence's --json stage medians) and whether OpenEXR's decode and
OpenCV's PNG encode release the GIL (four files in one thread against two threads).

The input is a 24-frame turntable of spot rendered by `npr-post render` first (not timed):
every texel stored, as Blender writes its EXRs, or with `--autocrop` only the box around the
model (the data window Arnold's and Nuke's autocrop write), which decodes in proportion.

    python benchmarks/bench_sequence.py [--size 1920x1080] [--frames 24] [--rounds 3] [--autocrop]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

NPR_POST = [sys.executable, "-m", "npr_post"]


def run(args) -> tuple[float, str, float]:
    """(wall seconds, stdout, CPU seconds: user + sys of the child and everything it started)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    result = subprocess.run(args, check=True, capture_output=True, text=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, result.stdout, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def decode(path: Path):
    import OpenEXR

    with OpenEXR.File(str(path), separate_channels=True) as exr:
        return [channel.pixels for channel in exr.parts[0].channels.values()]


def encode(image, path: Path) -> None:
    import cv2

    ok, data = cv2.imencode(".png", image)
    path.write_bytes(data.tobytes())


def _seconds(function, *args) -> float:
    start = time.perf_counter()
    function(*args)
    return time.perf_counter() - start


def threads_versus_one(function, items, repeats: int = 3) -> tuple[float, float]:
    """(seconds in one thread, seconds in two threads) for function over items: medians of
    `repeats` interleaved rounds after one untimed round. (Timed once and cold, four 1080p
    decodes took 1.4–1.6× longer in two threads than in one; after a round, about half as
    long. Each decode allocates about 140 MB: the first round's page faults, not the GIL.)"""
    for item in items:
        function(item)
    ones, twos = [], []
    with ThreadPoolExecutor(2) as pool:
        for _ in range(repeats):
            ones.append(_seconds(lambda: [function(item) for item in items]))
            twos.append(_seconds(lambda: list(pool.map(function, items))))
    return statistics.median(ones), statistics.median(twos)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="1920x1080")
    parser.add_argument("--frames", type=int, default=24)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--no-dask", action="store_true", help="skip the LocalCluster run")
    parser.add_argument("--autocrop", action="store_true", help="render the input with render --autocrop")
    args = parser.parse_args()
    import cv2
    import numpy as np

    import OpenEXR

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from common import byte_compile_npr_post

    byte_compile_npr_post()  # the per-frame processes start as an installed package's would

    # The floor decodes as npr_post does: on OpenEXR's pool, one thread per core (io/exr/decode.py).
    threads = min(len(os.sched_getaffinity(0)), 16)
    OpenEXR.set_global_thread_count(threads)
    n = args.frames
    work = Path(tempfile.mkdtemp(prefix="npr-bench-seq-"))
    try:
        subprocess.run(NPR_POST + ["render", "spot", "-o", str(work / "gb.####.exr"), "--frames", f"1-{n}",
                                   "--azimuth", "0:360", "--size", args.size] + ["--autocrop"] * args.autocrop,
                       check=True, capture_output=True)
        cluster = None
        if not args.no_dask:
            from distributed import LocalCluster

            cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                   host="127.0.0.1")
        ways = {
            "sequence": lambda out: NPR_POST + ["stylize", str(work / "gb.####.exr"), "-p", "comic",
                                                "-o", str(out / "c.####.png"), "--force", "--json"],
            "workers": lambda out: NPR_POST + ["stylize", str(work / "gb.####.exr"), "-p", "comic",
                                               "-o", str(out / "c.####.png"), "--force", "--workers", "2"],
        }
        if cluster is not None:
            ways["dask"] = lambda out: NPR_POST + ["stylize", str(work / "gb.####.exr"), "-p", "comic",
                                                   "-o", str(out / "c.####.png"), "--force",
                                                   "--scheduler", cluster.scheduler_address]
        times: dict[str, list[float]] = {name: [] for name in [*ways, "per-frame", "floor"]}
        stages, cpu = [], []
        reference = work / "sequence"
        for round_index in range(args.rounds):
            for name, command in ways.items():
                out = work / name
                out.mkdir(exist_ok=True)
                seconds, stdout, cpu_seconds = run(command(out))
                times[name].append(seconds)
                if name == "sequence":
                    stages.append(json.loads(stdout)["median_stage_seconds"])
                    cpu.append(cpu_seconds)
            out = work / "per-frame"
            out.mkdir(exist_ok=True)
            start = time.perf_counter()
            for frame in range(1, n + 1):
                subprocess.run(NPR_POST + ["stylize", str(work / f"gb.{frame:04d}.exr"), "-p", "comic",
                                           "-o", str(out / f"c.{frame:04d}.png")], check=True, capture_output=True)
            times["per-frame"].append(time.perf_counter() - start)
            images = [cv2.imread(str(reference / f"c.{frame:04d}.png"), cv2.IMREAD_UNCHANGED)
                      for frame in range(1, n + 1)]
            floor = work / "floor"
            floor.mkdir(exist_ok=True)
            start = time.perf_counter()
            for frame in range(1, n + 1):
                decode(work / f"gb.{frame:04d}.exr")
                encode(images[frame - 1], floor / f"c.{frame:04d}.png")
            times["floor"].append(time.perf_counter() - start)
        for name in [*ways, "per-frame"]:
            differ = [frame for frame in range(1, n + 1) if (work / name / f"c.{frame:04d}.png").read_bytes()
                      != (reference / f"c.{frame:04d}.png").read_bytes()]
            if differ:
                worst = max(int(np.abs(cv2.imread(str(work / name / f"c.{f:04d}.png"), cv2.IMREAD_UNCHANGED).astype(int)
                                       - cv2.imread(str(reference / f"c.{f:04d}.png"), cv2.IMREAD_UNCHANGED)).max())
                            for f in differ)
                print(f"WARNING: {name} frames {differ} differ from the sequence's (largest difference {worst} codes)")
        print(f"{n} frames of {args.size} spot turntable through comic"
              + (" (autocropped EXRs)" if args.autocrop else " (every texel stored)") + f", {args.rounds} rounds "
              "(frames/s, median; ratio: median of per-round ratios)")
        rates = {name: [n / t for t in samples] for name, samples in times.items()}
        for name, samples in rates.items():
            ratio = statistics.median(r / s for r, s in zip(rates["sequence"], samples))
            print(f"  {name:<10} {statistics.median(samples):6.2f} frames/s   sequence ÷ this {ratio:5.2f}×")
        print("one frame in the sequence, median stage seconds (read: hash + EXR decode, gpu: upload + run + "
              "read back, write: encode + rename + hash; read and write overlap the GPU stage):")
        for stage in stages[0]:
            print(f"  {stage:<6} {statistics.median(s[stage] for s in stages) * 1e3:7.1f} ms")
        cores = len(os.sched_getaffinity(0))
        per_frame = statistics.median(cpu) / n
        print(f"CPU of the sequence process (user + sys, start-up included): {per_frame * 1e3:.0f} ms a frame, "
              f"{statistics.median(c / t for c, t in zip(cpu, times['sequence'])):.0%} of one core over the run; "
              f"on {cores} cores a frame cannot take less than {per_frame / cores * 1e3:.0f} ms")
        exrs = [work / f"gb.{frame:04d}.exr" for frame in range(1, min(n, 4) + 1)]  # (fewer with --frames < 4)
        OpenEXR.set_global_thread_count(0)  # each decode on its caller's thread alone: does it hold the GIL?
        one, two = threads_versus_one(decode, exrs)
        print(f"GIL: {len(exrs)} EXR decodes (no OpenEXR pool) {one * 1e3:.0f} ms in one thread, {two * 1e3:.0f} ms in two "
              f"({one / two:.2f}×)")
        OpenEXR.set_global_thread_count(threads)
        decode(exrs[0])  # (warm-up, untimed)
        single = statistics.median(_seconds(decode, exrs[0]) for _ in range(3))
        print(f"one EXR decode on OpenEXR's pool of {threads} threads: {single * 1e3:.0f} ms")
        one, two = threads_versus_one(lambda i: encode(images[i], work / f"gil{i}.png"), range(len(exrs)))
        print(f"GIL: {len(exrs)} PNG encodes {one * 1e3:.0f} ms in one thread, {two * 1e3:.0f} ms in two "
              f"({one / two:.2f}×)")
        if cluster is not None:
            cluster.close()
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
