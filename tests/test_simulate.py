"""Closed-loop simulation of the paper's tasks: constraints, grasp forces, zero dynamics,
integrators, results on disk, error paths, and the figures drawn from a run.

Independent checks: the normal forces of a static grasp against the closed form of a ball
held by friction (``fn = (m g / 2) cos(beta) / sin(alpha + beta)``), RK4 against CVODES,
files against what was saved.
"""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure
from numpy.testing import assert_allclose, assert_array_equal
from oracles import newton_euler_residuals

from casroll.control.forces import force_measures
from casroll.control.law import Gains, Tracker
from casroll.control.references import Quintic, Sampled
from casroll.model.system import paper_system
from casroll.scenario.tasks import centering_task, grasp_adaptation_task
from casroll.show.plots import paper_figures, summarize
from casroll.sim.simulator import SimResult, SimulationError, Simulator, Tolerances

MU = 0.5  # real friction coefficient; the law keeps |Ft| <= 0.9 MU fn
FN_MIN = 1.0  # default Tracker.params fn_min [N]
RESIDUAL_NAMES = ("gap", "normal", "psi", "slip", "spin")


# ---------------------------------------------------------------------- fixtures
#: The pole tests roll a contact past the 0.2 m plate on its way to the ball's pole: the
#: opt-out (a warning, not an error, off the plate) lets them reach the pole.
PLATE_WARNS = Tolerances(plate_overhang=math.inf)


@pytest.fixture(scope="module")
def system():
    return paper_system()


@pytest.fixture(scope="module")
def centering(system):
    task = centering_task(system)
    sim = Simulator(Tracker(system, task.output), dt=1e-3)
    return task, sim, sim.run(task.x0, task.reference, task.T, every=10)


@pytest.fixture(scope="module")
def grasp(system):
    task = grasp_adaptation_task(system)
    sim = Simulator(Tracker(system, task.output), dt=1e-3)
    return task, sim, sim.run(task.x0, task.reference, task.T, every=10)


@pytest.fixture(scope="module", params=["centering", "grasp"])
def run(request):
    return request.getfixturevalue(request.param)


def test_residuals_and_arm_measures_are_read_when_first_asked_for(system, centering):
    """A run's stored residuals and the arms' least singularity measures are evaluated on
    first read, once (``Simulator.run`` does not need them: its checks have held every
    state), and equal the model's SX Functions on ``res.x``."""
    task, sim, _ = centering
    res = sim.run(task.x0, task.reference, 0.2, every=5)
    names = ["gap", "normal", "psi", "slip", "spin"]
    assert not set(dict.keys(res.residuals)) and "min_arm_measures" not in dict.keys(res.meta)
    assert res.meta["max_residuals"]["gap"] > 0  # the run's checks saw every state
    assert list(res.residuals) == names and set(dict.keys(res.residuals)) == set(names)
    for i, name in enumerate(names):
        want = np.stack([np.ravel(np.array(system.residuals(x)[i])) for x in res.x])
        assert_allclose(res.residuals[name], want, rtol=0, atol=1e-13)
    sm = [system.singularity_measures(x) for x in res.x]
    for k in (1, 2):
        want = min(float(np.min(np.array(s[2 + k]))) for s in sm)
        got = min(res.meta["min_arm_measures"][f"arm{k}"].values())
        assert got == pytest.approx(want, rel=1e-12)


# ---------------------------------------------------------------------- the tasks
def test_result_layout(run):
    task, sim, res = run
    K = int(round(task.T / (sim.dt * 10))) + 1
    assert_allclose(res.t, np.linspace(0.0, task.T, K), rtol=0, atol=1e-12)
    shapes = {"x": 38, "y": 10, "ydot": 10, "y_ref": 10, "tau": 12, "lam": 8}
    for name, n in shapes.items():
        assert getattr(res, name).shape == (K, n), name
    assert res.cone_ok.shape == (K,)
    assert_array_equal(res.x[0], task.x0)
    assert res.meta["output"] == task.output.name
    assert res.meta["method"] == "rk4"
    assert set(res.residuals) == set(RESIDUAL_NAMES)


def test_outputs_reach_the_goal(run):
    task, _, res = run
    assert_allclose(res.y[-1], task.reference.goal, rtol=0, atol=1e-9)
    assert_allclose(res.ydot[-1], 0.0, atol=1e-8)


