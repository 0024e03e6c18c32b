"""The plan -> track sweep task: the sweep makes the nominal plan, tracks it on the
compiled closed loop; its row at one point equals a single plan -> track run through the
public API (Plan.load, plan_reference, Tracker, Simulator with a true plant)."""

from __future__ import annotations

import numpy as np
import pytest

from casroll import paper_system
from casroll.cli.jobs import law_params
from casroll.control.forces import force_measures
from casroll.control.law import OUTPUT_II, Tracker
from casroll.sim.simulator import Simulator
from casroll.sweep import load_sweep, run_sweep
from ocp.compare import plan_reference
from ocp.plan import Plan

PLAN = {
    "sweep": {"task": "plan", "runs": 2, "seed": 3},
    "parameters": {"mass_error": {"dist": "grid", "values": [0.0, 0.15]}},
    "plan": {"N": 20},  # a lean plan: the comparison, not the plan's accuracy, is tested
}


def test_plan_track_sweep_row_equals_a_single_plan_track_run(tmp_path):
    spec = load_sweep(PLAN)
    res = run_sweep(spec, tmp_path, executor="serial", figures=False)
    assert [r["status"] for r in res.rows] == ["ok", "ok"], [r["message"] for r in res.rows]
    row = res.rows[1]
    e = row["mass_error"]
    assert e == 0.15
    # the single run: the plan the sweep made (the nominal model's), tracked by the
    # nominal tracker on a true ball lighter by 1 / (1 + e)
    plan = Plan.load(tmp_path / "plan.npz")
    model = paper_system()
    plant = paper_system(object_mass=2.0 / (1 + e), name="plant")
    dt = spec.config["simulate"]["dt"]
    ref = plan_reference(plan, model, dt=dt)
    sim = Simulator(Tracker(model, OUTPUT_II), dt=dt, plant=plant)
    one = sim.run(np.asarray(plan.X[0], float), ref, plan.T, law_params(spec.config), every=1)
    fm = force_measures(one.lam[:-1], 0.5)  # the sweep's metrics are at the step starts
    np.testing.assert_allclose(
        [row["min_cone_margin_1"], row["min_cone_margin_2"]],
        fm["cone_margin"].min(axis=0),
        atol=1e-8,
    )
    assert row["max_normal_force"] == pytest.approx(fm["normal"].max(), abs=1e-8)
    err = one.error[-1]
    assert row["final_position_error"] == pytest.approx(np.linalg.norm(err[:3]), abs=1e-10)
    assert row["final_angle_error"] == pytest.approx(np.linalg.norm(err[3:6]), abs=1e-10)
    for n in ("gap", "slip"):
        assert row[f"max_res_{n}"] == pytest.approx(
            one.meta["max_residuals"][n], rel=1e-3, abs=1e-12
        )
