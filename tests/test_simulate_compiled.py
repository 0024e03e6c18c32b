"""The simulator's compiled path and sampled-data control (issue 12, "Simulation").

Checks: every compiled Function of a simulator equals its SX counterpart to 1e-12 on
random consistent states (continuous law, sampled-data law, model error), whole runs
agree, the plant's lean forward dynamics equal ``TwoArmSystem.xdot`` (a second
formulation), one sampled-data period equals an independent numpy loop (law once, torques
held, RK4 of ``TwoArmSystem.xdot``), sampled-data runs converge to the continuous law at
first order in the period, the fallback to the SX VM without a compiler, the cold build
message and the warm load, the vectorised references against their pointwise values.
"""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest

from casroll import codegen
from casroll.codegen.functions import forward_dynamics
from casroll.control.law import OUTPUT_I, Tracker
from casroll.control.references import Quintic, Sampled
from casroll.model.system import paper_system
from casroll.scenario.tasks import centering_task, grasp_adaptation_task
from casroll.sim.simulator import Simulator

N_STATES = 200


def random_states(system, n: int, seed: int = 0, contact_spread: float = 0.08) -> np.ndarray:
    """``n`` consistent states (n, nx) near the paper's grasp, random ``nu``; the effector
    contact coordinates within ``+-contact_spread`` [m] of the plates' centres."""
    rng = np.random.default_rng(seed)
    h = 0.5 * math.pi
    xs = []
    for _ in range(n):
        u = rng.uniform(-0.3, 0.3, 6)
        xs.append(
            system.consistent_state(
                rng.normal(0.0, 0.2, 3),
                rng.uniform(-0.6, 0.6, 3),
                [*rng.uniform(-contact_spread, contact_spread, 2), h + u[0], h + u[1], h + u[2]],
                [*rng.uniform(-contact_spread, contact_spread, 2), h + u[3], -h + u[4], -h + u[5]],
                rng.normal(0.0, 0.3, 10),
            )
        )
    return np.array(xs)


def assert_close(actual, expected, rtol: float = 1e-12) -> None:
    actual, expected = np.asarray(actual, float), np.asarray(expected, float)
    scale = max(1.0, float(np.max(np.abs(expected))))
    np.testing.assert_allclose(actual, expected, rtol=rtol, atol=rtol * scale)


@pytest.fixture(scope="module")
def system():
    return paper_system()


@pytest.fixture(scope="module")
def tracker(system):
    return Tracker(system, OUTPUT_I)


@pytest.fixture(scope="module")
def plant():
    return paper_system(object_mass=2.4)  # the tracker believes 2.0 kg


