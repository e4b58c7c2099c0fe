"""Shared fixtures: one GL context for every GPU test, a clean GL error state
before and after each of them, the CLI, and ../shared/data when it is there."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
SHARED_DATA = Path(os.environ.get("NPR_POST_SHARED_DATA", REPO.parent / "shared" / "data"))


@pytest.fixture(scope="session")
def _session_context():
    from npr_post.gpu.context import get_context

    return get_context()


@pytest.fixture
def ctx(_session_context):
    """The process-wide context; the test fails if it leaves a GL error behind."""
    assert _session_context.error == "GL_NO_ERROR", "a previous test left a GL error"
    yield _session_context
    assert _session_context.error == "GL_NO_ERROR"


@pytest.fixture(scope="session")
def _session_device(_session_context):
    from npr_post.gpu.device import GpuDevice

    device = GpuDevice(_session_context)
    yield device
    device.close()


@pytest.fixture
def device(ctx, _session_device):
    """The session's GpuDevice (programs compiled once for the whole suite); the test fails
    if it leaves a GL error or a texture checked out of the pool."""
    live = _session_device.pool.live
    yield _session_device
    assert _session_device.pool.live == live, "a test left textures checked out of the pool"


@pytest.fixture
def shared_data() -> Path:
    if not SHARED_DATA.is_dir():
        pytest.skip(f"shared test data not found at {SHARED_DATA} (set NPR_POST_SHARED_DATA)")
    return SHARED_DATA


@pytest.fixture
def cli(capfd, ctx):
    """Run `npr-post ARGS…` in this process; returns (exit code, stdout, stderr)."""
    from npr_post.cli import main

    def run(*args):
        capfd.readouterr()
        code = main([str(a) for a in args])
        out, err = capfd.readouterr()
        return code, out, err

    return run


def run_subprocess(*args, env=None, timeout=120):
    """Run the real `python -m npr_post` entry point in a child process."""
    full_env = dict(os.environ, **(env or {}))
    return subprocess.run([sys.executable, "-m", "npr_post", *map(str, args)], capture_output=True, text=True,
                          env=full_env, timeout=timeout)


def assert_one_line_error(code: int, err: str, expected_code: int, fragment: str = "") -> None:
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == expected_code, f"exit {code}, stderr: {err}"
    assert len(lines) == 1, f"expected one line on stderr, got: {err!r}"
    assert lines[0].startswith("npr-post: error: "), lines[0]
    assert "Traceback" not in err
    assert fragment.lower() in lines[0].lower(), lines[0]
