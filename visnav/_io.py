"""Atomic file writes: write to a temporary name beside the target, then rename.

A reader never sees a half-written file, and an existing file is only replaced once
the new content is complete. Files get the permissions any other program would give
them (``0666`` less the user's umask), not the private ``0600`` of a temporary file. An
operating-system error (permission denied, read-only file system, no space left) names
the target file, never the temporary one.
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

__all__ = [
    "FolderBusyError",
    "atomic_path",
    "check_writable",
    "current_umask",
    "file_mode",
    "folder_lock",
    "json_safe",
    "write_bytes",
    "write_json",
    "write_text",
]


def current_umask() -> int:
    """The process's umask, read without changing it where the platform allows."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    old = os.umask(0o022)  # no other way to read it: set and restore at once
    os.umask(old)
    return old


def file_mode() -> int:
    """Permission bits a new file gets: ``0o666`` less the umask."""
    return 0o666 & ~current_umask()


def _naming(exc: OSError, target: Path, tmp: Path | None = None) -> OSError:
    """The same error with the target's name in place of a temporary one."""
    if exc.errno is None or (exc.filename not in (None, str(tmp)) and tmp is not None):
        return exc
    return type(exc)(exc.errno, exc.strerror, str(target))


def check_writable(path: str | os.PathLike, *, folder: bool = False) -> Path:
    """Check, before any work, that ``path`` (a file, or with ``folder=True`` a folder)
    could be written, without creating it or any missing folder on the way.

    A probe folder is made and removed in the nearest folder that exists.

    Raises
    ------
    OSError
        The error a later write would meet (permission denied, read-only file system, a
        folder where a file is wanted or the reverse), naming ``path``.
    """
    target = Path(path)
    if folder and target.exists() and not target.is_dir():
        raise NotADirectoryError(f"{target} exists and is not a folder")
    if not folder and target.is_dir():
        raise IsADirectoryError(f"cannot write {target}: it is a directory")
    where = (target if folder else target.parent).absolute()
    while not where.exists() and where != where.parent:
        where = where.parent
    if not where.is_dir():
        raise NotADirectoryError(f"cannot write {target}: {where} is not a folder")
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".write-probe-", dir=where))
    except OSError as exc:
        raise _naming(exc, target) from None
    return target


@contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path in the target's folder; rename it onto ``path`` on success.

    The temporary file keeps the target's suffix (or ``suffix``) so that writers that
    choose a format by extension (OpenCV, matplotlib) still do the right thing. On an
    exception the temporary file is removed and ``path`` is left as it was.
    """
    target = Path(path)
    if target.exists() and target.is_dir():
        raise IsADirectoryError(f"cannot write {target}: it is a directory")
    if target.parent.exists() and not target.parent.is_dir():
        raise NotADirectoryError(f"cannot write {target}: {target.parent} is not a folder")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(
            prefix=f".{target.name}.", suffix=suffix if suffix is not None else target.suffix,
            dir=target.parent,
        )
        os.close(fd)
    except OSError as exc:
        raise _naming(exc, target) from None
    tmp = Path(tmp_name)
    try:
        yield tmp
        os.chmod(tmp, file_mode())
        os.replace(tmp, target)
    except OSError as exc:
        raise _naming(exc, target, tmp) from None
    finally:
        if tmp.exists():
            tmp.unlink()


def write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically and return the path."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically and return the path."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_json(path: str | os.PathLike, obj: Any) -> Path:
    """Write ``obj`` as indented JSON to ``path`` atomically and return the path.

    The file is always valid JSON: NaN and infinities are written as ``null``
    (see :func:`json_safe`).
    """
    text = json.dumps(json_safe(obj), indent=2, sort_keys=False, allow_nan=False, default=_json_default)
    return write_text(path, text + "\n")


def json_safe(obj: Any) -> Any:
    """``obj`` with numpy values made plain and NaN / infinities replaced by None.

    JSON has no NaN: Python's ``json`` would write the token ``NaN``, which other readers
    (browsers, ``jq``) refuse.
    """
    import math

    import numpy as np

    if isinstance(obj, np.ndarray):
        obj = obj.tolist()
    elif isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj


class FolderBusyError(RuntimeError):
    """Another process holds the lock of an output folder (see :func:`folder_lock`)."""


@contextmanager
def folder_lock(folder: str | os.PathLike, what: str) -> Iterator[Path]:
    """Hold an exclusive lock on ``folder`` (created if needed) for the ``with`` block.

    The lock is an ``flock`` on ``folder/.visnav.lock``, so it ends with the process that
    holds it, however that process ends. The file says who holds the lock; it is removed
    when the block ends (while still locked), and a run that locked a file removed under it
    in the meantime locks the new one instead, so two runs never both hold the folder. A
    process that is killed leaves the file, which the next run takes over.

    Raises
    ------
    FolderBusyError
        At once, when another process holds the lock: one sentence naming the folder and
        the run that holds it.
    """
    import fcntl

    d = Path(folder)
    path = d / ".visnav.lock"
    for _ in range(100):
        try:
            d.mkdir(parents=True, exist_ok=True)
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as exc:
            raise _naming(exc, d) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 200, 0).decode("utf-8", "replace").strip() or "another process"
            os.close(fd)
            raise FolderBusyError(f"{d} is in use by {holder}; wait for it to finish or choose "
                                  "another output folder") from None
        try:
            same = os.stat(path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)  # the holder removed this file as it finished: lock the one at the path now
    else:
        raise FolderBusyError(f"{d} is being locked and unlocked by other runs; try again")
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{what} (pid {os.getpid()}, started {time.strftime('%Y-%m-%d %H:%M:%S')})".encode(), 0)
        yield d
    finally:
        try:
            os.unlink(path)
        except OSError:
            pass  # a read-only folder keeps its lock file; the next run takes it over
        os.close(fd)


def _json_default(obj: Any) -> Any:
    # numpy scalars and arrays appear in figures and results; write them as plain JSON.
    import numpy as np

    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"object of type {type(obj).__name__} is not JSON serialisable")
