"""Signals seen while a run works, for code that catches ``Exception`` around a C call.

A library that checks for signals inside its C code (IPOPT's callbacks through CasADi, for
example) turns the ``KeyboardInterrupt`` or :class:`Terminated` that the CLI's handler
raised into its own error ("NonIpopt_Exception_Thrown"), which a caller that catches
``Exception`` -- a re-planner keeping its last good plan, say -- would take for a failed
step and go on. The CLI's handlers :func:`note` each signal here; such a caller calls
:func:`check` in its ``except`` clause (and a loop once per period), which raises the
signal's exception again, so the run stops at once with its exit status (130, 143).
"""

from __future__ import annotations

import signal

__all__ = ["Terminated", "check", "clear", "note", "pending"]


class Terminated(BaseException):
    """SIGTERM arrived (raised by the CLI's handler, like KeyboardInterrupt for SIGINT)."""


_pending: int | None = None


def note(signum: int) -> None:
    """Record a SIGINT or SIGTERM (the first one counts)."""
    global _pending
    if _pending is None:
        _pending = int(signum)


def clear() -> None:
    """Forget the recorded signal (at the start and end of a run)."""
    global _pending
    _pending = None


def pending() -> int | None:
    """The recorded signal number, or None."""
    return _pending


def check() -> None:
    """Raise ``KeyboardInterrupt`` (SIGINT) or :class:`Terminated` (SIGTERM) when a signal
    was recorded; return otherwise."""
    if _pending == signal.SIGINT:
        raise KeyboardInterrupt
    if _pending == signal.SIGTERM:
        raise Terminated
