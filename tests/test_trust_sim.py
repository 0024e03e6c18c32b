"""Issue 10, the simulation side: no silent wrong result, a clear error for bad input.

Class 1 (residual checks at every state, dt against the gains, the +100 pi yaw case),
class 2 (law parameters), class 9 (run arguments). Independent references: the RK4
amplification polynomial against the exact mode ``exp(lambda dt)``; a run whose reference
is shifted by the same 50 turns as the state against the nominal run; checks fed by a
rollout Function that is not the simulator's own.
"""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from casroll.base.defaults import DEFAULTS
from casroll.control.law import Gains, Tracker
from casroll.control.preflight import check_params, rk4_amplification, rk4_error, rk4_gain_check
from casroll.control.references import Quintic
from casroll.model.system import paper_system
from casroll.scenario.tasks import centering_task, grasp_adaptation_task
from casroll.sim.checks import SimulationError, Tolerances
from casroll.sim.simulator import Simulator

TOL = DEFAULTS["checks"]
RESIDUALS = ("gap", "normal", "psi", "slip", "spin")


@pytest.fixture(scope="module")
def system():
    return paper_system()


@pytest.fixture(scope="module")
def centering(system):
    task = centering_task(system)
    return task, Simulator(Tracker(system, task.output), dt=1e-3)


@pytest.fixture(scope="module")
def grasp(system):
    task = grasp_adaptation_task(system)
    return task, Simulator(Tracker(system, task.output), dt=1e-3)


# ---------------------------------------------------------------------- class 1
def test_correct_runs_meet_the_tolerances_by_orders_of_magnitude(centering, grasp):
    """Every state of the paper's tasks (RK4 and CVODES) is far inside the tolerances:
    the largest residual over all steps is at least 1e4 (RK4) / 1e3 (CVODES) times smaller."""
    for task, sim in (centering, grasp):
        for method, margin in (("rk4", 1e4), ("cvodes", 1e3)):
            res = sim.run(task.x0, task.reference, task.T, method=method)
            seen = res.meta["max_residuals"]
            assert set(seen) == set(RESIDUALS)
            for name in RESIDUALS:
                assert seen[name] * margin < TOL[name], (task.name, method, name, seen[name])
            # The recorded residuals are a subset of the checked states.
            for name in RESIDUALS:
                assert np.abs(res.residuals[name]).max() <= 2 * seen[name] + 1e-300


def test_gains_too_fast_for_the_step_stop_the_run(centering, caplog):
    """The issue's case: settling time 5 ms at dt = 1e-3 used to return a 1.4 mm gap."""
    task, sim = centering
    p = Tracker.params(Gains(0.65, 0.005))
    with (
        caplog.at_level(logging.WARNING, logger="casroll"),
        pytest.raises(
            SimulationError,
            match=r"violated at t = 0\.0\d+ s: slip \(slip velocity\) at contact \d is .* m/s > "
            r"0\.0001 m/s \(checks\.slip\); also over tolerance: gap, normal, psi\. "
            r"Likely cause: the time step dt = 0\.001 s is too large for the gains",
        ),
    ):
        sim.run(task.x0, task.reference, 0.5, params=p, every=1)
    assert any("coarse for the gains of every output" in r.getMessage() for r in caplog.records)
    # The same gains with a step 10x smaller pass every check.
    fine = Simulator(sim.tracker, dt=1e-4)
    res = fine.run(task.x0, task.reference, 0.05, params=p)
    assert res.meta["max_residuals"]["gap"] < 1e-6


def test_unstable_step_is_refused_before_the_run(centering):
    task, sim = centering
    p = Tracker.params(Gains(0.65, 0.002))  # |lambda| dt = 3.1
    with pytest.raises(ValueError, match=r"RK4 is unstable on the error dynamics of every output"):
        sim.run(task.x0, task.reference, 0.1, params=p)


def test_rk4_stability_and_error_estimates_against_the_exact_mode():
    # Real axis: RK4 is stable up to |z| = 2.785.
    assert abs(rk4_amplification(-2.78)) < 1 < abs(rk4_amplification(-2.79))
    # The error estimate against the exact mode exp(z n) over one decay time.
    for z in (-0.01 + 0.012j, -0.1 + 0.1j, -0.5):
        n = int(round(1 / abs(z.real)))
        exact = np.exp(z * n)
        rk4 = rk4_amplification(z) ** n
        assert_allclose(abs(rk4 - exact) / abs(exact), rk4_error(z), rtol=0.1)
    # The paper's gains at 1 kHz: 3e-10, no warning, no refusal.
    info = rk4_gain_check(Tracker.params(), 1e-3)
    assert 1e-10 < info["error"] < 1e-9
    assert info["amplification"] < 1


