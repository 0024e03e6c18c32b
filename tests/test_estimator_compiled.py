"""The EKF compiled (issue 24) and its consistency.

* ``RollingEKF(evaluation=...)``: the process and measurement Functions as generated C
  (``casroll.codegen``) give the same filter as CasADi's virtual machine (1e-12; measured
  bitwise), ``"auto"`` falls back to the VM without a compiler, ``"compiled"`` raises.
* NEES consistency: 50 seeded runs of the filter on casroll's own plant (the sampled-data
  simulator at 0.25 ms, an integrator other than the filter's 1 ms RK4 step), measurements
  drawn with the filter's own measurement noise; the mean NEES over the runs against the
  chi-square 95 % band (scipy.stats). With the process noise matched to that plant (none:
  the default ``EKFNoise`` process noise makes the filter pessimistic, NEES ~15 of 38).
* On MuJoCo (measured, see ``docs/mujoco_loop.md``): the error is a deterministic model
  bias (MuJoCo's soft contact), the same with the tactile noise off; NEES stays above its
  band, the matched noises bring it down by orders of magnitude.
"""

from __future__ import annotations

import logging

import numpy as np
import pytest

from casroll.codegen.errors import CompilerError
from casroll.control.law import Tracker
from casroll.estimator import ekf as ekf_mod
from casroll.estimator.ekf import EKFNoise, RollingEKF, measurement_layout
from casroll.model.system import paper_system
from casroll.scenario.tasks import centering_task, grasp_adaptation_task
from casroll.sim.simulator import Simulator

stats = pytest.importorskip("scipy.stats")


@pytest.fixture(scope="module")
def system():
    return paper_system()


def _steps(ekf, x0, tau, n=25, seed=0):
    """``n`` predict/update steps with random held inputs and noisy measurements."""
    rng = np.random.default_rng(seed)
    ekf.start(x0, np.full(x0.size, 1e-8))
    ref = RollingEKF(ekf.system, ekf.period, evaluation="vm")  # the measurement to perturb
    nis = []
    for _ in range(n):
        ekf.predict(tau + rng.normal(scale=0.1, size=tau.size))
        z = np.ravel(np.array(ref.measure(ekf.x)[0]))
        nis.append(ekf.update(z + 1e-5 * rng.normal(size=z.size)))
    return ekf.x.copy(), ekf.P.copy(), np.array(nis)


def test_compiled_filter_equals_the_virtual_machine(system):
    """Same inputs, both evaluations: the states, covariances and NIS agree to 1e-12
    (relative to their size) over 25 steps; the compiled filter is really compiled."""
    task = centering_task(system)
    tau = np.zeros(system.layout.ntau)
    comp = RollingEKF(system, 1e-3, evaluation="compiled")
    vm = RollingEKF(system, 1e-3, evaluation="vm")
    a, b = _steps(comp, task.x0, tau), _steps(vm, task.x0, tau)
    if comp.path != "compiled":
        pytest.skip(f"no C compiler: {comp.numeric[3]}")
    assert vm.path == "vm"
    assert comp.numeric[3].endswith(".so") or ".so" in comp.numeric[3]
    for u, v in zip(a, b, strict=True):
        assert np.max(np.abs(u - v)) <= 1e-12 * max(1e-300, np.max(np.abs(v)))
    # the steps did something: the state moved and the covariance changed
    assert np.max(np.abs(a[0] - task.x0)) > 1e-6
    assert np.all(np.isfinite(a[1]))


def test_auto_falls_back_to_the_vm_without_a_compiler(system, monkeypatch, caplog):
    def no_compiler(*a, **k):
        raise CompilerError("no C compiler found (tried cc, gcc)")

    monkeypatch.setattr(ekf_mod, "compile_functions", no_compiler)
    with caplog.at_level(logging.WARNING, logger="casroll.estimator"):
        auto = RollingEKF(system, 1e-3, evaluation="auto")
        assert auto.path == "vm"
    assert "virtual machine" in caplog.text
    with pytest.raises(CompilerError, match="no C compiler"):
        _ = RollingEKF(system, 1e-3, evaluation="compiled").numeric
    with pytest.raises(ValueError, match="evaluation must be one of auto, compiled, vm"):
        RollingEKF(system, 1e-3, evaluation="fast")


def _nees_runs(system, noise, seeds=50, T=0.05, make=centering_task):
    """NEES per run and control period of the filter on casroll's own plant."""
    L = system.layout
    task = make(system)
    tracker = Tracker(system, task.output)
    sim = Simulator(tracker, dt=2.5e-4, control_rate=1000.0, compiled=False)
    run = sim.run(task.x0, task.reference, T, every=1)
    ekf = RollingEKF(system, 1e-3, noise=noise)
    Z = np.array([np.ravel(np.array(ekf.measure(x)[0])) for x in run.x])
    # the truth is on the contact manifold: its contact residuals are zero to round-off
    assert np.abs(Z[:, measurement_layout(system)["constraint"]]).max() < 1e-12
    sd = np.sqrt(np.diag(ekf.R))
    P0 = np.full(L.nx, 1e-12)
    out = np.zeros((seeds, run.x.shape[0]))
    for seed in range(seeds):
        rng = np.random.default_rng(seed)
        ekf.start(run.x[0] + np.sqrt(P0) * rng.normal(size=L.nx), P0)
        for k in range(run.x.shape[0]):
            if k:
                ekf.predict(run.tau[k - 1])
            ekf.update(Z[k] + sd * rng.normal(size=sd.size))
            e = run.x[k] - ekf.x
            out[seed, k] = e @ np.linalg.solve(ekf.P, e)
    return out


@pytest.mark.parametrize("make", [centering_task, grasp_adaptation_task])
def test_nees_inside_its_band_over_50_seeded_runs(system, make):
    """Both paper tasks, 50 ms (51 updates), 50 seeds: the mean NEES over the runs is inside the
    chi-square 95 % band [35.6, 40.5] (38 states) at >= 85 % of the periods (measured 96 % in
    both, mean 37.9 and 38.0). The process noise matched to this plant (1e-10, 1e-7 /s); with the
    default process noise the filter is pessimistic (NEES ~15: below the band), which the
    test sees."""
    L = system.layout
    lo, hi = stats.chi2.ppf([0.025, 0.975], 50 * L.nx) / 50
    matched = EKFNoise(process_q=1e-10, process_U=1e-10, process_nu=1e-7)
    m = _nees_runs(system, matched, make=make).mean(axis=0)
    inside = np.mean((m >= lo) & (m <= hi))
    assert inside >= 0.85, (inside, m)
    assert lo <= m.mean() <= hi
    pessimistic = _nees_runs(system, EKFNoise(), seeds=10, make=make).mean(axis=0)
    assert pessimistic[-20:].max() < stats.chi2.ppf(0.025, 10 * L.nx) / 10
