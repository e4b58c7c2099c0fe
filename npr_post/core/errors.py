"""Errors that end the command line with a documented exit code (SPEC §4).

Library code raises these; `npr_post.cli` turns them into one line on stderr
(`npr-post: error: …`) and the matching exit code. Messages say what was wrong,
where, and what to do.
"""

import os


class NprError(Exception):
    """Base class: `exit_code` is what the command line returns for it."""

    exit_code = 1


class BatchFailed(NprError):
    """Some frames of a sequence failed; the others were written (exit 1)."""

    exit_code = 1


class UsageError(NprError):
    """Bad arguments, a bad output path or a bad pipeline file (exit 2)."""

    exit_code = 2


class InputError(NprError):
    """Bad input data: a mesh, an EXR file or an image (exit 3)."""

    exit_code = 3


class GLContextError(NprError):
    """No usable OpenGL context, or a GPU failure (exit 4)."""

    exit_code = 4


def first_line(exc: BaseException) -> str:
    """The first line of an exception's message (library messages can run long)."""
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def not_a_file(path) -> str:
    """Why `path`, which is not a regular file, cannot be read as one: 'does not exist', 'is a
    folder' or 'is not a regular file' (a device, a FIFO), for a message."""
    if not os.path.exists(path):  # (follows links: a dangling one does not exist)
        return "does not exist"
    return "is a folder, not a file" if os.path.isdir(path) else "is not a regular file"
