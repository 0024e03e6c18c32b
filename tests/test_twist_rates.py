"""The plant's closed-form twist rates (issue 12, sampled-data speed) against independent
references.

* ``Contact.rolling_rates_sym`` (the rate of the relative angular velocity, the contact
  frame's angular velocity) against central differences along the exact rolling motion
  of general charts (a torus effector on an ellipsoid, a saddle on a sheared sphere);
* the effectors' twist rates of the plant against central differences of the twist along
  the exact motion of the system with ``nu`` held, and against forward-mode AD of the
  twist (the previous formulation), also with curved effectors;
* the forward dynamics with curved effectors against ``TwoArmSystem.xdot``;
* the surfaces' declared closed forms and constant curvature: the sphere's equal the
  chart's derivation (outward and flipped normal), and wrong declarations are refused.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from charts import saddle, sheared_sphere
from test_simulate_compiled import random_states

from casroll import Ellipsoid, Plane, Sphere, Surface, Torus
from casroll.codegen import plant
from casroll.codegen.functions import forward_dynamics
from casroll.model.contact import Contact
from casroll.model.system import paper_system


def _rk4(f, y, h, n):
    for _ in range(n):
        k1 = f(y)
        k2 = f(y + h / 2 * k1)
        k3 = f(y + h / 2 * k2)
        k4 = f(y + h * k3)
        y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return y


def _central(f_state, flow, y0, h=1e-5, n=2):
    """d/dt of ``f_state(y(t))`` at ``t = 0`` for ``y' = flow(y)``, ``y(0) = y0``: central
    differences over +-h (each leg by n RK4 steps), error O(h^2)."""
    fwd = _rk4(flow, y0, h / n, n)
    bwd = _rk4(lambda y: -flow(y), y0, h / n, n)
    return (f_state(fwd) - f_state(bwd)) / (2 * h)


@pytest.mark.parametrize(
    "pair", [(Torus(0.2, 0.05), Ellipsoid(0.12, 0.1, 0.09)), (saddle(), sheared_sphere(0.1))]
)
def test_rolling_rates_equal_central_differences_along_the_rolling_motion(pair):
    c = Contact(*pair, "c")
    U, U1d = ca.SX.sym("U", 5), ca.SX.sym("U1d", 2)
    rr = c.rolling_rates_sym(U, U1d)
    F2 = c.obj.symbolic(U[2], U[3])["frame"]  # index-ok: one contact's 5-vector
    f = ca.Function("f", [U, U1d], [rr.omega, rr.Udot, rr.omega_rate, rr.frame_rate, F2])
    B = ca.Function("B", [U], [c.obj.symbolic(U[2], U[3])["sqrtG"]])  # index-ok: same
    rng = np.random.default_rng(3)
    for _ in range(6):
        U0 = np.array([*rng.uniform(0.6, 1.2, 4), rng.uniform(-1, 1)])
        u1d = rng.normal(0, 1, 2)

        def flow(y, u1d=u1d):
            return np.ravel(np.array(f(y, u1d)[1]))

        def omega(y, u1d=u1d):
            return np.ravel(np.array(f(y, u1d)[0]))

        def frame(y, u1d=u1d):
            return np.array(f(y, u1d)[4])

        _, Ud, w_rate, frame_rate, F = (np.array(a) for a in f(U0, u1d))
        dw = _central(omega, flow, U0)
        np.testing.assert_allclose(np.ravel(w_rate), dw, rtol=1e-6, atol=1e-6 * np.abs(dw).max())
        Om = F.T @ _central(frame, flow, U0)  # = skew(frame_rate)
        want = np.array([Om[2, 1], Om[0, 2], Om[1, 0]])
        np.testing.assert_allclose(
            np.ravel(frame_rate), want, rtol=1e-6, atol=1e-6 * np.abs(want).max()
        )
        t = np.ravel(np.array(ca.Function("t", [U, U1d], [rr.tangent])(U0, u1d)))
        np.testing.assert_allclose(t, np.array(B(U0)) @ np.ravel(Ud)[2:4], rtol=1e-12)


def _curved_system():
    """Ball-shaped effectors (curvature and metric rates of body 1) on an ellipsoid."""
    return paper_system(
        obj=Ellipsoid(0.12, 0.1, 0.09),
        effector1=Sphere(0.3),
        effector2=Sphere(0.25),
        name="curved",
    )


def _curved_states(system, n, seed):
    rng = np.random.default_rng(seed)
    h = 0.5 * math.pi
    xs = []
    for _ in range(n):
        a = rng.uniform(-0.2, 0.2, 10)
        xs.append(
            system.consistent_state(
                rng.normal(0, 0.2, 3),
                rng.uniform(-0.5, 0.5, 3),
                [h + a[0], a[1], h + a[2], h + a[3], a[4]],
                [h + a[5], a[6], h + a[7], -h + a[8], a[9]],
                rng.normal(0, 0.3, 10),
            )
        )
    return np.array(xs)


def _twist_functions(system, rates):
    """``x -> (twists, their rates at nu' = 0)`` of both effectors."""
    s, L = system.sym, system.layout
    P2 = system.object_pose(s.q)[1]
    P2d = s.nu[L.nu["Phi2d"]]
    w2 = plant.W_rpy(P2) @ P2d
    w2d = ca.jtimes(w2, P2, P2d)
    tw, rt = [], []
    for k in range(2):
        geo = plant._frames(system, k, rates == "analytic")
        v, w, vd, wd, _, _ = plant._effector_twist(system, k, geo, w2, w2d, rates)
        tw.append(ca.vertcat(v, w))
        rt.append(ca.vertcat(vd, wd))
    return ca.Function("twist", [s.x], [ca.vertcat(*tw), ca.vertcat(*rt)])


@pytest.mark.parametrize("which", ["paper", "curved"])
def test_twist_rates_equal_central_differences_and_ad(which):
    system = paper_system() if which == "paper" else _curved_system()
    X = random_states(system, 5, 4, 0.05) if which == "paper" else _curved_states(system, 5, 4)
    analytic, ad = _twist_functions(system, "analytic"), _twist_functions(system, "ad")
    L = system.layout
    kin = ca.Function("k", [system.sym.x], [system.kinematics.qdot, system.kinematics.Udot])

    def flow(x):  # nu held: x' = (S1 nu, S2 nu, 0)
        qd, Ud = kin(x)
        return np.concatenate([np.ravel(np.array(qd)), np.ravel(np.array(Ud)), np.zeros(L.nnu)])

    for x in X:
        tw, rate = (np.ravel(np.array(a)) for a in analytic(x))
        tw_ad, rate_ad = (np.ravel(np.array(a)) for a in ad(x))
        fd = _central(lambda y: np.ravel(np.array(analytic(y)[0])), flow, x)
        scale = np.abs(fd).max()
        np.testing.assert_allclose(tw, tw_ad, rtol=1e-13, atol=1e-13 * np.abs(tw).max())
        np.testing.assert_allclose(rate, fd, rtol=1e-6, atol=1e-6 * scale)
        np.testing.assert_allclose(rate, rate_ad, rtol=1e-12, atol=1e-12 * scale)


def test_forward_dynamics_with_curved_effectors_equal_the_system_xdot():
    system = _curved_system()
    n = 12
    X = _curved_states(system, n, 9).T
    T = np.random.default_rng(10).normal(0, 10, (system.layout.ntau, n))
    got = np.array(forward_dynamics(system).map(n)(X, T))
    want = np.array(system.xdot.map(n)(X, T))
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())


