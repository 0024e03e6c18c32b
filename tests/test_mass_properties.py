"""Issue 10, class 4: mass properties follow the object and effectors the user gives.

Independent references: the closed forms of casroll.model.rigid against (a) the divergence
theorem over casroll's own surface charts (volume, first and second moments of the solid
from surface integrals with the chart's normal, Gauss-Legendre x trapezoid quadrature),
(b) Gauss-Legendre quadrature over the solid in its natural coordinates for the plate and
the cylinder, (c) Monte Carlo sampling of the solid (seeded). The paper default is checked
bitwise against a system built from the explicit bodies.
"""

from __future__ import annotations

import dataclasses
import math

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

import casroll as cr
from casroll.model.effector import RigidEffector
from casroll.model.rigid import RigidBody
from casroll.model.solids import builtin_kind, effector_body, object_body, outward
from casroll.model.system import TwoArmSystem, paper_system
from casroll.scenario.config import ConfigError, build_system, load_config
from casroll.scenario.tasks import centering_task


def _inertia(S, V, c):
    """Inertia about the COM from the second moments ``S`` (about the origin), per unit density."""
    Sc = S - V * np.outer(c, c)
    return np.trace(Sc) * np.eye(3) - Sc


def _divergence_moments(surface, u_range, v_range, nu=80, nv=160):
    """Volume, centroid and inertia per unit mass of the solid a closed chart bounds,
    from surface integrals (divergence theorem) with the chart's own oriented normal."""
    xg, wg = np.polynomial.legendre.leggauss(nu)
    (u0, u1), (v0, v1) = u_range, v_range
    us = 0.5 * (u1 - u0) * xg + 0.5 * (u1 + u0)
    wu = 0.5 * (u1 - u0) * wg
    if v1 - v0 == 2 * math.pi:  # periodic: trapezoid (spectrally accurate)
        vs = v0 + (v1 - v0) * np.arange(nv) / nv
        wv = np.full(nv, (v1 - v0) / nv)
    else:
        xv, wv0 = np.polynomial.legendre.leggauss(nv)
        vs = 0.5 * (v1 - v0) * xv + 0.5 * (v1 + v0)
        wv = 0.5 * (v1 - v0) * wv0
    U, Vv = (a.ravel() for a in np.meshgrid(us, vs, indexing="ij"))
    W = np.outer(wu, wv).ravel()
    K = U.size
    P = np.array(surface.point.map(K)(U, Vv))
    xu, xv, n = (np.array(a) for a in surface.basis.map(K)(U, Vv))
    area = np.linalg.norm(np.cross(xu.T, xv.T), axis=1)
    N = n * area  # oriented area element per du dv
    V = np.sum(W * np.sum(P * N, axis=0)) / 3.0
    c = np.array([np.sum(W * P[i] ** 2 * N[i]) / 2.0 for i in range(3)]) / V
    S = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            # div((x_i^2 x_j / 2) e_i) = x_i x_j (i != j); div((x_i^3 / 3) e_i) = x_i^2
            f = P[i] ** 3 / 3.0 if i == j else P[i] ** 2 * P[j] / 2.0
            S[i, j] = np.sum(W * f * N[i])
    S = 0.5 * (S + S.T)
    return V, c, _inertia(S, V, c) / V


