"""The one way the package opens a file a user names: presets, node parameter files, checkpoints,
search spaces, run files.

Only a regular file is opened, and it is looked at before it is opened for reading: a directory,
a FIFO (opening it would wait for a writer for ever), a device such as ``/dev/zero`` (reading it
never ends), a socket or a symlink loop is refused with a line that says what the path is.  What
is read is bounded before anything is parsed: a file larger than its limit is refused from its
size alone, and reading stops one byte past the limit even if the file grows meanwhile.
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path
from typing import BinaryIO

KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
         (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
         (stat.S_ISSOCK, "a socket"))


def kind_of(mode: int) -> str:
    """What a file of ``mode`` is, in words (``a directory``, ``a FIFO (named pipe)``, ...)."""
    for test, name in KINDS:
        if test(mode):
            return name
    return "a regular file" if stat.S_ISREG(mode) else "not a regular file"


def _problem(exc: OSError) -> str:
    if exc.errno == errno.ENOENT:
        return "does not exist"
    if exc.errno == errno.ELOOP:
        return "is a symlink loop (too many levels of symbolic links)"
    if exc.errno == errno.ENOTDIR:
        return "does not exist (a part of the path is a file, not a folder)"
    return f"cannot be read ({exc.strerror or exc})"


def describe(path: str | os.PathLike) -> str:
    """What is at ``path``, in words: ``is a file``, ``is a FIFO (named pipe)``, ``does not
    exist``, ``is a symlink loop ...``."""
    try:
        st = os.stat(path)
    except OSError as exc:
        return _problem(exc)
    return "is a file" if stat.S_ISREG(st.st_mode) else f"is {kind_of(st.st_mode)}"


def check_regular(path: str | os.PathLike, error: type[Exception] = ValueError,
                  what: str = "file") -> os.stat_result:
    """``os.stat(path)`` of a regular file; anything else raises ``error`` with a line saying
    what the path is.  Nothing is opened."""
    p = Path(path)
    try:
        st = os.stat(p)
    except OSError as exc:
        raise error(f"{p}: {_problem(exc)}; expected a {what}") from None
    if not stat.S_ISREG(st.st_mode):
        raise error(f"{p}: is {kind_of(st.st_mode)}, not a regular file; expected a {what}")
    return st


def open_regular(path: str | os.PathLike, limit: int, error: type[Exception] = ValueError,
                 what: str = "file") -> BinaryIO:
    """A regular file opened for binary reading, refused (``error``) if it is anything else or
    larger than ``limit`` bytes.  Opened without blocking, so a path that turns into a FIFO
    between the look and the open cannot hang the caller."""
    p = Path(path)
    st = check_regular(p, error, what)
    if st.st_size > limit:
        raise error(f"{p}: {st.st_size:,} bytes; a {what} may have at most {limit:,}")
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise error(f"{p}: {_problem(exc)}; expected a {what}") from None
    fh = os.fdopen(fd, "rb")
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode) or st.st_size > limit:  # replaced after the look
        fh.close()
        raise error(f"{p}: changed while being opened; expected a {what} of at most {limit:,}"
                    " bytes")
    os.set_blocking(fd, True)
    return fh


def read_bounded(path: str | os.PathLike, limit: int, error: type[Exception] = ValueError,
                 what: str = "file") -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes (see :func:`open_regular`)."""
    with open_regular(path, limit, error, what) as fh:
        try:
            raw = fh.read(limit + 1)
        except OSError as exc:
            raise error(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if len(raw) > limit:
        raise error(f"{path}: more than {limit:,} bytes; a {what} may have at most {limit:,}")
    return raw


def read_text(path: str | os.PathLike, limit: int, error: type[Exception] = ValueError,
              what: str = "file") -> str:
    """:func:`read_bounded`, decoded as UTF-8 (anything else is refused, not guessed)."""
    try:
        return read_bounded(path, limit, error, what).decode()
    except UnicodeDecodeError:
        raise error(f"{path}: not UTF-8 text; expected a {what}") from None
