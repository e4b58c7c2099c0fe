"""Safe output files: written under a temporary name in the same folder, then
renamed into place, and never over one of the command's inputs (SPEC §4)."""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

from npr_post.core.errors import UsageError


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
    """Everything knowable about an output path before any work: not an input, not a
    folder, and in a folder that exists."""
    output = Path(output)
    check_not_input(output, inputs)
    folder = output.parent if str(output.parent) else Path(".")
    if not folder.is_dir():
        raise UsageError(f"cannot write '{output}': folder '{folder}' does not exist")


@contextmanager
def atomic_output(path: str | Path, inputs=()):
    """Yield a temporary path next to `path`; rename it to `path` if the block succeeds.

    On any failure the temporary file is removed and `path` is left as it was.
    """
    path = Path(path)
    check_not_input(path, inputs)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise UsageError(f"cannot write '{path}': folder '{folder}' does not exist")
    try:
        fd, temp_name = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".partial{path.suffix}", dir=folder)
    except OSError as exc:
        raise UsageError(f"cannot write in '{folder}': {exc.strerror}") from None
    os.close(fd)
    temp = Path(temp_name)
    try:
        yield temp
        # mkstemp makes the file private (0600); give it the permissions a plain open() would.
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(temp, 0o666 & ~umask)
        os.replace(temp, path)
    except OSError as exc:
        temp.unlink(missing_ok=True)
        raise UsageError(f"cannot write '{path}': {exc.strerror or exc}") from exc
    except BaseException:
        temp.unlink(missing_ok=True)
        raise
