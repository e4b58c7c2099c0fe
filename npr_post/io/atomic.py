"""Safe output files (SPEC §4): written under a temporary name in the same folder and renamed
into place, never over one of the command's inputs; several files replaced together or not
at all; temporaries removed on failure, on SIGTERM/SIGHUP/SIGINT, and — when a run was killed
outright — by the next run that writes to that folder.

    with write_batch():                       # every atomic_output inside commits together
        with atomic_output("a.png") as temp:
            temp.write_bytes(...)
        with atomic_output("b.exr") as temp:
            ...
    # both renamed into place here, or neither (and no temporary left)

Temporary names are short whatever the target's (`.npr-<host>.<pid>-<start>-<n>.partial`) and
record their owner: the host, the process id and its start time, so a later run on the same
host can tell a dead owner's files (another host's, on shared storage, are never touched).
"""

from __future__ import annotations

import contextvars
import itertools
import logging
import os
import signal
import socket
from contextlib import contextmanager
from pathlib import Path

from npr_post.core.errors import UsageError

log = logging.getLogger("npr_post")

PREFIX = ".npr-"
SUFFIX = ".partial"
_counter = itertools.count()
_batch: contextvars.ContextVar = contextvars.ContextVar("npr_post_write_batch", default=None)
_swept: set[Path] = set()


def check_not_input(output: str | Path, inputs) -> None:
    """Refuse an output path that names (or hard-links to) any input file."""
    output = Path(output)
    if output.is_dir():
        raise UsageError(f"cannot write '{output}': it is a folder; give a file name")
    for item in inputs:
        item = Path(item)
        same = output.resolve() == item.resolve()
        if not same and output.exists() and item.exists():
            same = os.path.samefile(output, item)
        if same:
            raise UsageError(f"refusing to write '{output}' over the input '{item}'; choose another output path")


def check_output(output: str | Path, inputs) -> None:
    """Everything knowable about an output path before any work: not an input, not a folder,
    in a folder that exists and can be written, a name the file system takes."""
    output = Path(output)
    folder = output.parent if str(output.parent) else Path(".")
    try:
        limit = os.pathconf(folder if folder.is_dir() else ".", "PC_NAME_MAX")
    except (OSError, ValueError):
        limit = 255
    if len(os.fsencode(output.name)) > limit:
        raise UsageError(f"cannot write '{output}': the name is longer than the {limit} bytes this file system takes")
    check_not_input(output, inputs)
    if not folder.is_dir():
        what = "is not a folder" if folder.exists() else "does not exist"
        raise UsageError(f"cannot write '{output}': '{folder}' {what}")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise UsageError(f"cannot write '{output}': folder '{folder}' is not writable")