def test_rolling_constraints_hold(run):
    res = run[2]
    worst = res.max_residuals()
    for name in RESIDUAL_NAMES:
        assert worst[name] <= 1e-9, (name, worst[name])


def test_forces_stay_in_compression_and_inside_the_cone(run):
    res = run[2]
    fm = force_measures(res.lam, mu=MU)
    assert np.min(fm["normal"]) >= FN_MIN
    assert np.min(fm["cone_margin"]) >= 0.0
    # The law designs for 0.9 mu: the real cone keeps a margin of 0.1 mu fn.
    assert np.all(fm["tangential"] <= 0.9 * MU * fm["normal"] * (1 + 1e-9))
    assert np.all(res.cone_ok == 1)


@pytest.mark.parametrize(("which", "alpha", "k"), [("centering", 0.0, 0), ("grasp", 0.5, -1)])
def test_static_grasp_normal_force_closed_form(request, system, which, alpha, k):
    # At rest, with both contacts alpha below the ball's equator, each arm carries half the
    # weight and the least squeeze puts the force on the (design) cone:
    # fn = (m g / 2) cos(beta) / sin(alpha + beta), tan(beta) = 0.9 mu. On the equator
    # (start of both tasks) that is m g / (2 mu_design): friction alone holds the ball.
    res = request.getfixturevalue(which)[2]
    assert_allclose(res.ydot[k], 0.0, atol=1e-8)  # the object is at rest there
    m, g = system.obj_body.mass, 9.81
    beta = math.atan(0.9 * MU)
    fn = force_measures(res.lam[k], mu=MU)["normal"]
    assert_allclose(fn, m * g / 2 * math.cos(beta) / math.sin(alpha + beta), rtol=1e-6)


def test_centering_zero_dynamics_bounded_and_settled(system, centering):
    res = centering[2]
    for block in ("U2", "U4"):
        uv = res.x[:, system.layout.x[block]]  # a contact point (u, v) on the ball
        assert np.all(np.isfinite(uv))
        u = uv[:, 0]
        assert np.min(np.minimum(u, math.pi - u)) > 0.5  # far from the chart poles 0, pi
        assert np.ptp(uv[:, 1]) < 1.0
        # Rolling is nonholonomic: centred on the effectors, the points on the ball drifted.
        assert np.max(np.abs(uv[-1] - uv[0])) > 0.1
        # ... and settled: their rate over the last 0.1 s is nil.
        rate = np.abs(uv[-1] - uv[-11]) / (res.t[-1] - res.t[-11])
        assert np.max(rate) < 1e-6


def test_grasp_zero_dynamics_bounded_and_settled(system, grasp):
    res = grasp[2]
    for block in ("U1", "U3"):
        uv = res.x[:, system.layout.x[block]]  # a contact point (u, v) on its plate
        assert np.all(np.isfinite(uv))
        assert np.max(np.abs(uv)) < 0.1  # on the 0.2 x 0.2 m effector plate
        assert np.max(np.abs(uv[-1] - uv[0])) > 0.01
        rate = np.abs(uv[-1] - uv[-11]) / (res.t[-1] - res.t[-11])
        assert np.max(rate) < 1e-6


def test_cvodes_agrees_with_rk4(centering):
    task, sim, rk4 = centering
    cv = sim.run(task.x0, task.reference, task.T, method="cvodes")
    assert cv.meta["method"] == "cvodes"
    assert_allclose(cv.t, rk4.t, rtol=0, atol=1e-12)
    assert np.max(np.abs(cv.x[-1] - rk4.x[-1])) < 1e-6
    assert_allclose(cv.x, rk4.x, rtol=0, atol=1e-6)
    assert max(cv.max_residuals().values()) <= 1e-9


# ---------------------------------------------------------------------- results on disk
def test_save_load_round_trip(tmp_path, grasp):
    res = grasp[2]
    path = res.save(tmp_path / "sub" / "run.npz")
    assert path == tmp_path / "sub" / "run.npz"
    back = SimResult.load(path)
    for name in ("t", "x", "y", "ydot", "y_ref", "ydot_ref", "yddot_ref", "tau", "lam"):
        assert_array_equal(getattr(back, name), getattr(res, name))
    assert_array_equal(back.cone_ok, res.cone_ok)
    assert set(back.residuals) == set(res.residuals)
    for name, r in res.residuals.items():
        assert_array_equal(back.residuals[name], r)
    assert back.meta == res.meta
    assert sorted(os.listdir(path.parent)) == ["run.npz"]  # no temporary file left


