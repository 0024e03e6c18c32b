"""The front door: ``casroll --version`` and what the CLI's log looks like in a file or pipe.

Logs to a terminal go through rich; written to a file or a pipe they must be plain lines
that are never wrapped (rich wraps at 80 columns when it cannot ask a terminal), so that a
long path in a message stays whole on its line.
"""

from __future__ import annotations

import io
import logging
import os
import platform
import re
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import casadi
from cli_run import cli_env, run_cli

import casroll
from casroll.base.progress import Steps, setup_logging

#: A plain log line: time, level, message.
PLAIN_LINE = re.compile(r"^\d\d:\d\d:\d\d (DEBUG|INFO|WARNING|ERROR|CRITICAL) +\S")


def test_version_is_the_package_version(tmp_path):
    p = run_cli(["--version"], tmp_path)
    assert p.returncode == 0, p.stderr
    words = p.stdout.split()
    assert words[:2] == ["casroll", casroll.__version__], p.stdout
    assert casroll.__version__ == version("casroll")
    # the rest names the casadi and Python it runs on
    assert f"(casadi {casadi.__version__}, Python {platform.python_version()})" in p.stdout
    assert p.stdout.count("\n") == 1 and p.stderr == ""


def _long_folder(tmp_path: Path) -> Path:
    name = "a_results_folder_whose_name_is_far_longer_than_a_console_line_of_eighty_columns"
    out = tmp_path / name / ("and_deeper_still_" * 3 + "run")
    assert len(str(out)) > 160
    return out


def test_logs_to_a_pipe_are_plain_unwrapped_lines(tmp_path):
    out = _long_folder(tmp_path)
    # COLUMNS=40 would make rich wrap at 40: plain lines ignore the width
    p = run_cli(
        ["simulate", "centering", "--set", "simulate.T=0.05", "--no-figures", "--out", out],
        tmp_path,
        COLUMNS="40",
    )
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == str(out)  # the results folder, printed at the end
    lines = p.stderr.splitlines()
    assert lines, "the run logged nothing"
    # every line is one whole message: no continuation lines, no blank spinner lines
    for ln in lines:
        assert PLAIN_LINE.match(ln), (ln, p.stderr)
    assert any(ln.endswith(f"INFO    results in {out}") for ln in lines), p.stderr
    assert any("centering: closed-loop simulation (0.05 s): " in ln for ln in lines), p.stderr
    assert "\x1b[" not in p.stderr  # no terminal escapes in a file


def test_logs_to_a_terminal_still_go_through_rich(tmp_path):
    """A pseudo-terminal on stderr: rich's layout (level column, padded lines), escapes."""
    out = tmp_path / "run"
    main_fd, sub_fd = os.openpty()
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "casroll", "simulate", "centering"]
            + ["--set", "simulate.T=0.05", "--no-figures", "--out", str(out)],
            cwd=tmp_path,
            env=cli_env(tmp_path, COLUMNS="100"),
            stdout=subprocess.PIPE,
            stderr=sub_fd,
        )
        os.close(sub_fd)
        chunks = []
        while True:
            try:
                data = os.read(main_fd, 65536)
            except OSError:  # the child closed the terminal (EIO on Linux)
                break
            if not data:
                break
            chunks.append(data)
        proc.wait(timeout=600)
    finally:
        os.close(main_fd)
    assert proc.returncode == 0
    err = b"".join(chunks).decode(errors="replace")
    assert "\x1b[" in err  # styled by rich
    assert "results in" in err
    assert not any(PLAIN_LINE.match(ln) for ln in err.splitlines()), err


def test_setup_logging_writes_plain_lines_to_a_non_terminal(monkeypatch):
    """In process: the handler writes to the current ``sys.stderr``, one line a message."""
    buf = io.StringIO()
    monkeypatch.setattr(sys, "stderr", buf)
    saved = {
        name: (lg.handlers[:], lg.level, lg.propagate)
        for name in ("casroll", "ocp")
        for lg in [logging.getLogger(name)]
    }
    try:
        console = setup_logging()
        path = "/" + "/".join(["a_long_folder_name_that_will_not_fit"] * 6) + "/file.npz"
        logging.getLogger("casroll").info("wrote %s", path)
        logging.getLogger("ocp").warning("IPOPT iter %3d  cost %.6g", 1, 2.5)
        logging.getLogger("casroll").debug("not shown at INFO")
        with Steps(console=console)("a step"):
            pass
    finally:
        for name, (handlers, level, propagate) in saved.items():
            lg = logging.getLogger(name)
            lg.handlers[:] = handlers
            lg.setLevel(level)
            lg.propagate = propagate
    lines = buf.getvalue().splitlines()
    assert len(lines) == 3, buf.getvalue()
    assert lines[0].endswith(f" INFO    wrote {path}")
    assert lines[1].endswith(" WARNING IPOPT iter   1  cost 2.5")  # spaces kept as logged
    assert re.search(r" INFO    a step: \d+\.\d\d s$", lines[2])
    assert all(PLAIN_LINE.match(ln) for ln in lines)
