"""Progress reporting for long steps (rich spinners) that stays quiet in scripts.

``Steps`` is a small context-manager factory: ``with steps("simulating"): ...`` shows a
spinner with the elapsed time while the step runs (when enabled and attached to a
terminal-capable console) and always logs the step and its duration.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

from rich.console import Console
from rich.logging import RichHandler
from rich.progress import Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

__all__ = ["Steps", "setup_logging"]

log = logging.getLogger("casroll")


def setup_logging(quiet: bool = False, verbose: bool = False) -> Console:
    """Route casroll's logging through rich on stderr; returns the console."""
    console = Console(stderr=True)
    level = logging.WARNING if quiet else (logging.DEBUG if verbose else logging.INFO)
    root = logging.getLogger("casroll")
    root.handlers.clear()
    root.addHandler(RichHandler(console=console, show_path=False, markup=False))
    root.setLevel(level)
    root.propagate = False
    for name in ("ocp",):
        lg = logging.getLogger(name)
        lg.handlers.clear()
        lg.addHandler(RichHandler(console=console, show_path=False, markup=False))
        lg.setLevel(level)
        lg.propagate = False
    return console


@dataclass
class Steps:
    """Spinners for long steps; ``enabled=False`` (quiet mode) only logs."""

    console: Console | None = None
    enabled: bool = True
    timings: dict[str, float] = field(default_factory=dict)

    @contextmanager
    def __call__(self, what: str) -> Iterator[None]:
        tic = time.perf_counter()
        if self.enabled and self.console is not None:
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
