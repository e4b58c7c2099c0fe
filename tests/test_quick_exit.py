"""`npr-post`'s quick exit (cli.entry): the exit code, everything written to stdout and stderr,
the atexit handlers and the GL context's release all still happen; with another thread alive
it exits the ordinary way."""

from __future__ import annotations

import os
import subprocess
import sys

from npr_post.graph.pipeline import bundled_pipelines


def _child(script: str, tmp_path, *args):
    # (stdout block-buffered, as on most machines: this one sets PYTHONUNBUFFERED)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    return subprocess.run([sys.executable, "-c", script, str(tmp_path), *args], capture_output=True, text=True,
                          timeout=120, env=env)


QUICK = """
import atexit, os, sys
from pathlib import Path
from npr_post import cli
folder = Path(sys.argv[1])
atexit.register(lambda: (folder / "atexit-ran").write_text("yes"))
real_exit = os._exit
def spy(code):
    (folder / "quick").write_text(str(code))
    real_exit(code)
os._exit = spy
sys.argv = ["npr-post", *sys.argv[2:]]
cli.entry()
"""


def test_a_quick_exit_keeps_the_code_the_output_and_the_atexit_handlers(tmp_path):
    result = _child(QUICK, tmp_path, "pipelines")  # (a command that leaves its output in the buffer)
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "quick").read_text() == "0"  # it did exit quickly
    assert (tmp_path / "atexit-ran").read_text() == "yes"
    listed = result.stdout.splitlines()
    assert len(listed) == len(bundled_pipelines()) and all(line.split()[0] in bundled_pipelines() for line in listed)


def test_a_quick_exit_keeps_an_error_code_and_its_line(tmp_path):
    result = _child(QUICK, tmp_path, "stylize", str(tmp_path / "missing.exr"), "-p", "comic", "-o",
                    str(tmp_path / "out.png"))
    assert (tmp_path / "quick").read_text() == str(result.returncode) and result.returncode != 0
    assert result.stderr.startswith("npr-post: error:") and len(result.stderr.splitlines()) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["atexit-ran", "quick"]  # no output, no temporary


def test_a_run_that_made_a_gl_context_exits_quickly_and_writes_its_file(tmp_path):
    result = _child(QUICK, tmp_path, "render", "spot", "-o", str(tmp_path / "gb.exr"), "--size", "64x48")
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "quick").read_text() == "0" and (tmp_path / "gb.exr").stat().st_size > 0


def test_with_another_thread_alive_the_exit_is_the_ordinary_one(tmp_path):
    script = QUICK.replace("cli.entry()", "import threading, time\n"
                           "threading.Thread(target=time.sleep, args=(0.3,)).start()\ncli.entry()")
    result = _child(script, tmp_path, "pipelines")
    assert result.returncode == 0 and "comic" in result.stdout
    assert not (tmp_path / "quick").exists() and (tmp_path / "atexit-ran").read_text() == "yes"


def test_with_stdout_or_stderr_closed_the_exit_code_stays(tmp_path):
    for redirect in (">&-", "2>&-"):
        command = f"{sys.executable} -m npr_post pipelines {redirect}"
        result = subprocess.run(["sh", "-c", command], capture_output=True, text=True, timeout=120)
        assert result.returncode == 0 and "Traceback" not in result.stderr, (redirect, result.stderr)
