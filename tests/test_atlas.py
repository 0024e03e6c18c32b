"""Tests of casroll.model.atlas: charts that cover a surface, and switching a contact.

References: the sphere's and ellipsoid's implicit equations and outward normals; the
round trip of a switch; the physical quantities of a state (world contact points and
normals, world contact forces, the configuration and speed rates) before and after a
switch, from the global system of each chart assignment; the contact residuals of the
re-expressed state (an independent check of the new psi); Gauss-Bonnet: rolling a plane
without spin around a closed loop on the ball turns it by the loop's solid angle, with the
loop crossing a chart switch.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose

from casroll.model.atlas import Atlas, atlas_for, ellipsoid_atlas, sphere_atlas
from casroll.model.attitude import quat_from_rpy
from casroll.model.contact import Contact
from casroll.model.geometry import Ellipsoid, Plane, Sphere, Surface, Torus
from casroll.model.system import paper_system
from casroll.sim.global_sim import GlobalSimulator

RNG = np.random.default_rng(3)


def _sphere_points(n: int) -> np.ndarray:
    p = RNG.normal(size=(n, 3))
    return p / np.linalg.norm(p, axis=1, keepdims=True)


def test_sphere_atlas_charts_are_the_sphere_and_cover_it():
    A = sphere_atlas(0.1)
    assert A.charts[0].name == "sphere" and len(A.charts) == 2
    for p in 0.1 * _sphere_points(50):
        worst = 0.0
        for i in range(2):
            u, v = A.locate(i, p)
            assert_allclose(A.point(i, u, v), p, atol=1e-15)
            s = A.charts[i].evaluate(u, v) if A.regularity(i, u, v) > 1e-6 else None
            if s is not None:
                assert_allclose(s["n"].ravel(), p / 0.1, atol=1e-14)  # outward
            worst = max(worst, A.regularity(i, u, v))
        assert worst >= 1 / math.sqrt(2) - 1e-12  # the pair's worst point
    assert len(atlas_for(Torus(0.3, 0.1)).charts) == 1
    assert len(atlas_for(Plane()).charts) == 1


@pytest.mark.parametrize("atlas", [sphere_atlas(0.1), ellipsoid_atlas(Ellipsoid(0.12, 0.1, 0.09))])
def test_switch_round_trip(atlas):
    for _ in range(10):
        u, v, psi = RNG.uniform(0.2, 2.9), RNG.uniform(-3, 3), RNG.uniform(-3, 3)
        rate = RNG.normal(size=2)
        u1, v1, psi1, r1 = atlas.switch(0, 1, u, v, psi, rate)
        u0, v0, psi0, r0 = atlas.switch(1, 0, u1, v1, psi1, r1)
        assert abs(u0 - u) < 1e-12 and abs(math.remainder(v0 - v, 2 * math.pi)) < 1e-12
        assert abs(math.remainder(psi0 - psi, 2 * math.pi)) < 1e-12
        assert_allclose(r0, rate, atol=1e-11)


def _physics(g, x, tau):
    """World contact points and normals, world contact forces and moments, and the
    configuration and speed rows of xdot except the effectors' chart rates."""
    L = g.layout
    p1, C1, p2, C2 = (np.array(a, float) for a in g.contact_world(x))
    lam = np.array(g.contact_forces(x, tau)[0], float).ravel()
    F = []
    for k, C in ((1, C1), (2, C2)):
        f = lam[L.lam[f"contact{k}"]]
        F += [C @ f[L.lam["Ft1"].start : L.lam["Mz1"].start], f[L.lam["Mz1"]] * C[:, 2]]
    xd = np.array(g.xdot(x, tau), float).ravel()
    return np.concatenate(
        [p1.ravel(), p2.ravel(), C1[:, 2], C2[:, 2], *F, xd[L.x["q"]], xd[L.x["object_d"]]]
    )