def test_save_is_atomic(tmp_path, monkeypatch, grasp):
    res = grasp[2]
    target = tmp_path / "run.npz"

    def boom(fh, **arrays):
        fh.write(b"PK\x03\x04 half a file")  # a partial write, then failure
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez_compressed", boom)
    with pytest.raises(OSError, match="disk full"):
        res.save(target)
    assert not target.exists()
    assert os.listdir(tmp_path) == []
    # An existing result is not clobbered by a failed save.
    monkeypatch.undo()
    res.save(target)
    monkeypatch.setattr(np, "savez_compressed", boom)
    with pytest.raises(OSError, match="disk full"):
        res.save(target)
    assert os.listdir(tmp_path) == ["run.npz"]
    assert_array_equal(SimResult.load(target).x, res.x)


# ---------------------------------------------------------------------- error paths
def test_inconsistent_initial_state_raises(centering):
    task, sim, _ = centering
    Lx = sim.tracker.system.layout.x
    x0 = task.x0.copy()
    x0[Lx.index("z1")] += 1e-3  # lift effector 1 off the ball by 1 mm
    with pytest.raises(
        ValueError, match=r"inconsistent state: effector and object contact points are apart"
    ):
        sim.run(x0, task.reference, 0.01)
    x0 = task.x0.copy()
    x0[Lx.index("z2'")] = 0.1  # nu holds the independent velocities: any nu is consistent
    sim.tracker.system.check_state(x0)
    x0 = task.x0.copy()
    # the contact coordinate on the ball no longer where the effector touches
    x0[Lx.index("u2")] += 0.01
    with pytest.raises(ValueError, match="inconsistent state"):
        sim.run(x0, task.reference, 0.01)
    with pytest.raises(ValueError, match="shape"):
        sim.run(task.x0[:37], task.reference, 0.01)


def test_bad_arguments_raise(centering):
    task, sim, _ = centering
    ref9 = Quintic.make(np.zeros(9), np.ones(9))
    with pytest.raises(ValueError, match="10 components"):
        sim.run(task.x0, ref9, 0.01)
    with pytest.raises(ValueError, match="params must have shape"):
        sim.run(task.x0, task.reference, 0.01, params=np.ones(21))
    with pytest.raises(ValueError, match="unknown method"):
        sim.run(task.x0, task.reference, 0.01, method="euler")
    with pytest.raises(ValueError, match="shorter than one step"):
        sim.run(task.x0, task.reference, 1e-4)
    grid = np.array([0.0, 1.0])
    y = np.array(task.reference.sample(grid)[:10])
    sampled = Sampled(grid, y, np.zeros_like(y), np.zeros_like(y))
    with pytest.raises(ValueError, match="needs a Quintic"):
        sim.run(task.x0, sampled, 0.01, method="cvodes")
    with pytest.raises(ValueError, match="dt must be positive"):
        Simulator(sim.tracker, dt=0.0)


def test_reference_onto_the_sphere_pole_raises(system, grasp):
    # Roll contact 1 down to the ball's south pole u2 = pi in 0.5 s (quintic, exact
    # tracking): the chart of U2 is singular there.
    task, sim, _ = grasp
    start = np.array(task.reference.start)
    goal = start.copy()
    goal[6] = math.pi
    t1 = np.where(np.arange(10) == 6, 0.5, 0.0)
    ref = Quintic.make(start, goal, 0.0, t1)
    sim = Simulator(sim.tracker, dt=1e-3, tolerances=PLATE_WARNS)
    with pytest.raises(SimulationError, match=r"U2 \(object, contact 1\) reached a singular point"):
        sim.run(task.x0, ref, 0.6)


def test_step_through_the_pole_raises(system):
    task = grasp_adaptation_task(system, lower=1.6, T=0.4)
    sim = Simulator(Tracker(system, task.output), dt=1e-3, tolerances=PLATE_WARNS)
    with pytest.raises(SimulationError, match="singular"):
        sim.run(task.x0, task.reference, task.T)


