"""The one-line message of a failed computation (exit 1) says what its folder holds.

A job that writes its results at the end (``casroll mpc``) and fails before then leaves
only the marker ``INCOMPLETE``: the message must not promise "finished results kept".
"""

from __future__ import annotations

import argparse

from casroll.cli.driver import EXIT_FAILED, _fail
from casroll.io.folders import ResultsFolder


def _message(tmp_path, capsys, write: bool) -> tuple[int, str, ResultsFolder]:
    folder = ResultsFolder.new("mpc", base=tmp_path)
    if write:
        (folder.path / "tracker.npz").write_bytes(b"")
    err = ValueError("mpc+replan: the true state became non-finite by t = 1.373 s")
    code = _fail(err, argparse.Namespace(verbose=False), folder)  # no signal recorded
    return code, capsys.readouterr().err, folder


def test_nothing_finished_is_said(tmp_path, capsys):
    code, err, folder = _message(tmp_path, capsys, write=False)
    assert code == EXIT_FAILED
    assert "no results were finished" in err and "kept" not in err
    assert folder.marker.is_file() and "non-finite" in folder.marker.read_text()


def test_finished_results_are_said_kept(tmp_path, capsys):
    code, err, folder = _message(tmp_path, capsys, write=True)
    assert code == EXIT_FAILED
    assert f"finished results kept in {folder.path}" in err
    assert (folder.path / "tracker.npz").is_file() and folder.marker.is_file()
