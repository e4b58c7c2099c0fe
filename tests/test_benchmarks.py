"""Every benchmark script still runs, at a tiny size, and prints its measurements: each the
line its README numbers come from, with a finite number where the measurement goes (the
numbers' values are not checked: performance is judged by the benchmarks themselves, never
by a test). A change of an interface a benchmark
uses otherwise shows only when someone next measures: bench_tune read a G-buffer role back
without filling it and raised, and bench_sequence failed with fewer than four frames."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
BASELINES = Path(os.environ.get("NPR_POST_BASELINES", BENCHMARKS.parents[1] / "shared" / "baselines"))

RUNS = {
    "bench_tune.py": ["--size", "64x36", "--settings", "2"],
    "bench_samples.py": ["--size", "64x36", "--rounds", "1", "--max-samples", "2"],
    "bench_gbuffer.py": ["--size", "64x36", "--runs", "2"],
    "bench_nodes.py": ["--size", "64x36", "--runs", "2"],
    "bench_frame.py": ["--size", "64x36", "--rounds", "1", "--triangles", "2000"],
    "bench_process.py": ["--size", "64x36", "--rounds", "1"],
    "bench_scene.py": ["--size", "64x36", "--instances", "2"],
    "bench_sequence.py": ["--size", "64x36", "--frames", "2", "--rounds", "1", "--autocrop"],
    "bench_serve.py": ["--size", "64x36", "--moves", "2"],
}
NUMBER = r"[0-9]+(?:\.[0-9]+)?"
PRINTS = {  # a line each benchmark prints, with its measurement: NUMBER where a number goes
    "bench_tune.py": [rf"one comic stylize run \(baseline\)\s+{NUMBER} ms",
                      rf"{NUMBER} settings/s; one setting costs {NUMBER} of a stylize run"],
    "bench_samples.py": [rf"--samples 2: built-in\s+{NUMBER} \(\s*{NUMBER} x N=1\)"],
    "bench_gbuffer.py": [rf"baseline\s+{NUMBER} ms .* npr_post\s+{NUMBER} ms .* speed-up x{NUMBER}"],
    "bench_nodes.py": [rf"end to end EXR -> comic -> PNG\s+{NUMBER} ms"],
    "bench_frame.py": [rf"{name}\s+{NUMBER} \({NUMBER}-{NUMBER}\)\s+{NUMBER} x A frame"
                       for name in ("comic", "technical", "sketch")],
    "bench_process.py": [rf"ratio {NUMBER} x the floor"],
    "bench_scene.py": [rf"frame\s+{NUMBER} s", rf"peak resident memory {NUMBER} GiB"],
    "bench_sequence.py": [rf"{way}\s+{NUMBER} frames/s\s+sequence ÷ this\s+{NUMBER}×"
                          for way in ("workers", "dask", "per-frame", "floor")]
                         + [rf"CPU of the sequence process .*: {NUMBER} ms a frame"],
    "bench_serve.py": [rf"event -> preview shown median {NUMBER} ms"],
}
NEED_BASELINES = {"bench_frame.py", "bench_process.py"}  # (bench_process renders the baselines' sphere)
CHROMIUM = Path("/usr/bin/chromium")


def test_every_benchmark_is_listed():
    assert sorted(RUNS) == sorted(PRINTS) == sorted(path.name for path in BENCHMARKS.glob("bench_*.py"))


@pytest.mark.parametrize("script", sorted(RUNS))
def test_the_benchmark_runs_at_a_tiny_size(script, tmp_path):
    if script in NEED_BASELINES and not (BASELINES / "naive.py").is_file():
        pytest.skip(f"the baselines {script} draws are not at {BASELINES}")
    if script == "bench_serve.py":
        pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install '.[test]')")
        pytest.importorskip("starlette", reason="the serve extra is not installed: pip install '.[serve]'")
        if not CHROMIUM.is_file():
            pytest.skip(f"no browser: {CHROMIUM} is missing (.ci/run installs it)")
    done = subprocess.run([sys.executable, str(BENCHMARKS / script), *RUNS[script]], capture_output=True, text=True,
                          timeout=300, cwd=tmp_path, env={**os.environ, "NPR_POST_BASELINES": str(BASELINES)})
    assert done.returncode == 0, done.stderr[-2000:]
    missing = [line for line in PRINTS[script] if not re.search(line, done.stdout)]
    assert not missing, f"{script} did not print {missing}:\n{done.stdout[-2000:]}"
    assert not re.search(r"\b(nan|inf)\b", done.stdout, re.IGNORECASE), done.stdout[-2000:]
