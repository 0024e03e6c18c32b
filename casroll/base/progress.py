"""Progress reporting for long steps (rich spinners) that stays quiet in scripts.

``Steps`` is a small context-manager factory: ``with steps("simulating"): ...`` shows a
spinner with the elapsed time while the step runs (when enabled and stderr is a terminal)
and always logs the step and its duration.

:func:`setup_logging` routes casroll's logging to stderr: through rich when stderr is a
terminal, otherwise (a file, a pipe, a test's capture) as plain lines,
``HH:MM:SS LEVEL message``, one line per message and never wrapped, so that a path in a
logged message stays whole and ``grep`` finds it.
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import TextIO

from rich.console import Console
from rich.logging import RichHandler
from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

__all__ = ["PLAIN_FORMAT", "Steps", "setup_logging"]

log = logging.getLogger("casroll")

#: The format of a log line when stderr is not a terminal (``logging`` fields).
PLAIN_FORMAT = "%(asctime)s %(levelname)-7s %(message)s"
_PLAIN_DATEFMT = "%H:%M:%S"

#: The loggers :func:`setup_logging` configures (the planner logs as ``ocp``).
_LOGGERS = ("casroll", "ocp")


class _StderrHandler(logging.StreamHandler):
    """A stream handler that writes to the *current* ``sys.stderr`` (as rich's console
    does), so a later redirection of ``sys.stderr`` (a test's capture) is followed."""

    @property  # type: ignore[override]
    def stream(self) -> TextIO:
        return sys.stderr

    @stream.setter
    def stream(self, value: TextIO) -> None:  # the base class assigns it; ignore
        pass


def _handler(console: Console) -> logging.Handler:
    """Rich's handler on a terminal; plain unwrapped lines otherwise."""
    if console.is_terminal:
        return RichHandler(console=console, show_path=False, markup=False)
    handler = _StderrHandler()
    handler.setFormatter(logging.Formatter(PLAIN_FORMAT, datefmt=_PLAIN_DATEFMT))
    return handler


def setup_logging(quiet: bool = False, verbose: bool = False) -> Console:
    """Route casroll's (and the planner's) logging to stderr; returns the console.

    On a terminal the lines go through rich (times, levels, wrapping at the terminal's
    width); to a file or a pipe each message is one plain line, ``HH:MM:SS LEVEL
    message``, however long.
    """
    console = Console(stderr=True)
    level = logging.WARNING if quiet else (logging.DEBUG if verbose else logging.INFO)
    for name in _LOGGERS:
        lg = logging.getLogger(name)
        lg.handlers.clear()
        lg.addHandler(_handler(console))
        lg.setLevel(level)
        lg.propagate = False
    return console


@dataclass
class Steps:
    """Spinners for long steps; ``enabled=False`` (quiet mode) only logs, and so does a
    console that is not a terminal (no spinner frames in a file or a pipe)."""

    console: Console | None = None
    enabled: bool = True
    timings: dict[str, float] = field(default_factory=dict)

    @contextmanager
    def __call__(self, what: str) -> Iterator[None]:
        tic = time.perf_counter()
        if self.enabled and self.console is not None and self.console.is_terminal:
            with Progress(
                SpinnerColumn(),
                TextColumn("{task.description}"),
                TimeElapsedColumn(),
                console=self.console,
                transient=True,
            ) as bar:
                bar.add_task(what, total=None)
                yield
        else:
            yield
        dt = time.perf_counter() - tic
        self.timings[what] = dt
        log.info("%s: %.2f s", what, dt)