def _start_time(pid: int) -> str | None:
    """A process's start time (clock ticks since boot), or None if there is no such process."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as handle:
            return handle.read().rsplit(b")", 1)[1].split()[19].decode()
    except (OSError, IndexError):
        return None


_HOST = "".join(c for c in socket.gethostname() if c.isalnum())[:16] or "host"
_OWNER = f"{_HOST}.{os.getpid()}-{_start_time(os.getpid()) or 0}"
_SIGNALS = {signal.SIGINT, signal.SIGTERM, signal.SIGHUP}


def temporary_name(folder: Path) -> Path:
    return folder / f"{PREFIX}{_OWNER}-{next(_counter)}{SUFFIX}"


def remove_stale_temporaries(folder: Path, again: bool = False) -> None:
    """Remove temporaries whose owner process is gone (a SIGKILL leaves them), once per folder
    and process unless `again` (a batch sweeps its folders at the end: a worker process that
    died in the meantime may have left some)."""
    folder = folder.resolve()
    if folder in _swept and not again:
        return
    _swept.add(folder)
    try:
        entries = list(folder.iterdir())
    except OSError:
        return
    for entry in entries:
        name = entry.name
        if not (name.startswith(PREFIX) and name.endswith(SUFFIX)):
            continue
        parts = name[len(PREFIX):-len(SUFFIX)].split("-")
        host, _, pid = parts[0].rpartition(".")
        if len(parts) != 3 or host != _HOST or not pid.isdigit() or _start_time(os.getpid()) is None:
            continue  # not ours to judge: another host's, or no /proc to tell the living
        if _start_time(int(pid)) == parts[1]:
            continue  # its owner is still running
        try:
            if entry.is_dir():
                for child in entry.iterdir():
                    child.unlink()
                entry.rmdir()
            else:
                entry.unlink()
            log.info("removed '%s', left by a run that was killed", entry)
        except OSError:
            pass


class WriteBatch:
    """Temporaries waiting to be renamed into place together."""

    def __init__(self):
        self.pending: list[tuple[Path, Path]] = []  # (temporary, final)

    def commit(self) -> None:
        """Rename every temporary into place, or — if one rename fails — put back every target
        already replaced (each old file is kept as a hard-linked backup until the end). The
        termination signals wait until the renames are done."""
        blocked = signal.pthread_sigmask(signal.SIG_BLOCK, _SIGNALS)
        backups: list[tuple[Path, Path]] = []  # (backup, final) of targets that existed
        done: list[Path] = []
        try:
            for temp, final in self.pending:
                if final.exists():
                    backup = temporary_name(final.parent if str(final.parent) else Path("."))
                    try:
                        os.link(final, backup)
                    except OSError:  # no hard links here (FAT, some network shares): no rollback
                        continue
                    backups.append((backup, final))
            for temp, final in self.pending:
                os.replace(temp, final)
                done.append(final)
        except BaseException as exc:
            restored = {final for _, final in backups}
            for backup, final in backups:
                if final in done:
                    os.replace(backup, final)
            for final in done:
                if final not in restored:
                    final.unlink(missing_ok=True)  # it did not exist before this run
            self.discard()
            if isinstance(exc, OSError):
                raise UsageError(f"cannot write '{exc.filename or final}': {exc.strerror or exc}") from exc
            raise
        finally:
            for backup, _ in backups:
                backup.unlink(missing_ok=True)
            self.pending = []
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)

    def discard(self) -> None:
        for temp, _ in self.pending:
            temp.unlink(missing_ok=True)
        self.pending = []


@contextmanager
def write_batch():
    """Within the block every atomic_output waits; at its end all are renamed into place,
    or, on any failure or signal, all temporaries are removed and no target is touched."""
    batch = WriteBatch()
    token = _batch.set(batch)
    try:
        yield batch
    except BaseException:
        batch.discard()
        raise
    else:
        batch.commit()
    finally:
        _batch.reset(token)


@contextmanager
def atomic_output(path: str | Path, inputs=()):
    """Yield a temporary path next to `path`; rename it to `path` if the block succeeds (at the
    end of the enclosing write_batch, if there is one).

    On any failure the temporary file is removed and `path` is left as it was.
    """
    path = Path(path)
    check_output(path, inputs)
    folder = path.parent if str(path.parent) else Path(".")
    remove_stale_temporaries(folder)
    temp = temporary_name(folder)
    batch = _batch.get()
    try:
        # Inside the clean-up's try: a signal right after the file appears (a test waits for
        # exactly that moment) must not leave it behind.
        try:
            temp.touch(mode=0o666)  # the permissions a plain open() would give, after the umask
        except OSError as exc:
            raise UsageError(f"cannot write in '{folder}': {exc.strerror}") from None
        yield temp
        if batch is not None:
            batch.pending.append((temp, path))
        else:
            os.replace(temp, path)
    except OSError as exc:
        temp.unlink(missing_ok=True)
        raise UsageError(f"cannot write '{path}': {exc.strerror or exc}") from exc
    except BaseException:
        temp.unlink(missing_ok=True)
        raise
