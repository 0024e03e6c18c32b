"""casroll.cli.prebuild: the first-use worker's marker, its switches and its bookkeeping.

The worker itself builds through the command's own functions (the same cache keys); that
a cold ``casroll demo`` then loads every library the worker built is measured, not tested
here (a cold build costs a minute of CPU): docs/first_use.md.
"""

from __future__ import annotations

import json
import logging
import signal

import pytest

from casroll.cli import prebuild as pb


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("CASROLL_CACHE", str(tmp_path))
    monkeypatch.delenv(pb.ENV, raising=False)
    return tmp_path


CFG = {"model": {"object_mass": 2.0}, "plan": {"N": 40}}


def test_marker_path_is_keyed_by_command_and_configuration(cache):
    a = pb.marker_path(CFG, "demo")
    assert a == pb.marker_path(json.loads(json.dumps(CFG)), "demo")
    assert a.parent == cache / "prebuilt" and a.name.startswith("demo-")
    assert pb.marker_path(CFG, "mpc") != a
    other = {"model": {"object_mass": 2.1}, "plan": {"N": 40}}
    assert pb.marker_path(other, "demo") != a


def test_no_worker_when_off_marked_or_nothing_to_build(cache, monkeypatch):
    with pb.prebuild(CFG, "simulate") as proc:  # no jobs for this command
        assert proc is None
    monkeypatch.setenv(pb.ENV, "0")
    with pb.prebuild(CFG, "demo") as proc:
        assert proc is None
    monkeypatch.delenv(pb.ENV)
    marker = pb.marker_path(CFG, "demo")
    marker.parent.mkdir(parents=True)
    marker.write_text("{}")
    with pb.prebuild(CFG, "demo") as proc:
        assert proc is None


@pytest.fixture
def records(caplog):
    """The worker's log records (the CLI's set-up may stop casroll's loggers propagating)."""
    lg = logging.getLogger(pb.__name__)
    lg.addHandler(caplog.handler)
    caplog.set_level(logging.INFO, logger=pb.__name__)
    yield caplog
    lg.removeHandler(caplog.handler)


def _run_worker(monkeypatch, fail_on=None):
    calls = []

    def fake_build(cfg, kind, arg):
        calls.append((kind, arg))
        if kind == fail_on:
            raise RuntimeError("no compiler")

    monkeypatch.setattr(pb, "build", fake_build)
    monkeypatch.setattr(signal, "signal", lambda *a: None)  # not in the test's process
    monkeypatch.setattr("casroll.base.progress.setup_logging", lambda **kw: None)
    pb._worker(CFG, "demo", logging.INFO, str(pb.marker_path(CFG, "demo")))
    return calls


def test_worker_builds_in_order_then_writes_the_marker(cache, monkeypatch, records):
    calls = _run_worker(monkeypatch)
    assert calls == list(pb.JOBS["demo"])
    marker = pb.marker_path(CFG, "demo")
    data = json.loads(marker.read_text())
    assert data["command"] == "demo" and data["wall_s"] >= 0 and data["cpu_s"] >= 0
    assert any("ready after" in r.getMessage() for r in records.records)
    assert not list(marker.parent.glob("*.tmp"))


def test_a_failed_job_is_logged_the_others_built_and_no_marker(cache, monkeypatch, records):
    calls = _run_worker(monkeypatch, fail_on="planner")
    assert calls == list(pb.JOBS["demo"])  # the later jobs still built
    assert not pb.marker_path(CFG, "demo").exists()
    warned = [r.getMessage() for r in records.records if r.levelno == logging.WARNING]
    assert any("planner" in m and "no compiler" in m and "builds it itself" in m for m in warned)


def test_unknown_job_kind_is_refused():
    with pytest.raises(ValueError, match="unknown job"):
        pb.build({}, "rocket", "")


def test_the_mpc_worker_builds_the_scenario_parts_in_its_order(monkeypatch):
    """``casroll mpc``'s worker asks ``prepare_job`` for the parts in JOBS' order (the
    longest builds first), and ``prepare_scenario`` refuses a part it does not know
    before building anything."""
    from casroll.ocp import jobs_mpc, robustness

    got = []
    monkeypatch.setattr(jobs_mpc, "prepare_job", lambda cfg, parts: got.append(parts))
    ((kind, arg),) = pb.JOBS["mpc"]
    pb.build({}, kind, arg)
    assert got == [("controllers", "window", "plant")]
    assert set(got[0]) == set(robustness.PREPARE_PARTS)
    with pytest.raises(ValueError, match="parts must be among"):
        robustness.prepare_scenario(robustness.Scenario(), parts=("plant", "rocket"))
