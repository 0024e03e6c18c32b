"""The K-contact law (casroll.control.multi_law), its simulator (casroll.sim.multi_sim) and
the two K-contact tasks (casroll.scenario.multi_tasks).

References, none of them the module under test:
* K = 2: today's two-contact law (:class:`casroll.control.law.Tracker`, its default
  twist-coordinate formulation) on the paper's system, and today's simulator
  (:class:`casroll.sim.simulator.Simulator`) on the paper's two tasks;
* the symmetric three-finger grasp of a ball under gravity: its static optimum in closed
  form (derived in tests/test_multi_contact.py), here with the inscribed pyramid whose
  face lies along the meridian (``mu cos(pi/8)``), and the fingertips' own torques;
* :class:`~casroll.control.multi_force.InternalForceQP` (SVD null spaces, qpOASES) on the
  wrench the law gives the object, for the distribution; its least-bad violation when
  no force exists;
* the plant's own multipliers (``MultiContactSystem.contact_forces`` at the law's
  torques) and Newton-Euler of the object from five-point differences of the simulated
  motion;
* the designed linear error dynamics ``e'' + Kd e' + Kp e = 0`` in closed form;
* rolling without slip or spin on a plane (the ball on the table turns by ``|shift| / R``
  about ``z x shift``).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose
from oracles import body_motion_fd, pd_free_response, rot_rpy_np
from test_multi_contact import _finger_system, _sphere_uv, _table_system
from test_multi_contact import _state as _k3_state

from casroll.control.law import OUTPUT_I, OUTPUT_II, Gains, Tracker
from casroll.control.multi_force import InternalForceQP, wrench_forces
from casroll.control.multi_law import MultiTracker, contact_output
from casroll.model.multi import MultiContactSystem, lambda_vector
from casroll.model.system import paper_system
from casroll.scenario.multi_tasks import table_task, three_finger_task
from casroll.scenario.tasks import centering_task, grasp_adaptation_task
from casroll.sim.checks import Tolerances
from casroll.sim.multi_sim import MultiSimulator, reference_function
from casroll.sim.simulator import Simulator

DT = 2e-3


def _np(v):
    return np.array(v, float).ravel()


def _rel(a, b):
    return float(np.max(np.abs(a - b)) / (1.0 + np.max(np.abs(a))))


# ====================================================================== K = 2
def _paper_states(ps, n, seed):
    rng = np.random.default_rng(seed)
    h = 0.5 * math.pi
    out = []
    for _ in range(n):
        du = rng.uniform(-0.35, 0.35, 4)
        out.append(
            ps.consistent_state(
                rng.normal(0.0, 0.1, 3) + [0.0, 0.0, 0.5],
                rng.uniform(-0.5, 0.5, 3),
                [*rng.uniform(-0.05, 0.05, 2), rng.uniform(1.2, 1.9), h + du[0], h + du[1]],
                [*rng.uniform(-0.05, 0.05, 2), rng.uniform(1.2, 1.9), -h + du[2], -h + du[3]],
                rng.normal(0.0, 0.3, ps.layout.nnu),
            )
        )
    return out


@pytest.mark.parametrize(("output", "where"), [(OUTPUT_I, "eff"), (OUTPUT_II, "obj")])
def test_k2_is_todays_law(output, where):
    """With two contacts the K-contact law is today's: tau, lambda and cone_ok to 1e-12
    where the squeeze is feasible; where it falls back to the least-bad squeeze, to the
    golden-section search's resolution (as today's two formulations agree with each
    other there)."""
    ps = paper_system(name="paper")
    ms = MultiContactSystem.from_two_arm(ps)
    today, law = Tracker(ps, output), MultiTracker(ms, contact_output(ms, where))
    assert law.ny == 10 and law.params_vector.size == 2 * 10 + 1 + 2 + 1
    rng = np.random.default_rng(3)
    seen = set()
    for x in _paper_states(ps, 6, 11):
        y, y1 = today.output_fn(x)
        assert_allclose(_np(law.output_fn(x)[0]), _np(y), rtol=0, atol=1e-15)
        assert_allclose(_np(law.output_fn(x)[1]), _np(y1), rtol=0, atol=1e-13)
        yd = _np(y) + 0.01 * rng.normal(size=10)
        yd1, yd2 = 0.1 * rng.normal(size=10), rng.normal(size=10)
        for mu in (0.2, 1.0):
            a = [_np(v) for v in today.law(x, yd, yd1, yd2, today.params(mu=mu, fn_min=2.0))]
            b = [_np(v) for v in law.law(x, yd, yd1, yd2, law.params(mu=mu, fn_min=2.0))]
            assert a[2][0] == b[2][0]
            tol = 1e-12 if a[2][0] == 1 else 1e-6
            assert _rel(a[0], b[0]) < tol and _rel(a[1], b[1]) < tol, (mu, a[2][0])
            seen.add(int(a[2][0]))
    assert seen == {0, 1}  # both branches were compared


@pytest.mark.parametrize("task_name", ["centering", "grasp_adaptation"])
def test_k2_runs_the_paper_tasks_as_today(task_name):
    """The paper's two tasks (1 s of each, RK4, dt = 1 ms): the K-contact simulator with
    the K-contact law on the paper's pair gives today's Simulator's states to 1e-13 and
    torques to 1e-10 N at every step."""
    ps = paper_system(name="paper")
    ms = MultiContactSystem.from_two_arm(ps)
    task = (centering_task if task_name == "centering" else grasp_adaptation_task)(ps)
    where = "eff" if task.output.name == "I" else "obj"
    t = ca.SX.sym("t")
    ref = ca.Function("paper_ref", [t], list(task.reference.sym(t)))
    a = Simulator(Tracker(ps, task.output), dt=1e-3).run(task.x0, task.reference, 1.0, every=1)
    mt = MultiTracker(ms, contact_output(ms, where))
    b = MultiSimulator(mt, ref).run(task.x0, 1.0, 1e-3, mt.params(), every=1)
    assert a.x.shape == b.x.shape
    assert np.max(np.abs(a.x - b.x)) < 1e-13
    assert np.max(np.abs(a.tau - b.tau)) < 1e-10


# ====================================================================== K = 3, static
def _symmetric(elevation, mu):
    az = tuple(0.1 + 2 * math.pi * k / 3 for k in range(3))
    sys_, dirs, eff = _finger_system(elevation, az)
    Uc = [[e[0], e[1], *_sphere_uv(d), e[2]] for d, e in zip(dirs, eff, strict=True)]
    x = sys_.consistent_state([0.0, 0.0, 0.2], np.zeros(3), Uc)  # Phi2 = 0: chart x = meridian
    return MultiTracker(sys_), x


@pytest.mark.parametrize(
    ("elevation", "mu", "fn_min"),
    [(-0.3, 0.6, 1.0), (-0.5, 3.0, 1.0), (0.2, 0.6, 1.0), (-0.3, 2.0, 9.0)],
)
def test_symmetric_three_finger_static_law(elevation, mu, fn_min):
    """The law holding the ball still (y = yd, every rate zero) gives the closed-form
    optimum: fn = max(fn_min, fc, fu) with fc = m g / (3 (mu_f cos b - sin b)), fu = -(m g
    / 3) sin b, mu_f = cos(pi/8) cone_margin mu the inscribed pyramid along the meridian;
    ft = (m g / 3 + fn sin b) / cos b; and each fingertip's input force holds it still:
    the force it passes on to the ball plus its own weight."""
    tr, x = _symmetric(elevation, mu)
    sys_ = tr.system
    y = _np(tr.output_fn(x)[0])
    margin = 0.9
    p = tr.params(fn_min=fn_min, mu=mu, cone_margin=margin)
    tau, lam, ok = (_np(v) for v in tr.law(x, y, np.zeros(12), np.zeros(12), p))
    assert ok[0] == 1
    m, g, b = sys_.obj_body.mass, 9.81, elevation
    mu_f = math.cos(math.pi / 8) * margin * mu
    fc = m * g / (3 * (mu_f * math.cos(b) - math.sin(b)))
    fu = -(m * g / 3) * math.sin(b)
    fn = max(fn_min, fc, fu)
    lv = lambda_vector(3)
    assert_allclose(-lam[[lv.index(f"F{k}z") for k in (1, 2, 3)]], fn, rtol=1e-9)
    ft = [np.linalg.norm(lam[lv[f"Ft{k}"]]) for k in (1, 2, 3)]
    assert_allclose(ft, (m * g / 3 + fn * math.sin(b)) / math.cos(b), rtol=1e-9)
    assert_allclose(lam[[lv.index(f"M{k}z") for k in (1, 2, 3)]], 0, atol=1e-12)
    L = sys_.layout
    q, U = x[L.x["q"]], x[L.x["U"]]
    for k in range(3):
        C = np.array(sys_.contact_frames(q, U, k).C_obj, float)
        tip = sys_.contacts[k].body.body.mass
        force = C @ lam[lv[f"contact{k + 1}"]][:3] + tip * g * np.array([0.0, 0.0, 1.0])
        assert_allclose(tau[L.tau[f"arm{k + 1}_force"]], force, rtol=0, atol=1e-12)


# ====================================================================== distribution
def _random_inputs(tr, x, rng):
    y = _np(tr.output_fn(x)[0])
    ny = tr.ny
    return y + 0.002 * rng.normal(size=ny), 0.05 * rng.normal(size=ny), 0.5 * rng.normal(size=ny)


@pytest.mark.parametrize("which", ["fingers", "table"])
def test_distribution_is_the_internal_force_qp(which):
    """On random consistent states with random rates and references, the law's forces
    are InternalForceQP's (least norm, inscribed pyramid) for the wrench the law gives the
    object, to 1e-8; and the plant's multipliers at the law's torques are the law's."""
    sys_, dirs, eff = _table_system() if which == "table" else _finger_system()
    tr = MultiTracker(sys_)
    rng = np.random.default_rng(5)
    qp = InternalForceQP(3, 8, "inner")
    fn_min = 1.0
    for _ in range(5):
        x = _k3_state(sys_, dirs, eff, nu=0.2 * rng.normal(size=sys_.layout.nnu))
        p = tr.params(fn_min=fn_min)
        tau, lam, ok = (_np(v) for v in tr.law(x, *_random_inputs(tr, x, rng), p))
        assert ok[0] == 1
        G = np.array(sys_.grasp_map(x), float)
        ref = qp.solve(G, wrench_forces(G, G @ lam), fn_min, 0.9 * np.array(sys_.mu))
        assert ref.feasible
        assert_allclose(lam, ref.lam, rtol=0, atol=1e-8 * (1 + np.max(np.abs(lam))))
        lam_plant = _np(sys_.contact_forces(x, tau)[0])
        assert_allclose(lam_plant, lam, rtol=0, atol=1e-10 * (1 + np.max(np.abs(lam))))