@pytest.mark.parametrize(
    ("surface", "u_range", "v_range", "body", "volume"),
    [
        (
            cr.Sphere(0.13),
            (0, math.pi),
            (0, 2 * math.pi),
            RigidBody.solid_sphere(1.0, 0.13),
            4 / 3 * math.pi * 0.13**3,
        ),
        (
            cr.Ellipsoid(0.12, 0.1, 0.07),
            (0, math.pi),
            (0, 2 * math.pi),
            RigidBody.solid_ellipsoid(1.0, 0.12, 0.1, 0.07),
            4 / 3 * math.pi * 0.12 * 0.1 * 0.07,
        ),
        (
            cr.Torus(0.3, 0.08),
            (0, 2 * math.pi),
            (0, 2 * math.pi),
            RigidBody.solid_torus(1.0, 0.3, 0.08),
            2 * math.pi**2 * 0.3 * 0.08**2,
        ),
    ],
)
def test_closed_forms_against_the_divergence_theorem_over_the_chart(
    surface, u_range, v_range, body, volume
):
    V, c, I = _divergence_moments(surface, u_range, v_range)
    assert_allclose(V, volume, rtol=1e-10)  # positive: the chart's normal points out
    assert_allclose(c, 0.0, atol=1e-12)
    assert_allclose(np.array(body.inertia), I, rtol=1e-9, atol=1e-14)
    # The library's solid for that surface is the closed form.
    assert object_body(surface, 1.0) == body


def test_closed_forms_against_monte_carlo():
    rng = np.random.default_rng(1)
    n = 400_000
    for body, R, inside in (
        (
            RigidBody.solid_torus(1.0, 0.3, 0.08),
            0.38,
            lambda p: (np.hypot(p[:, 0], p[:, 1]) - 0.3) ** 2 + p[:, 2] ** 2 < 0.08**2,
        ),
        (
            RigidBody.solid_ellipsoid(1.0, 0.12, 0.1, 0.07),
            0.12,
            lambda p: (p[:, 0] / 0.12) ** 2 + (p[:, 1] / 0.1) ** 2 + (p[:, 2] / 0.07) ** 2 < 1,
        ),
    ):
        p = rng.uniform(-R, R, (n, 3))
        q = p[inside(p)]
        # index-ok below: q holds body points (n, 3)
        Ixx = np.mean(q[:, 1] ** 2 + q[:, 2] ** 2)  # index-ok: points
        Iyy = np.mean(q[:, 0] ** 2 + q[:, 2] ** 2)  # index-ok: points
        Izz = np.mean(q[:, 0] ** 2 + q[:, 1] ** 2)  # index-ok: points
        assert_allclose(np.diag(body.inertia), [Ixx, Iyy, Izz], rtol=1e-2)


def _box_quadrature(lo, hi, n=12):
    """Volume, centroid and inertia per unit mass of the box [lo, hi] by Gauss-Legendre."""
    x, w = np.polynomial.legendre.leggauss(n)
    axes = [
        (0.5 * (b - a) * x + 0.5 * (a + b), 0.5 * (b - a) * w) for a, b in zip(lo, hi, strict=True)
    ]
    P = np.stack(np.meshgrid(*[a[0] for a in axes], indexing="ij"), -1).reshape(-1, 3)
    W = np.einsum("i,j,k->ijk", *[a[1] for a in axes]).ravel()
    V = W.sum()
    c = (W[:, None] * P).sum(0) / V
    S = np.einsum("k,ki,kj->ij", W, P, P)
    return V, c, _inertia(S, V, c) / V


def test_plate_and_cylinder_against_quadrature_over_the_solid():
    # The paper's plate: 0.2 x 0.2 x 0.01 m behind the face z = 0.
    body = effector_body(cr.Plane(), 1.0)
    V, c, I = _box_quadrature((-0.1, -0.1, -0.01), (0.1, 0.1, 0.0))
    assert_allclose(body.com, c, atol=1e-15)
    assert_allclose(np.array(body.inertia), I, rtol=1e-12, atol=1e-16)
    # A cylinder effector: radius 0.3, length 0.2 (the plate's lx), in (rho, phi, z).
    x, w = np.polynomial.legendre.leggauss(16)
    rho, wr = 0.15 * x + 0.15, 0.15 * w
    zz, wz = 0.1 * x, 0.1 * w
    phi = 2 * math.pi * np.arange(64) / 64
    Rr, Pp, Zz = np.meshgrid(rho, phi, zz, indexing="ij")
    W = np.einsum("i,j,k->ijk", wr, np.full(64, 2 * math.pi / 64), wz) * Rr
    P = np.stack([Rr * np.cos(Pp), Rr * np.sin(Pp), Zz], -1).reshape(-1, 3)
    W = W.ravel()
    V = W.sum()
    S = np.einsum("k,ki,kj->ij", W, P, P)
    assert_allclose(V, math.pi * 0.3**2 * 0.2, rtol=1e-12)
    assert_allclose(
        np.array(effector_body(cr.Cylinder(0.3), 1.0).inertia),
        _inertia(S, V, np.zeros(3)) / V,
        rtol=1e-12,
        atol=1e-16,
    )


