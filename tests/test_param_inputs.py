"""The object's mass properties as inputs of the compiled planner, re-planner and MPC step.

One parametric build (``theta = [m, Ixx, Iyy, Izz, Ixy, Ixz, Iyz]`` an input) serves every
object mass: its Functions, and so the compile cache's keys, are the same for two masses,
and its values at a mass equal those of the former build with that mass compiled in as
constants (``parametric=False``: the reference) to round-off; plans solved through the
one compiled library for two masses equal plans of the constant builds (same IPOPT
iterates). A second mass loads the library built for the first (the cache says so).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from test_mpc import GAINS, LIMITS, _qp_inputs, random_states

from casroll.codegen.manifest import function_hashes
from casroll.control.law import Tracker
from casroll.model.system import paper_system
from casroll.mpc import MpcQP, affine_maps
from casroll.mpc.maps import ParametricTracker, parametric_affine_maps
from casroll.mpc.step import FastStep, parametric_law, qp_data_function, step_function
from casroll.scenario.tasks import grasp_adaptation_task
from casroll.sim.plants import theta_of
from ocp import Collocation, GraspPlanner, grasp_adaptation_problem
from ocp.model import PlanningModel
from ocp.reduced import ReducedWindow

P = Tracker.params()
#: Two object masses of one model name (the robustness scenario's model is 20 % light).
MASSES = (1.6, 2.3)


def _system(mass: float):
    return paper_system(object_mass=mass, name="model")


@pytest.fixture(scope="module")
def systems():
    return {m: _system(m) for m in MASSES}


def _planner(system, N=6, collocation=None, **kw):
    pb = grasp_adaptation_problem(system, N=N, edge_margin=0.0)
    return GraspPlanner(pb, collocation or Collocation(), quiet=True, **kw)


class _ConstantPlanner(GraspPlanner):
    """The former planner: the object's mass properties compiled in as constants."""

    @property
    def model(self) -> PlanningModel:
        return PlanningModel(self.problem.system, parametric=False)


def _constant_planner(system, N=6, collocation=None, **kw):
    pb = grasp_adaptation_problem(system, N=N, edge_margin=0.0)
    return _ConstantPlanner(pb, collocation or Collocation(), quiet=True, **kw)


# ---------------------------------------------------------------------- the planning model
def test_parametric_newton_euler_is_the_model_newton_euler(systems):
    """The object's Newton-Euler rows with ``theta`` an input equal the model's own rows
    (``M q'' + V + G + A^T lam`` of the system, object block) at that model's ``theta``,
    for two masses (1e-12 relative), and differ at the other mass's ``theta``."""
    rng = np.random.default_rng(3)
    pms = {m: PlanningModel(s) for m, s in systems.items()}
    for m, s in systems.items():
        ref = PlanningModel(s, parametric=False)
        for _ in range(4):
            z = 0.3 * rng.standard_normal(ref.layout.nx)
            a, lam = rng.standard_normal(ref.layout.nnu), 10 * rng.standard_normal(8)
            want = np.array(ref.newton_euler(z, a, lam, np.zeros(7))).ravel()
            for pm in pms.values():  # either model's Function: only theta matters
                got = np.array(pm.newton_euler(z, a, lam, theta_of(s.obj_body))).ravel()
                assert np.abs(got - want).max() < 1e-12 * (1 + np.abs(want).max())
            other = next(o for o in systems.values() if o is not s)
            off = np.array(pms[m].newton_euler(z, a, lam, theta_of(other.obj_body))).ravel()
            assert np.abs(off - want).max() > 1e-3


def test_planner_functions_and_cache_keys_omit_the_mass(systems):
    """The per-interval Functions of the planner and of the reduced re-plan window (what
    the cache key hashes) are the same for two object masses; the constant builds' differ."""
    a, b = (_planner(systems[m]) for m in MASSES)
    ha, hb = (function_hashes(list(p.transcription.blocks.values())) for p in (a, b))
    assert ha == hb
    ca_, cb = (_constant_planner(systems[m]) for m in MASSES)
    assert function_hashes(list(ca_.transcription.blocks.values())) != function_hashes(
        list(cb.transcription.blocks.values())
    )
    ra, rb = (ReducedWindow(_planner(systems[m], 4, Collocation(2))) for m in MASSES)
    assert function_hashes(list(ra.transcription.blocks.values())) == function_hashes(
        list(rb.transcription.blocks.values())
    )
    assert np.array_equal(a.parameters()[-7:], theta_of(systems[MASSES[0]].obj_body))


@pytest.fixture(scope="module")
def compiled_pair(systems):
    """The planner compiled for the first mass, then the second (the same library)."""
    out = {}
    for m in MASSES:
        pl = _planner(systems[m])
        pl.setup()
        out[m] = pl
    return out


