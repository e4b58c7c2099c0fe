"""The allocator keeps a freed frame-sized block for the next frame instead of mapping it anew."""

from __future__ import annotations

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