def test_yaw_plus_100_pi_is_refused(system, centering):
    """The issue's +100 pi yaw: a consistent state, but 50 turns from the reference."""
    task, sim = centering
    x0 = task.x0.copy()
    x0[system.layout.x.index("yaw2")] += 100 * math.pi
    system.check_state(x0)  # the state itself is consistent (RPY is periodic)
    with pytest.raises(ValueError, match=r"yaw2 \[rad\] = 314\.159 is .* \(50 turns\)"):
        sim.run(x0, task.reference, 0.5)


def test_yaw_plus_100_pi_with_a_matching_reference_is_the_nominal_run(centering):
    """Root cause of the 0.10 m gap: the reference, not an angle-dependent bug. With the
    reference shifted by the same 50 turns, the run equals the nominal one to round-off."""
    task, sim = centering
    ref = task.reference
    yaw_y = sim.tracker.layout.y.index("yaw2")  # the object's yaw among the outputs
    yaw_x = sim.tracker.system.layout.x.index("yaw2")  # and in the state
    start, goal = np.array(ref.start), np.array(ref.goal)
    start[yaw_y] += 100 * math.pi
    goal[yaw_y] += 100 * math.pi
    shifted = Quintic(tuple(start), tuple(goal), ref.t0, ref.t1)
    x0 = task.x0.copy()
    x0[yaw_x] += 100 * math.pi
    a = sim.run(x0, shifted, 0.3)
    b = sim.run(task.x0, ref, 0.3)
    a.x[:, yaw_x] -= 100 * math.pi
    assert_allclose(a.x, b.x, rtol=0, atol=1e-12)


def _perturbed(sim, column, chunk_index):
    """A rollout (not the simulator's own: it wraps it) that lifts effector 1 by 1e-5 m at
    one state of one chunk: the checks must catch it whichever rollout made the chunk."""
    roll = sim._rollout_call  # the compiled rollout or the SX one
    calls = {"n": 0}

    def rollout(x, *args):
        X = np.array(roll(x, *args))
        if calls["n"] == chunk_index:
            X[2, column] += 1e-5
        calls["n"] += 1
        return X

    return rollout


def test_every_state_of_a_chunk_is_checked_whatever_produced_it(centering, monkeypatch):
    task, sim = centering
    for compiled in (False, None):  # the SX rollout and (if a compiler works) the C one
        fresh = Simulator(sim.tracker, dt=1e-3, compiled=compiled)
        monkeypatch.setitem(fresh.__dict__, "_rollout_call", _perturbed(fresh, 3, 1))
        # State 104 is not stored (every = 10) but checked.
        with pytest.raises(SimulationError, match=r"violated at t = 0\.104 s: gap .* contact 1"):
            fresh.run(task.x0, task.reference, 0.3, every=10)


def test_checks_apply_to_cvodes_and_to_a_plant(centering, system):
    task, sim = centering
    tight = Tolerances(gap=1e-13)
    strict = Simulator(sim.tracker, dt=1e-3, tolerances=tight)
    with pytest.raises(SimulationError, match=r"gap .* > 1e-13 .*adaptive integrator"):
        strict.run(task.x0, task.reference, 0.5, method="cvodes")
    plant = paper_system(object_mass=2.2)
    model_error = Simulator(sim.tracker, dt=1e-3, plant=plant, tolerances=Tolerances(gap=1e-14))
    with pytest.raises(SimulationError, match=r"gap .* > 1e-14"):
        model_error.run(task.x0, task.reference, 1.0)
    ok = Simulator(sim.tracker, dt=1e-3, plant=plant).run(task.x0, task.reference, 0.5)
    assert ok.meta["max_residuals"]["gap"] < 1e-10


def test_tolerances_are_validated():
    for bad in (0.0, -1.0, math.nan, math.inf, "1e-6"):
        with pytest.raises(ValueError, match="tolerance gap must be a finite number > 0"):
            Tolerances(gap=bad)


