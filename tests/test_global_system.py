"""Tests of the global (quaternion) two-arm system and its simulator.

* casroll.model.global_system against the roll-pitch-yaw system (casroll.model.system, a
  second formulation: Lagrangian in Euler angles) at random states away from its
  singularity: the state derivative mapped by the Jacobian of the RPY -> quaternion map,
  the contact forces, the energies, both maps;
* at pitch +-pi/2, where the RPY system refuses, against the dynamics' equivariance under
  a rotation of the world (no gravity);
* casroll.sim.global_sim: a run that pitches the ball through pi/2 and rolls each contact
  over a pole of the sphere chart twice, with the energy and momentum balances (a closed
  form: the work and the impulses of the wrenches), the contact residuals and the
  quaternion drift; and a free run (no wrench, no gravity) that conserves energy and both
  momenta.
"""

from __future__ import annotations

import json
import math

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose

from casroll.arms.scenes import puma_pair
from casroll.base.files import load_npz
from casroll.model.attitude import quat_from_rpy, quat_multiply, quat_rotation
from casroll.model.geometry import Ellipsoid
from casroll.model.global_system import GlobalSystem
from casroll.model.layout import ARM_POSE
from casroll.model.rigid import W_rpy
from casroll.model.system import paper_system
from casroll.sim.checks import SimulationError
from casroll.sim.global_sim import GlobalSimulator, squeeze_law, tumble_motion

RNG = np.random.default_rng(11)


@pytest.fixture(scope="module")
def pair():
    rpy = paper_system(gravity=(0.3, -0.2, -9.81), name="gtest")
    return rpy, GlobalSystem.of(rpy)


@pytest.fixture(scope="module")
def rate_map(pair):
    rpy, g = pair
    F = g.from_rpy_function(rpy)
    xs = ca.SX.sym("x", rpy.layout.nx)
    return ca.Function("J", [xs], [ca.jacobian(F(xs), xs)])


def _random_rpy_state(rpy, rng):
    L = rpy.layout
    Phi = rng.uniform([-1.0, -1.0, -2.0], [1.0, 1.0, 2.0])
    uc1 = [*rng.uniform(-0.05, 0.05, 2), rng.uniform(0.8, 2.3), rng.uniform(-3, 3), 0.0]
    uc2 = [*rng.uniform(-0.05, 0.05, 2), rng.uniform(0.8, 2.3), rng.uniform(-3, 3), 0.0]
    uc1[4] = math.pi / 2 + rng.uniform(-0.4, 0.4)  # keeps the effectors' pitch off +-pi/2
    uc2[4] = -math.pi / 2 + rng.uniform(-0.4, 0.4)
    return rpy.consistent_state(rng.normal(size=3) * 0.1, Phi, uc1, uc2, rng.normal(size=L.nnu))


def test_layout_names_every_block(pair):
    rpy, g = pair
    L = g.layout
    assert (L.nq, L.nU, L.nnu, L.nx, L.ntau, L.nlam) == (21, 10, 10, 41, 12, 8)
    for b in ("X1", "Q1", "X2", "Q2", "X3", "Q3", "arm1", "object", "arm2"):
        assert b in L.q and b in L.x
    assert L.q.names_of("Q2") == ("qw2", "qx2", "qy2", "qz2")
    assert L.U.names == rpy.layout.U.names and L.lam.names == rpy.layout.lam.names
    assert L.nu.names_of("w2") == ("wx2", "wy2", "wz2")
    assert L.tau.names_of("arm2_torque") == ("T3x", "T3y", "T3z")
    assert len(set(L.x.names)) == L.nx
    assert g.speeds.size == 18 and g.speeds.names_of("w3") == ("wx3", "wy3", "wz3")


