"""Surface geometry (issue #2): built-in charts against closed forms.

Paper sign conventions (Sarkar, Yun & Kumar 1997, Appendix C): outward normal
``n = x_u x x_v / |x_u x x_v|`` and ``L_ij = n . x_ij``, so a convex body has negative ``L``
and negative mean curvature; the Gaussian curvature has the usual sign.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from charts import ROTATION, SADDLE_K, reparametrized, rotated_sphere, saddle, sheared_sphere
from numpy.testing import assert_allclose
from oracles import christoffel_from_metric

from casroll import Cylinder, Ellipsoid, Plane, Sphere, Surface, Torus

RNG_SEED = 20260502


def _points(n, u_range=(0.2, math.pi - 0.2), v_range=(-math.pi, math.pi), seed=RNG_SEED):
    rng = np.random.default_rng(seed)
    return list(zip(rng.uniform(*u_range, n), rng.uniform(*v_range, n), strict=True))


def _num(surface, u, v):
    """All quantities at (u, v) as float arrays."""
    return {k: np.asarray(val, dtype=float) for k, val in surface.evaluate(u, v).items()}


# ---------------------------------------------------------------------- Appendix C: plane


@pytest.mark.parametrize(("u", "v"), [(0.0, 0.0), (1.3, -2.1), (-4.0, 7.5)])
def test_plane_matches_appendix_c(u, v):
    q = _num(Plane(), u, v)
    assert_allclose(q["p"].ravel(), [u, v, 0.0], rtol=0, atol=1e-15)
    assert_allclose(q["G"], np.eye(2), rtol=0, atol=1e-15)
    assert_allclose(q["sqrtG"], np.eye(2), rtol=0, atol=1e-15)
    assert_allclose(q["frame"], np.eye(3), rtol=0, atol=1e-15)
    assert_allclose(q["n"].ravel(), [0.0, 0.0, 1.0], rtol=0, atol=1e-15)
    for key in ("L", "H", "Gamma1", "Gamma2"):
        assert_allclose(q[key], np.zeros((2, 2)), rtol=0, atol=1e-15, err_msg=key)
    assert_allclose(q["T"], np.zeros((1, 2)), rtol=0, atol=1e-15)
    assert_allclose([q["gauss"].item(), q["mean"].item()], [0.0, 0.0], rtol=0, atol=1e-15)


# ---------------------------------------------------------------------- Appendix C: sphere


@pytest.mark.parametrize("rho", [0.1, 1.0, 2.7])
def test_sphere_matches_appendix_c(rho):
    sphere = Sphere(rho)
    for u, v in _points(6):
        q = _num(sphere, u, v)
        su, cu, sv, cv = math.sin(u), math.cos(u), math.sin(v), math.cos(v)
        tol = {"rtol": 0, "atol": 1e-14}
        assert_allclose(q["G"], [[rho**2, 0], [0, rho**2 * su**2]], **tol)
        assert_allclose(q["sqrtG"], [[rho, 0], [0, rho * su]], **tol)
        # Gamma1[i, j] = Gamma^1_ij, Gamma2[i, j] = Gamma^2_ij.
        assert_allclose(q["Gamma1"], [[0, 0], [0, -su * cu]], **tol)
        assert_allclose(q["Gamma2"], [[0, cu / su], [cu / su, 0]], **tol)
        # Paper sign: L = diag(-rho, -rho sin^2 u) for the outward normal.
        assert_allclose(q["L"], [[-rho, 0], [0, -rho * su**2]], **tol)
        assert_allclose(q["H"], -np.eye(2) / rho, rtol=1e-14, atol=1e-14)
        assert_allclose(q["n"].ravel(), [su * cv, su * sv, cu], **tol)
        # Contact frame of the paper (Sec. VII, o2_R_c2).
        paper_frame = [[cu * cv, -sv, su * cv], [cu * sv, cv, su * sv], [-su, 0, cu]]
        assert_allclose(q["frame"], paper_frame, **tol)
        # Torsion T = sigma Gamma with sigma = sqrt(g22/g11), Gamma = [G^2_11, G^2_12].
        sigma = math.sqrt(q["G"][1, 1] / q["G"][0, 0])
        gamma = np.array([q["Gamma2"][0, 0], q["Gamma2"][0, 1]])
        assert_allclose(q["T"].ravel(), [0.0, cu], **tol)
        assert_allclose(q["T"].ravel(), sigma * gamma, **tol)
        assert_allclose(q["gauss"].item(), 1 / rho**2, rtol=1e-14, atol=0)
        assert_allclose(q["mean"].item(), -1 / rho, rtol=1e-14, atol=0)


def test_sphere_christoffel_derivatives_match_appendix_c():
    sphere = Sphere(1.7)
    u, v = ca.SX.sym("us"), ca.SX.sym("vs")
    gam1, gam2 = sphere.christoffel(u, v)
    dgam = ca.Function(
        "dgam",
        [u, v],
        [
            ca.jacobian(ca.vec(gam1), u),
            ca.jacobian(ca.vec(gam2), u),
            ca.jacobian(ca.vertcat(ca.vec(gam1), ca.vec(gam2)), v),
        ],
    )
    for uu, vv in _points(5):
        d1_du, d2_du, d_dv = (np.asarray(x, dtype=float).ravel() for x in dgam(uu, vv))
        # vec is column-major: [G_11, G_21, G_12, G_22].
        assert_allclose(d1_du, [0, 0, 0, -math.cos(2 * uu)], rtol=0, atol=1e-14)
        csc2 = 1 / math.sin(uu) ** 2
        assert_allclose(d2_du, [0, -csc2, -csc2, 0], rtol=1e-14, atol=1e-14)
        assert_allclose(d_dv, np.zeros(8), rtol=0, atol=1e-14)


# ---------------------------------------------------------------------- ellipsoid


def _ellipsoid_point(a, b, c, u, v):
    return np.array([a * math.sin(u) * math.cos(v), b * math.sin(u) * math.sin(v), c * math.cos(u)])


@pytest.mark.parametrize(("a", "b", "c"), [(0.3, 0.5, 0.8), (1.2, 0.4, 0.7), (2.0, 1.0, 1.5)])
def test_triaxial_ellipsoid_against_implicit_formulas(a, b, c):
    ell = Ellipsoid(a, b, c)
    for u, v in _points(6, seed=7):
        q = _num(ell, u, v)
        x, y, z = p = _ellipsoid_point(a, b, c, u, v)
        assert_allclose(q["p"].ravel(), p, rtol=0, atol=1e-15)
        s = x**2 / a**4 + y**2 / b**4 + z**2 / c**4
        gauss = 1 / (a**2 * b**2 * c**2 * s**2)
        # Textbook mean curvature for the inward normal has the opposite sign.
        mean = (x**2 + y**2 + z**2 - a**2 - b**2 - c**2) / (2 * a**2 * b**2 * c**2 * s**1.5)
        assert_allclose(q["gauss"].item(), gauss, rtol=1e-12, atol=0)
        assert_allclose(q["mean"].item(), mean, rtol=1e-12, atol=0)
        grad = np.array([x / a**2, y / b**2, z / c**2])
        assert_allclose(q["n"].ravel(), grad / np.linalg.norm(grad), rtol=0, atol=1e-14)
        # The chart is not orthogonal.
        g12 = (b**2 - a**2) * math.sin(u) * math.cos(u) * math.sin(v) * math.cos(v)
        assert_allclose(q["G"][0, 1], g12, rtol=1e-12, atol=1e-15)
        assert_allclose(q["G"][1, 0], g12, rtol=1e-12, atol=1e-15)
        B = q["sqrtG"]
        assert B[1, 0] == 0.0
        assert_allclose(B.T @ B, q["G"], rtol=1e-13, atol=1e-15)
        # [x_u x_v] = [e1 e2] B: B maps chart rates to tangent velocity in the frame.
        F = q["frame"]
        xu_xv = np.column_stack([q["xu"].ravel(), q["xv"].ravel()])
        assert_allclose(F[:, :2] @ B, xu_xv, rtol=0, atol=1e-14)
        assert_allclose(F.T @ F, np.eye(3), rtol=0, atol=1e-14)
        assert_allclose(np.linalg.det(F), 1.0, rtol=0, atol=1e-14)
        assert_allclose(F[:, 2], q["n"].ravel(), rtol=0, atol=1e-15)
        # H = B^-T L B^-1 is the curvature form in the frame: det = K, trace/2 = mean.
        H = q["H"]
        assert_allclose(H, H.T, rtol=0, atol=1e-12)
        assert_allclose(np.linalg.det(H), gauss, rtol=1e-12, atol=0)
        assert_allclose(0.5 * np.trace(H), mean, rtol=1e-12, atol=0)
        assert np.all(np.linalg.eigvalsh(H) < 0)


def test_triaxial_ellipsoid_chart_is_not_orthogonal():
    q = _num(Ellipsoid(0.3, 0.5, 0.8), 0.9, 0.6)
    assert abs(q["G"][0, 1]) > 1e-2
    assert abs(q["sqrtG"][0, 1]) > 1e-2


# ---------------------------------------------------------------------- non-orthogonal charts
# None of the built-in charts has L12 = n . x_uv != 0, and only the ellipsoid is not
# orthogonal. These charts exercise the off-diagonal metric and second fundamental form.


def _chart_points(surface, n, seed=RNG_SEED):
    """Regular points of a test chart (away from the poles of the sphere-like charts)."""
    rng = np.random.default_rng(seed)
    pts = []
    while len(pts) < n:
        if surface.name == "saddle":
            pts.append(tuple(rng.uniform(-1.5, 1.5, 2)))
            continue
        u, v = rng.uniform(0.3, math.pi - 0.3), rng.uniform(-math.pi, math.pi)
        if surface.name.startswith("rotated"):  # polar angle of the underlying chart
            c, s = math.cos(ROTATION), math.sin(ROTATION)
            if not 0.3 < c * u - s * v < math.pi - 0.3:
                continue
        pts.append((u, v))
    return pts


RADII = {"sheared_sphere": 0.4, "rotated_sphere": 1.3}
CHARTS = {
    "saddle": saddle(),
    "sheared_sphere": sheared_sphere(RADII["sheared_sphere"]),
    "rotated_sphere": rotated_sphere(RADII["rotated_sphere"]),
    "ellipsoid": Ellipsoid(0.3, 0.5, 0.8),
    "rotated_ellipsoid": reparametrized(
        Ellipsoid(0.3, 0.5, 0.8),
        "rotated_ellipsoid",
        math.cos(ROTATION),
        -math.sin(ROTATION),
        math.sin(ROTATION),
        math.cos(ROTATION),
    ),
    "torus": Torus(0.5, 0.2),
}


@pytest.mark.parametrize("name", ["saddle", "sheared_sphere", "rotated_sphere"])
def test_test_charts_really_are_non_orthogonal_with_L12(name):
    for u, v in _chart_points(CHARTS[name], 4):
        q = _num(CHARTS[name], u, v)
        g = q["G"]
        assert abs(g[0, 1]) > 1e-2 * math.sqrt(g[0, 0] * g[1, 1])
        assert abs(q["L"][0, 1]) > 1e-2 * np.abs(q["L"]).max()


@pytest.mark.parametrize("name", sorted(CHARTS))
def test_christoffel_symbols_are_those_of_the_metric(name):
    """Gamma^k_ij = 1/2 g^kl (d_i g_jl + d_j g_il - d_l g_ij), the metric differentiated
    numerically: holds for any chart, orthogonal or not (a G^-1 replaced by the inverse
    of its diagonal is wrong wherever g12 != 0)."""
    surface = CHARTS[name]
    metric = surface.metric
    for u, v in _chart_points(surface, 5, seed=5):
        q = _num(surface, u, v)
        g1, g2 = christoffel_from_metric(lambda a, b: metric(a, b)[0], u, v)
        scale = max(1.0, np.abs(g1).max(), np.abs(g2).max())
        assert_allclose(q["Gamma1"], g1, rtol=0, atol=1e-8 * scale)
        assert_allclose(q["Gamma2"], g2, rtol=0, atol=1e-8 * scale)


def test_saddle_matches_the_monge_patch_closed_forms():
    """z = f(u, v) = k u v: W^2 = 1 + f_u^2 + f_v^2, n = (-f_u, -f_v, 1) / W, L_ij = f_ij / W,
    K = (f_uu f_vv - f_uv^2) / W^4, mean = ((1 + f_v^2) f_uu - 2 f_u f_v f_uv
    + (1 + f_u^2) f_vv) / (2 W^3), Gamma^k_ij = f_ij f_k / W^2 (do Carmo, Sec. 3-3)."""
    k = SADDLE_K
    surface = CHARTS["saddle"]
    for u, v in _chart_points(surface, 6):
        q = _num(surface, u, v)
        fu, fv = k * v, k * u
        W = math.sqrt(1 + fu**2 + fv**2)
        tol = {"rtol": 1e-13, "atol": 1e-14}
        assert_allclose(q["n"].ravel(), np.array([-fu, -fv, 1.0]) / W, **tol)
        assert_allclose(q["G"], [[1 + fu**2, fu * fv], [fu * fv, 1 + fv**2]], **tol)
        assert_allclose(q["L"], [[0.0, k / W], [k / W, 0.0]], **tol)
        assert_allclose(q["gauss"].item(), -(k**2) / W**4, **tol)
        assert_allclose(q["mean"].item(), -2 * fu * fv * k / (2 * W**3), **tol)
        assert_allclose(q["Gamma1"], [[0.0, k * fu / W**2], [k * fu / W**2, 0.0]], **tol)
        assert_allclose(q["Gamma2"], [[0.0, k * fv / W**2], [k * fv / W**2, 0.0]], **tol)
        # H = B^-T L B^-1 in the contact frame: its eigenvalues are the principal curvatures.
        kappa = np.linalg.eigvalsh(q["H"])
        mean, gauss = q["mean"].item(), q["gauss"].item()
        root = math.sqrt(mean**2 - gauss)
        assert_allclose(np.sort(kappa), [mean - root, mean + root], rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("name", ["sheared_sphere", "rotated_sphere"])
def test_any_sphere_chart_has_L_equal_to_minus_G_over_rho(name):
    """On a sphere of radius rho with outward normal p / rho, x_ij . n = -x_i . x_j / rho
    in every chart (differentiate x . x = rho^2 twice): L = -G / rho, H = -I / rho."""
    surface = CHARTS[name]
    rho = RADII[name]
    for u, v in _chart_points(surface, 5, seed=11):
        q = _num(surface, u, v)
        assert_allclose(np.linalg.norm(q["p"]), rho, rtol=1e-14)
        assert_allclose(q["n"].ravel(), q["p"].ravel() / rho, rtol=0, atol=1e-14)
        assert_allclose(q["L"], -q["G"] / rho, rtol=0, atol=1e-13 * rho)
        assert_allclose(q["H"], -np.eye(2) / rho, rtol=0, atol=1e-12 / rho)
        assert_allclose(q["gauss"].item(), 1 / rho**2, rtol=1e-12)
        assert_allclose(q["mean"].item(), -1 / rho, rtol=1e-12)
        assert_allclose(np.linalg.det(q["frame"]), 1.0, rtol=0, atol=1e-13)


@pytest.mark.parametrize("name", ["ellipsoid", "saddle", "sheared_sphere"])
def test_torsion_form_is_the_frame_spin_about_the_normal(name):
    # T [u', v'] = e2 . d(e1)/dt along a curve, checked by central differences of e1.
    ell = CHARTS[name]
    frame = ell.frame
    h = 1e-6
    for u, v in _chart_points(ell, 4, seed=3):
        for du, dv in ((1.0, 0.0), (0.0, 1.0), (0.7, -1.3)):
            e1p = np.asarray(frame(u + h * du, v + h * dv), dtype=float)[:, 0]
            e1m = np.asarray(frame(u - h * du, v - h * dv), dtype=float)[:, 0]
            e2 = np.asarray(frame(u, v), dtype=float)[:, 1]
            spin_fd = e2 @ (e1p - e1m) / (2 * h)
            T = np.asarray(ell.torsion(u, v), dtype=float).ravel()
            assert_allclose(T @ [du, dv], spin_fd, rtol=0, atol=1e-8)


# ---------------------------------------------------------------------- cylinder, torus


@pytest.mark.parametrize("r", [0.05, 0.4, 3.0])
def test_cylinder(r):
    cyl = Cylinder(r)
    for u, v in _points(5, u_range=(-math.pi, math.pi), v_range=(-2.0, 2.0)):
        q = _num(cyl, u, v)
        assert_allclose(q["gauss"].item(), 0.0, rtol=0, atol=1e-12)
        assert_allclose(q["mean"].item(), -1 / (2 * r), rtol=1e-14, atol=0)
        assert_allclose(q["n"].ravel(), [math.cos(u), math.sin(u), 0.0], rtol=0, atol=1e-15)
        assert_allclose(q["L"], [[-r, 0], [0, 0]], rtol=0, atol=1e-14)


@pytest.mark.parametrize(("R", "r"), [(0.5, 0.2), (2.0, 1.9), (1.0, 0.01)])
def test_torus_curvature_and_outward_normal(R, r):
    torus = Torus(R, r)
    for u, v in _points(6, u_range=(-math.pi, math.pi)):
        q = _num(torus, u, v)
        cv = math.cos(v)
        # Flipping the sign of L flips both principal curvatures: K keeps its sign.
        assert_allclose(q["gauss"].item(), cv / (r * (R + r * cv)), rtol=1e-11, atol=1e-11)
        mean = -(R + 2 * r * cv) / (2 * r * (R + r * cv))
        assert_allclose(q["mean"].item(), mean, rtol=1e-11, atol=1e-11)
        # Outward = away from the tube's centre circle.
        p = q["p"].ravel()
        centre = R * np.array([math.cos(u), math.sin(u), 0.0])
        assert_allclose(q["n"].ravel(), (p - centre) / r, rtol=0, atol=1e-13)


def test_textbook_torus_chart_points_inward_and_flip_normal_fixes_it():
    R, r = 0.6, 0.25
    u, v = ca.SX.sym("u"), ca.SX.sym("v")
    chart = ca.vertcat(
        (R + r * ca.cos(u)) * ca.cos(v), (R + r * ca.cos(u)) * ca.sin(v), r * ca.sin(u)
    )
    textbook = Surface(chart, u, v, "torus_textbook")
    fixed = Surface(chart, u, v, "torus_textbook_flipped", flip_normal=True)
    for uu, vv in _points(5, u_range=(-math.pi, math.pi)):
        p = _num(textbook, uu, vv)["p"].ravel()
        centre = R * np.array([math.cos(vv), math.sin(vv), 0.0])
        outward = (p - centre) / r
        n_raw = _num(textbook, uu, vv)["n"].ravel()
        assert_allclose(n_raw, -outward, rtol=0, atol=1e-13)
        q = _num(fixed, uu, vv)
        assert_allclose(q["n"].ravel(), outward, rtol=0, atol=1e-13)
        assert_allclose(np.linalg.det(q["frame"]), 1.0, rtol=0, atol=1e-13)
        cu = math.cos(uu)
        assert_allclose(q["gauss"].item(), cu / (r * (R + r * cu)), rtol=1e-11, atol=1e-11)
        mean = -(R + 2 * r * cu) / (2 * r * (R + r * cu))
        assert_allclose(q["mean"].item(), mean, rtol=1e-11, atol=1e-11)


# ---------------------------------------------------------------------- bad inputs


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: Sphere(0), r"Sphere: radius must be a positive"),
        (lambda: Sphere(-1), r"Sphere: radius must be a positive"),
        (lambda: Sphere(float("nan")), r"radius must be a positive finite"),
        (lambda: Sphere("1"), r"radius must be a positive"),
        (lambda: Torus(0.1, 0.3), r"R > r"),
        (lambda: Torus(0.3, 0.3), r"R > r"),
        (lambda: Torus(0.3, -0.1), r"r must be a positive"),
        (lambda: Ellipsoid(1, 0, 1), r"Ellipsoid: b must be a positive"),
        (lambda: Cylinder(-0.2), r"Cylinder: radius must be a positive"),
    ],
)
def test_builtin_surfaces_reject_bad_parameters(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_surface_rejects_bad_charts():
    u, v, w = ca.SX.sym("u"), ca.SX.sym("v"), ca.SX.sym("w")
    with pytest.raises(ValueError, match=r"3-vector"):
        Surface(ca.vertcat(u, v), u, v)
    with pytest.raises(ValueError, match=r"3-vector"):
        Surface(ca.vertcat(u, v, u * v, v), u, v)
    with pytest.raises(ValueError, match=r"symbols \['w'\] besides u and v"):
        Surface(ca.vertcat(u, v, w * u), u, v)
    with pytest.raises(ValueError, match=r"u must be a scalar casadi.SX symbol"):
        Surface(ca.vertcat(u, v, u * v), 2 * u, v)
    with pytest.raises(ValueError, match=r"v must be a scalar casadi.SX symbol"):
        Surface(ca.vertcat(u, v, u * v), u, 3.0)
    with pytest.raises(ValueError, match=r"two different symbols"):
        Surface(ca.vertcat(u, u, u), u, u)
    with pytest.raises(ValueError, match=r"does not depend on v"):
        Surface(ca.vertcat(ca.cos(u), ca.sin(u), 0), u, v)
    with pytest.raises(ValueError, match=r"does not depend on u"):
        Surface(ca.vertcat(v, 1, 0), u, v)
    with pytest.raises(ValueError, match=r"must be a casadi.SX expression"):
        Surface(np.array([1.0, 2.0, 3.0]), u, v)


def test_surface_rejects_a_foreign_symbol_with_the_same_name():
    u, v = ca.SX.sym("u"), ca.SX.sym("v")
    other_u = ca.SX.sym("u")  # a different symbol that happens to be called "u"
    with pytest.raises(ValueError, match=r"besides u and v"):
        Surface(ca.vertcat(other_u, v, u), u, v)


@pytest.mark.parametrize("radius", [np.float32(0.5), np.int64(2)])
def test_builtin_surfaces_accept_numpy_scalars(radius):
    q = _num(Sphere(radius), 1.0, 0.5)
    assert_allclose(q["mean"].item(), -1 / float(radius), rtol=1e-6, atol=0)


def test_surface_rejects_a_name_casadi_cannot_use():
    u, v = ca.SX.sym("u"), ca.SX.sym("v")
    with pytest.raises(ValueError, match=r"name"):
        Surface(ca.vertcat(u, v, u * v), u, v, "my surface")


def test_check_regular_names_the_degenerate_coordinate():
    sphere = Sphere(1.0)
    with pytest.raises(ValueError, match=r"singular") as info:
        sphere.check_regular(0, 1)
    assert "v is not a coordinate" in str(info.value)
    with pytest.raises(ValueError, match=r"singular chart at \(u, v\) = \(3\.14159"):
        sphere.evaluate(math.pi, 0.2)
    with pytest.raises(ValueError, match=r"singular"):
        Ellipsoid(0.3, 0.5, 0.8).evaluate(0.0, 0.4)
    with pytest.raises(ValueError, match=r"not defined"):
        sphere.evaluate(float("nan"), 0.0)
    sphere.check_regular(0.5, 1.0)  # regular: no exception


def test_regularity_measure_vanishes_at_the_pole():
    sphere = Sphere(2.0)
    u, v = ca.SX.sym("a"), ca.SX.sym("b")
    reg = ca.Function("reg", [u, v], [sphere.regularity(u, v)])
    assert_allclose(float(reg(math.pi / 2, 0.3)), 1.0, rtol=1e-14, atol=0)
    assert_allclose(float(reg(1e-6, 0.3)), 1e-6, rtol=1e-6, atol=0)


# ---------------------------------------------------------------------- Function API


def test_function_names_and_signatures():
    sphere = Sphere(1)
    assert sphere.metric.name() == "sphere_metric"
    assert sphere.metric.name_in() == ["u", "v"]
    assert sphere.metric.name_out() == ["G", "sqrtG"]
    expected = {
        "point": ["p"],
        "basis": ["xu", "xv", "n"],
        "frame": ["frame"],
        "second_form": ["L", "H"],
        "christoffel": ["Gamma1", "Gamma2"],
        "torsion": ["T"],
        "curvature": ["gauss", "mean"],
    }
    for attr, outs in expected.items():
        fun = getattr(sphere, attr)
        assert fun.name_in() == ["u", "v"], attr
        assert fun.name_out() == outs, attr
    assert sphere.curvature(u=1.0, v=0.0)["gauss"].shape == (1, 1)
    assert sphere.torsion(1.0, 0.0).shape == (1, 2)
    assert set(sphere.evaluate(1.0, 0.0)) == set(sphere.all.name_out())