def test_joint_arms_on_a_table():
    """Two PUMA-like arms (joint torques) and the table under the ball: the plant's
    multipliers at the law's joint torques are the law's forces, and those are
    InternalForceQP's for the wrench the law gives the ball."""
    from test_multi_contact import RADIUS, _puma_start

    from casroll.arms.scenes import puma_pair
    from casroll.model.geometry import Plane
    from casroll.model.multi import ContactSpec, FixedSupport

    ps = puma_pair()
    table = FixedSupport((0.0, 0.0, 0.5 - RADIUS), name="table")
    specs = (
        ContactSpec(ps.effector1, ps.arm1),
        ContactSpec(ps.effector2, ps.arm2),
        ContactSpec(Plane(), table, 0.8),
    )
    sys_ = MultiContactSystem(ps.obj, ps.obj_body, specs, ps.gravity, name="puma_table")
    x0 = _puma_start(ps)
    R2 = rot_rpy_np([0.4, 0.0, 0.0])
    Uc = [x0[ps.layout.x["contact1"]], x0[ps.layout.x["contact2"]]]
    Uc.append([0.0, 0.0, *_sphere_uv(R2.T @ [0, 0, -1]), 0.0])
    nu = 0.1 * np.random.default_rng(1).normal(size=sys_.layout.nnu)
    x = sys_.consistent_state([0.0, 0.0, 0.5], [0.4, 0.0, 0.0], Uc, nu=nu)
    tr = MultiTracker(sys_)
    assert tr.ny == 6  # the ball's point on the table and the two effectors' points
    rng = np.random.default_rng(2)
    tau, lam, ok = (_np(v) for v in tr.law(x, *_random_inputs(tr, x, rng), tr.params(fn_min=1.0)))
    assert ok[0] == 1
    assert_allclose(_np(sys_.contact_forces(x, tau)[0]), lam, rtol=0, atol=1e-10)
    G = np.array(sys_.grasp_map(x), float)
    ref = InternalForceQP(3, 8, "inner").solve(
        G, wrench_forces(G, G @ lam), 1.0, 0.9 * np.array(sys_.mu)
    )
    assert ref.feasible
    assert_allclose(lam, ref.lam, rtol=0, atol=1e-8 * (1 + np.max(np.abs(lam))))


