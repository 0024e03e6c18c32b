"""A signal seen during a run stops it, even when a library swallowed its exception.

The CLI's handlers raise KeyboardInterrupt (SIGINT) or Terminated (SIGTERM) and record the
signal. A C extension that checks for signals inside a long call may clear the raised error
and return normally; the run must still end as interrupted (exit 130, the unfinished results
removed), not as finished with exit 0 and a summary.
"""

from __future__ import annotations

import dataclasses
import os
import signal

import pytest

from casroll.cli import driver as cli_main
from casroll.cli.driver import EXIT_INTERRUPTED
from casroll.io.folders import SUMMARY


def _swallowing_run(ctx):
    try:
        os.kill(os.getpid(), signal.SIGINT)  # the handler raises KeyboardInterrupt here
        for _ in range(10**6):  # the pending handler runs in this loop at the latest
            pass
    except KeyboardInterrupt:
        pass  # what a library that clears the error does
    return {"done": True}


@pytest.fixture
def default_sigint():
    """The interpreter's own SIGINT handler while the test runs (pytest started with SIGINT
    ignored, as a background job of a non-interactive shell is, keeps it ignored; the CLI
    restores what it found, which is what the test checks), the previous one back
    afterwards."""
    prev = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, prev)


def test_a_swallowed_interrupt_still_stops_the_run(tmp_path, monkeypatch, capsys, default_sigint):
    commands = [
        dataclasses.replace(c, run=_swallowing_run, prepare=None) if c.name == "simulate" else c
        for c in cli_main.COMMANDS
    ]
    monkeypatch.setattr(cli_main, "COMMANDS", commands)
    out = tmp_path / "run"
    rc = cli_main.main(["simulate", "centering", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == EXIT_INTERRUPTED, err
    assert "interrupted (Ctrl-C)" in err
    assert not (out / SUMMARY).exists()
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored
