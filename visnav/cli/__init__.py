"""The ``visnav`` command line.

Each sub-command lives in its own module under ``visnav.cli`` and provides two functions:

``add_parser(subparsers)``
    registers the sub-command's ``argparse`` parser;
``run(args) -> int``
    does the work and returns the exit status.

Every error ends the same way, in :func:`main`: one line on stderr naming the file or
the size, and an exit status that says what kind of failure it was (``EXIT_STATUSES``);
no traceback reaches the terminal. A command that works through a batch catches each
item's error with :func:`describe_error`, goes on with the rest and reports the failed
ones at the end. SIGTERM ends a command the same tidy way as Ctrl-C.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import os
import signal
import threading
import sys

__all__ = [
    "COMMANDS",
    "CommandError",
    "build_parser",
    "main",
    "Interrupted",
    "describe_error",
]

# Sub-command modules, in the order ``visnav --help`` lists them.
COMMANDS = [
    "reproduce",
    "bench",
    "match",
    "detect",
    "odometry",
    "adapt",
    "navigate",
    "plan",
    "synth",
    "sweep",
]


#: Exit statuses, as ``visnav --help`` lists them.
EXIT_INPUT = 1  # bad input: an option value, a file that is missing or cannot be decoded
EXIT_NO_RESULT = 2  # the input was fine but holds no answer (plan: no path); also usage errors
EXIT_TOO_LARGE = 3  # over a stated size limit, or out of memory
EXIT_SYSTEM = 4  # the system refused a read or write: permission, read-only, disk full, ...
EXIT_LOCKED = 5  # another run holds the output folder
EXIT_BROKEN_PIPE = 141  # standard output was closed, or closed early (128 + SIGPIPE)
EXIT_INTERRUPTED = 130  # Ctrl-C (128 + SIGINT); SIGTERM gives 143 (128 + SIGTERM)
EXIT_HANGUP = 129  # the terminal went away (128 + SIGHUP)
EXIT_TERMINATED = 143  # SIGTERM (128 + SIGTERM)

EXIT_STATUSES = f"""exit status:
  0    success
  {EXIT_INPUT}    bad input (an option value; a file that is missing, unreadable, a FIFO or
       device, a link loop or cannot be decoded; an output that would overwrite an input)
  {EXIT_NO_RESULT}    usage error, or no result for good input (plan: no path)
  {EXIT_TOO_LARGE}    over a size limit (see each command's --help) or out of memory
  {EXIT_SYSTEM}    the system refused a read or write (permission, read-only, disk full, ...)
  {EXIT_LOCKED}    another run is using the output folder
  {EXIT_HANGUP}  hung up (SIGHUP: the terminal closed)
  {EXIT_INTERRUPTED}  interrupted (Ctrl-C, SIGINT)
  {EXIT_BROKEN_PIPE}  standard output is closed (>&-) or was closed early (broken pipe)
  {EXIT_TERMINATED}  terminated (SIGTERM)
Every failure prints one line on stderr. A file is replaced only once it is complete, and
the files of one result (odometry's poses, maps and plot) together or not at all."""


class CommandError(Exception):
    """An error whose message is shown as-is, with the given exit status."""

    def __init__(self, message: str, status: int = 1):
        super().__init__(message)
        self.status = status


class Interrupted(KeyboardInterrupt):
    """Raised in the main thread by SIGINT, SIGTERM or SIGHUP, so all three end alike."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _os_message(exc: OSError) -> str:
    if exc.errno is None or not exc.strerror:
        return str(exc)
    what = exc.strerror[:1].lower() + exc.strerror[1:]
    if exc.filename is not None:
        names = os.fsdecode(exc.filename)
        if getattr(exc, "filename2", None) is not None:
            names += f" -> {os.fsdecode(exc.filename2)}"
        return f"{names}: {what}"
    return what


def describe_error(exc: BaseException) -> tuple[int, str] | None:
    """The exit status and one-line message for an error a user can act on.

    ``None`` for an error that is a bug (the traceback is then worth seeing).
    """
    from visnav._checks import SizeLimitError
    from visnav._io import FolderBusyError

    if isinstance(exc, CommandError):
        return exc.status, str(exc)
    if isinstance(exc, FolderBusyError):
        return EXIT_LOCKED, str(exc)
    if isinstance(exc, SizeLimitError):
        return EXIT_TOO_LARGE, str(exc)
    if isinstance(exc, MemoryError):
        detail = str(exc)
        return EXIT_TOO_LARGE, f"out of memory: {detail}" if detail else "out of memory"
    if isinstance(exc, BrokenPipeError) or (isinstance(exc, OSError) and exc.errno == errno.EPIPE):
        return EXIT_BROKEN_PIPE, "standard output was closed early (broken pipe)"
    if isinstance(exc, (ValueError, FileNotFoundError)):
        return EXIT_INPUT, str(exc) if not isinstance(exc, OSError) else _os_message(exc)
    if isinstance(exc, (IsADirectoryError, NotADirectoryError)) and exc.errno is None:
        return EXIT_INPUT, str(exc)  # our own message: a path of the wrong kind was given
    if isinstance(exc, OSError):
        if exc.errno == errno.ENOMEM:
            return EXIT_TOO_LARGE, _os_message(exc)
        return EXIT_SYSTEM, _os_message(exc)
    import cv2

    if isinstance(exc, cv2.error):
        lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
        return EXIT_INPUT, f"OpenCV could not process the input: {lines[-1] if lines else exc}"
    if isinstance(exc, OverflowError):
        return EXIT_INPUT, f"a value is too large to compute with: {exc}"
    if isinstance(exc, RecursionError):
        return EXIT_INPUT, "an input is nested too deeply to read"
    return None


def _quiet_stdout() -> None:
    """After a broken pipe, point stdout at /dev/null so the exit flush stays silent."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass


def _one_line_warnings(command: str):
    """A ``warnings.showwarning`` that prints one line, ``visnav CMD: warning: ...``."""

    def show(message, category, filename, lineno, file=None, line=None):  # noqa: ARG001
        text = " ".join(str(message).split())
        _say(command, f"warning: {text}" if category is UserWarning else
             f"warning: {text} ({category.__name__})")

    return show


def _on_signal(signum, frame):  # noqa: ARG001 - the signal-handler signature
    # Once: a second signal (``timeout`` passes SIGTERM on, a user presses Ctrl-C twice)
    # must not cut short the clean-up the first one started.
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
    from visnav import _interrupt

    _interrupt.note(signum)  # seen by a long wait should the exception below be swallowed
    raise Interrupted(signum)


def _quiet_unraisable(default):
    """A ``sys.unraisablehook`` that stays silent about the interruption it swallowed.

    A signal's exception raised inside a garbage-collector callback or a finaliser cannot
    propagate; Python would print it (and the errors it causes there) as a traceback.
    """

    def hook(unraisable):
        from visnav import _interrupt

        if isinstance(unraisable.exc_value, KeyboardInterrupt) or _interrupt.pending() is not None:
            return
        default(unraisable)

    return hook


class _Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose help text, when it cannot be written, fails the run.

    argparse ignores an error writing ``--help`` (``visnav --help > /dev/full`` would exit 0).
    """

    def _print_message(self, message, file=None):
        if message:
            file = file if file is not None else sys.stderr  # stdout closed: argparse's choice
            file.write(message)
            file.flush()


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="visnav",
        description="Color-invariant visual navigation: experiments, tools and benchmarks.",
        epilog=EXIT_STATUSES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMANDS:
        module = importlib.import_module(f"visnav.cli.{name}")
        p = module.add_parser(sub)
        p.set_defaults(_run=module.run)
    return parser


def _say(command: str, message: str) -> None:
    text = " ".join(str(message).split())  # one line, whatever a library put in its message
    try:
        print(f"visnav {command}: {text}" if command else f"visnav: {text}", file=sys.stderr, flush=True)
    except (OSError, ValueError):
        pass  # stderr itself is gone: the exit status still tells


def _stdout_closed() -> bool:
    """Whether standard output is closed (``>&-``): Python then has no ``sys.stdout``."""
    if sys.stdout is None:
        return True
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):
        return False  # not a file (a test's capture): it takes writes
    try:
        os.fstat(fd)
    except OSError:
        return True
    return False


def _forgiving_streams() -> None:
    """Let a name the terminal's encoding cannot show be escaped rather than fail the run."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.reconfigure(errors="backslashreplace")
        except (AttributeError, ValueError, OSError):
            pass


def _parse(parser: argparse.ArgumentParser, argv: list[str] | None) -> argparse.Namespace:
    """The parsed arguments; ``--help`` and a usage error exit as argparse makes them,
    and a help text that cannot be written (``> /dev/full``) with status 4."""
    try:
        return parser.parse_args(argv)
    except OSError as err:  # --help > /dev/full, or | head
        _quiet_stdout()
        if err.errno == errno.EPIPE:
            raise SystemExit(EXIT_BROKEN_PIPE) from None
        _say("", f"could not write the help: {_os_message(err)}")
        raise SystemExit(EXIT_SYSTEM) from None


def main(argv: list[str] | None = None) -> int:
    _forgiving_streams()
    parser = build_parser()
    args = _parse(parser, argv)
    if _stdout_closed():
        # Every command prints its result or its progress there: refuse before any work
        # rather than fail after writing some files.
        _say(args.command, "standard output is closed; redirect it to a file or /dev/null instead")
        return EXIT_BROKEN_PIPE
    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", None)):
        if sig is not None:
            try:
                previous[sig] = signal.signal(sig, _on_signal)
            except ValueError:  # not the main thread (tests may call main from a thread)
                pass
    import warnings

    from visnav import _interrupt

    _interrupt.clear()
    shown = warnings.showwarning
    warnings.showwarning = _one_line_warnings(args.command)  # a library warning is one line too
    unraisable = sys.unraisablehook
    sys.unraisablehook = _quiet_unraisable(unraisable)
    try:
        status = args._run(args)
        sys.stdout.flush()
    except KeyboardInterrupt as exc:
        signum = getattr(exc, "signum", signal.SIGINT)
        _say(args.command, {signal.SIGINT: "interrupted", getattr(signal, "SIGHUP", -1): "hung up"}
             .get(signum, "terminated"))
        if any(t.is_alive() and not t.daemon for t in threading.enumerate() if t is not threading.main_thread()):
            # Worker threads (parallel notebooks) would hold the exit until they finish;
            # every clean-up of this call stack has run, so end the process now.
            sys.stderr.flush()
            os._exit(128 + int(signum))
        return 128 + int(signum)
    except Exception as exc:  # noqa: BLE001 - the one place errors become exit statuses
        described = describe_error(exc)
        if described is None:
            raise
        status, message = described
        if status == EXIT_BROKEN_PIPE:
            _quiet_stdout()
        _say(args.command, message)
        return status
    finally:
        warnings.showwarning = shown
        sys.unraisablehook = unraisable
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return int(status or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
