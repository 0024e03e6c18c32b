"""The sweep's compiled loop returns the decoupling matrices at the states a single run
checks them at (x0 and each chunk's last state, x_N included), and a run whose matrix is
rank-deficient there is classified ``singular`` at the first such time, as the Simulator
raises (`Tracker.check_decoupling`). References: the loop's own trajectory (its trace,
a second Function) and numpy's SVD of the tracker's decoupling matrix at those states."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from casroll import paper_system
from casroll.control.law import Tracker
from casroll.scenario.tasks import centering_task
from casroll.sim.plants import ParametricPlant
from casroll.sweep.loop import METRICS, ClosedLoop
from casroll.sweep.report import classify
from casroll.sweep.runs import _decoupling

P = Tracker.params()
SUCCESS = {
    "min_cone_margin": -np.inf,
    "min_normal_force": -np.inf,
    "max_final_position_error": np.inf,
    "max_final_angle_error": np.inf,
    "max_final_contact_error": np.inf,
}


@pytest.fixture(scope="module")
def run():
    system = paper_system()
    task = centering_task(system)
    tr = Tracker(system, task.output)
    cl = ClosedLoop(tr, 1e-3, 7, check_every=3)
    N, h = cl.n_steps, cl.dt
    R = [task.reference.sample(np.arange(N) * h + s) for s in (0.0, h / 2, h)]
    x0 = np.array(task.x0)
    th = ParametricPlant(system).theta_model
    args = [x0, *R, np.zeros((x0.size, N)), P, th, np.zeros(8), 0.8, 1.0]
    out = cl.run(*args)
    X = np.vstack([x0, np.array(cl.trace_function(*args))[0 : x0.size].T])  # x_0 .. x_N
    return tr, cl, out, X


def test_matrices_at_the_checked_states(run):
    tr, cl, out, X = run
    assert cl.check_steps == [0, 3, 6, 7]
    ny, m = tr.lie.size_out(1)
    D = np.array(out[3])
    assert D.shape == (ny, m * 4)
    for j, k in enumerate(cl.check_steps):
        ref = np.array(tr.lie(X[k])[1])  # the tracker's Lg Lf h at the trace's x_k
        assert np.allclose(D[:, j * m : (j + 1) * m], ref, rtol=1e-12, atol=1e-12)


def test_rank_deficiency_is_singular_at_the_first_time(run):
    tr, cl, out, X = run
    conds = [np.linalg.cond(np.array(tr.lie(X[k])[1])) for k in cl.check_steps]
    times = [k * cl.dt for k in cl.check_steps]
    extra = {"decoupling_shape": tr.lie.size_out(1), "cond_max": tr.cond_max, "check_times": times}
    ok = _decoupling(SimpleNamespace(extra=extra), np.array(out[3]))
    assert ok["max_cond_decoupling"] == pytest.approx(max(conds), rel=1e-9)
    assert ok["t_first_decoupling_singular"] == -1.0
    # A bound between the conditions: the first check time whose matrix reaches it.
    order = np.argsort(conds)
    cut = 0.5 * (conds[order[-1]] + conds[order[-2]])
    extra["cond_max"] = cut
    bad = _decoupling(SimpleNamespace(extra=extra), np.array(out[3]))
    first = next(t for t, c in zip(times, conds, strict=True) if c >= cut)
    assert bad["t_first_decoupling_singular"] == first
    row = dict(zip(METRICS, np.ravel(np.array(out[1])).tolist(), strict=True))
    row.update(final_position_error=0.0, final_angle_error=0.0, final_contact_error=0.0)
    row.update(final_state_finite=True, **ok)
    assert classify(row, SUCCESS)[0] == "ok"
    row.update(bad)
    status, msg = classify(row, SUCCESS)
    assert status == "singular" and "decoupling" in msg and f"t = {first:.4g} s" in msg, msg
    # A non-finite matrix is never well conditioned.
    nan = np.array(out[3]).copy()
    nan[0, 0] = np.nan
    extra["cond_max"] = tr.cond_max
    assert _decoupling(SimpleNamespace(extra=extra), nan)["t_first_decoupling_singular"] == 0.0