def test_the_object_inertia_follows_the_sphere_given():
    """The issue's case: paper_system(obj=Sphere(0.2)) kept the 0.1 m ball's 0.008 kg m^2."""
    s = paper_system(obj=cr.Sphere(0.2))
    assert_allclose(np.diag(s.obj_body.inertia), 0.4 * 2.0 * 0.2**2, rtol=1e-15)  # 0.032
    assert paper_system(radius=0.2).obj_body == s.obj_body
    e = paper_system(obj=cr.Ellipsoid(0.12, 0.1, 0.09), object_mass=3.0)
    assert e.obj_body == RigidBody.solid_ellipsoid(3.0, 0.12, 0.1, 0.09)


def test_effector_mass_properties_follow_the_effectors_given():
    s = paper_system(effector1=cr.Torus(0.3, 0.1), effector2=cr.Sphere(0.05), effector_mass=1.5)
    assert s.arm1.body == RigidBody.solid_torus(1.5, 0.3, 0.1)
    assert s.arm2.body == RigidBody.solid_sphere(1.5, 0.05)
    # A plane whose normal is flipped has its plate on the other side of the face.
    flipped = dataclasses.replace(cr.Plane(), flip_normal=True)
    assert effector_body(flipped, 1.0).com == (0.0, 0.0, 0.005)


def test_paper_default_keeps_its_numbers_exactly():
    """The default model equals, bitwise, the one built from its explicit bodies (the
    pre-issue-10 construction), so the paper tasks' numbers cannot change."""
    s = paper_system()
    ball = RigidBody.solid_sphere(2.0, 0.1)
    plate = RigidBody.box(1.0, 0.2, 0.2, 0.01, com=(0.0, 0.0, -0.005))
    assert s.obj_body == ball
    assert s.arm1.body == plate and s.arm2.body == plate
    i = 0.4 * 2.0 * 0.1**2  # the 0.008 kg m^2 of the paper's ball
    assert s.obj_body.inertia == ((i, 0, 0), (0, i, 0), (0, 0, i))
    assert plate.com == (0.0, 0.0, -0.005)
    ref = TwoArmSystem(
        cr.Plane(),
        cr.Sphere(0.1),
        cr.Plane(),
        ball,
        RigidEffector(plate),
        RigidEffector(plate),
        name="paper",
    )
    x0 = centering_task(s).x0
    X = x0[:, None] + 0.01 * np.random.default_rng(0).standard_normal((38, 16))
    assert_array_equal(np.array(s.f.map(16)(X)), np.array(ref.f.map(16)(X)))
    assert_array_equal(np.array(s.g.map(16)(X)), np.array(ref.g.map(16)(X)))
    # The config's default builds the same system.
    assert_array_equal(np.array(build_system(load_config()).f(x0)), np.array(s.f(x0)))


