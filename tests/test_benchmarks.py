"""Every benchmark script still runs, at a tiny size (its numbers are not checked: performance is
judged by the benchmarks themselves, never by a test). A change of an interface a benchmark
uses otherwise shows only when someone next measures: bench_tune read a G-buffer role back
without filling it and raised, and bench_sequence failed with fewer than four frames."""

from __future__ import annotations

import os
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
NEED_BASELINES = {"bench_frame.py", "bench_process.py"}  # (bench_process renders the baselines' sphere)
CHROMIUM = Path("/usr/bin/chromium")


def test_every_benchmark_is_listed():
    assert sorted(RUNS) == sorted(path.name for path in BENCHMARKS.glob("bench_*.py"))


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
    assert any(unit in done.stdout for unit in (" ms", " s\n", "/s")), done.stdout[-2000:]  # (it measured something)