# ---------------------------------------------------------------------- figures
def test_paper_figures_and_summary(tmp_path, run):
    task, _, res = run
    figs = paper_figures(res, tmp_path, mu=MU, prefix=f"{task.name}_")
    assert set(figs) == {
        "effector_loci",
        "object_motion",
        "object_contacts",
        "effector_contacts",
        "forces",
        "tracking_errors",
    }
    for path in figs.values():
        assert path.parent == tmp_path
        assert path.name.startswith(task.name)
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(os.listdir(tmp_path)) == sorted(p.name for p in figs.values())
    s = summarize(res, mu=MU)
    json.dumps(s)  # JSON-able
    assert s["max_final_error"] < 1e-9
    assert s["cone_ok_min"] == 1.0
    assert min(s["min_normal_force"]) >= FN_MIN
    assert min(s["min_cone_margin"]) >= 0.0
    assert set(s["steps"]) == (
        {"u1", "v1", "u3", "v3"} if task.output.name == "I" else {"u2", "u4"}
    )


def test_figure_write_is_atomic(tmp_path, monkeypatch, centering):
    res = centering[2]

    def boom(self, fname, **kw):
        with open(fname, "wb") as fh:
            fh.write(b"\x89PNG partial")
        raise RuntimeError("renderer failed")

    monkeypatch.setattr(Figure, "savefig", boom)
    with pytest.raises(RuntimeError, match="renderer failed"):
        paper_figures(res, tmp_path)
    assert os.listdir(tmp_path) == []


def test_atomic_write_gives_the_usual_permissions(tmp_path):
    from casroll.sim.simulator import atomic_write

    umask = os.umask(0)
    os.umask(umask)
    target = tmp_path / "f.txt"
    atomic_write(target, lambda tmp: Path(tmp).write_text("x"))
    assert target.stat().st_mode & 0o777 == 0o666 & ~umask


def test_result_reports_the_decoupling_condition_number(system, run):
    """meta['max_cond_decoupling'] is the largest cond(Lg Lf h) over the recorded states.

    ``Lg Lf h = dy''/dtau`` computed here without the tracker's Lie derivatives: ``y'' = J
    nu' + (terms without tau)`` with ``J = dy'/dnu`` from the kinematics (output I: ``y' =
    nu``; output II: the object rows of ``nu`` and the rows of ``U' = S2 nu`` of u2, v2, u4,
    v4) and ``dnu'/dtau`` from differences of the system's ``xdot`` (affine in tau).
    """
    task, _, res = run
    conds = []
    for x in res.x:
        xd0 = np.array(system.xdot(x, np.zeros(12))).ravel()
        g3 = np.column_stack(
            [np.array(system.xdot(x, e)).ravel()[28:38] - xd0[28:38] for e in np.eye(12)]
        )
        if task.output.name == "I":
            J = np.eye(10)
        else:
            S2 = np.array(system.S2(x[system.layout.x["q"]], x[system.layout.x["U"]]))
            J = np.vstack([np.eye(10)[:6], S2[[2, 3, 7, 8]]])
        conds.append(np.linalg.cond(J @ g3))
    assert_allclose(res.meta["max_cond_decoupling"], max(conds), rtol=1e-6)
    assert res.meta["max_cond_decoupling"] < 1e4


# ---------------------------------------------------------------------- model error
@pytest.fixture(scope="module")
def plant_run(system):
    """Grasp adaptation by a law built for a 2.5 kg ball on the true 2.0 kg plant (every
    RK4 step recorded)."""
    model = paper_system(object_mass=2.5, name="model")
    task = grasp_adaptation_task(model, T=0.5)
    tracker = Tracker(model, task.output)
    sim = Simulator(tracker, dt=1e-3, plant=system)
    return task, sim, sim.run(task.x0, task.reference, task.T, every=1)


def test_plant_run_records_the_plants_contact_forces(system, plant_run):
    """The recorded forces are those of the plant: (1) equal to the plant's own
    contact_forces at the recorded state and torques; (2) they satisfy Newton-Euler for
    the plant's three bodies with the accelerations of the recorded motion (five-point
    differences of the poses, tests/oracles.py); the law's prediction for the 2.5 kg
    model does not (1.2 N off)."""
    task, sim, res = plant_run
    assert res.meta["plant_object_mass"] == 2.0 and res.meta["model_object_mass"] == 2.5
    K = len(res.t)
    lam_plant = np.array(system.contact_forces.map(K)(res.x.T, res.tau.T)[0]).T
    scale = np.abs(res.lam).max()
    assert_allclose(res.lam, lam_plant, rtol=0, atol=1e-9 * scale)
    R = task.reference.sample(res.t)
    p = sim.tracker.params()
    lam_law = np.array(sim.tracker.law.map(K)(res.x.T, R[:10], R[10:20], R[20:], p)[1]).T
    assert np.abs(lam_law - res.lam).max() > 0.5  # the model error is visible in the forces
    h = sim.dt
    for k in range(2, K - 2, 7):
        for lam, ok in ((res.lam[k], True), (lam_law[k], False)):
            r, fscale = newton_euler_residuals(system, res.x[k - 2 : k + 3], res.tau[k], lam, h)
            worst = max(np.abs(np.concatenate(v)).max() for v in r.values()) / fscale
            if ok:
                assert worst < 1e-8, (res.t[k], r)
            elif k > 50:  # once the ball accelerates, the wrong forces show
                assert worst > 1e-3, (res.t[k], r)