def _user_chart():
    u, v = ca.SX.sym("u"), ca.SX.sym("v")
    return cr.Surface(ca.vertcat(u, v, 0.3 * (u**2 + v**2)), u, v, "bowl", flip_normal=True)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"obj": cr.Cylinder(0.1)}, r"infinite cylinder bounds no finite solid.*obj_body="),
        ({"obj": cr.Plane()}, r"a plane bounds no finite solid.*obj_body="),
        ({"obj": _user_chart()}, r"user chart \(no solid is implied\).*obj_body="),
        ({"effector1": _user_chart()}, r"user chart.*effector1_body="),
        (
            {"effector2": dataclasses.replace(cr.Sphere(0.05), flip_normal=True)},
            r"normal points into it \(a concave cup\).*effector2_body=",
        ),
        (
            {"obj": dataclasses.replace(cr.Sphere(0.1), flip_normal=True)},
            r"its normal points into the sphere",
        ),
        ({"radius": 0.2, "obj": cr.Sphere(0.2)}, r"either radius .* or obj, not both"),
        (
            {"object_mass": 3.0, "obj_body": RigidBody.solid_sphere(2.0, 0.1)},
            r"object_mass = 3.0 kg contradicts obj_body.mass = 2.0 kg",
        ),
        ({"gravity": (0.0, 0.0, math.nan)}, r"gravity must be 3 finite numbers"),
        ({"gravity": (0.0, -9.81)}, r"gravity must be 3 finite numbers"),
    ],
)
def test_paper_system_asks_for_what_it_cannot_derive(kw, match):
    with pytest.raises(ValueError, match=match):
        paper_system(**kw)


def test_explicit_bodies_are_used():
    body = RigidBody(1.0, np.diag([0.01, 0.01, 0.005]))
    s = paper_system(obj=cr.Cylinder(0.1), obj_body=body)
    assert s.obj_body is body
    s = paper_system(effector1=_user_chart(), effector1_body=body)
    assert s.arm1.body is body


def test_builtin_recognition_is_by_chart_not_by_name():
    u, v = ca.SX.sym("u"), ca.SX.sym("v")
    fake = cr.Surface(
        ca.vertcat(0.1 * ca.sin(u) * ca.cos(v), 0.1 * ca.sin(u) * ca.sin(v), 0.2 * ca.cos(u)),
        u,
        v,
        "sphere",
        params={"radius": 0.1},
    )
    assert builtin_kind(fake) is None
    assert builtin_kind(cr.Sphere(0.1)) == "sphere"
    assert outward(cr.Sphere(0.1)) and outward(cr.Torus(0.3, 0.1))
    assert not outward(dataclasses.replace(cr.Ellipsoid(0.1, 0.2, 0.3), flip_normal=True))


def test_config_mass_properties():
    cfg = load_config(overrides=["model.object=ellipsoid", "model.object_size=[0.12, 0.1, 0.09]"])
    assert build_system(cfg).obj_body == RigidBody.solid_ellipsoid(2.0, 0.12, 0.1, 0.09)
    cfg = load_config(overrides=["model.object=torus", "model.object_size=[0.3, 0.1]"], tasks=())
    assert build_system(cfg).obj_body == RigidBody.solid_torus(2.0, 0.3, 0.1)
    cfg = load_config(overrides=["model.object_inertia=[0.01, 0.02, 0.025]"])
    s = build_system(cfg, object_mass=3.0)  # a mass error scales the given inertia
    assert_allclose(np.diag(s.obj_body.inertia), np.array([0.01, 0.02, 0.025]) * 1.5)
    cfg = load_config(overrides=["model.effector=cylinder", "model.effector_size=[0.3]"])
    assert build_system(cfg).arm1.body == RigidBody.solid_cylinder(1.0, 0.3, 0.2)
    with pytest.raises(ConfigError, match=r"model.object_inertia must be moments a mass"):
        load_config(overrides=["model.object_inertia=[0.01, 0.01, 0.05]"])
    with pytest.raises(ConfigError, match=r"model.effector_inertia must be \[\]"):
        load_config(overrides=["model.effector_inertia=[0.01, 0.01]"])
    with pytest.raises(ConfigError, match=r"model.plate_size must be 3 positive lengths"):
        load_config(overrides=["model.plate_size=[0.2, 0.2, 0]"])
