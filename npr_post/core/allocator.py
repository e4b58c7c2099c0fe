"""The C allocator's thresholds: a frame's big arrays reused in place, not mapped anew each time.

glibc serves a request above its mmap threshold with a fresh mapping and unmaps it when it is
freed; below it, from the heap, whose free top it hands back to the system past the trim
threshold. The mmap threshold starts at 128 KiB and rises only to the size of a mapped block
once freed, the trim threshold with it. So a frame's big arrays (a 1080p RGBA32F plane is 31.6
MiB, each decoded EXR channel 7.9 MiB, the PNG's buffers) came back as fresh pages frame after
frame, every page faulted in and cleared by the kernel, and unmapped again: system time.
With the thresholds raised once, freed blocks stay in the heap for the next frame.

Timed by hand on this project's machine (2 cores, llvmpipe), a 12-frame 1080p sequence through
comic: 3152 → 2943 ms (6 interleaved runs against the commit before), system time 1.1–1.4 →
0.4–0.5 s (the same thresholds set by GLIBC_TUNABLES, two runs each). bench_sequence.py's
24-frame numbers in the README include it. What it costs: the
process keeps up to MAX_KEPT of freed memory for reuse instead of returning it.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

M_TRIM_THRESHOLD, M_TOP_PAD, M_MMAP_THRESHOLD = -1, -2, -3  # glibc's <malloc.h>
MMAP_THRESHOLD = 32 << 20  # glibc's largest (HEAP_MAX_SIZE / 2 on 64-bit): a 1080p RGBA32F plane fits
MAX_KEPT = 1 << 30  # freed memory at the heap's top kept for reuse before any goes back
TOP_PAD = 64 << 20  # what the heap grows by past a request: fewer, larger extensions

_done: bool | None = None


def keep_freed_memory() -> bool:
    """Raise glibc's mmap and trim thresholds for this process (once); False where the C
    library is not glibc or refuses. The commands and the frame workers call it at start."""
    global _done
    if _done is None:
        _done = False
        if sys.platform.startswith("linux"):
            try:
                libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
                mallopt = libc.mallopt
            except (OSError, AttributeError):
                return False
            mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
            _done = all(mallopt(option, value) == 1 for option, value in (
                (M_MMAP_THRESHOLD, MMAP_THRESHOLD), (M_TRIM_THRESHOLD, MAX_KEPT), (M_TOP_PAD, TOP_PAD)))
    return _done
