"""Tests of the global law as one SX Function and in generated C, and of the compiled step.

References: the numeric Python law of :class:`GlobalTracker` (numpy solves on the global
system's ``f3``, ``g3``, ``lambda0``, ``Lambda``: another formulation of the same law) at
random states and along a tracked run; the contact forces of the global system at the
law's wrench; the RPY lean law (another state, another formulation) at the same physical
state and motion away from the singularity, its torques mapped to wrenches; the SX
virtual machine for the compiled law and the compiled step (the step's residuals against
``GlobalSystem.residuals`` at every state of a run).
"""

from __future__ import annotations

import dataclasses
import math

import casadi as ca
import numpy as np
import pytest

from casroll.control.global_law import (
    GLOBAL_REF,
    GlobalTracker,
    global_law_function,
)
from casroll.control.law import OUTPUT_I, Tracker
from casroll.model.global_system import GlobalSystem
from casroll.model.system import paper_system
from casroll.sim.global_sim import GlobalSimulator, tumble_motion


@pytest.fixture(scope="module")
def scene():
    """The tumble with gravity (180 degrees in 2 s); the "cone" law compiled and bound by a
    compiling simulator, which runs 0.032 s (its step compiled: one chart assignment, so a
    cold cache builds two libraries); the same law then drives a 0.2 s run with the step
    on the virtual machine, across the first chart switch."""
    sim_c = GlobalSimulator(paper_system(name="glawc"), dt=4e-3, compiled="yes")
    x0, _, ref = tumble_motion(sim_c, pitch_rate=math.pi / 2)
    law = GlobalTracker(ref.outputs, kp=400.0, kd=40.0, squeeze="cone", fn_min=1.0, mu=0.45)
    rng = np.random.default_rng(5)
    x1 = x0.copy()
    x1[sim_c.layout.x["nu"]] += 0.05 * rng.normal(size=sim_c.layout.nnu)
    short = sim_c.run(x1, 0.032, law=law)
    assert not short.switches
    sim = GlobalSimulator(paper_system(name="glawc"), dt=4e-3, compiled="no")
    run = sim.run(x1, 0.2, law=law)  # crosses a chart switch at ~0.05 s
    assert np.abs(run.x[: len(short.t)] - short.x).max() < 1e-12
    return sim, x0, ref, law, run, sim_c, short


def _states(sim, x0, rng, n):
    g = sim.system_for()
    X = g.state_layout
    out = []
    for _ in range(n):
        x = x0.copy()
        x[X["nu"]] += 0.4 * rng.normal(size=g.layout.nnu)
        out.append((float(rng.uniform(0.0, 2.0)), x))
    return out


@pytest.mark.parametrize("squeeze", ["target", "cone"])
def test_sx_law_equals_the_python_law(scene, squeeze):
    """At random states and reference times: the SX Function's wrench equals the numeric
    law's to 1e-10 relative, and its lambda the system's contact forces at that wrench."""
    sim, x0, ref, *_ = scene
    g = sim.system_for()
    tr = GlobalTracker(ref.outputs, kp=150.0, kd=20.0, squeeze=squeeze, evaluation="vm")
    F = global_law_function(g, squeeze)
    assert F.name().endswith(f"global_law_{squeeze}") and F.n_instructions() < 6000
    for t, x in _states(sim, x0, np.random.default_rng(1), 6):
        want = tr.python(t, x, g)
        tau, lam, ok = (np.array(a, float).ravel() for a in F(x, *tr.reference_inputs(t),
                                                                  tr.params))  # fmt: skip
        assert np.abs(tau - want).max() < 1e-10 * np.abs(want).max()
        lam_sys = np.array(g.contact_forces(x, tau)[0], float).ravel()
        assert np.abs(lam - lam_sys).max() < 1e-10 * np.abs(lam_sys).max()
        assert ok[0] == 1.0
        assert np.abs(tr(t, x, g) - tau).max() == 0.0  # "vm" evaluates this Function


def test_sx_law_in_the_other_chart(scene):
    """After a chart switch (the run's last charts) the SX law of that assignment equals
    the Python law there."""
    sim, _, _ref, law, run, *_ = scene
    charts = tuple(int(c) for c in run.charts[-1])
    assert charts != (0, 0, 0, 0)
    g = sim.system_for(charts)
    t, x = float(run.t[-1]), run.x[-1]
    want = law.python(t, x, g)
    got = np.array(law.law_function(g)(x, *law.reference_inputs(t), law.params)[0]).ravel()
    assert np.abs(got - want).max() < 1e-10 * np.abs(want).max()