def test_infeasible_grasp_is_flagged_with_the_least_bad_forces():
    """Fingers above the equator with mu below tan(b): no force holds the ball; cone_ok =
    0 and the forces violate the pyramid by InternalForceQP's least uniform violation."""
    tr, x = _symmetric(0.4, 0.3)
    sys_ = tr.system
    y = _np(tr.output_fn(x)[0])
    p = tr.params(fn_min=1.0, mu=0.3)
    tau, lam, ok = (_np(v) for v in tr.law(x, y, np.zeros(12), np.zeros(12), p))
    assert ok[0] == 0 and np.all(np.isfinite(tau))
    G = np.array(sys_.grasp_map(x), float)
    qp = InternalForceQP(3, 8, "inner")
    ref = qp.solve(G, wrench_forces(G, G @ lam), 1.0, 0.9 * 0.3)
    assert not ref.feasible and ref.violation > 0.1
    _, b, _, _ = qp.constraints(lam, np.zeros((12, 0)), 1.0, 0.27)
    assert_allclose(float(np.max(-b)), ref.violation, rtol=1e-5)  # the same least-bad t


# ====================================================================== the tasks
@pytest.fixture(scope="module")
def fingers_run():
    task = three_finger_task()
    sim = MultiSimulator(task.tracker, task.reference)
    return task, sim.run(task.x0, task.t_final, DT, task.params)