@pytest.mark.parametrize("obj", ["sphere", "ellipsoid"])
def test_switch_keeps_the_physics(obj):
    """A contact near the pole moves to the other chart; the world contact point, normal
    and force, and every physical rate, are the same to round-off; the new state is
    consistent (its psi residual checks the re-expressed psi independently); the new
    chart rates are the old ones mapped by the transition (finite differences)."""
    kw = {} if obj == "sphere" else {"obj": Ellipsoid(0.12, 0.1, 0.09)}
    rpy = paper_system(gravity=(0.2, 0.1, -9.81), name=f"at_{obj}", **kw)
    sim = GlobalSimulator(rpy)
    g0 = sim.system_for()
    L = g0.layout
    uc1 = [0.02, -0.01, 0.25, 1.1, 0.7]  # near the z pole of chart 0 (u = 0.25)
    uc2 = [0.01, 0.03, math.pi - 0.9, -2.0, -0.4]
    x = g0.consistent_state([0, 0, 0.5], quat_from_rpy([0.4, 1.1, -0.3]), uc1, uc2,
                            RNG.normal(size=L.nnu))  # fmt: skip
    tau = RNG.normal(size=L.ntau) * 5
    y, charts, events = sim.switch(x, (0, 0, 0, 0), 0.0, tau)
    assert charts == (0, 1, 0, 0) and len(events) == 1
    g1 = sim.system_for(charts)
    a, b = _physics(g0, x, tau), _physics(g1, y, tau)
    assert np.abs(a - b).max() < 1e-11 * (1 + np.abs(a).max())
    assert max(v for k, v in g1.consistency(y).items() if k != "unit") < 1e-14
    assert_allclose(y[L.x["nu"]], x[L.x["nu"]], atol=0)  # no object chart rate in nu
    # U2' in the new chart = d/dt of the old point located in the new chart
    atlas = sim.atlases["obj"]
    d0 = np.array(g0.xdot(x, tau), float).ravel()[L.x["U2"]]
    d1 = np.array(g1.xdot(y, tau), float).ravel()[L.x["U2"]]
    h = 1e-6
    u, v = x[L.x["U2"]]
    fwd = atlas.locate(1, atlas.point(0, u + h * d0[0], v + h * d0[1]))
    bwd = atlas.locate(1, atlas.point(0, u - h * d0[0], v - h * d0[1]))
    assert_allclose(d1, (np.array(fwd) - np.array(bwd)) / (2 * h), atol=1e-7)


def test_user_atlas_for_an_effector_maps_its_chart_rate():
    """A user atlas for a plane effector (a turned, shifted second chart, inverted by
    Gauss-Newton): a switch re-expresses U1 and its rate in nu; the physics is the same."""
    rpy = paper_system(gravity=(0.0, 0.0, -9.81), name="at_user")
    u, v = ca.SX.sym("u"), ca.SX.sym("v")
    a = 0.7
    c, sn = math.cos(a), math.sin(a)
    chart = ca.vertcat(c * u - sn * v + 0.01, sn * u + c * v - 0.02, 0)
    turned = Surface(chart, u, v, "plane_turned")
    atlas = Atlas((rpy.effector1, turned), (None, None), name="plate_atlas")
    sim = GlobalSimulator(rpy, atlases={"effector1": atlas})
    g0, g1 = sim.system_for((0, 0, 0, 0)), sim.system_for((1, 0, 0, 0))
    L = g0.layout
    x = g0.consistent_state([0, 0, 0.5], quat_from_rpy([0.1, -0.3, 0.2]),
                            [0.03, -0.02, 1.4, 1.5, 1.0], [0.01, 0.02, 1.7, -1.6, -0.5],
                            RNG.normal(size=L.nnu))  # fmt: skip
    tau = RNG.normal(size=L.ntau)
    y = x.copy()
    uj, vj, psij, rj = atlas.switch(0, 1, *x[L.x["U1"]], x[L.x["psi1"]][0], x[L.x["U1d"]])
    y[L.x["U1"]], y[L.x["psi1"]], y[L.x["U1d"]] = (uj, vj), psij, rj
    turn = psij - x[L.x["psi1"]][0]
    assert abs(math.remainder(turn - a, 2 * math.pi)) < 1e-12  # e1 turned by a
    pa, pb = _physics(g0, x, tau), _physics(g1, y, tau)
    assert np.abs(pa - pb).max() < 1e-11 * (1 + np.abs(pa).max())
    assert max(v for k, v in g1.consistency(y).items() if k != "unit") < 1e-14


