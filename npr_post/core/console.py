"""The console the process's threads share.

OpenEXR's binding prints its warnings to the process's stdout and stderr, so decoding a file
redirects both file descriptors for as long as it runs (`npr_post.io.exr.decode.captured_output`).
Whatever another thread wrote meanwhile would land in that capture and never be seen: a
sequence decodes the next frame on a thread while the main one reports the last. `CONSOLE` keeps
them apart: the capture holds it from start to end, and each writer of ours (the log handler,
the progress lines) holds it while it writes and flushes.
"""

from __future__ import annotations

import logging
import threading

CONSOLE = threading.RLock()


class ConsoleHandler(logging.StreamHandler):
    """A StreamHandler that writes only while no decode has the console redirected. Its lock is
    CONSOLE itself: with a lock of its own, taken before CONSOLE, a thread logging while it holds
    the capture and another logging meanwhile would each wait for the other's lock."""

    def createLock(self) -> None:
        self.lock = CONSOLE

    def emit(self, record: logging.LogRecord) -> None:
        with CONSOLE:
            super().emit(record)


_held: list = []  # writers' flushes held back while a capture had the console (hold)
_held_lock = threading.Lock()


def hold(flush) -> None:
    """Have `flush()` called once the capture that has the console now ends (it then still
    holds CONSOLE, the streams back): a writer that would not wait for the console (the
    progress of a sequence's GPU stage) gets its text out as soon as the decode is done."""
    with _held_lock:
        if flush not in _held:
            _held.append(flush)


def flush_held() -> None:
    """Call what `hold` was given (the capture's end, holding CONSOLE)."""
    with _held_lock:
        flushes = _held[:]
        _held.clear()
    for flush in flushes:
        flush()