@pytest.fixture(scope="module")
def table_run():
    task = table_task()
    sim = MultiSimulator(task.tracker, task.reference)
    return task, sim.run(task.x0, task.t_final, DT, task.params, every=5)


def _check_run(task, res):
    sys_ = task.system
    L = sys_.layout
    tol = Tolerances()
    for name, v in res.residuals.items():
        assert v.max() < 1e-3 * getattr(tol, name), name  # far below today's tolerances
    assert np.all(res.cone_ok == 1)
    assert np.max(res.cone_use(sys_.mu)) <= 0.9 + 1e-9  # inside the design cone, 0.9 mu
    assert (
        np.min(res.normal_forces())
        >= task.params[task.tracker.params_vector.index("fn_min")] - 1e-9
    )
    assert_allclose(res.lam_plant, res.lam, rtol=0, atol=1e-9)
    xf = res.x[-1]
    assert np.max(np.abs(xf[L.x["X2"]] - task.X2_goal)) < 1e-3
    assert np.max(np.abs(xf[L.x["Phi2"]] - task.Phi2_goal)) < 1e-3


def test_three_finger_task(fingers_run):
    """Three fingertips roll the ball to its new orientation: residuals far below today's
    tolerances, every contact inside its cone above fn_min, final pose within 1 mm /
    1 mrad; the contacts moved on the fingertips (they roll)."""
    task, res = fingers_run
    _check_run(task, res)
    L = task.system.layout
    for k in range(3):
        ue = res.x[:, L.x[f"contact{k + 1}.U_eff"]]
        assert np.max(np.linalg.norm(ue - ue[0], axis=1)) > 0.2  # rad on the fingertip


def test_table_task(table_run):
    """Two plates roll the ball on the table: the same checks; the final orientation is
    the closed form of rolling on a plane (Phi2_goal, built from |shift| / R about z x
    shift), and the ball's centre moved by the shift at the same height."""
    task, res = table_run
    _check_run(task, res)
    L = task.system.layout
    assert_allclose(res.x[-1][L.x["X2"]] - res.x[0][L.x["X2"]], [0.06, 0.02, 0.0], atol=1e-9)
    R = rot_rpy_np(res.x[-1][L.x["Phi2"]]) @ rot_rpy_np(res.x[0][L.x["Phi2"]]).T
    angle = math.acos((np.trace(R) - 1) / 2)
    assert abs(angle - math.hypot(0.06, 0.02) / 0.1) < 1e-3


def test_object_newton_euler_in_closed_loop(fingers_run):
    """The object's motion (five-point differences of the simulated pose) obeys
    Newton-Euler with the plant's K contact forces: m (a - g) = sum of the forces, and
    I w' + w x I w = sum of their moments about the centre, to 1e-9 of the weight (the
    moments divided by the radius)."""
    task, res = fingers_run
    sys_ = task.system
    L = sys_.layout
    body = sys_.obj_body
    lv = lambda_vector(3)
    worst = 0.0
    for i in range(30, res.t.size - 20, 60):  # not across t = 1 s, where the jerk jumps
        X = res.x[i - 2 : i + 3, L.x["X2"]]
        P = res.x[i - 2 : i + 3, L.x["Phi2"]]
        c, a, R, w, wd = body_motion_fd(X, P, DT, body.com)
        x = res.x[i]
        q, U = x[L.x["q"]], x[L.x["U"]]
        F = np.zeros(3)
        T = np.zeros(3)
        for k in range(3):
            geo = sys_.contact_frames(q, U, k)
            C = np.array(geo.C_obj, float)
            pk = _np(geo.p_obj)
            lk = res.lam_plant[i][lv[f"contact{k + 1}"]]
            F += C @ lk[:3]
            T += np.cross(pk - c, C @ lk[:3]) + C[:, 2] * lk[3]
        I = R @ np.asarray(body.inertia) @ R.T
        r_f = body.mass * (a - np.array(sys_.gravity)) - F
        r_t = I @ wd + np.cross(w, I @ w) - T
        worst = max(worst, np.max(np.abs(r_f)), np.max(np.abs(r_t)) / 0.05)
    assert worst < 1e-9 * body.mass * 9.81