def test_gauss_bonnet_holonomy_across_a_switch():
    """Rolling a plane without spin around a closed loop on the ball (a small circle whose
    far side passes within 0.15 rad of chart 0's pole, so the contact changes chart)
    turns psi by minus the loop's solid angle 2 pi (1 - cos rho) (Gauss-Bonnet, K = 1/r^2)."""
    r = 0.1
    atlas = sphere_atlas(r)
    contacts = [Contact(Plane(), c, f"gb{i}") for i, c in enumerate(atlas.charts)]
    frames = [ca.Function("F", [c.u, c.v], [c.symbolic(c.u, c.v)["frame"]]) for c in atlas.charts]
    for rho in (0.35, 0.6):
        centre = np.array([math.sin(rho + 0.15), 0.0, math.cos(rho + 0.15)])
        e1, e2 = np.array([centre[2], 0.0, -centre[0]]), np.array([0.0, 1.0, 0.0])

        def dpath(s, rho=rho, centre=centre, e1=e1, e2=e2):
            return r * math.sin(rho) * (-math.sin(s) * e1 + math.cos(s) * e2)

        p0 = r * (math.cos(rho) * centre + math.sin(rho) * e1)
        i = 0
        u, v = atlas.locate(0, p0)
        Uc = np.array([0.0, 0.0, u, v, 0.3])
        switches = 0

        def rate(s, Uc, i):
            F = np.array(frames[i](Uc[2], Uc[3]), float)
            tang = F[:, :2].T @ dpath(s)  # in c2  # index-ok: the frame's tangent columns
            B1 = np.eye(2)  # plane: sqrtG = I
            c, sn = math.cos(Uc[4]), math.sin(Uc[4])
            U1d = np.linalg.solve(B1, np.array([[c, -sn], [-sn, -c]]) @ tang)
            return np.array(contacts[i].rolling_from_effector(Uc, U1d)[1], float).ravel()

        n = 1200
        ds = 2 * math.pi / n
        for k in range(n):
            s = k * ds
            k1 = rate(s, Uc, i)
            k2 = rate(s + ds / 2, Uc + ds / 2 * k1, i)
            k3 = rate(s + ds / 2, Uc + ds / 2 * k2, i)
            k4 = rate(s + ds, Uc + ds * k3, i)
            Uc = Uc + ds / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            j = atlas.choose(i, Uc[2], Uc[3])
            if j != i:
                Uc[2], Uc[3], Uc[4], _ = atlas.switch(i, j, Uc[2], Uc[3], Uc[4])
                i, switches = j, switches + 1
        if i != 0:
            Uc[2], Uc[3], Uc[4], _ = atlas.switch(i, 0, Uc[2], Uc[3], Uc[4])
        assert switches >= 1  # into chart 1 near the pole (and back, when chart 1 nears
        # its own pole on the far side); the end state is read in chart 0
        assert_allclose(atlas.point(0, Uc[2], Uc[3]), p0, atol=1e-12)  # the loop closed
        omega = 2 * math.pi * (1 - math.cos(rho))
        # the loop runs anticlockwise about the outward normal, so the parallel-transported
        # effector axis e1_eff (at angle -psi from the object's e1) turns by +omega
        assert abs(math.remainder(Uc[4] - 0.3 + omega, 2 * math.pi)) < 1e-9


def test_bad_atlases_are_refused():
    s = Sphere(0.1)
    u, v = ca.SX.sym("u"), ca.SX.sym("v")
    inward = Surface(ca.vertcat(0.1 * ca.cos(u), 0.1 * ca.sin(u) * ca.sin(v),
                                0.1 * ca.sin(u) * ca.cos(v)), u, v, "sphere_in")  # fmt: skip
    with pytest.raises(ValueError, match="normal"):
        Atlas((s, inward), name="bad_normals")
    with pytest.raises(ValueError, match="do not cover"):
        Atlas((s, Sphere(0.1)), name="same_twice")
    with pytest.raises(ValueError, match="inverses"):
        Atlas((s, inward), (None,), name="short")
    with pytest.raises(ValueError, match="switch_below"):
        Atlas((s,), switch_below=1.5)
    with pytest.raises(ValueError, match="not a built-in sphere"):
        ellipsoid_atlas(Torus(0.3, 0.1))