@pytest.mark.parametrize("seed", range(4))
def test_dynamics_equal_the_rpy_system(pair, rate_map, seed):
    """x' of the RPY system, mapped by d(x_quat)/d(x_rpy), equals the global x' to 1e-10
    (relative to its size); the contact forces and energies are the same."""
    rpy, g = pair
    rng = np.random.default_rng(seed)
    x = _random_rpy_state(rpy, rng)
    tau = rng.normal(size=rpy.layout.ntau) * 3
    xg = g.from_rpy(rpy, x)
    assert max(g.consistency(xg).values()) < 1e-14
    tg = g.tau_from_rpy(rpy, x, tau)
    ref = np.array(rate_map(x) @ rpy.xdot(x, tau), float).ravel()
    got = np.array(g.xdot(xg, tg), float).ravel()
    assert np.abs(got - ref).max() < 1e-10 * (1 + np.abs(ref).max())
    f, gm = (np.array(v, float) for v in (g.f(xg), g.g(xg)))
    assert_allclose(f.ravel() + gm @ tg, got, atol=1e-12 * (1 + np.abs(got).max()))
    lr = np.array(rpy.contact_forces(x, tau)[0], float).ravel()
    lg = np.array(g.contact_forces(xg, tg)[0], float).ravel()
    assert np.abs(lg - lr).max() < 1e-10 * (1 + np.abs(lr).max())
    for a, b in zip(rpy.energy(x), g.energy(xg), strict=True):
        assert abs(float(a) - float(b)) < 1e-12
    A = np.array(g.A(xg[g.layout.x["q"]], xg[g.layout.x["U"]]))
    S1 = np.array(g.S1(xg[g.layout.x["q"]], xg[g.layout.x["U"]]))
    assert np.abs(A @ S1).max() < 1e-13
    assert_allclose(g.to_rpy(rpy, xg), x, atol=1e-13)


def _rotate_state(g, x, qw):
    """The state of the whole scene turned by the unit quaternion ``qw`` about the origin."""
    L, Rw = g.layout, np.array(quat_rotation(qw))
    y = np.array(x, float)
    for b in (1, 2, 3):
        y[L.x[f"X{b}"]] = Rw @ x[L.x[f"X{b}"]]
        y[L.x[f"Q{b}"]] = np.array(quat_multiply(qw, x[L.x[f"Q{b}"]])).ravel()
    y[L.x["X2d"]] = Rw @ x[L.x["X2d"]]
    return y


def test_regular_through_pitch_half_pi_where_rpy_refuses():
    """At pitch pi/2 the RPY system refuses; the global system's dynamics there equal
    those of the same scene turned back to pitch 0.3, turned (world equivariance)."""
    rpy = paper_system(gravity=(0.0, 0.0, 0.0), name="gfree")
    g = GlobalSystem.of(rpy)
    L = g.layout
    uc1 = [0.02, -0.01, 1.3, 1.4, math.pi / 2 + 0.2]
    uc2 = [0.01, 0.03, 1.8, -1.7, -math.pi / 2 - 0.1]
    with pytest.raises(ValueError, match="pitch"):
        rpy.consistent_state([0, 0, 0.5], [0.2, math.pi / 2, -0.4], uc1, uc2)
    x_ref = g.consistent_state([0.1, -0.2, 0.5], quat_from_rpy([0.2, 0.3, -0.4]), uc1, uc2,
                               RNG.normal(size=L.nnu))  # fmt: skip
    a = np.array(quat_rotation(x_ref[L.x["Q2"]]))[:, 0]  # the object's body x axis
    axis = np.cross(a, [0.0, 0.0, -1.0])  # turn it onto -z: pitch +pi/2
    th = math.atan2(np.linalg.norm(axis), -a[2])  # index-ok: a 3-vector
    qw = np.concatenate([[math.cos(th / 2)], math.sin(th / 2) * axis / np.linalg.norm(axis)])
    x = _rotate_state(g, x_ref, qw)
    Rw = np.array(quat_rotation(qw))
    R2 = np.array(quat_rotation(x[L.x["Q2"]]))
    assert abs(math.hypot(R2[0, 0], R2[1, 0])) < 1e-12  # |cos pitch| = 0: gimbal lock
    with pytest.raises(ValueError, match="pitch"):
        g.to_rpy(rpy, x)
    tau_ref = RNG.normal(size=L.ntau)
    tau = np.concatenate([Rw @ tau_ref[L.tau[b]] for b in L.tau.block_names[:4]])
    d_ref = np.array(g.xdot(x_ref, tau_ref), float).ravel()
    d = np.array(g.xdot(x, tau), float).ravel()
    assert np.all(np.isfinite(d))
    want = _rotate_state(g, d_ref, qw)  # positions, quaternions and X2' turn alike
    for b in (1, 2, 3):  # velocities of the frame origins turn; no translation offset
        want[L.x[f"X{b}"]] = Rw @ d_ref[L.x[f"X{b}"]]
    want[L.x["nu"]] = d_ref[L.x["nu"]]
    want[L.x["X2d"]] = Rw @ d_ref[L.x["X2d"]]
    assert np.abs(d - want).max() < 1e-10 * (1 + np.abs(d).max())
    lam_ref = np.array(g.contact_forces(x_ref, tau_ref)[0]).ravel()
    assert_allclose(np.array(g.contact_forces(x, tau)[0]).ravel(), lam_ref, atol=1e-10)
    assert max(g.consistency(x).values()) < 1e-14


