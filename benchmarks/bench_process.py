"""`npr-post stylize X.exr -p comic -o Y.png` as a process, against the floor: a process that only
reads the same EXR (OpenEXR, every channel) and writes a PNG of the same size (OpenCV).
The floor's PNG is nearly constant (RGB 0, alpha from the first channel), so it compresses
faster than a stylised frame: the floor errs low, and the ratio against it errs high.

Both are started the same way (`python -c` / `python -m npr_post`), interleaved, N rounds;
medians and the median of per-round ratios. npr_post is byte-compiled first, as `pip install`
does: with PYTHONDONTWRITEBYTECODE set (this machine sets it) an editable checkout would
otherwise compile its ~70 modules from source in every process (about 100 ms), which the
floor's installed packages never do. The EXR is a 1080p G-buffer of the baselines'
100k-triangle sphere, written by `npr-post render` first (not timed).

    python benchmarks/bench_process.py [--size 1920x1080] [--rounds 7] [--pipeline comic]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

FLOOR = """
import sys, OpenEXR, numpy as np, cv2
exr = OpenEXR.File(sys.argv[1], separate_channels=True)
planes = [c.pixels for c in exr.parts[0].channels.values()]
h, w = planes[0].shape
rgba = np.zeros((h, w, 4), np.uint8)
rgba[..., 3] = (planes[0] * 255).clip(0, 255).astype(np.uint8)
ok, data = cv2.imencode(".png", rgba)
open(sys.argv[2], "wb").write(data.tobytes())
"""


def run(command) -> float:
    start = time.perf_counter()
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return (time.perf_counter() - start) * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="1920x1080")
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--pipeline", default="comic")
    args = parser.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_frame import import_baselines
    from common import byte_compile_npr_post

    naive = import_baselines()
    byte_compile_npr_post()
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        vertices, faces, _ = naive.uv_sphere(100_000)
        naive.write_obj(folder / "sphere.obj", vertices, faces)
        exr = folder / "sphere.exr"
        subprocess.run([sys.executable, "-m", "npr_post", "render", str(folder / "sphere.obj"), "-o", str(exr),
                        "--size", args.size, "--azimuth", "0", "--elevation", "0", "--distance", "3", "--fov", "40"],
                       check=True, stdout=subprocess.DEVNULL)
        ours = [sys.executable, "-m", "npr_post", "stylize", str(exr), "-p", args.pipeline, "-o", str(folder / "y.png")]
        floor = [sys.executable, "-c", FLOOR, str(exr), str(folder / "floor.png")]
        run(ours), run(floor)  # warm the file cache
        samples = {"stylize": [], "floor": []}
        for index in range(args.rounds):
            pair = [("stylize", ours), ("floor", floor)]
            for name, command in pair if index % 2 == 0 else pair[::-1]:
                samples[name].append(run(command))
    ratio = statistics.median(s / f for s, f in zip(samples["stylize"], samples["floor"]))
    print(f"load average {os.getloadavg()[0]:.2f}; {args.size}, {args.rounds} interleaved rounds, median ms")
    print(f"  npr-post stylize X.exr -p {args.pipeline} -o Y.png  {statistics.median(samples['stylize']):7.0f}")
    print(f"  read the EXR + write a PNG (floor)        {statistics.median(samples['floor']):7.0f}")
    print(f"  ratio {ratio:.2f} x the floor")


if __name__ == "__main__":
    main()
