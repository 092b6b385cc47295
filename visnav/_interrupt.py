"""The signal a run was asked to stop by, kept where a long wait can see it.

A signal handler raises its exception wherever the main thread happens to be; inside a
garbage-collector callback or a finaliser Python prints that exception as "ignored" and
goes on, so the request to stop would be lost. The handler therefore also records the
signal here, and a loop that waits on other processes (a sweep on Dask) checks it.
"""

from __future__ import annotations

import signal

__all__ = ["clear", "note", "pending", "raise_if_pending"]

_pending: int | None = None


def note(signum: int) -> None:
    """Record that signal ``signum`` asked the run to stop."""
    global _pending
    _pending = int(signum)


def clear() -> None:
    """Forget a recorded signal (a new run starts)."""
    global _pending
    _pending = None


def pending() -> int | None:
    """The recorded signal number, or None."""
    return _pending


def raise_if_pending() -> None:
    """Raise ``KeyboardInterrupt`` (with the signal as ``signum``) when one was recorded."""
    if _pending is not None:
        exc = KeyboardInterrupt(signal.Signals(_pending).name)
        exc.signum = _pending  # type: ignore[attr-defined]
        raise exc
