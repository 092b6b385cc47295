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
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

__all__ = [
    "atomic_path",
    "check_writable",
    "current_umask",
    "file_mode",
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
    """Write ``obj`` as indented JSON to ``path`` atomically and return the path."""
    return write_text(path, json.dumps(obj, indent=2, sort_keys=False, default=_json_default) + "\n")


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
