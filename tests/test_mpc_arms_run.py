"""``casroll mpc`` with joint-space arms says, before it runs, that its re-planner is not yet
reliable for them (measured on a UR10 pair: re-plans at the iteration limit, the MPC
diverging after the push), and says nothing of the kind for free effectors."""

from __future__ import annotations

import logging

import pytest

import ocp.jobs_mpc as jobs_mpc
from casroll.scenario.config import load_config


class _StopError(Exception):
    pass


def _stop(*args, **kwargs):
    raise _StopError


@pytest.mark.parametrize("arms, warned", [("puma", True), ("free", False)])
def test_the_replanner_caveat_for_joint_space_arms(arms, warned, monkeypatch, caplog, tmp_path):
    monkeypatch.setattr(jobs_mpc, "run_scenario", _stop)
    cfg = load_config(None, [f"model.arms={arms}"])
    with caplog.at_level(logging.WARNING, logger="ocp"), pytest.raises(_StopError):
        jobs_mpc.mpc_job(cfg, tmp_path)
    said = [r.getMessage() for r in caplog.records if "not yet reliable" in r.getMessage()]
    assert bool(said) == warned
    if warned:
        assert said[0].startswith(f"model.arms = {arms}:")
