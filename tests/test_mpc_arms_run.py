"""``casroll mpc`` with joint-space arms: a UR5 pair runs the scenario, the MPC re-planning on
the arms' window (``ocp.arms_window``: the joint angles algebraic, tied to the contacts by
forward kinematics, its blocks compiled and cached), with no caveat printed.

A short scenario (0.6 s, the push at 0.3 s, a 0.3 s window of 6 intervals: the MPC's
interval of 50 ms, so the compiled blocks are the default window's); every re-plan passes
the plan check and the grasp holds (no slip under the true, 10 % lower friction)."""

from __future__ import annotations

import json
import logging

import pytest

pytest.importorskip("adam")

from casroll.cli import main

SETS = (
    "model.arms=ur5",
    "plan.T=0.6",
    "plan.N=6",
    "grasp_adaptation.move_time=0.4",
    "grasp_adaptation.shift=0.05",
    "mpc.push_start=0.3",
    "mpc.replan_window=0.3",
    "mpc.replan_N=6",
    "mpc.controllers=mpc+replan",
)


def test_mpc_with_a_ur5_pair(tmp_path, caplog):
    out = tmp_path / "run"
    args = ["mpc", "-q", "--out", str(out)]
    for s in SETS:
        args += ["--set", s]
    with caplog.at_level(logging.WARNING):
        assert main(args) == 0
    assert not [r for r in caplog.records if "not yet reliable" in r.getMessage()]
    summary = json.loads((out / "summary.json").read_text())["mpc"]
    (row,) = summary["rows"]
    assert row["controller"] == "mpc+replan"
    assert row["slip"] is False, row
    assert row["replans"] >= 4 and row["replans_failed"] == 0, row
    assert summary["replan"]["first_failure"] is None
