"""Crash-safe files: whole-file replacement, and append-only logs of lines.

``atomic_write`` puts the new bytes in a temporary file in the same directory, fsyncs it, renames
it over the old file (atomic on POSIX) and fsyncs the directory, so that after a crash or a power
cut a reader sees the old content or the new, never a mixture.

``AppendLog`` is a file of lines, each appended with ``write`` on an ``O_APPEND`` descriptor and
then fsynced: a process killed with SIGKILL keeps every line it finished and at worst leaves a
torn last line without its newline. ``read_lines`` reads the complete lines and hands the torn
tail back unparsed; opening an ``AppendLog`` moves that tail aside to ``NAME.torn`` and truncates
it off, so the next line starts clean. Only the standard library: the robot uses this too.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any


def atomic_write(path: str | Path, data: bytes, mode: int = 0o644) -> None:
    """Replace ``path`` with ``data`` so that a crash leaves the old or the new content, nothing else.

    A new file gets ``mode``. Raises ``OSError``; the temporary file is removed then.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, mode)
        try:
            _write_all(fd, data)
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
        dir_fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
    except OSError:
        try:
            tmp.unlink()
        except OSError:
            pass
        raise


def write_json_atomic(path: str | Path, obj: Any) -> None:
    """``atomic_write`` of ``obj`` as indented JSON with a final newline (NaN refused)."""
    atomic_write(path, (json.dumps(obj, indent=2, allow_nan=False) + "\n").encode())


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


@dataclass(frozen=True)
class Lines:
    """What ``read_lines`` found: the complete, non-blank lines (numbered from 1) and the torn tail."""

    numbered: tuple[tuple[int, bytes], ...]
    good_bytes: int      # length of the file up to and including the last newline
    torn_tail: bytes     # bytes after the last newline (a line cut by a kill), usually empty


def read_lines(path: str | Path) -> Lines:
    """Every complete line of ``path`` (none if it does not exist); the bytes after the last newline
    are reported, not split."""
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        return Lines((), 0, b"")
    cut = data.rfind(b"\n") + 1
    numbered = tuple((number, raw) for number, raw in enumerate(data[:cut].split(b"\n")[:-1], start=1)
                     if raw.strip())
    return Lines(numbered, cut, data[cut:])


class AppendLog:
    """An append-only file of lines, fsynced line by line.

    ``AppendLog(path, lines)`` takes what ``read_lines(path)`` returned (read again if None): the
    caller checks the lines before the file is touched. A torn tail is then set aside and cut off.
    """

    def __init__(self, path: str | Path, lines: Lines | None = None) -> None:
        self.path = Path(path)
        lines = read_lines(self.path) if lines is None else lines
        if lines.torn_tail:
            with open(self.path.with_name(self.path.name + ".torn"), "ab") as aside:
                aside.write(lines.torn_tail + b"\n")
            os.truncate(self.path, lines.good_bytes)
        self.torn_bytes = len(lines.torn_tail)
        self._fd: int | None = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)

    @property
    def closed(self) -> bool:
        return self._fd is None

    def append(self, line: str) -> None:
        """Write ``line`` and a newline, then fsync; ``ValueError`` once closed or for a line with a newline."""
        if self._fd is None:
            raise ValueError(f"{self.path}: log is closed")
        if "\n" in line:
            raise ValueError("a log line cannot hold a newline")
        _write_all(self._fd, (line + "\n").encode())
        os.fsync(self._fd)

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> AppendLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