def test_quaternion_scale_changes_nothing_physical(pair):
    rpy, g = pair
    L = g.layout
    x = g.from_rpy(rpy, _random_rpy_state(rpy, np.random.default_rng(5)))
    y = x.copy()
    y[L.x["Q2"]] *= 1.001
    y[L.x["Q1"]] *= 0.998
    tau = RNG.normal(size=L.ntau)
    assert_allclose(g.residuals(y)[5].full().ravel()[[0, 1]], [0.998**2 - 1, 1.001**2 - 1],
                    atol=1e-15)  # fmt: skip  # the 'unit' residual reports the drift
    dx, dy = (np.array(g.xdot(z, tau), float).ravel() for z in (x, y))
    assert_allclose(dy[L.x["nu"]], dx[L.x["nu"]], atol=1e-11)
    assert_allclose(g.normalize(y), x, atol=1e-15)


# ---------------------------------------------------------------------- the simulator
@pytest.fixture(scope="module")
def tumble():
    rpy = paper_system(gravity=(0.0, 0.0, 0.0), name="gsim")
    sim = GlobalSimulator(rpy, dt=4e-3)
    x0, law, ref = tumble_motion(sim)
    return rpy, sim, sim.run(x0, 2.0, law=law), ref


def test_tumble_pitches_through_half_pi_and_crosses_the_poles(tumble):
    rpy, sim, run, _ = tumble
    L = run.layout
    R = np.array([np.array(quat_rotation(q)) for q in run.x[:, L.x["Q2"]]])
    a = R[:, :, 0]  # the object's body x axis in the world
    k = int(np.argmin(a[:, 2]))  # index-ok: a 3-vector's z
    # it tumbles over the top: pitch (the angle of body x below the horizontal) passes
    # pi/2, body x crosses the vertical in the plane of the motion
    assert a[k, 2] < -0.9999 and 0.1 < run.t[k] < 1.9  # index-ok: a 3-vector's z
    assert np.sign(a[k - 5, 0]) != np.sign(a[k + 5, 0])  # index-ok: a 3-vector's x
    # there the RPY rates the RPY system would integrate are hundreds of times the
    # physical rate (W(Phi)^-1 ~ 1/cos pitch): roll and yaw turn by ~pi in a few ms
    g = sim.system_for(tuple(run.charts[k]))
    w = np.linalg.norm(run.x[:, L.x["w2"]], axis=1).max()
    rpy_rate = np.abs(g.to_rpy(rpy, run.x[k])[rpy.layout.x["Phi2d"]]).max()
    assert rpy_rate > 100 * w
    # contact 1 on the ball crosses the chart-0 pole (body +z) twice, contact 2 the -z one
    crossings = {1: 0, 2: 0}
    for c, (pk, sgn) in ((1, ("p1", 1)), (2, ("p2", -1))):
        by = []
        for i in range(len(run.t)):
            gi = sim.system_for(tuple(run.charts[i]))
            p = np.array(gi.contact_world(run.x[i])[0 if pk == "p1" else 2]).ravel()
            b = np.array(quat_rotation(run.x[i, L.x["Q2"]])).T @ (p - run.x[i, L.x["X2"]])
            assert sgn * b[2] > -1e-9 or abs(b[1]) > 0.05  # index-ok: a body point (3,)
            by.append(b[1])  # index-ok: a body point (3,)
        by = np.array(by)
        crossings[c] = int(np.sum(np.sign(by[1:]) != np.sign(by[:-1])))
    assert crossings == {1: 2, 2: 2}
    # each object contact switched to the x-polar chart before the pole, continuously
    objs = [s for s in run.switches if s.surface.startswith("object")]
    assert {s.surface for s in objs} == {"object at contact 1", "object at contact 2"}
    for s in run.switches:
        assert max(s.jump_point, s.jump_normal, s.jump_force, s.jump_rates) < 1e-9


