"""The batch record, `npr_post_batch.json` (SPEC §4): what every frame of a sequence run was
made from and what it wrote, so a rerun can skip the frames that are up to date.

    record = BatchRecord.load(folder)
    entry = record.frames.get(key)           # key: the frame's first output path
    record.frames[key] = {...}; record.save()   # written new, then renamed over the old

One record per output folder holds the frames of every sequence written there, keyed by
each frame's first output path, so two shots rendered into one folder keep apart. The file is
replaced whole by a rename: a kill at any moment leaves the old record or the new one, never
a mix. Two runs writing into the same folder at the same time are not supported (the last to
save wins; each frame's outputs stay whole).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

from npr_post.io.atomic import atomic_output

log = logging.getLogger("npr_post")

RECORD_NAME = "npr_post_batch.json"
FORMAT = 1
_CHUNK = 1 << 20


def file_hash(path: str | Path) -> str:
    """sha256 of a file's bytes, as 'sha256:<hex>'."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        while chunk := handle.read(_CHUNK):
            digest.update(chunk)
    return "sha256:" + digest.hexdigest()


def file_state(path: str | Path, known: dict | None = None) -> dict:
    """{'sha256', 'size', 'mtime_ns'} of a file; the hash is taken from `known` (an earlier
    state) when size and modification time are unchanged, as make and rsync judge."""
    stat = os.stat(path)
    if known and known.get("size") == stat.st_size and known.get("mtime_ns") == stat.st_mtime_ns:
        digest = known["sha256"]
    else:
        digest = file_hash(path)
    return {"sha256": digest, "size": stat.st_size, "mtime_ns": stat.st_mtime_ns}


def same_file(path: str | Path, recorded: dict | None) -> bool:
    """Whether the file at `path` still has the recorded content."""
    if not recorded or not os.path.isfile(path):
        return False
    try:
        return file_state(path, recorded)["sha256"] == recorded.get("sha256")
    except OSError:
        return False


@dataclass
class BatchRecord:
    path: Path
    frames: dict[str, dict] = field(default_factory=dict)
    # key → (entry, its JSON line): each frame's entry is serialised once, not at every save
    # (a 1000-frame record took 45 ms to dump, after each frame: quadratic over a shot).
    _lines: dict[str, tuple[dict, str]] = field(default_factory=dict, repr=False, compare=False)

    @staticmethod
    def load(folder: str | Path) -> "BatchRecord":
        """The folder's record; an unreadable or foreign one is ignored with a warning (its
        frames are then redone, and it is replaced when the batch saves), never a reason to stop."""
        path = Path(folder) / RECORD_NAME
        if not path.exists():
            return BatchRecord(path)
        try:
            data = json.loads(path.read_text())
            if not isinstance(data, dict) or data.get("format") != FORMAT or not isinstance(data.get("frames"), dict):
                raise ValueError("not an npr_post batch record of this format")
            frames = {key: entry for key, entry in data["frames"].items() if isinstance(entry, dict)}
        except (OSError, ValueError, UnicodeDecodeError) as exc:
            log.warning("warning: ignoring the batch record '%s' (%s); its frames will be redone", path, exc)
            return BatchRecord(path)
        return BatchRecord(path, frames)

    def save(self) -> None:
        """Write the record new, one frame a line, and rename it over the old one."""
        lines = []
        for key in sorted(self.frames):
            entry = self.frames[key]
            cached = self._lines.get(key)
            if cached is None or cached[0] is not entry:  # (a frame recorded again: a new entry)
                cached = self._lines[key] = (entry, f" {json.dumps(key)}: {json.dumps(entry)}")
            lines.append(cached[1])
        text = f'{{"format": {FORMAT}, "frames": {{\n' + ",\n".join(lines) + "\n}}"
        with atomic_output(self.path) as temp:
            with open(temp, "w") as handle:
                handle.write(text + "\n")
                handle.flush()
                os.fsync(handle.fileno())  # the new record is on disk before it replaces the old