# ---------------------------------------------------------------------- class 2
@pytest.mark.parametrize(
    ("kw", "what"),
    [
        ({"mu": math.nan}, "mu"),
        ({"mu": 0.0}, "mu"),
        ({"mu": -0.5}, "mu"),
        ({"mu": math.inf}, "mu"),
        ({"fn_min": -1.0}, "fn_min"),
        ({"fn_min": math.nan}, "fn_min"),
        ({"fn_min": math.inf}, "fn_min"),
        ({"cone_margin": math.nan}, "cone_margin"),
        ({"cone_margin": 0.0}, "cone_margin"),
        ({"cone_margin": 1.5}, "cone_margin"),
    ],
)
def test_tracker_params_reject_bad_values(kw, what):
    with pytest.raises(ValueError, match=rf"{what} must be"):
        Tracker.params(**kw)


@pytest.mark.parametrize(
    ("zeta", "ts"), [(math.inf, 0.5), (0.65, math.inf), (math.nan, 0.5), (0.0, 0.5), (0.65, -1)]
)
def test_gains_reject_bad_values(zeta, ts):
    with pytest.raises(ValueError, match="Gains: damping and settling time must be"):
        Gains(zeta, ts)


@pytest.mark.parametrize(
    ("index", "value", "match"),
    [
        (3, 0.0, r"Kp\[3\] \(gain of roll2 \[rad\]\) must be a finite number > 0"),
        (12, -1.0, r"Kd\[2\] \(gain of z2 \[m\]\) must be a finite number > 0"),
        (0, math.nan, r"Kp\[0\]"),
        (19, math.inf, r"Kd\[9\]"),
        (20, -1.0, r"fn_min \(params\[20\]\) must be a finite number >= 0"),
        (20, math.inf, r"fn_min"),
        (21, 0.0, r"mu \(params\[21\], the friction coefficient\) must be"),
        (22, 1.5, r"cone_margin \(params\[22\], the design margin\) must be a number in"),
        (21, math.nan, r"mu \(params\[21\]"),
    ],
)
def test_simulator_rejects_bad_raw_params(centering, index, value, match):
    task, sim = centering
    p = Tracker.params()
    p[index] = value
    with pytest.raises(ValueError, match=match):
        sim.run(task.x0, task.reference, 0.01, params=p)


def test_nan_mu_on_grasp_adaptation_is_refused(grasp):
    """The issue's case: mu = NaN used to run with cone_ok = 1 and a 10 N cone violation."""
    task, sim = grasp
    p = Tracker.params()
    p[21] = math.nan
    with pytest.raises(ValueError, match=r"mu \(params\[21\]"):
        sim.run(task.x0, task.reference, 0.1, params=p)
    with pytest.raises(ValueError, match="params must be 23 numbers"):
        check_params(["a"] * 23)


# ---------------------------------------------------------------------- class 9
@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"T": 1e-4}, r"T = 0\.0001 s is shorter than one step dt = 0\.001 s"),
        ({"T": 0.0007 * 3 + 0.0011}, r"not a whole number of steps"),
        ({"T": math.nan}, r"T \(duration \[s\]\) must be a finite number > 0"),
        ({"T": -1.0}, r"T \(duration \[s\]\) must be a finite number > 0"),
        ({"T": math.inf}, r"T \(duration \[s\]\)"),
        ({"every": 0}, r"every must be a positive integer"),
        ({"every": 2.5}, r"every must be a positive integer .*, got 2\.5"),
        ({"every": -3}, r"every must be a positive integer"),
        ({"every": True}, r"every must be a positive integer"),
        ({"method": None}, r"unknown method None"),
    ],
)
def test_run_arguments_are_validated(centering, kw, match):
    task, sim = centering
    args = {"T": 0.01, **kw}
    T = args.pop("T")
    with pytest.raises(ValueError, match=match):
        sim.run(task.x0, task.reference, T, **args)


def test_dt_larger_than_T_is_refused(centering):
    task, sim = centering
    coarse = Simulator(sim.tracker, dt=0.7)
    with pytest.raises(ValueError, match=r"T = 1 s is not a whole number of steps dt = 0\.7 s"):
        coarse.run(task.x0, task.reference, 1.0)