def test_tumble_residuals_and_balances(tumble):
    _, sim, run, _ = tumble
    tol = sim.tolerances
    for name, r in run.residuals.items():
        assert r.max() < 1e-2 * getattr(tol, name), name  # far inside the run checks
    assert run.unit_drift.max() < 1e-11
    b = run.balances()
    E = np.abs(run.energy).max() + np.abs(run.work).max()
    assert b["energy"] < 1e-6 * E  # RK4 at dt = 4 ms (4e-7 measured)
    assert b["momentum"] < 1e-10 and b["angular_momentum"] < 1e-7
    L = run.layout
    assert (-run.lam[:, [L.lam.index("F1z"), L.lam.index("F2z")]]).min() > 0  # pressing


def test_free_motion_conserves_energy_and_momenta():
    """No wrench, no gravity: energy, linear and angular momentum are constant."""
    rpy = paper_system(gravity=(0.0, 0.0, 0.0), name="gfree2")
    sim = GlobalSimulator(rpy, dt=2e-3)
    g = sim.system_for()
    L = g.layout
    uc1 = [0.01, -0.02, 1.3, 1.4, 0.3]
    uc2 = [0.02, 0.01, 1.8, -1.7, -0.2]
    # Its own generator: drawn from the module's, the speeds depend on which tests ran
    # before (alone or on another pytest-xdist worker), and for many draws a contact
    # slides off its plate within the 0.3 s (the plate-edge check stops the run).
    nu0 = 0.3 * np.random.default_rng(1).normal(size=L.nnu)
    x0 = g.consistent_state([0, 0, 0.5], quat_from_rpy([0.3, 1.2, -0.5]), uc1, uc2, nu0)
    run = sim.run(x0, 0.3)
    assert np.abs(run.work).max() == 0 and np.abs(run.impulse).max() == 0
    E, P, Lm = run.energy, run.momentum, run.angular
    assert np.abs(E - E[0]).max() < 1e-9 * abs(E[0])
    assert np.abs(P - P[0]).max() < 1e-9 and np.abs(Lm - Lm[0]).max() < 1e-9


def test_the_rpy_system_cannot_run_the_tumble(tumble):
    """The same law and RK4 step on the RPY system (one chart per surface, the law's wrench
    mapped to its generalised forces): the run leaves the run tolerances when the contacts
    reach the sphere chart's poles (t = period / 6), long before the pitch crossing."""
    rpy, sim, run, _ = tumble
    g = sim.system_for()
    L, Lr = g.layout, rpy.layout
    _, law, _ = tumble_motion(sim)
    xr, dt, tol = g.to_rpy(rpy, run.x[0]), sim.dt, sim.tolerances
    failed_at = None
    for k in range(int(0.5 / dt)):
        xg = g.from_rpy(rpy, xr)
        tg = law(k * dt, xg, g)
        tr = np.zeros(Lr.ntau)
        for a in (1, 2):
            W = np.array(W_rpy(xr[Lr.x[f"arm{a}"]][ARM_POSE["Phi"]]))
            tr[Lr.tau[f"arm{a}_force"]] = tg[L.tau[f"arm{a}_force"]]
            tr[Lr.tau[f"arm{a}_torque"]] = W.T @ tg[L.tau[f"arm{a}_torque"]]
        k1 = np.array(rpy.xdot(xr, tr)).ravel()
        k2 = np.array(rpy.xdot(xr + dt / 2 * k1, tr)).ravel()
        k3 = np.array(rpy.xdot(xr + dt / 2 * k2, tr)).ravel()
        k4 = np.array(rpy.xdot(xr + dt * k3, tr)).ravel()
        xr = xr + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        res = rpy.consistency(xr) if np.all(np.isfinite(xr)) else {"gap": math.inf}
        if any(v > getattr(tol, n) for n, v in res.items()):
            failed_at = (k + 1) * dt
            break
    assert failed_at is not None and abs(failed_at - 2.0 / 6) < 0.03
    # the global run went on through the same instant within its tolerances
    i = int(round(failed_at / dt))
    assert max(run.residuals[n][i] / getattr(tol, n) for n in run.residuals) < 1e-2


