"""Frame sequences (SPEC §4): frame patterns in paths, `--frames` ranges, camera ranges.

    >>> pattern = FramePattern.find("shot/gb.####.exr")
    >>> pattern.path(12)
    'shot/gb.0012.exr'
    >>> parse_frames("1-5x2,10")
    [1, 3, 5, 10]
    >>> Ramp((0.0,), (360.0,)).at(6, 24)      # frame k of n takes the value at k / n
    90.0

Patterns: `####` (Nuke/Houdini: as many digits as '#', zero-padded), `%04d` or `%d` (printf)
and `$F4` or `$F` (Houdini). A path may hold the same pattern more than once (every one takes
the frame number); two different patterns in one path are refused. Frame numbers are whole
and not negative; a number wider than the padding is written in full, as Nuke does.
"""

from __future__ import annotations

import glob
import re
from dataclasses import dataclass
from pathlib import Path

from npr_post.core.errors import UsageError

MAX_FRAMES = 100_000  # a --frames selection longer than this is a typing mistake, not a shot
MAX_FRAME_NUMBER = 10**9

_TOKEN = re.compile(r"#+|%0\dd|%d|\$F\d?")  # %04d zero-padded (so "my%20drawing" holds no token)


@dataclass(frozen=True)
class FramePattern:
    """A path with a frame token: `text` as given, `token` the pattern, `width` its padding."""

    text: str
    token: str
    width: int

    @staticmethod
    def find(text: str) -> "FramePattern | None":
        """The path's frame pattern, or None when it has none."""
        tokens = {match.group(0) for match in _TOKEN.finditer(text)}
        if not tokens:
            return None
        if len(tokens) > 1:
            raise UsageError(f"'{text}' holds more than one kind of frame pattern ({', '.join(sorted(tokens))}); "
                             "use one, e.g. ####")
        token = tokens.pop()
        if token.startswith("#"):
            width = len(token)
        elif token.startswith("%"):
            width = int(token[2:-1] or 0)
        else:
            width = int(token[2:] or 0)
        if width > 9:
            raise UsageError(f"'{text}': frame padding of {width} digits; at most 9")
        return FramePattern(text, token, width)

    def path(self, frame: int) -> str:
        """The path of one frame: the token replaced by the zero-padded frame number."""
        return self.text.replace(self.token, f"{frame:0{self.width}d}")

    def on_disk(self) -> list[int]:
        """The frame numbers of the files that exist and match the pattern exactly (a name that
        the pattern would not write, such as 12 for ####, is not a frame of it)."""
        parts = self.text.split(self.token)
        wildcard = "*".join(glob.escape(part) for part in parts)
        exact = re.compile("(\\d+)".join(re.escape(part) for part in parts) + "$")
        frames = set()
        for found in glob.glob(wildcard):
            match = exact.match(found)
            if match and len(set(match.groups())) == 1:
                frame = int(match.group(1))
                if self.path(frame) == found:
                    frames.add(frame)
        return sorted(frames)


def parse_frames(text: str) -> list[int]:
    """`--frames`: `N`, `A-B`, `A-BxS` (every S-th from A) and commas between them, e.g.
    `1-240x2,300`. Sorted, each frame once."""
    frames: set[int] = set()
    for item in (part.strip() for part in text.split(",")):
        match = re.fullmatch(r"(\d{1,30})(?:-(\d{1,30})(?:x(\d{1,30}))?)?", item)
        if not match:
            raise UsageError(f"--frames '{text}': '{item}' is not N, A-B or A-BxSTEP (whole numbers, not negative)")
        first = int(match.group(1))
        last = int(match.group(2)) if match.group(2) is not None else first
        step = int(match.group(3)) if match.group(3) is not None else 1
        if max(first, last) > MAX_FRAME_NUMBER:
            raise UsageError(f"--frames '{text}': frame numbers go up to {MAX_FRAME_NUMBER:,}")
        if last < first:
            raise UsageError(f"--frames '{text}': '{item}' ends before it starts")
        if step < 1:
            raise UsageError(f"--frames '{text}': the step in '{item}' must be at least 1")
        if (last - first) // step + 1 > MAX_FRAMES:
            raise UsageError(f"--frames '{text}' chooses more than {MAX_FRAMES:,} frames")
        frames.update(range(first, last + 1, step))
        if len(frames) > MAX_FRAMES:
            raise UsageError(f"--frames '{text}' chooses more than {MAX_FRAMES:,} frames")
    return sorted(frames)


@dataclass(frozen=True)
class Ramp:
    """A value that changes over a sequence: `A:B` goes linearly from A at the first frame to B
    one frame past the last (so a 0:360 turntable loops: frame k of n is at A + (B − A)·k/n); a
    plain value stays put. For directions (`--light X,Y,Z:X,Y,Z`) each component is
    interpolated and the caller normalises."""

    start: tuple[float, ...]
    end: tuple[float, ...]

    @property
    def moves(self) -> bool:
        return self.start != self.end

    def at(self, k: int, n: int):
        """The value at frame k of n (a float, or a tuple for several components)."""
        t = k / n if n > 0 else 0.0
        value = tuple(a + (b - a) * t for a, b in zip(self.start, self.end))
        return value[0] if len(value) == 1 else value


def is_sequence(input_text: str, outputs: dict[str, str], frames_text: str | None) -> bool:
    """A sequence run: --frames, a frame pattern in an output, or one in INPUT that is not
    simply the name of an existing file ("take #2.exr" is that file)."""
    if frames_text is not None or any(FramePattern.find(str(path)) is not None for path in outputs.values()):
        return True
    return FramePattern.find(input_text) is not None and not Path(input_text).exists()
