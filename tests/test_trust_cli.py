"""Issue 10, classes 5, 6, 10, 11: the CLI's exit statuses, messages and results folders.

Every CLI test here runs ``python -m casroll`` as a subprocess and checks the exit status,
the one ``casroll: error:`` line and that stderr carries no traceback.
"""

from __future__ import annotations

import json
import os
import signal

import numpy as np
import pytest
from cli_run import (
    assert_clean_error,
    run_cli,
    run_python,
    start_cli,
    wait_for_line,
)

from casroll.io.folders import MARKER, SUMMARY
from casroll.scenario.config import load_config

SHORT = ["-q", "--no-figures", "--set", "simulate.T=0.05"]


def _files(folder):
    return sorted(p.name for p in folder.iterdir())


# ---------------------------------------------------------------------- class 10: inputs
def test_config_that_is_a_folder_or_not_utf8_is_bad_input_and_writes_nothing(tmp_path):
    out = tmp_path / "run"
    p = run_cli(["simulate", "centering", "--config", tmp_path, "--out", out, "-q"], tmp_path)
    assert p.returncode == 2
    assert_clean_error(p.stderr, f"config file {tmp_path} is a folder")
    bad = tmp_path / "latin1.toml"
    bad.write_bytes("[control]\nmu = 0.5  # coefficient de frottement \xe9\n".encode("latin-1"))
    p = run_cli(["simulate", "centering", "--config", bad, "--out", out, "-q"], tmp_path)
    assert p.returncode == 2
    assert_clean_error(p.stderr, f"config file {bad} is not UTF-8")
    assert not out.exists()
    assert p.stdout == ""


@pytest.fixture(scope="module")
def plans(tmp_path_factory):
    """A small converged plan for the configured planning model (2.2 kg: the default
    mass_error) and one for the paper's 2.0 kg model."""
    from casroll import paper_system
    from casroll.ocp import GraspPlanner, static_hold_problem
    from casroll.ocp.jobs import planning_model

    d = tmp_path_factory.mktemp("plans")
    out = {}
    for name, system in (("match", planning_model(load_config())), ("paper", paper_system())):
        plan = GraspPlanner(static_hold_problem(system, T=0.3, N=4), quiet=True).solve()
        out[name] = plan.save(d / f"{name}.npz")
    return out


