"""A sweep applies the run checks of casroll.sim.checks: a run whose contact residual (gap,
slip, ...) exceeds the Tolerances is a failed run, where the single-run Simulator raises
SimulationError; with looser [checks] both go through and their residuals agree."""

from __future__ import annotations

import numpy as np
import pytest

from casroll.cli.jobs import law_params
from casroll.sim.checks import SimulationError
from casroll.sim.simulator import Simulator
from casroll.sweep import load_sweep, run_sweep
from casroll.sweep.runs import Setup

# dt = 30 ms is too coarse for the paper's gains (|lambda| dt = 0.37): RK4 drifts off the
# contact constraints, the gap passes its 1e-6 m tolerance at the first steps.
COARSE = {
    "sweep": {"task": "centering", "runs": 1, "seed": 0},
    "parameters": {"mass_error": {"dist": "choice", "values": [0.0]}},
    "simulate": {"dt": 0.03},
}
LOOSE = {"gap": 1e-3, "normal": 1e-3, "psi": 1e-3, "slip": 1e-1, "spin": 1e-1}


def _simulate(spec, **kw):
    setup = Setup(spec)
    x0, ref, T = setup._task[1:]
    sim = Simulator(setup.tracker, dt=setup.dt, compiled=False, **kw)
    return sim.run(x0, ref, T, law_params(spec.config), every=1)


def test_run_over_the_gap_tolerance_fails_as_the_simulator_raises(tmp_path):
    spec = load_sweep(COARSE)
    (row,) = run_sweep(spec, tmp_path / "strict", executor="serial", figures=False).rows
    assert row["status"] == "residual" and not row["success"]
    assert row["max_res_gap"] > spec.tolerances.gap == 1e-6  # DEFAULTS['checks']
    assert "gap" in row["message"] and "checks.gap" in row["message"]
    with pytest.raises(SimulationError, match=r"gap .* > 1e-06 m \(checks.gap\)"):
        _simulate(spec)

    loose = load_sweep({**COARSE, "checks": LOOSE})
    (row2,) = run_sweep(loose, tmp_path / "loose", executor="serial", figures=False).rows
    assert row2["status"] != "residual", row2["message"]
    res = _simulate(loose, tolerances=loose.tolerances)  # goes through with these
    worst = res.meta["max_residuals"]  # the run checks' own maxima over every state
    # the same residuals (largest per-contact norm over every state) on two plants: the
    # compiled Newton-Euler plant of the sweep and the system's Lagrangian one in the VM
    for n in ("gap", "normal", "psi", "slip"):
        assert worst[n] > 1e-9
        np.testing.assert_allclose(row2[f"max_res_{n}"], worst[n], rtol=1e-6, err_msg=n)
    assert row2["max_res_gap"] > 1e-6  # over the default tolerance: the strict case above