def test_outputs_follow_the_linear_error_dynamics():
    """From a perturbed grasp towards a held reference the outputs' errors are those of
    e'' + Kd e' + Kp e = 0 (closed form) to 1e-6 of the initial error."""
    task = three_finger_task()
    sys_, tr = task.system, task.tracker
    y_ref = _np(task.reference(0)[0])
    ref = reference_function("hold", tr.ny, lambda t: ca.DM(y_ref) + 0 * t)
    L = sys_.layout
    x0 = task.x0
    Uc = [x0[L.x[f"contact{k + 1}"]] + [0.05, -0.04, 0.02, -0.03, 0.0][:5] for k in range(3)]
    x1 = sys_.consistent_state(x0[L.x["X2"]] + [0.002, -0.001, 0.0015], [0.005, -0.004, 0.006], Uc)
    e0 = _np(tr.output_fn(x1)[0]) - y_ref
    assert np.max(np.abs(e0)) > 1e-3
    res = MultiSimulator(tr, ref).run(x1, 0.6, 1e-3, task.params, every=10)
    gains = Gains()
    kp, kd = gains.vectors(tr.ny)
    e_cf = pd_free_response(res.t, e0, np.zeros_like(e0), kp, kd)
    err = res.y - res.y_ref
    assert np.max(np.abs(err - e_cf)) < 1e-6 * np.max(np.abs(e0))
    assert np.max(np.abs(err[-1])) < 0.05 * np.max(np.abs(e0))  # and it decays


# ====================================================================== C
def test_generated_c_is_the_virtual_machine(fingers_run):
    """The K = 3 law (daqp linked statically) compiled to C agrees with CasADi's virtual
    machine to 1e-12 along the run (cached by content after the first build)."""
    from casroll.codegen import cached_library
    from casroll.codegen.manifest import function_hashes
    from casroll.mpc.step import solver_dependencies

    task, res = fingers_run
    F = task.tracker.law
    deps = solver_dependencies("daqp")
    lib = cached_library(
        "multi_law_daqp",
        {"functions": function_hashes([F]), "dependencies": deps.digest},
        lambda: {"functions": [F]},
        flags=deps.flags,
        definition={"link": deps.link},
    )
    Fc = lib.external(F.name())
    for i in range(0, res.t.size, 150):
        args = (res.x[i], *(_np(v) for v in task.reference(res.t[i])), task.params)
        for a, b in zip(F(*args), Fc(*args), strict=True):
            assert_allclose(_np(b), _np(a), rtol=0, atol=1e-12 * (1 + np.max(np.abs(_np(a)))))


def test_bad_input():
    sys_, dirs, eff = _finger_system()
    with pytest.raises(ValueError, match="solver must be one of"):
        MultiTracker(sys_, solver="qpoases")
    with pytest.raises(ValueError, match="where must be"):
        contact_output(sys_, "middle")
    tr = MultiTracker(sys_)
    with pytest.raises(ValueError, match="every mu > 0"):
        tr.params(mu=[0.5, 0.0, 0.5])
    ref = reference_function("r", tr.ny, lambda t: ca.DM.zeros(tr.ny) + t)
    sim = MultiSimulator(tr, ref)
    x = _k3_state(sys_, dirs, eff)
    with pytest.raises(ValueError, match="inconsistent state"):
        sim.run(x + 1e-3, 0.1, 1e-3)
    with pytest.raises(ValueError, match="dt must be"):
        sim.run(x, 0.1, -1.0)
    with pytest.raises(ValueError, match="reference's outputs must be 12-vectors"):
        MultiSimulator(tr, reference_function("r", 3, lambda t: ca.vertcat(t, t, t)))
