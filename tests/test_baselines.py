"""Baseline arm controllers (casroll.control.baselines): gravity compensation and the
computed-torque joint-space PD.

Independent references: conservation of kinetic energy of gravity-compensated arms (fine
fixed-step RK4 and the exact rate dK/dt = theta'^T (tau - G) at sampled states, with a
negative control), the closed-form solution of the designed error dynamics
e'' + Kd e' + Kp e = 0, and the system's energy balance d/dt (K + P - P_arms) = 0 with the
arms compensated inside the rolling system.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose

pytest.importorskip("adam.casadi")

from casroll.arms import scenes
from casroll.arms.joint import JointArm
from casroll.control.baselines import (
    computed_torque,
    gravity_compensation,
    pd_gains,
    system_computed_torque,
    system_gravity_compensation,
)
from casroll.scenario.tasks import centering_task

G0 = (0.0, 0.0, -9.81)


@pytest.fixture(scope="module")
def ur5_pair():
    return scenes.ur5_pair(name="ur5_baselines")


def _forward(arm, theta, thetad, tau):
    """theta'' of the arm alone: M^-1 (E tau - V - G)."""
    M, V, G = arm.terms(theta, thetad, G0)
    E = arm.input_map(theta)
    u = tau if E is None else E @ tau
    return ca.solve(M, u - V - G)


def _rk4(f, s, t, dt):
    k1 = f(s, t)
    k2 = f(s + 0.5 * dt * k1, t + 0.5 * dt)
    k3 = f(s + 0.5 * dt * k2, t + 0.5 * dt)
    k4 = f(s + dt * k3, t + dt)
    return s + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def _pair_energy_run(arms, law, T, dt, th0, thd0):
    """Both arms (no object) under ``law(k, theta) -> tau`` by RK4: K(t) at every step."""
    n = [a.n for a in arms]
    s = ca.SX.sym("s", 2 * sum(n))
    t = ca.SX.sym("t")

    def split(v):
        out, i = [], 0
        for m in n:
            out.append((v[i : i + m], v[sum(n) + i : sum(n) + i + m]))
            i += m
        return out

    def f(v, _t):
        parts = split(v)
        rates = [thd for _, thd in parts]
        accs = [
            _forward(a, th, thd, law(k, th))
            for k, (a, (th, thd)) in enumerate(zip(arms, parts, strict=True))
        ]
        return ca.vertcat(*rates, *accs)

    K = sum(a.energy(th, thd, G0)[0] for a, (th, thd) in zip(arms, split(s), strict=True))
    step = ca.Function("step", [s, t], [_rk4(f, s, t, dt)])
    kin = ca.Function("kin", [s], [K])
    steps = int(round(T / dt))
    run = step.mapaccum("run", steps)
    S = np.array(run(np.concatenate([th0, thd0]), np.arange(steps) * dt))
    return np.array(
        [float(kin(S[:, k])) for k in range(0, steps, steps // 10)] + [float(kin(S[:, -1]))]
    )


def test_gravity_compensated_ur5_pair_keeps_its_kinetic_energy(ur5_pair):
    """The two UR5s alone (plates on, no ball), tau = G(theta) by the baseline, released
    at the scene's start configuration with random joint velocities: the kinetic energy is
    constant to 1e-8 (relative) over 1 s of RK4 at 1 ms; without the compensation it is not."""
    arms = ur5_pair.arms
    gcs = [gravity_compensation(a, G0) for a in arms]
    x0 = centering_task(ur5_pair).x0
    L = ur5_pair.layout
    th0 = np.concatenate([x0[L.x["arm1"]], x0[L.x["arm2"]]])
    thd0 = 0.5 * np.random.default_rng(3).standard_normal(th0.size)
    K = _pair_energy_run(arms, lambda k, th: gcs[k](th), 1.0, 1e-3, th0, thd0)
    assert K[0] > 0.1  # J: the motion is not trivial
    assert np.max(np.abs(K - K[0])) <= 1e-8 * K[0]
    # Negative control: unpowered (tau = 0) the arms fall and K changes by far more.
    K0 = _pair_energy_run(arms, lambda k, th: ca.SX.zeros(arms[k].n), 1.0, 1e-3, th0, thd0)
    assert np.max(np.abs(K0 - K0[0])) > 1e-2 * K0[0]


@pytest.mark.parametrize("which", ["ur5", "puma"])
def test_gravity_compensation_makes_the_kinetic_energy_rate_zero(which, ur5_pair):
    """dK/dt along the compensated motion (jtimes of K = theta'^T M theta' / 2) is
    theta'^T (tau - G) = 0 at random states, and the plain G it replaces balances the
    potential: with tau = 0, dK/dt = -dP/dt (the URDF arm and the PUMA-like JointArm)."""
    arm = ur5_pair.arm1 if which == "ur5" else JointArm.puma_like((0.1, 0, 0.3), (0, 0, 0.4))
    gc = gravity_compensation(arm, G0)
    th, thd = ca.SX.sym("th", arm.n), ca.SX.sym("thd", arm.n)
    Kin, Pot = arm.energy(th, thd, G0)
    s, sd = ca.vertcat(th, thd), ca.vertcat(thd, _forward(arm, th, thd, gc(th)))
    rate = ca.Function("rate", [th, thd], [ca.jtimes(Kin, s, sd), Kin])
    sd0 = ca.vertcat(thd, _forward(arm, th, thd, ca.SX.zeros(arm.n)))
    balance = ca.Function("bal", [th, thd], [ca.jtimes(Kin + Pot, s, sd0), ca.jtimes(Pot, th, thd)])
    rng = np.random.default_rng(7)
    for _ in range(5):
        q, qd = rng.uniform(-2.5, 2.5, arm.n), rng.normal(size=arm.n)
        dK, K = (float(v) for v in rate(q, qd))
        assert abs(dK) <= 1e-10 * max(K, 1.0)
        dE, dP = (float(v) for v in balance(q, qd))
        assert abs(dP) > 1e-2  # gravity does work along this velocity
        assert abs(dE) <= 1e-10 * abs(dP)


def _error_closed_form(e0, ed0, kp, kd, t):
    """e(t) of e'' + kd e' + kp e = 0 (underdamped: kd^2 < 4 kp)."""
    a = 0.5 * kd
    wd = math.sqrt(kp - a * a)
    return np.exp(-a * t) * (e0 * np.cos(wd * t) + (ed0 + a * e0) / wd * np.sin(wd * t))