@pytest.mark.parametrize("dt", [0.0, -1e-3, math.nan, math.inf])
def test_simulator_step_is_validated(centering, dt):
    with pytest.raises(ValueError, match=r"dt must be positive \(a finite number > 0"):
        Simulator(centering[1].tracker, dt=dt)


@pytest.mark.parametrize("chunk", [0, -1, 2.5])
def test_simulator_chunk_is_validated(centering, chunk):
    with pytest.raises(ValueError, match=r"chunk must be a positive integer"):
        Simulator(centering[1].tracker, chunk=chunk)


def test_cvodes_and_rk4_share_the_output_grid(centering):
    """T < dt * every used to give CVODES one sample at t = 0; now both methods keep
    every n-th step and the last one."""
    task, sim = centering
    for T, every in ((0.005, 10), (0.023, 10), (0.02, 10)):
        a = sim.run(task.x0, task.reference, T, every=every)
        b = sim.run(task.x0, task.reference, T, every=every, method="cvodes")
        assert_allclose(a.t, b.t, rtol=0, atol=1e-15)
        assert a.t[-1] == pytest.approx(T, abs=1e-15)
        assert_allclose(a.x, b.x, rtol=0, atol=1e-9)


def test_vectorised_quintic_sample_is_the_pointwise_reference_bit_for_bit():
    rng = np.random.default_rng(0)
    t0 = rng.uniform(0, 1, 10)
    t1 = np.where(rng.uniform(size=10) < 0.3, t0, t0 + rng.uniform(0.5, 2, 10))  # steps too
    q = Quintic.make(rng.standard_normal(10), rng.standard_normal(10), t0, t1)
    t = np.concatenate([rng.uniform(-1, 3, 300), q.t0, q.t1])
    pointwise = np.stack([np.concatenate(q.at(float(tk))) for tk in t], axis=1)
    assert np.array_equal(q.sample(t), pointwise)


def test_unstable_step_names_the_component_with_its_own_gains(centering):
    task, sim = centering
    p = Tracker.params()
    p[7] = 9.467e6  # Kp of v1 only
    p[17] = 4000.0
    with pytest.raises(
        ValueError, match=r"unstable on the error dynamics of v1 \(kp = 9\.467e\+06"
    ):
        sim.run(task.x0, task.reference, 0.1, params=p)


def test_sampled_data_poles_against_scipy_zoh_discretisation():
    """zoh_poles against scipy's exact ZOH discretisation of the double integrator with the
    state feedback v = -kp e - kd e' (an independent formulation)."""
    from scipy.signal import cont2discrete

    from casroll.control.preflight import zoh_poles

    A, B = np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]])
    for kp, kd, T in ((151.5, 16.0, 1e-3), (1.515e4, 160.0, 1e-2), (1.515e4, 160.0, 2e-2)):
        Ad, Bd, *_ = cont2discrete((A, B, np.eye(2), np.zeros((2, 1))), T, method="zoh")
        want = np.sort_complex(np.linalg.eigvals(Ad - Bd @ np.array([[kp, kd]])))
        got = np.sort_complex(zoh_poles(kp, kd, T)[0])
        assert_allclose(got, want, rtol=1e-10, atol=1e-12)


def test_sampled_data_control_rate_against_the_gains(centering, caplog):
    task, sim = centering
    fast = Tracker.params(Gains(0.65, 0.05))  # wn = 123 rad/s
    with pytest.raises(ValueError, match=r"control period 0\.02 s is too long for the gains"):
        Simulator(sim.tracker, dt=1e-3, control_rate=50.0).run(
            task.x0, task.reference, 0.1, params=fast
        )
    with caplog.at_level(logging.WARNING, logger="casroll"):
        Simulator(sim.tracker, dt=1e-3, control_rate=100.0).run(
            task.x0, task.reference, 0.05, params=fast, check=False
        )
    assert any("the sampled outer loop differs" in r.getMessage() for r in caplog.records)
    # The paper's gains at 1 kHz sampled-data control: every check passes, no warning.
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="casroll"):
        res = Simulator(sim.tracker, dt=1e-3, control_rate=1000.0).run(
            task.x0, task.reference, task.T
        )
    assert not [r for r in caplog.records if "gains" in r.getMessage()]
    for name, value in res.meta["max_residuals"].items():
        assert value * 1e4 < TOL[name], (name, value)