def test_compiled_law_along_the_run(scene):
    """The run used the compiled law (bound by the simulator); at every 5th state of it the
    compiled law equals the Python law to 1e-10 and the SX virtual machine to 1e-12."""
    sim, _, _, law, run, *_ = scene
    assert law.path == "compiled" and law.source and "global_law_cone" in law.source
    assert len(run.switches) >= 1
    for k in range(0, len(run.t) - 1, 5):
        g = sim.system_for(tuple(int(c) for c in run.charts[k]))
        t, x = float(run.t[k]), run.x[k]
        got = law(t, x, g)
        assert np.abs(got - run.tau[k]).max() == 0.0  # what the run held
        want = law.python(t, x, g)
        assert np.abs(got - want).max() < 1e-10 * np.abs(want).max()
        vm = np.array(law.law_function(g)(x, *law.reference_inputs(t), law.params)[0]).ravel()
        assert np.abs(got - vm).max() < 1e-12 * np.abs(vm).max()


def test_same_torques_as_the_rpy_law():
    """Away from pitch +-pi/2, at an RPY state with the outputs on their reference and a
    commanded acceleration: the RPY lean law's torques, mapped to world wrenches, equal
    the global law's for the same physical acceleration, to 1e-10 (the "cone" squeeze on
    the same design cone; "target" with the RPY law's normal forces as its target)."""
    rpy = paper_system(name="glawc_rpy")
    g = GlobalSystem.of(rpy)
    tr = Tracker(rpy, OUTPUT_I)
    Jf = g.from_rpy_function(rpy)
    xs = ca.SX.sym("x", rpy.layout.nx)
    J = ca.Function("J", [xs], [ca.jacobian(Jf(xs), xs)])
    rng = np.random.default_rng(3)
    fn_min, mu, margin = 1.0, 0.5, 0.9
    params = Tracker.params(fn_min=fn_min, mu=mu, cone_margin=margin)
    Lr, Lg = rpy.layout, g.layout
    checked = 0
    for _ in range(20):
        x = rpy.consistent_state(
            rng.normal(size=3) * 0.05,
            rng.uniform([-0.6, -0.6, -1.0], [0.6, 0.6, 1.0]),
            [*rng.uniform(-0.03, 0.03, 2), rng.uniform(1.3, 1.8), rng.uniform(-3, 3),
             math.pi / 2 + rng.uniform(-0.2, 0.2)],
            [*rng.uniform(-0.03, 0.03, 2), rng.uniform(1.3, 1.8), rng.uniform(-3, 3),
             -math.pi / 2 + rng.uniform(-0.2, 0.2)],
            0.1 * rng.normal(size=Lr.nnu),
        )  # fmt: skip
        y, ydot = (np.array(a, float).ravel() for a in tr.output_fn(x))
        v = 0.5 * rng.normal(size=Lr.ny)
        tau_r, lam_r, ok = (np.array(a, float).ravel() for a in tr.law(x, y, ydot, v, params))
        if ok[0] != 1.0:  # the squeeze's fallback: a search, not the same to 1e-10
            continue
        checked += 1
        xg = g.from_rpy(rpy, x)
        nud = (np.array(J(x), float) @ np.array(rpy.xdot(x, tau_r), float).ravel())[Lg.x["nu"]]
        Xg = g.state_layout
        yd = np.empty(GLOBAL_REF.size)
        yd[GLOBAL_REF["X2"]] = xg[Xg["X2"]]
        yd[GLOBAL_REF["Q2"]] = xg[Xg["Q2"]]
        yd[GLOBAL_REF["U1"]] = xg[Xg["U1"]]
        yd[GLOBAL_REF["U3"]] = xg[Xg["U3"]]
        want = g.tau_from_rpy(rpy, x, tau_r)
        fn = 0.5 * -(lam_r[Lr.lam.index("F1z")] + lam_r[Lr.lam.index("F2z")])
        for squeeze, p in (
            ("cone", [150.0, 20.0, 20.0, fn_min, margin * mu]),
            ("target", [150.0, 20.0, fn, fn_min, margin * mu]),
        ):
            F = global_law_function(g, squeeze)
            tau_g, lam_g, _ = (np.array(a, float).ravel() for a in
                               F(xg, yd, xg[Xg["nu"]], nud, p))  # fmt: skip
            if squeeze == "target" and abs(lam_r[Lr.lam.index("M1z")]) > 1e-9:
                continue  # the RPY law's twist leaves M1z = 0 only where it can
            assert np.abs(tau_g - want).max() < 1e-10 * np.abs(want).max(), squeeze
            assert np.abs(lam_g - lam_r).max() < 1e-10 * np.abs(lam_r).max(), squeeze
        if checked == 4:
            break
    assert checked == 4