@pytest.mark.parametrize("which", ["ur5", "puma"])
def test_computed_torque_error_follows_the_designed_dynamics(which, ur5_pair):
    """The computed-torque PD on the true model (the arm's own terms as the plant),
    tracking sinusoids from a start 0.1 rad off: every joint's error equals the closed-form
    solution of e'' + Kd e' + Kp e = 0 (omega 8 rad/s, zeta 0.4) to 1e-8 rad over 2 s."""
    arm = ur5_pair.arm1 if which == "ur5" else JointArm.puma_like((0.1, 0, 0.3), (0, 0, 0.4))
    n = arm.n
    ct = computed_torque(arm, G0)
    kp, kd = pd_gains(n, 8.0, 0.4)
    c = np.array(scenes.UR5_HOME) if which == "ur5" else np.linspace(-0.8, 0.9, n)
    amp, w = 0.2 * np.linspace(0.5, 1.0, n), np.linspace(1.0, 2.5, n)

    def ref(t):
        return c + amp * np.sin(w * t), amp * w * np.cos(w * t), -amp * w**2 * np.sin(w * t)

    s, t = ca.SX.sym("s", 2 * n), ca.SX.sym("t")

    def f(v, tt):
        th, thd = v[:n], v[n:]
        r = (c + amp * ca.sin(w * tt), amp * w * ca.cos(w * tt), -amp * w**2 * ca.sin(w * tt))
        return ca.vertcat(thd, _forward(arm, th, thd, ct(th, thd, *r, kp, kd)))

    dt, steps = 1e-3, 2000
    step = ca.Function("step", [s, t], [_rk4(f, s, t, dt)])
    e0 = 0.1 * np.cos(np.arange(n))
    ed0 = -0.3 * np.sin(np.arange(n))
    r0 = ref(0.0)
    S = np.array(
        step.mapaccum("run", steps)(
            np.concatenate([r0[0] - e0, r0[1] - ed0]), np.arange(steps) * dt
        )
    )
    for k in (199, 999, 1999):
        tk = (k + 1) * dt
        e = ref(tk)[0] - S[:n, k]
        expect = np.array([_error_closed_form(e0[i], ed0[i], kp[i], kd[i], tk) for i in range(n)])
        assert_allclose(e, expect, rtol=0, atol=1e-8)
    assert np.max(np.abs(ref(0.2)[0] - S[:n, 199])) > 1e-2  # the error is not already gone