def test_ellipsoid_contact_rolls_over_its_chart_pole():
    """A triaxial ellipsoid (non-orthogonal chart) squeezed between plates, set rolling
    towards its chart's poles: both contacts switch to the x-polar chart and roll over the
    poles (body y changes sign at z = +-c); residuals and balances stay at round-off."""
    rpy = paper_system(gravity=(0.0, 0.0, 0.0), obj=Ellipsoid(0.12, 0.1, 0.09), name="gell")
    sim = GlobalSimulator(rpy, dt=4e-3)
    g = sim.system_for()
    L, LX = g.layout, g.state_layout
    u0 = 0.6
    Q2 = quat_from_rpy([-(math.pi / 2 - u0), 0.0, 0.0])
    uc1 = [0.0, 0.0, u0, math.pi / 2, math.pi / 2]
    uc2 = [0.0, 0.0, math.pi - u0, -math.pi / 2, -math.pi / 2]
    nu = np.zeros(L.nnu)
    nu[L.nu["U1d"]] = nu[L.nu["U3d"]] = (0.0, 0.15)
    x0 = g.consistent_state([0, 0, 0.5], Q2, uc1, uc2, nu)
    run = sim.run(x0, 1.2, law=squeeze_law(20.0))
    assert [s.surface for s in run.switches] == ["object at contact 1", "object at contact 2"]
    assert max(max(s.jump_point, s.jump_normal, s.jump_force, s.jump_rates)
               for s in run.switches) < 1e-12  # fmt: skip
    body = []
    for i in range(len(run.t)):
        p = np.array(sim.system_for(tuple(run.charts[i])).contact_world(run.x[i])[0]).ravel()
        body.append(quat_rotation(run.x[i, LX["Q2"]]).T @ (p - run.x[i, LX["X2"]]))
    body = np.array(body)
    flips = np.nonzero(np.sign(body[1:, 1]) != np.sign(body[:-1, 1]))[0]
    assert len(flips) == 1 and abs(body[flips[0], 2] - 0.09) < 1e-4  # over the +z pole
    tol = sim.tolerances
    for name, r in run.residuals.items():
        assert r.max() < 1e-2 * getattr(tol, name), name
    b = run.balances()
    assert b["energy"] < 1e-8 and b["momentum"] < 1e-12 and b["angular_momentum"] < 1e-7


def test_a_contact_past_the_plate_edge_stops_the_run():
    """Rolled fast towards the plate's edge, the run stops there with SimulationError; an
    initial contact off the plate is refused."""
    rpy = paper_system(gravity=(0.0, 0.0, 0.0), name="gedge")
    sim = GlobalSimulator(rpy, dt=4e-3)
    g = sim.system_for()
    L = g.layout
    nu = np.zeros(L.nnu)
    nu[L.nu["U1d"]] = (1.0, 0.0)  # 1 m/s over a plate 0.2 m wide
    x0 = g.consistent_state([0, 0, 0.5], [1, 0, 0, 0], [0.0, 0.0, 1.5, 1.5, 1.0],
                            [0.0, 0.0, 1.6, -1.6, -1.0], nu)  # fmt: skip
    with pytest.raises(SimulationError, match="past its plate's edge"):
        sim.run(x0, 0.5)
    bad = g.consistent_state([0, 0, 0.5], [1, 0, 0, 0], [0.15, 0.0, 1.5, 1.5, 1.0],
                             [0.0, 0.0, 1.6, -1.6, -1.0])  # fmt: skip
    with pytest.raises(ValueError, match="x0: effector 1"):
        sim.run(bad, 0.1)


def test_a_run_saves_and_reads_back(tumble, tmp_path):
    _, _, run, _ = tumble
    data = load_npz(run.save(tmp_path / "tumble.npz"), ["x", "charts", "switches", "layout"])
    assert_allclose(data["x"], run.x, rtol=0, atol=0)
    assert_allclose(data["residual_gap"], run.residuals["gap"], rtol=0, atol=0)
    assert data["switches"].shape == (len(run.switches), 8)
    assert json.loads(str(data["layout"]))["x"]["labels"] == list(run.layout.x.labels)


def test_joint_space_arms_are_refused():
    system = puma_pair(name="gpuma")
    with pytest.raises(ValueError, match="free effectors"):
        GlobalSystem.of(system)
    with pytest.raises(ValueError, match="free effectors"):
        GlobalSimulator(system)
