"""Helpers for tests that run the ``casroll`` CLI as a subprocess (not a test module)."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def cli_env(tmp_path: Path, **extra: str) -> dict:
    """This checkout first on the path; the temp dir (default results folders) in
    ``tmp_path``."""
    env = os.environ.copy()
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    env["TMPDIR"] = str(tmp_path)
    env.update(extra)
    return env


def run_cli(
    args, tmp_path: Path, cwd=None, timeout: float = 600, **env
) -> subprocess.CompletedProcess:
    """``python -m casroll ARGS``; returns the finished process (text output)."""
    return subprocess.run(
        [sys.executable, "-m", "casroll", *map(str, args)],
        cwd=cwd or tmp_path,
        env=cli_env(tmp_path, **env),
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


def run_python(
    code: str, tmp_path: Path, cwd=None, timeout: float = 600
) -> subprocess.CompletedProcess:
    """``python -c CODE`` with the same environment as :func:`run_cli`."""
    return subprocess.run(
        [sys.executable, "-c", code],
        cwd=cwd or tmp_path,
        env=cli_env(tmp_path),
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )


def start_cli(args, tmp_path: Path, cwd=None) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "casroll", *map(str, args)],
        cwd=cwd or tmp_path,
        env=cli_env(tmp_path),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def wait_for_line(proc: subprocess.Popen, text: str, timeout: float = 300) -> str:
    """Read ``proc``'s stderr until a line contains ``text``; returns what was read."""
    seen, t0 = "", time.monotonic()
    while time.monotonic() - t0 < timeout:
        line = proc.stderr.readline()
        if not line:
            raise AssertionError(f"process ended before printing {text!r}:\n{seen}")
        seen += line
        if text in line:
            return seen
    raise AssertionError(f"no {text!r} within {timeout} s:\n{seen}")


def assert_clean_error(stderr: str, *fragments: str) -> str:
    """stderr carries no traceback and exactly one ``casroll: error:`` line holding
    every fragment; returns that line."""
    assert "Traceback" not in stderr, stderr
    lines = [ln for ln in stderr.splitlines() if ln.startswith("casroll: error:")]
    assert len(lines) == 1, stderr
    for f in fragments:
        assert f in lines[0], (f, lines[0])
    return lines[0]