def test_system_baselines_act_on_the_layouts_arm_blocks(ur5_pair):
    """Inside the rolling system: tau of the system's gravity compensation keeps
    d/dt (K + P - P_arm1 - P_arm2) = 0 along system.xdot at a moving consistent state
    (exact rate by jtimes; the ball's weight is what moves it), and the computed torque
    equals each arm's own at the arm's coordinates and rates S1 nu, by layout block."""
    system = ur5_pair
    L = system.layout
    gc, ct = system_gravity_compensation(system), system_computed_torque(system)
    assert gc.name() == "ur5_baselines_gravity_compensation"
    x = system.sym.x
    W = sum(
        arm.energy(x[L.x[b]], ca.SX.zeros(arm.n), system.gravity)[1]
        for b, arm in zip(("arm1", "arm2"), system.arms, strict=True)
    )
    K, P = system.energy(x)
    E = K + P - W
    rate = ca.Function(
        "rate",
        [x],
        [ca.jtimes(E, x, system.xdot(x, gc(x))), ca.jtimes(P, x, system.xdot(x, gc(x)))],
    )
    x0 = centering_task(system).x0
    x0[L.x["nu"]] = 0.05 * np.random.default_rng(2).standard_normal(L.nnu)
    dE, dP = (float(v) for v in rate(x0))
    assert abs(dP) > 1e-2
    assert abs(dE) <= 1e-9 * abs(dP)
    # The computed torque, block by block.
    qd = np.array(system.S1(x0[L.x["q"]], x0[L.x["U"]])).dot(x0[L.x["nu"]])
    rng = np.random.default_rng(4)
    refs = [rng.normal(size=L.ntau) for _ in range(3)]
    kp, kd = pd_gains(L.ntau, 5.0)
    tau = np.array(ct(x0, *refs, kp, kd)).ravel()
    for b, arm in zip(("arm1", "arm2"), system.arms, strict=True):
        own = computed_torque(arm, system.gravity)(
            x0[L.x[b]], qd[L.q[b]], *(r[L.tau[b]] for r in refs), kp[L.tau[b]], kd[L.tau[b]]
        )
        assert_allclose(tau[L.tau[b]], np.array(own).ravel(), rtol=1e-12, atol=1e-10)


@pytest.mark.parametrize(("omega", "zeta"), [(8.0, 0.4), (3.0, 1.0), (5.0, 2.5)])
def test_pd_gains_place_the_error_poles(omega, zeta):
    """The roots of s^2 + Kd s + Kp (numpy's polynomial roots) are the poles asked for:
    underdamped at |s| = omega with -Re(s) / |s| = zeta; critically or overdamped real, at
    -omega (zeta - sqrt(zeta^2 - 1)) and -omega (zeta + sqrt(zeta^2 - 1))."""
    kp, kd = pd_gains(4, omega, zeta)
    for p, d in zip(kp, kd, strict=True):
        s = np.roots([1.0, d, p])
        if zeta < 1:
            assert_allclose(np.abs(s), omega, rtol=1e-12)
            assert_allclose(-s.real / np.abs(s), zeta, rtol=1e-12)
        else:
            r = math.sqrt(zeta * zeta - 1)
            want = sorted([-omega * (zeta + r), -omega * (zeta - r)])
            assert_allclose(sorted(s.real), want, rtol=1e-6)  # a double root: ~1e-8


def test_bad_baseline_input_is_named():
    with pytest.raises(TypeError, match=r"expected an arm .* got str"):
        gravity_compensation("ur5")
    with pytest.raises(ValueError, match=r"gravity must be 3 finite numbers"):
        computed_torque(JointArm.puma_like((0, 0, 0), (0, 0, 0)), (0.0, float("nan"), -9.81))
    with pytest.raises(ValueError, match=r"omega \[rad/s\] must be a positive finite number"):
        pd_gains(6, -1.0)