def _inputs(tracker, n, seed=0):
    rng = np.random.default_rng(seed)
    X = random_states(tracker.system, n, seed).T
    Y, Yd = (np.array(a) for a in tracker.output_fn.map(n)(X))
    P = np.tile(tracker.params()[:, None], (1, n))
    P[21, : n // 4] = 0.05  # low friction: the cones cannot both be met (fallback squeeze)
    return [
        X,
        Y + rng.normal(0, 0.01, Y.shape),
        Yd + rng.normal(0, 0.1, Yd.shape),
        rng.normal(0, 1.0, Y.shape),
        P,
    ]


@pytest.mark.parametrize("mode", ["continuous", "sampled", "plant"])
def test_compiled_functions_equal_the_sx_functions_on_random_states(tracker, plant, mode):
    kw = {"sampled": {"control_rate": 1000.0}, "plant": {"plant": plant}}.get(mode, {})
    sim = Simulator(tracker, chunk=20, compiled=True, **kw)
    vm = Simulator(tracker, chunk=20, compiled=False, **kw)
    assert sim.uses_compiled_code and not vm.uses_compiled_code
    X, Yd, Yd1, Yd2, P = _inputs(tracker, N_STATES)
    law_args = [X, Yd, Yd1, Yd2, P]
    for role, args in [
        ("law", law_args),
        ("output", [X]),
        ("lie", [X]),
        ("residuals", [X]),
        ("singularity_measures", [X]),
        ("contact_forces", [X, np.random.default_rng(3).normal(0, 20, (12, N_STATES))]),
    ]:
        got, want = sim.mapped(role, N_STATES)(*args), vm.mapped(role, N_STATES)(*args)
        for g, w in zip(got, want, strict=True):
            assert_close(g, w, 1e-12)
    assert 0 < np.sum(sim.mapped("law", N_STATES)(*law_args)[2] == 0) < N_STATES  # both branches
    # The rollout: 20 steps from each of 10 random states with random references.
    rng = np.random.default_rng(4)
    n_ref = 3 if mode != "sampled" else 1
    for k in range(10):
        R = [
            np.tile(np.concatenate([Yd[:, k], Yd1[:, k], 0.1 * Yd2[:, k]])[:, None], (1, 20))
            + rng.normal(0, 1e-3, (30, 20))
            for _ in range(n_ref)
        ]
        assert_close(
            sim._rollout_call(X[:, k], *R, P[:, 0]), vm._rollout_call(X[:, k], *R, P[:, 0])
        )


def test_compiled_and_vm_runs_agree_with_model_error(tracker, plant):
    task = centering_task(tracker.system)
    runs = [
        Simulator(tracker, plant=plant, compiled=c).run(task.x0, task.reference, 0.5, every=5)
        for c in (True, False)
    ]
    for name in ("x", "tau", "lam", "y"):
        assert_close(getattr(runs[0], name), getattr(runs[1], name), 1e-10)
    # The recorded forces are the plant's, from its own contact_forces (another formulation
    # of the dynamics than the lean forward dynamics that moved it).
    lam = np.array(plant.contact_forces.map(len(runs[0].t))(runs[0].x.T, runs[0].tau.T)[0]).T
    assert_close(runs[0].lam, lam, 1e-9)
    assert runs[0].meta["compiled"] and not runs[1].meta["compiled"]


def test_lean_forward_dynamics_equal_the_system_xdot(system):
    fd = forward_dynamics(system)
    X = random_states(system, N_STATES, seed=7).T
    T = np.random.default_rng(8).normal(0, 10, (12, N_STATES))
    assert fd.n_instructions() < 0.5 * system.xdot.n_instructions()
    assert_close(fd.map(N_STATES)(X, T), system.xdot.map(N_STATES)(X, T), 1e-12)


def test_one_sampled_data_period_equals_an_independent_loop(tracker, system):
    """Law once at t_k, torques held, RK4 substeps of the full TwoArmSystem.xdot."""
    task = centering_task(system)
    dt, rate, n = 2.5e-4, 1000.0, 120
    sim = Simulator(tracker, dt=dt, control_rate=rate, compiled=False)
    res = sim.run(task.x0, task.reference, n / rate, every=1, check=False)
    x, p, h = task.x0.copy(), tracker.params(), 1.0 / rate

    def f(xx, tau):
        return np.array(system.xdot(xx, tau)).ravel()

    for k in range(n):
        r = task.reference.sample([k * h])[:, 0]
        tau = np.array(tracker.law(x, r[:10], r[10:20], r[20:], p)[0]).ravel()
        np.testing.assert_allclose(res.tau[k], tau, rtol=1e-10, atol=1e-10)
        for _ in range(4):  # 4 substeps of dt
            k1 = f(x, tau)
            k2 = f(x + dt / 2 * k1, tau)
            k3 = f(x + dt / 2 * k2, tau)
            k4 = f(x + dt * k3, tau)
            x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        assert_close(res.x[k + 1], x, 1e-11)
    assert res.meta["control_rate"] == rate and np.allclose(np.diff(res.t), h)


def test_sampled_data_converges_to_the_continuous_law_at_first_order(tracker, system):
    """Zero-order hold perturbs the loop by O(T): halving the period halves the gap."""
    task = centering_task(system)
    T = 0.4
    cont = Simulator(tracker, dt=2.5e-4, compiled=False).run(task.x0, task.reference, T, every=4)
    gaps = []
    for rate in (500.0, 1000.0, 2000.0):
        run = Simulator(tracker, dt=1 / rate, control_rate=rate, compiled=False).run(
            task.x0, task.reference, T, every=max(1, round(rate / 1000))
        )
        k = np.round(run.t / 1e-3).astype(int)  # the same times on the 1 ms grid of cont
        assert np.allclose(cont.t[k], run.t)
        gaps.append([np.max(np.abs(run.y - cont.y[k])), np.max(np.abs(run.lam - cont.lam[k]))])
    gaps = np.array(gaps)
    ratios = gaps[:-1] / gaps[1:]
    assert np.all((ratios > 1.7) & (ratios < 2.3)), ratios


@pytest.mark.slow
@pytest.mark.parametrize(
    "make, loci_rel, force_rel",
    [(grasp_adaptation_task, 0.01, 0.01), (centering_task, 0.03, 0.12)],
)
def test_paper_tasks_at_1khz_against_the_continuous_law(system, make, loci_rel, force_rel):
    """The paper's tasks with the compiled law at 1 kHz (zero-order hold) against the
    continuous law. Grasp adaptation matches to plotting accuracy (< 1 % of the plotted
    range); centering's step references (4 cm steps of the contact loci) show the
    sampling in the transient: 2.2 % on the loci, 10 % at the normal-force peak
    (docs/sampled_data.md, benchmarks/sampled_data.py). The bounds are those documented
    figures with a margin; that the gaps are the O(T) effect of sampling, and not a bug,
    is the convergence test above and the independent one-period loop."""
    task = make(system)
    tr = Tracker(system, task.output)
    cont = Simulator(tr).run(task.x0, task.reference, task.T, every=1)
    zoh = Simulator(tr, control_rate=1000.0).run(task.x0, task.reference, task.T, every=1)
    assert zoh.meta["compiled"] and zoh.x.shape == cont.x.shape
    # the outputs: the object's pose, then the four contact loci
    loci = slice(system.layout.q.size_of("object"), None)
    loci = np.max(np.abs(zoh.y[:, loci] - cont.y[:, loci])) / np.max(
        np.ptp(cont.y[:, loci], axis=0)
    )
    force = np.max(np.abs(zoh.lam - cont.lam)) / np.max(np.abs(cont.lam))
    assert loci < loci_rel and force < force_rel, (loci, force)
    assert np.all(zoh.cone_ok == 1) and np.max(np.abs(zoh.error[-1])) < 1e-3


def test_no_compiler_falls_back_to_the_vm_with_a_warning(tmp_path, monkeypatch, caplog):
    monkeypatch.setenv("CASROLL_CACHE", str(tmp_path / "empty-cache"))
    monkeypatch.setenv("PATH", str(tmp_path))  # no cc, no gcc
    monkeypatch.delenv("CC", raising=False)
    tr = Tracker(paper_system(), OUTPUT_I)
    task = centering_task(tr.system)
    with caplog.at_level(logging.WARNING, logger="casroll.sim.simulator"):
        res = Simulator(tr, chunk=10).run(task.x0, task.reference, 0.02, every=1)
    assert not res.meta["compiled"] and "SX virtual machine" in caplog.text
    assert "no C compiler" in caplog.text
    with pytest.raises(codegen.CompilerError, match="no C compiler"):
        Simulator(tr, chunk=10, compiled=True).run(task.x0, task.reference, 0.02)


def test_cold_build_says_so_and_a_warm_cache_loads_without_generating(
    tmp_path, monkeypatch, caplog
):
    monkeypatch.setenv("CASROLL_CACHE", str(tmp_path / "cache"))
    tr = Tracker(paper_system(), OUTPUT_I)
    with caplog.at_level(logging.INFO, logger="casroll.codegen"):
        cold = Simulator(tr, chunk=7, compiled=True)
        lib = cold._compiled[0]
    assert not lib.cache_hit and "compiling the simulator of sim_paper_outI" in caplog.text
    caplog.clear()
    from casroll.codegen import simulation

    def no_generation(*a, **k):
        raise AssertionError("a warm cache must not build the Functions")

    monkeypatch.setattr(simulation, "simulator_functions", no_generation)
    with caplog.at_level(logging.INFO, logger="casroll.codegen"):
        warm = Simulator(tr, chunk=7, compiled=True)
        assert warm._compiled[0].cache_hit and warm._compiled[0].library == lib.library
    assert "compiling" not in caplog.text
    # Another chunk or rate is another library.
    assert Simulator(tr, chunk=8, compiled=False).spec != cold.spec


def test_a_large_model_is_not_compiled_unasked(tracker, monkeypatch, caplog):
    import casroll.sim.simulator as simulate

    monkeypatch.setattr(simulate, "AUTO_COMPILE_MAX_INSTRUCTIONS", 1000)
    with caplog.at_level(logging.INFO, logger="casroll.sim.simulator"):
        assert not Simulator(tracker, chunk=9).uses_compiled_code
    assert "too large to compile without being asked" in caplog.text
    assert "compiled=True" in caplog.text


def test_control_rate_is_validated(tracker):
    with pytest.raises(ValueError, match="whole number of steps"):
        Simulator(tracker, dt=1e-3, control_rate=300.0)
    for bad in (0.0, -5.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="positive rate"):
            Simulator(tracker, control_rate=bad)
    with pytest.raises(ValueError, match="needs method='rk4'"):
        task = centering_task(tracker.system)
        Simulator(tracker, control_rate=1000.0, compiled=False).run(
            task.x0, task.reference, 0.01, method="cvodes"
        )
    assert Simulator(tracker, dt=2.5e-4, control_rate=1000.0).spec.substeps == 4


def test_vectorised_references_equal_their_pointwise_values():
    q = Quintic.make(
        np.arange(10.0),
        np.arange(10.0) + 1,
        np.linspace(0, 1, 10),
        np.linspace(0, 1, 10) + np.r_[0, 0.5 * np.ones(9)],
    )
    t = np.r_[np.linspace(-0.5, 3, 333), 0.0, 1.0, 1.5]
    np.testing.assert_array_equal(
        q.sample(t), np.stack([np.concatenate(q.at(float(tk))) for tk in t], 1)
    )
    rng = np.random.default_rng(0)
    T = np.linspace(0, 2, 21)
    s = Sampled(T, *(rng.normal(size=(10, 21)) for _ in range(3)))
    t = np.r_[np.linspace(-0.5, 3, 501), T]
    np.testing.assert_allclose(
        s.sample(t), np.stack([np.concatenate(s.at(float(tk))) for tk in t], 1), atol=1e-13
    )