def test_rotation_vector_at_zero_and_near_pi(scene):
    """The SX law's attitude error at a reference equal to the state (zero angle, where
    the branch-free rotation vector divides 0 by its floor) and 3 rad away about an
    oblique axis: finite, and equal to the Python law to 1e-10."""
    sim, x0, ref, *_ = scene
    g = sim.system_for()
    F = global_law_function(g, "target")
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    turn = np.eye(3) + math.sin(3.0) * K + (1 - math.cos(3.0)) * K @ K
    r0 = ref.outputs(0.0)
    for R in (r0.R2, r0.R2 @ turn):
        rr = dataclasses.replace(r0, R2=R)
        tr = GlobalTracker(lambda t, rr=rr: rr, evaluation="vm")
        got = np.array(F(x0, *tr.reference_inputs(0.0), tr.params)[0]).ravel()
        want = tr.python(0.0, x0, g)
        assert np.all(np.isfinite(got))
        assert np.abs(got - want).max() < 1e-10 * np.abs(want).max()


def test_compiled_step_equals_the_vm_and_its_residuals_the_system(scene):
    """The compiled step (the one the short run used) against the same Function on the SX
    virtual machine, and its residual and energy outputs against GlobalSystem's own
    Functions at the projected state; the two runs (compiled step, VM step) agree."""
    *_, sim_c, short = scene
    charts = (0, 0, 0, 0)
    fast = sim_c.fast_step(charts)
    assert any(n.startswith("global_step_") for n in sim_c.libraries)  # compiled
    assert "global_step" in str(fast.function) or fast.function.is_a("external")
    F = sim_c.step_function(charts)
    k = len(short.t) // 2
    x, tau = short.x[k], short.tau[k]
    c_out = fast(x, tau, sim_c.dt)
    v_out = [np.array(a, float).ravel() for a in F(x, tau, sim_c.dt)]
    for a, b in zip(c_out, v_out, strict=True):
        assert np.abs(np.ravel(a) - b).max() <= 1e-12 * (1 + np.abs(b).max())
    g = sim_c.system_for(charts)
    xn = np.ravel(c_out[0])
    assert np.abs(xn - short.x[k + 1]).max() == 0.0
    res = g.residuals(xn)
    for i, r in enumerate(res[:5]):
        r = np.array(r, float).reshape(2, -1)
        assert abs(np.linalg.norm(r, axis=1).max() - np.ravel(c_out[4])[i]) < 1e-15
        assert abs(short.residuals[("gap", "normal", "psi", "slip", "spin")[i]][k + 1]
                   - np.ravel(c_out[4])[i]) == 0.0  # fmt: skip
    e = sum(float(v) for v in g.energy(xn))
    assert abs(e - float(np.ravel(c_out[6])[0])) < 1e-12
    assert abs(e - short.energy[k + 1]) < 1e-12


def test_bad_evaluation_is_refused(scene):
    _, _, ref, *_ = scene
    with pytest.raises(ValueError, match="evaluation must be one of"):
        GlobalTracker(ref.outputs, evaluation="C")
    with pytest.raises(ValueError, match="compiled must be one of"):
        GlobalSimulator(paper_system(name="glawc_bad"), compiled="maybe")


def test_auto_keeps_a_short_run_on_the_virtual_machine(scene):
    """compiled="auto" builds nothing for a run shorter than AUTO_COMPILE_STEPS (a cold
    build would not pay back): the tracker's law stays on the virtual machine, with the
    same wrenches as the compiled one to round-off."""
    from casroll.sim.global_sim import AUTO_COMPILE_STEPS

    sim_c, x0, ref = scene[5], scene[1], scene[2]
    sim = GlobalSimulator(paper_system(name="glawc"), dt=4e-3)
    assert sim.compiled == "auto" and AUTO_COMPILE_STEPS > 3
    law = GlobalTracker(ref.outputs, kp=400.0, kd=40.0, squeeze="cone", fn_min=1.0, mu=0.45)
    run = sim.run(x0, 0.012, law=law)
    assert sim.libraries == {} and law.path == "vm"
    compiled = scene[3]
    for k in range(len(run.t) - 1):
        got = compiled(float(run.t[k]), run.x[k], sim_c.system_for())
        assert np.abs(got - run.tau[k]).max() < 1e-12 * np.abs(got).max()


def test_chunked_closed_loop_equals_the_step_by_step_loop(scene, monkeypatch):
    """The compiled closed loop in chunks (the law and the step under mapaccum, checks
    vectorised per chunk) gives the step-by-step loop's run bitwise (chunks of 3 steps
    here, so that 8 steps take two chunks and a tail)."""
    import casroll.sim.global_sim as gs

    short, law = scene[6], scene[3]
    x1 = short.x[0]
    monkeypatch.setattr(gs, "CHUNK", 3)
    sim = GlobalSimulator(paper_system(name="glawc"), dt=4e-3, compiled="yes")
    run = sim.run(x1, 0.032, law=law)
    assert sim.chunk((0, 0, 0, 0), law, 8) is not None  # the chunks were used
    for name in ("x", "tau", "lam", "energy", "unit_drift", "momentum"):
        assert np.array_equal(getattr(run, name), getattr(short, name)), name
    for k, v in run.residuals.items():
        assert np.array_equal(v, short.residuals[k]), k
    assert np.abs(run.work - short.work).max() < 1e-15
