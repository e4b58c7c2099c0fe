"""The memory budget (SPEC §4 `--max-memory`): every request is estimated before anything is
allocated, and what would not fit is refused with one line naming what to make smaller.

    >>> require(w * h * 56, "a 16000x16000 G-buffer", "choose a smaller --size", UsageError)

The limit is process-wide (the command line sets it once); the default is half the machine's
physical memory.
"""

from __future__ import annotations

import os

_limit: int | None = None


def default_limit() -> int:
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE") // 2
    except (ValueError, OSError, AttributeError):
        return 8 << 30


def limit() -> int:
    return _limit if _limit is not None else default_limit()


def set_limit(nbytes: int | None) -> None:
    global _limit
    _limit = nbytes


def parse_size(text: str) -> int:
    """'512M', '8G', '1.5GiB', '1000000' → bytes; ValueError for anything else."""
    value = text.strip().upper().removesuffix("IB").removesuffix("B")
    scale = 1
    for suffix, factor in (("K", 1 << 10), ("M", 1 << 20), ("G", 1 << 30), ("T", 1 << 40)):
        if value.endswith(suffix):
            value, scale = value[:-1], factor
            break
    number = float(value)
    if not (number > 0 and number * scale < 1 << 62):
        raise ValueError(text)
    return int(number * scale)


def show(nbytes: float) -> str:
    return f"{nbytes / (1 << 30):.1f} GiB" if nbytes >= 1 << 30 else f"{nbytes / (1 << 20):.0f} MiB"


def require(nbytes: float, what: str, remedy: str, error: type[Exception]) -> None:
    """Raise `error` when `what` would need more than the budget."""
    if nbytes > limit():
        raise error(f"{what} needs about {show(nbytes)}, over the {show(limit())} of --max-memory; {remedy}")
