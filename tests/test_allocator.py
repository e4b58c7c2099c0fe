"""The allocator keeps a freed frame-sized block for the next frame instead of mapping it anew."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

CHILD = """
import resource, sys
import numpy as np
if sys.argv[1] == "keep":
    from npr_post.core.allocator import keep_freed_memory
    assert keep_freed_memory()
def faults():
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt
plane = np.ones((1080, 1920, 4), np.float32)  # 31.6 MiB, the size of a 1080p RGBA32F plane
del plane
before = faults()
for _ in range(3):  # three frames' planes, each allocated, written and freed
    plane = np.empty((1080, 1920, 4), np.float32)
    plane.fill(1.0)
    del plane
print(faults() - before)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_a_freed_frame_sized_block_is_reused_without_page_faults():
    """Without the thresholds each new plane is a fresh mapping whose pages fault in again (8100
    4-KiB pages a plane; at least 16 where huge pages back it); with them, the freed block is
    reused and none do. The counts come from the kernel (getrusage), in child processes."""
    counts = {}
    for mode in ("default", "keep"):
        done = subprocess.run([sys.executable, "-c", CHILD, mode], capture_output=True, text=True, timeout=60)
        assert done.returncode == 0, done.stderr
        counts[mode] = int(done.stdout)
    assert counts["keep"] <= 5 and counts["default"] >= 40, counts


THREADS = """
import ctypes, glob, os, sys
if sys.argv[1] == "cli":
    import npr_post.cli  # noqa: F401
import numpy as np
found = glob.glob(os.path.join(os.path.dirname(np.__file__), "..", "numpy.libs", "*openblas*"))
library = ctypes.CDLL(found[0]) if found else None
count = getattr(library, "scipy_openblas_get_num_threads64_", None)
print(count() if count is not None else -1)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux") or (os.cpu_count() or 1) < 2,
                    reason="asks OpenBLAS how many threads it uses; needs two cores for it to use more than one")
def test_the_command_line_keeps_blas_to_one_thread():
    """OpenBLAS uses a thread per core; the command line sets OPENBLAS_NUM_THREADS=1 before numpy
    loads it (its threads spin after a product and slowed llvmpipe's next pass), unless the
    caller set it. Asked from OpenBLAS itself (numpy's wheel's scipy-openblas build)."""
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    counts = {}
    for mode in ("plain", "cli"):
        done = subprocess.run([sys.executable, "-c", THREADS, mode], capture_output=True, text=True, timeout=60, env=env)
        assert done.returncode == 0, done.stderr
        counts[mode] = int(done.stdout)
    if counts["plain"] < 0:
        pytest.skip("this numpy's BLAS is not the scipy-openblas build the test can ask")
    assert counts["cli"] == 1 < counts["plain"], counts
