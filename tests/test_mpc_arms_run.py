"""``casroll mpc`` with joint-space arms: a UR5 pair runs the scenario, the MPC re-planning on
the arms' window (``ocp.arms_window``: the joint angles algebraic, tied to the contacts by
forward kinematics, its blocks compiled and cached), with no caveat printed.

A short scenario (0.6 s, the push at 0.3 s, a 0.3 s window of 6 intervals: the MPC's
interval of 50 ms, so the compiled blocks are the default window's); every re-plan passes
the plan check and the grasp holds under the true, 10 % lower friction but for the 50 ms
of the push (the arms' inertia: docs/own_robot.md)."""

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
    assert row["replans"] >= 4 and row["replans_failed"] == 0, row
    assert summary["replan"]["first_failure"] is None
    # the grasp holds but for the push: the arms' reflected inertia loads the contacts
    # before the QP reacts (measured: 0.050 s of slip at -1.7 N, then held; 1.2 mm off
    # 0.3 s after the push, where the free effectors' MPC does not slip)
    push = summary["scenario"]["push_duration"]
    assert row["slip_time_s"] <= push + 1e-9, row
    assert row["final_object_error_mm"] < 2.0, row