def test_a_second_mass_loads_the_first_mass_library(compiled_pair):
    """The second mass's planner is a cache hit on the library of the first (no code
    generation, no compiler): the same file, and the manifest's key has no mass in it."""
    a, b = (compiled_pair[m] for m in MASSES)
    assert a.evaluation_used == b.evaluation_used == "compiled"
    assert b._compiled.cache_hit
    assert a._compiled.library == b._compiled.library


def test_nlp_functions_equal_the_constant_build(systems, compiled_pair):
    """At random points, the compiled parametric NLP's constraints, gradient, Jacobian and
    Hessian for each mass equal those of the constant build of that mass (SX, virtual
    machine) to 1e-10 relative."""
    rng = np.random.default_rng(7)
    for m in MASSES:
        par = compiled_pair[m]
        ref = _constant_planner(systems[m], evaluation="vm")
        Dp, Dr = par._nlp["derivatives"], ref._nlp["derivatives"]
        assert np.array_equal(par.parameters(), ref.parameters())
        V0 = np.clip(par.initial_guess(), *par._x_bounds(None))
        for _ in range(2):
            V = V0 + 1e-2 * rng.standard_normal(V0.size)
            lg = rng.standard_normal(par.transcription.n_con)
            for name, args in (
                ("jac_g", (V, par.parameters())),
                ("grad_f", (V, par.parameters())),
                ("hess_lag", (V, par.parameters(), 1.0, lg)),
            ):
                outs = zip(Dp[name].call(list(args)), Dr[name].call(list(args)), strict=True)
                for got, want in outs:
                    got, want = np.array(got.full()).ravel(), np.array(want.full()).ravel()
                    assert np.abs(got - want).max() < 1e-10 * (1 + np.abs(want).max()), name


def test_plans_for_two_masses_equal_the_constant_builds(systems, compiled_pair):
    """Plans of two masses through the one compiled library equal the constant builds'
    plans (same iterations, states and forces to 1e-8; IPOPT tol 1e-8)."""
    for m in MASSES:
        got = compiled_pair[m].solve()
        want = _constant_planner(systems[m], evaluation="vm").solve()
        assert got.meta["iterations"] == want.meta["iterations"]
        assert abs(got.cost - want.cost) < 1e-9 * (1 + abs(want.cost))
        assert np.abs(got.V - want.V).max() < 1e-8 * (1 + np.abs(want.V).max())
    a, b = (compiled_pair[m].solve() for m in MASSES)
    assert np.abs(a.lam - b.lam).max() > 0.5  # the mass matters [N]


# ---------------------------------------------------------------------- the MPC step
@pytest.fixture(scope="module")
def grasp():
    base = _system(MASSES[0])
    task = grasp_adaptation_task(base)
    return task, {m: Tracker(s, task.output) for m, s in _each_system().items()}


def _each_system():
    return {m: _system(m) for m in MASSES}


def test_parametric_maps_and_law_equal_each_model(grasp):
    """The affine maps and the law with ``theta`` an input, built once (on the first mass's
    model), equal each model's own maps and law at its ``theta`` (1e-10 relative)."""
    task, trackers = grasp
    first = trackers[MASSES[0]]
    maps = parametric_affine_maps(first)
    law = parametric_law(first)
    rng = np.random.default_rng(11)
    for _m, tr in trackers.items():
        th = theta_of(tr.system.obj_body)
        ref = affine_maps(tr)
        for x in random_states(tr.system, task, 2, seed=60):
            for got, want in zip(maps(x, th), ref(x), strict=True):
                got, want = np.array(got).ravel(), np.array(want).ravel()
                assert np.abs(got - want).max() < 1e-10 * (1 + np.abs(want).max())
            y, y1 = (np.array(o).ravel() for o in tr.output_fn(x))
            v = rng.normal(0.0, 3.0, y.size)
            for got, want in zip(law(x, y, y1, v, P, th), tr.law(x, y, y1, v, P), strict=True):
                got, want = np.array(got).ravel(), np.array(want).ravel()
                assert np.abs(got - want).max() < 1e-10 * (1 + np.abs(want).max())
    assert isinstance(ParametricTracker.of(first), ParametricTracker)


def _cold(F, qp, x, R, extra=()):
    z = np.zeros
    out = F(x, R, z(10), 0.0, z(qp.n_var), z(qp.n_var), z(qp.n_con), 0.0, P, *extra)
    return dict(zip(F.name_out(), [np.array(o).ravel() for o in out], strict=True))