def _bad_plans(tmp_path, good):
    raw = good.read_bytes()
    files = {
        "garbage": b"this is not a plan\n",
        "empty": b"",
        "truncated": raw[: len(raw) // 2],
        "pickle": b"\x80\x04\x95\x05\x00\x00\x00\x00\x00\x00\x00}\x94.",
    }
    paths = {}
    for name, data in files.items():
        paths[name] = tmp_path / f"{name}.npz"
        paths[name].write_bytes(data)
    sim = tmp_path / "simulation.npz"
    np.savez(sim, t=np.zeros(2), x=np.zeros((2, 38)), y_ref=np.zeros((2, 10)))
    paths["simulation"] = sim
    other = tmp_path / "other.npz"
    np.savez(other, a=np.zeros(3))
    paths["other"] = other
    paths["folder"] = tmp_path
    paths["missing"] = tmp_path / "missing.npz"
    return paths


def test_garbage_or_truncated_plan_files_are_bad_input_and_write_nothing(tmp_path, plans):
    """Before: BadZipFile / EOFError / "pickled data" tracebacks, and an empty results
    folder created first."""
    out = tmp_path / "cmp"
    expect = {
        "garbage": "not an .npz (zip) archive",
        "empty": "is empty",
        "truncated": "truncated or damaged",
        "pickle": "not an .npz (zip) archive",
        "simulation": "is a simulation result",
        "other": "lacks t, t_colloc",
        "folder": "is a folder",
        "missing": "does not exist",
    }
    paths = _bad_plans(tmp_path, plans["match"])
    for name in ("truncated", "garbage"):  # two through the shell ...
        p = run_cli(["compare", paths[name], "--out", out, "-q"], tmp_path)
        assert p.returncode == 2, p.stderr
        assert_clean_error(p.stderr, str(paths[name]), expect[name])
    from casroll.cli.driver import main  # ... and every kind in-process (fast)

    for name, path in paths.items():
        assert main(["compare", str(path), "--out", str(out), "-q"]) == 2, name
    assert not out.exists()


def test_a_failed_write_is_one_line_exit_1_and_removes_the_runs_files(tmp_path):
    """Disk full while the run writes (injected: the 2nd file casroll writes fails with
    ENOSPC). Before: an OSError traceback and the first files left behind."""
    out = tmp_path / "run"
    code = f"""
import errno, os, sys
import casroll.base.files as files
real, calls = files.atomic_write, []
def full(path, write):
    calls.append(path)
    if len(calls) == 2:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
    return real(path, write)
files.atomic_write = full  # save_npz and write_text call it through the module
from casroll.cli.driver import main
sys.exit(main(["simulate", "centering", "--out", {str(out)!r}, *{SHORT!r}]))
"""
    p = run_python(code, tmp_path)
    assert p.returncode == 1, p.stderr
    assert_clean_error(p.stderr, "cannot write", "No space left on device")
    assert not out.exists()


def test_unwritable_or_file_out_is_bad_input(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("keep me\n")
    p = run_cli(["simulate", "centering", "--out", blocker, *SHORT], tmp_path)
    assert p.returncode == 2
    assert_clean_error(p.stderr, "is a file, not a folder")
    p = run_cli(["simulate", "centering", "--out", blocker / "sub", *SHORT], tmp_path)
    assert p.returncode == 2
    assert_clean_error(p.stderr, "cannot create the results folder")
    assert blocker.read_text() == "keep me\n"


# ---------------------------------------------------------------------- class 10: Ctrl-C
@pytest.mark.slow
def test_ctrl_c_during_planning_exits_130_and_leaves_nothing(tmp_path):
    """Before: exit 1, "PlanError: ... IPOPT returned NonIpopt_Exception_Thrown ... Most
    violated constraint: none", and the (empty) results folder left."""
    out = tmp_path / "plan"
    proc = start_cli(["plan", "--out", out], tmp_path)
    wait_for_line(proc, "IPOPT iter")
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err
    line = assert_clean_error(err, "interrupted (Ctrl-C)")
    assert "PlanError" not in err and "failed" not in line
    assert not out.exists()


@pytest.mark.slow
def test_ctrl_c_during_a_compile_exits_130_without_traceback(tmp_path):
    """Before: a KeyboardInterrupt traceback, killed by SIGINT (status -2)."""
    out = tmp_path / "cg"
    proc = start_cli(["codegen", "--out", out, "--set", "model.object_mass=2.345"], tmp_path)
    wait_for_line(proc, "compiling")
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err
    assert_clean_error(err, "interrupted (Ctrl-C)")
    assert not list((out / "build").glob("lib*.so"))  # no library from a cut-off build


# ---------------------------------------------------------------------- class 5: folders
def test_runs_started_together_get_their_own_default_folders(tmp_path):
    """Four runs started at once. Before: one path printed four times (folders were
    named by the second) and each run overwrote the others' files."""
    procs = [start_cli(["simulate", "centering", *SHORT], tmp_path) for _ in range(4)]
    outs = [p.communicate(timeout=600) for p in procs]
    assert [p.returncode for p in procs] == [0] * 4, [e for _, e in outs]
    paths = [o.strip() for o, _ in outs]
    assert len(set(paths)) == 4, paths
    for path in paths:
        folder = tmp_path / "casroll-runs" / os.path.basename(path)
        assert os.path.samefile(folder, path)
        assert _files(folder) == ["centering.npz", "centering_summary.json", SUMMARY]


def test_an_out_folder_that_holds_files_is_refused(tmp_path):
    """Before: the second run wrote into it, mixing two runs' files (exit 0)."""
    out = tmp_path / "results"
    out.mkdir()
    (out / "notes.txt").write_text("mine\n")
    p = run_cli(["simulate", "centering", "--out", out, *SHORT], tmp_path)
    assert p.returncode == 2
    assert_clean_error(p.stderr, f"results folder {out} is in use", "notes.txt")
    assert _files(out) == ["notes.txt"]
    assert p.stdout == ""


def test_two_runs_racing_for_one_out_folder_one_wins(tmp_path):
    """Before: both exited 0 into the same folder."""
    out = tmp_path / "shared"
    procs = [start_cli(["simulate", "centering", "--out", out, *SHORT], tmp_path) for _ in "ab"]
    outs = [p.communicate(timeout=600) for p in procs]
    codes = sorted(p.returncode for p in procs)
    assert codes == [0, 2], outs
    loser = next(e for p, (_, e) in zip(procs, outs, strict=True) if p.returncode == 2)
    assert_clean_error(loser, "is in use")
    assert _files(out) == ["centering.npz", "centering_summary.json", SUMMARY]


# ---------------------------------------------------------------------- class 11: marks
def test_a_complete_run_writes_its_summary_last_and_no_marker(tmp_path):
    out = tmp_path / "run"
    p = run_cli(["simulate", "centering", "--out", out, *SHORT], tmp_path)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == str(out)
    names = _files(out)
    assert MARKER not in names
    newest = max(out.iterdir(), key=lambda f: f.stat().st_mtime_ns)
    assert newest.name == SUMMARY
    summary = json.loads((out / SUMMARY).read_text())
    assert summary["centering"]["data"] == "centering.npz"
    # the run records the model it was made with
    from casroll.model.identity import model_hash
    from casroll.scenario.config import build_system
    from casroll.sim.simulator import SimResult

    meta = SimResult.load(out / "centering.npz").meta
    assert meta["model_hash"] == model_hash(build_system(load_config()))


def test_killed_and_interrupted_runs_are_marked_or_removed(tmp_path):
    """SIGKILL leaves the INCOMPLETE marker (and no summary.json); Ctrl-C removes the
    run's files. Before: a killed run's folder looked like a finished one minus files."""
    args = ["simulate", "centering", "--no-figures", "--set", "simulate.T=20"]
    killed, stopped = tmp_path / "killed", tmp_path / "stopped"
    for out, sig in ((killed, signal.SIGKILL), (stopped, signal.SIGINT)):
        proc = start_cli([*args, "--out", out], tmp_path)
        wait_for_line(proc, "symbolic model:")  # the simulation itself is running now
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=300)
        if sig == signal.SIGINT:
            assert proc.returncode == 130, err
            assert_clean_error(err, "interrupted (Ctrl-C)", "removed the unfinished results")
    assert MARKER in _files(killed) and SUMMARY not in _files(killed)
    assert "has not finished" in (killed / MARKER).read_text()
    assert not stopped.exists()
    # and a later run will not write into the killed run's folder
    p = run_cli(["simulate", "centering", "--out", killed, *SHORT], tmp_path)
    assert p.returncode == 2
    assert_clean_error(p.stderr, "failed or was killed in it")


def test_a_failed_computation_keeps_finished_results_marked(tmp_path):
    """A computation that fails after the data was written (injected in the summary
    step): exit 1, the data kept and the marker saying why."""
    out = tmp_path / "run"
    code = f"""
import sys
import casroll.show.plots as plots
def boom(*a, **k):
    raise RuntimeError("summary failed on purpose")
plots.summarize = boom
from casroll.cli.driver import main
sys.exit(main(["simulate", "centering", "--out", {str(out)!r}, *{SHORT!r}]))
"""
    p = run_python(code, tmp_path)
    assert p.returncode == 1, p.stderr
    assert_clean_error(p.stderr, "summary failed on purpose", "kept in", "marked INCOMPLETE")
    assert _files(out) == [MARKER, "centering.npz"]
    assert "stopped:" in (out / MARKER).read_text()
    assert "summary failed on purpose" in (out / MARKER).read_text()


# ---------------------------------------------------------------------- class 6: models
def test_compare_refuses_a_plan_for_another_model_unless_asked(tmp_path, plans):
    """Before: exit 0 with the other model's "tracking error"."""
    out = tmp_path / "cmp"
    p = run_cli(["compare", plans["paper"], "--out", out, "-q"], tmp_path)
    assert p.returncode == 2
    line = assert_clean_error(
        p.stderr, "was made for another model", "object_body.mass: 2.0 (plan)"
    )
    assert "!= 2.2 (this model)" in line and "--allow-model-mismatch" in line
    assert not out.exists()
    p = run_cli(["compare", plans["paper"], "--out", out, "-q", "--allow-model-mismatch"], tmp_path)
    assert p.returncode == 0, p.stderr
    s = json.loads((out / SUMMARY).read_text())["compare"]
    assert any(m.startswith("object_body.mass: 2.0 (plan) != 2.2") for m in s["model_mismatch"])
    assert s["plan_model_hash"] != s["model_hash"]
    # the deliberate tracker-vs-plant error (mass_error) is reported as well
    assert "object_body.mass: 2.2 (tracker model) != 2.0 (plant)" in s["model_error"]


def test_compare_accepts_the_plan_of_its_own_model(tmp_path, plans):
    out = tmp_path / "cmp"
    p = run_cli(["compare", plans["match"], "--out", out, "-q"], tmp_path)
    assert p.returncode == 0, p.stderr
    s = json.loads((out / SUMMARY).read_text())["compare"]
    assert s["model_mismatch"] == [] and s["plan_model_hash"] == s["model_hash"]


@pytest.mark.slow
def test_the_issues_object_size_mismatch(tmp_path):
    """`casroll plan --set model.object_size=[0.15] --out P && casroll compare P/plan.npz`:
    before, exit 0 and 34 mm of "tracking error"."""
    P = tmp_path / "P"
    small = ["--set", "plan.N=8"]
    p = run_cli(["plan", "-q", "--set", "model.object_size=[0.15]", *small, "--out", P], tmp_path)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == str(P / "plan.npz")
    p = run_cli(["compare", P / "plan.npz", "-q", *small], tmp_path)
    assert p.returncode == 2
    assert_clean_error(p.stderr, "object: Sphere(radius=0.15) (plan) != Sphere(radius=0.1)")
    assert not (tmp_path / "casroll-runs").exists() or not list(
        (tmp_path / "casroll-runs").iterdir()
    )


def test_help_documents_folders_and_exit_statuses(tmp_path):
    p = run_cli(["simulate", "--help"], tmp_path)
    assert p.returncode == 0
    text = " ".join(p.stdout.split())
    for phrase in (
        "must be a new or empty folder",
        "summary.json is written last",
        "130 interrupted",
    ):
        assert phrase in text, phrase
