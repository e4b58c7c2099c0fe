"""Progress of a sequence run on stderr: a bar redrawn in place on a terminal, one plain line
per frame otherwise (a log file, a farm's job output). A failed frame is always its own line.

    progress = Progress(sys.stderr)
    progress.start(total=24, skipped=3)
    progress.update(result)            # after each frame
    progress.finish()
"""

from __future__ import annotations

import sys
import threading
import time

from npr_post.core.console import CONSOLE, hold

BAR = 24  # characters


class Progress:
    def __init__(self, stream=None):
        self.stream = stream or sys.stderr
        self.terminal = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.total = self.finished = self.failed = self.skipped = 0
        self.started = 0.0
        self._drawn = False
        self._pending: list[str] = []  # what update() could not write yet: a decode had the console
        self._pending_lock = threading.Lock()  # (a log line's clear() may drain it from another thread)

    def start(self, total: int, skipped: int) -> None:
        self.total, self.skipped, self.finished = total, skipped, skipped
        self.started = time.perf_counter()
        if skipped:
            self._line(f"{skipped} of {total} frames up to date, skipped (--force redoes them)")

    def update(self, result: dict) -> None:
        self.finished += 1
        failed = result["status"] != "done"
        self.failed += failed
        ran = self.finished - self.skipped
        elapsed = time.perf_counter() - self.started
        rate = ran / elapsed if elapsed > 0 else 0.0
        left = (self.total - self.finished) / rate if rate > 0 else 0.0
        status = f"{self.finished}/{self.total} frames, {rate:.2f} frames/s, {_duration(left)} left" + (
            f", {self.failed} failed" if self.failed else "")
        # The caller is the thread that runs the GPU stage: it must not wait for the console
        # while the next frame's decode has it redirected (a whole decode, 50–200 ms a frame).
        if failed:
            self._line(f"frame {result['frame']} failed: {result.get('error', '')}", wait=False)
        if self.terminal:
            filled = round(BAR * self.finished / max(self.total, 1))
            self._write(f"\r[{'#' * filled}{'.' * (BAR - filled)}] {status}\x1b[K", wait=False)
            self._drawn = True
        elif not failed:
            self._line(f"frame {result['frame']} done in {result.get('seconds', 0.0):.2f} s ({status})", wait=False)

    def clear(self) -> bool:
        """Take the bar off its line (before another message is written there); True, so that
        it can serve as a logging filter."""
        if self._drawn:
            self._write("\r\x1b[K")
            self._drawn = False
        return True

    def finish(self) -> None:
        self._write("\n" if self._drawn else "")
        self._drawn = False

    def _line(self, text: str, wait: bool = True) -> None:
        text = "".join(c if c.isprintable() or c == " " else repr(c)[1:-1] for c in text)  # one line
        self._write(("\r\x1b[K" if self._drawn else "") + f"npr-post: {text}\n", wait)
        self._drawn = False

    def _write(self, text: str, wait: bool = True) -> None:
        """Write and flush, after what is pending, while no decode has the console redirected
        (a line written then would vanish into the decoder's capture). Without `wait`, a busy
        console keeps the text pending until the capture ends (console.hold) or the next write."""
        with self._pending_lock:
            self._pending.append(text)
        if not CONSOLE.acquire(blocking=wait):
            hold(self._flush)
            if not CONSOLE.acquire(blocking=False):  # (unless the capture ended meanwhile)
                return
        try:
            self._flush()
        finally:
            CONSOLE.release()

    def _flush(self) -> None:
        """Write what is pending (holding CONSOLE)."""
        with self._pending_lock:
            text = "".join(self._pending)
            self._pending.clear()
        if text:
            self.stream.write(text)
            self.stream.flush()


def _duration(seconds: float) -> str:
    seconds = int(round(seconds))
    if seconds < 60:
        return f"{seconds} s"
    minutes, seconds = divmod(seconds, 60)
    if minutes < 60:
        return f"{minutes} min {seconds:02d} s"
    hours, minutes = divmod(minutes, 60)
    return f"{hours} h {minutes:02d} min"