def test_step_for_two_masses_equals_the_constant_steps(grasp):
    """The parametric MPC step (one Function, built on the first mass's model) at each
    mass's ``theta`` equals that model's constant step of the same (generalised) lean law:
    the QP data, the QP's solution, the command, torques and forces to 1e-10 relative; a
    wrong ``theta`` moves the forces. The Functions of both models' parametric steps are
    the same (one compiled library). (Against the default twist-coordinate law the QP
    data agree to 1e-15 as well, but daqp's solution of the weakly regularised squeeze
    amplifies it to ~2e-8.)"""
    task, trackers = grasp
    qp = MpcQP(4, 0.025, GAINS.kp, GAINS.kd, 0.0, **LIMITS)
    first = trackers[MASSES[0]]
    F = step_function(qp, first, parametric=True)
    other = step_function(qp, trackers[MASSES[1]], parametric=True)
    assert function_hashes([F]) == function_hashes([other])
    D = qp_data_function(qp, first, parametric=True)
    moved = 0.0
    for m, tr in trackers.items():
        # the constant step of the same formulation (the generalised lean law)
        flat = Tracker(tr.system, tr.output, twist=False)
        ref, Dref = step_function(qp, flat), qp_data_function(qp, flat)
        th = theta_of(tr.system.obj_body)
        for seed, x in enumerate(random_states(tr.system, task, 2, seed=70)):
            _, _, _, R = _qp_inputs(tr.system, task, tr, affine_maps(tr), x, qp, 30.0, seed)
            s_ref = 10.0
            for got, want in zip(
                D(x, R, np.zeros(10), s_ref, th, qp.mu),
                Dref(x, R, np.zeros(10), s_ref),
                strict=True,
            ):
                got, want = np.array(got).ravel(), np.array(want).ravel()
                fin = np.isfinite(want)
                assert np.array_equal(fin, np.isfinite(got))
                got, want = got[fin], want[fin]
                assert np.all(np.abs(got - want) <= 1e-10 * (1 + np.abs(want).max(initial=0)))
            got, want = _cold(F, qp, x, R, (th, qp.mu)), _cold(ref, qp, x, R)
            assert want["kkt"][0] < 1e-6 and got["kkt"][0] < 1e-6
            for k in ("v", "w", "tau", "lambda"):
                assert np.abs(got[k] - want[k]).max() < 1e-10 * (1 + np.abs(want[k]).max()), k
            wrong = _cold(
                F,
                qp,
                x,
                R,
                (
                    theta_of(trackers[MASSES[1] if m == MASSES[0] else MASSES[0]].system.obj_body),
                    qp.mu,
                ),
            )
            moved = max(moved, np.abs(wrong["lambda"] - want["lambda"]).max())
    assert moved > 0.5  # the other mass's theta gives other forces [N]


def test_step_friction_input_equals_the_constant_qp(grasp):
    """The parametric step's friction coefficient (the QP pyramid's ``mu``) at another value
    equals the constant step of the QP built with that ``mu`` (QP data and solution to
    1e-10 relative), and changes the QP's rows from the step's own ``qp.mu``."""
    task, trackers = grasp
    tr = trackers[MASSES[0]]
    flat = Tracker(tr.system, tr.output, twist=False)
    qp = MpcQP(4, 0.025, GAINS.kp, GAINS.kd, 0.0, **LIMITS)
    mu2 = 0.8 * qp.mu
    F = step_function(qp, tr, parametric=True)
    D = qp_data_function(qp, tr, parametric=True)
    qp2 = replace(qp, mu=mu2)
    ref, Dref = step_function(qp2, flat), qp_data_function(qp2, flat)
    th = theta_of(tr.system.obj_body)
    x = random_states(tr.system, task, 1, seed=80)[0]
    _, _, _, R = _qp_inputs(tr.system, task, tr, affine_maps(tr), x, qp, 30.0, 0)
    A2, A0 = (np.array(D(x, R, np.zeros(10), 10.0, th, m)[1]) for m in (mu2, qp.mu))
    Aref = np.array(Dref(x, R, np.zeros(10), 10.0)[1])
    assert np.abs(A2 - Aref).max() <= 1e-10 * (1 + np.abs(Aref).max())
    assert np.abs(A0 - Aref).max() > 1e-3
    got, want = _cold(F, qp, x, R, (th, mu2)), _cold(ref, qp2, x, R)
    for k in ("v", "w", "tau", "lambda"):
        assert np.abs(got[k] - want[k]).max() < 1e-10 * (1 + np.abs(want[k]).max()), k


def test_fast_step_takes_theta_and_rejects_a_bad_one(grasp):
    """FastStep starts at its model's theta and its QP's mu and takes others per call; a
    bad theta or mu is one clear ValueError."""
    _, trackers = grasp
    qp = MpcQP(4, 0.025, GAINS.kp, GAINS.kd, 0.0, **LIMITS)
    tr = trackers[MASSES[0]]
    fs = FastStep(qp, tr, compiled=False)
    assert np.array_equal(fs.theta, theta_of(tr.system.obj_body))
    with pytest.raises(ValueError, match="positive mass"):
        FastStep(qp, tr, compiled=False, theta=[-1.0] + [0.01] * 6)
    assert fs.mu == qp.mu
    with pytest.raises(ValueError, match="mu must be one positive"):
        FastStep(qp, tr, compiled=False, mu="high")
