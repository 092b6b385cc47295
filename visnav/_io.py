"""Atomic file writes: write to a temporary name beside the target, then rename.

A reader never sees a half-written file, and an existing file is only replaced once
the new content is complete. Files get the permissions any other program would give
them (``0666`` less the user's umask), not the private ``0600`` of a temporary file. An
operating-system error (permission denied, read-only file system, no space left) names
the target file, never the temporary one.
"""

from __future__ import annotations

import errno
import json
import os
import stat
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path
from contextlib import ExitStack
from typing import Any, Iterator, Mapping

__all__ = [
    "FolderBusyError",
    "OutputSet",
    "atomic_path",
    "check_input",
    "check_outputs",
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
    end = suffix if suffix is not None else target.suffix
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        _remove_stale_temporaries(target, end)
        fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.{os.getpid()}-", suffix=end, dir=target.parent)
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


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # another user's process: alive
        return True
    return True


def _remove_stale_temporaries(target: Path, suffix: str) -> None:
    """Remove the temporary files of ``target`` that a killed writer left behind.

    A temporary name is ``.<name>.<pid>-<random><suffix>``; one whose process no longer
    runs can never be completed (SIGKILL, a power cut), so the next write removes it.
    """
    prefix = f".{target.name}."
    try:
        names = os.listdir(target.parent)
    except OSError:
        return
    for name in names:
        if not (name.startswith(prefix) and name.endswith(suffix)):
            continue
        pid, dash, _ = name[len(prefix):].partition("-")
        if dash and pid.isdigit() and int(pid) != os.getpid() and not _pid_alive(int(pid)):
            try:
                (target.parent / name).unlink()
            except OSError:
                pass


_KINDS = {stat.S_ISFIFO: "a FIFO (named pipe)", stat.S_ISCHR: "a character device",
          stat.S_ISBLK: "a block device", stat.S_ISSOCK: "a socket"}


def check_input(path: str | os.PathLike, what: str = "input", *, folder: bool | None = False) -> Path:
    """Check that an input ``path`` names something that can be read, before reading it.

    Parameters
    ----------
    path : path-like
    what : str
        How the message names the input (``"--camera"``, ``"map"``, ...).
    folder : bool or None
        ``False``: a regular file is wanted; ``True``: a folder; ``None``: either.

    Raises
    ------
    FileNotFoundError
        A missing path, or a symbolic link to a missing file (the message says which).
    ValueError
        An empty name, a symbolic link loop, a FIFO or device (reading one would hang or
        never end), a folder where a file is wanted or the reverse.
    NotADirectoryError
        A path through a file (``file.png/x``).
    """
    text = os.fspath(path)
    if text == "":
        raise ValueError(f"{what} is an empty file name")
    p = Path(text)
    try:
        st = os.stat(p)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise ValueError(f"{what} {p} is a symbolic link loop: it never reaches a file") from None
        if exc.errno == errno.ENOTDIR:
            raise NotADirectoryError(f"{what} {p} goes through a file as if it were a folder") from None
        if exc.errno == errno.ENOENT:
            if os.path.islink(p):
                raise FileNotFoundError(f"{what} {p} is a symbolic link to {os.readlink(p)}, "
                                        "which does not exist") from None
            raise FileNotFoundError(f"{what} {p} does not exist") from None
        raise _naming(exc, p) from None
    if stat.S_ISDIR(st.st_mode):
        if folder is False:
            raise IsADirectoryError(f"{what} {p} is a folder; give a file")
        return p
    if folder is True:
        raise NotADirectoryError(f"{what} {p} is a file; give a folder")
    for test, kind in _KINDS.items():
        if test(st.st_mode):
            raise ValueError(f"{what} {p} is {kind}, not a regular file")
    return p


def _identity(p: Path) -> tuple:
    """What names one file: its device and inode when it exists, else its real path."""
    try:
        st = os.stat(p)
        return ("inode", st.st_dev, st.st_ino)
    except OSError:
        return ("path", os.path.realpath(os.path.abspath(p)))


def check_outputs(outputs: Mapping[str, Any], inputs: Mapping[str, Any] | None = None, *,
                  probe: bool = True) -> dict[str, Path]:
    """Check, before any work, that a command's outputs can be written and lose nothing.

    Refused, each with one sentence naming the options: an output with an empty name, an
    output that is a symbolic link (the write would replace the link, not its target), two
    outputs naming one file, and an output that is one of the command's inputs (the same
    file under any name: a hard link, a ``..`` path, a symbolic link to it). Then every
    output must be writable (:func:`check_writable`).

    Parameters
    ----------
    outputs, inputs : mapping of option name -> path (or None, skipped)
        E.g. ``{"--out": "poses.csv", "--plot": "p.png"}``; an input may be a folder.
    probe : bool
        Also check that each output could be written (:func:`check_writable`); a caller
        writing many files into one folder probes the folder once instead.

    Returns
    -------
    dict of option name -> Path
        The outputs that were given.

    Raises
    ------
    ValueError
        A collision or a link, as above.
    OSError
        The error a later write would meet (permission, read-only file system, ...).
    """
    given = {k: v for k, v in outputs.items() if v is not None}
    for name, value in given.items():
        if os.fspath(value) == "":
            raise ValueError(f"{name} is an empty file name")
    seen_in = {}
    for name, value in (inputs or {}).items():
        if value is not None and os.fspath(value) != "":
            seen_in.setdefault(_identity(Path(value)), (name, value))
    seen_out: dict[tuple, str] = {}
    for name, value in given.items():
        p = Path(value)
        if os.path.islink(p):
            raise ValueError(f"{name} {p} is a symbolic link (to {os.readlink(p)}); writing would "
                             "replace the link, not its target: give the target's own path")
        key = _identity(p)
        if key in seen_in:
            what, src = seen_in[key]
            named = f" ({what})" if what and what != os.fspath(src) else ""
            raise ValueError(f"{name} {p} would overwrite the input {src}{named}; choose another name")
        if key in seen_out:
            raise ValueError(f"{seen_out[key]} and {name} both name {p}; give each output its own file")
        seen_out[key] = name
    if probe:
        for value in given.values():
            check_writable(value)
    return {k: Path(v) for k, v in given.items()}


class OutputSet:
    """Write several files so that either all are replaced or none is.

    ``with OutputSet() as out:`` then ``tmp = out.path(target)`` for each output; write
    each ``tmp``. When the block ends without an error, every temporary file is renamed
    onto its target; on an error (or a signal) all are removed and every target is left
    as it was.
    """

    def __init__(self):
        self._stack = ExitStack()

    def __enter__(self) -> "OutputSet":
        self._stack.__enter__()
        return self

    def path(self, target: str | os.PathLike, suffix: str | None = None) -> Path:
        """A temporary path beside ``target``, renamed onto it when the set completes."""
        return self._stack.enter_context(atomic_path(target, suffix))

    def __exit__(self, *exc) -> bool:
        return self._stack.__exit__(*exc)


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