def test_the_closed_forms_cut_the_paper_plant_and_bad_choices_are_refused():
    system = paper_system()
    new, old = forward_dynamics(system), forward_dynamics(system, "ad")
    assert new.n_instructions() < 0.7 * old.n_instructions()
    with pytest.raises(ValueError, match="twist_rates must be one of"):
        forward_dynamics(system, "jtimes")
    with pytest.raises(ValueError, match="rates must be one of"):
        plant.twist_terms(system, "fd")


@pytest.mark.parametrize("flip", [False, True])
def test_sphere_closed_form_equals_the_chart_derivation(flip):
    import dataclasses

    s = dataclasses.replace(Sphere(0.1), flip_normal=flip)
    assert s.closed_form is not None and s.constant_curvature
    for u, v in [(0.4, -2.0), (1.5, 0.3), (2.9, 5.0)]:
        fast, ref = s.symbolic(u, v, closed_form=True), s.evaluate(u, v)
        for k in ("p", "frame", "sqrtG", "H", "T"):
            np.testing.assert_allclose(np.array(ca.evalf(fast[k])), ref[k], rtol=1e-13, atol=1e-14)
        Hd = np.array(s.rates(u, v, 0.7, -1.3)[0])
        assert np.all(Hd == 0)


def test_wrong_declarations_are_refused():
    e = Ellipsoid(0.12, 0.1, 0.09)
    with pytest.raises(ValueError, match="constant_curvature=True but the curvature form H"):
        Surface(e.chart, e.u, e.v, "ellipsoid", constant_curvature=True)

    def wrong(u, v, flip):
        return {"T": ca.horzcat(0, ca.sin(u))}

    s = Sphere(0.1)
    with pytest.raises(ValueError, match=r"closed_form\['T'\] differs"):
        Surface(s.chart, s.u, s.v, "sphere", closed_form=wrong)
    with pytest.raises(ValueError, match="unknown quantities"):
        Surface(s.chart, s.u, s.v, "sphere", closed_form=lambda u, v, f: {"K": u})
    assert Plane().constant_curvature


def test_ldl_solve_equals_a_dense_solve():
    from casroll.model.symbolic import ldl_solve

    A, b = ca.SX.sym("A", 6, 6), ca.SX.sym("b", 6)
    F = ca.Function("ldl", [A, b], [ldl_solve(A, b)])
    rng = np.random.default_rng(2)
    for cond in (1e1, 1e6, 1e10):
        Q, _ = np.linalg.qr(rng.normal(size=(6, 6)))
        G = Q @ np.diag(np.geomspace(1.0, 1.0 / cond, 6)) @ Q.T
        r = rng.normal(size=6)
        want = np.linalg.solve(G, r)
        got = np.ravel(np.array(F(G, r)))
        np.testing.assert_allclose(
            got, want, rtol=cond * 1e-14, atol=cond * 1e-14 * np.abs(want).max()
        )
    with pytest.raises(ValueError, match="ldl_solve: need G"):
        ldl_solve(ca.SX.sym("G", 3, 3), ca.SX.sym("r", 2))