def test_plant_run_follows_the_plant_not_the_model(system, plant_run):
    """x' of the recorded run is the plant's xdot under the recorded torques (five-point
    differences), not the model's."""
    _, sim, res = plant_run
    model = sim.tracker.system
    h = sim.dt
    stencil = np.array([1.0, -8.0, 0.0, 8.0, -1.0]) / (12 * h)
    for k in range(2, len(res.t) - 2, 25):
        fd = stencil @ res.x[k - 2 : k + 3]
        xd = np.array(system.xdot(res.x[k], res.tau[k])).ravel()
        assert_allclose(fd, xd, rtol=0, atol=1e-7 * max(1.0, np.abs(xd).max()))
        if k > 50:
            wrong = np.array(model.xdot(res.x[k], res.tau[k])).ravel()
            assert np.abs(fd - wrong).max() > 1e-2


def _reported_time(err: ValueError) -> float:
    found = re.findall(r"t = ([-+0-9.eE]+) s", str(err))
    assert found, f"the error does not say when: {err}"
    return float(found[0])


def test_an_unchecked_run_that_diverges_returns_its_states(centering):
    """check=False: a run that blows up (gains far too high for the 1 ms RK4 step) still
    returns its result, non-finite states included (it used to fail computing the
    condition number of the non-finite states: 'SVD did not converge'); checked, it stops
    at the first step."""
    task, sim, _ = centering
    p = Tracker.params(Gains(0.65, 0.002))  # wn = 3000 rad/s: RK4 unstable at dt = 1 ms
    res = sim.run(task.x0, task.reference, 0.2, params=p, every=1, check=False)
    finite = np.all(np.isfinite(res.x), axis=1)
    assert finite[0] and not finite[-1]
    assert res.meta["max_cond_decoupling"] == math.inf
    with pytest.raises(ValueError, match="RK4 is unstable"):  # checked: refused up front
        sim.run(task.x0, task.reference, 0.2, params=p)


@pytest.fixture(scope="module")
def pole_crossing(system):
    """A step response through the ball's pole: lower = 1.6 asks for u2 = pi/2 + 1.6 > pi.
    Returns (task, tracker, crossing time), the time found on an unchecked run as the
    moment u2 passes pi (where the sphere chart's v2 is no coordinate)."""
    task = grasp_adaptation_task(system, lower=1.6, T=0.4)
    tracker = Tracker(system, task.output)
    free = Simulator(tracker, dt=1e-3).run(task.x0, task.reference, task.T, every=1, check=False)
    u2 = free.x[:, system.layout.x.index("u2")]
    i = int(np.argmax(u2 >= math.pi))
    assert i > 0 and np.all(np.isfinite(free.x[: i + 1]))
    return task, tracker, float(np.interp(math.pi, u2[i - 1 : i + 1], free.t[i - 1 : i + 1]))


@pytest.mark.parametrize("chunk", [1, 100])
def test_pole_crossed_inside_a_chunk_is_reported_at_its_time(pole_crossing, chunk):
    """The checked run stops within one step after the crossing, also when the crossing
    falls in the middle of a chunk of RK4 steps (every state of a chunk is checked)."""
    task, tracker, t_cross = pole_crossing
    dt = 1e-3
    if chunk > 1:
        assert 10 < (t_cross / dt) % chunk < chunk - 10  # in the middle of a chunk
    with pytest.raises(SimulationError) as err:
        sim = Simulator(tracker, dt=dt, chunk=chunk, tolerances=PLATE_WARNS)
        sim.run(task.x0, task.reference, task.T)
    t_rep = _reported_time(err.value)
    assert t_cross - 0.5 * dt <= t_rep <= t_cross + dt + 1e-12, (t_rep, t_cross)
