"""K contacts on one object: the K-contact system (casroll.model.multi) and the K-contact
internal-force distribution (casroll.control.multi_force).

References, none of them the module under test:
* K = 2: :class:`TwoArmSystem` (``paper_system``) itself, every Function to 1e-12, and
  today's two-contact squeeze (``casroll.control.squeeze``), which the inscribed and the
  circumscribed friction pyramids must bracket.
* K = 3 (two free plates and a fixed table under a ball; three fingertip spheres on a
  ball): the grasp map built by hand from the contact points and normals the states were
  built from; energy of the passive system (no inputs, gravity) along a fine RK4 run;
  Newton-Euler of every moving body with the contact forces (motions by five-point
  differences of the flow); the internal-force QP against a brute-force enumeration of the
  LP's vertices and against scipy's HiGHS (``linprog``).
"""

from __future__ import annotations

import itertools
import math

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose
from oracles import D2_5, body_motion_fd, rk4_flow, rot_rpy_np, rpy_torque_map

from casroll.control.multi_force import InternalForceQP, internal_basis_k, wrench_forces
from casroll.control.squeeze import internal_basis, internal_force
from casroll.model import solids
from casroll.model.effector import RigidEffector
from casroll.model.geometry import Plane, Sphere
from casroll.model.multi import ContactSpec, FixedSupport, MultiContactSystem, lambda_vector
from casroll.model.rigid import RigidBody
from casroll.model.system import paper_system

RADIUS = 0.1
PHI2 = np.array([0.3, -0.2, 0.25])


def _np(v):
    return np.array(v, float)


def _sphere_uv(d):
    """The ball chart's ``(u, v)`` of the body-frame outward direction ``d``."""
    d = np.asarray(d, float) / np.linalg.norm(d)
    return [math.acos(d[2]), math.atan2(d[1], d[0])]


def _plate(name):
    return RigidEffector(solids.effector_body(Plane(), 1.0, (0.2, 0.2, 0.01)), name)


def _ball():
    obj = Sphere(RADIUS)
    return obj, solids.object_body(obj, 2.0)


def _table_system():
    """Two free plates on the ball's +-y sides, the ball on a fixed table (z = 0)."""
    obj, body = _ball()
    specs = (
        ContactSpec(Plane(), FixedSupport(name="table"), 0.8),
        ContactSpec(Plane(), _plate("plate 1"), 0.5),
        ContactSpec(Plane(), _plate("plate 2"), 0.5),
    )
    sys = MultiContactSystem(obj, body, specs, name="table3")
    dirs = [np.array([0.0, 0.0, -1.0]), np.array([0.0, 1.0, 0.0]), np.array([0.0, -1.0, 0.0])]
    return sys, dirs, [(0.02, -0.01, 0.0), (0.01, 0.02, 0.4), (-0.01, 0.01, -0.5)]


def _finger_system(elevation=-0.3, azimuths=(0.1, 2.2, 4.3)):
    """Three fingertip spheres (r = 2 cm, 50 g) around the ball, below its equator."""
    obj, body = _ball()
    tip = RigidBody.solid_sphere(0.05, 0.02)
    specs = tuple(
        ContactSpec(Sphere(0.02), RigidEffector(tip, f"finger {k + 1}"), 0.6) for k in range(3)
    )
    sys = MultiContactSystem(obj, body, specs, name="fingers3")
    ce = math.cos(elevation)
    dirs = [np.array([math.cos(a) * ce, math.sin(a) * ce, math.sin(elevation)]) for a in azimuths]
    eff = [(1.1, 0.0, 0.2), (1.3, 0.3, 0.7), (1.5, 0.6, 1.2)]
    return sys, dirs, eff


def _state(sys, dirs, eff, nu=None):
    """A consistent state with contact k at the object's world outward direction dirs[k]."""
    R2 = rot_rpy_np(PHI2)
    Uc = [[e[0], e[1], *_sphere_uv(R2.T @ d), e[2]] for d, e in zip(dirs, eff, strict=True)]
    X2 = None if sys.support is not None else [0.0, 0.0, 0.2]
    return sys.consistent_state(X2, PHI2, Uc, nu=nu)


@pytest.fixture(scope="module")
def pair():
    ps = paper_system(name="paper")
    specs = (ContactSpec(ps.effector1, ps.arm1), ContactSpec(ps.effector2, ps.arm2))
    return ps, MultiContactSystem(ps.obj, ps.obj_body, specs, ps.gravity, name="paper")


@pytest.fixture(scope="module", params=["table", "fingers"])
def k3(request):
    sys, dirs, eff = _table_system() if request.param == "table" else _finger_system()
    return request.param, sys, dirs, eff


# ====================================================================== K = 2
def test_k2_layout_is_the_two_arm_layout(pair):
    ps, ms = pair
    for v in ("q", "U", "nu", "x", "tau", "lam", "y", "params"):
        a, b = getattr(ps.layout, v), getattr(ms.layout, v)
        assert a.names == b.names and a.units == b.units, v
        for blk, i, j in a.blocks:
            assert b[blk] == slice(i, j), (v, blk)
    # the per-contact names are aliases of the paper's blocks
    U = ms.layout.U
    assert U["contact2.U_obj"] == U["U4"] and U["contact1.U_eff"] == U["U1"]
    assert ms.layout.nu["contact2.U_effd"] == ms.layout.nu["U3d"]
    assert lambda_vector(2) == ps.layout.lam


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_k2_functions_are_the_two_arm_functions(pair, seed):
    ps, ms = pair
    rng = np.random.default_rng(seed)
    L = ps.layout
    uc1 = [0.03 * rng.uniform(-1, 1), 0.02, 1.4 + 0.2 * rng.uniform(), 1.5, math.pi / 2]
    uc2 = [0.01, 0.02 * rng.uniform(-1, 1), 1.7, -1.6 + 0.3 * rng.uniform(), -math.pi / 2]
    X2, P2 = rng.normal(size=3) * 0.05, rng.normal(size=3) * 0.3
    nu = rng.normal(size=L.nnu)
    x = ps.consistent_state(X2, P2, uc1, uc2, nu=nu)
    assert_allclose(ms.consistent_state(X2, P2, [uc1, uc2], nu=nu), x, rtol=0, atol=1e-15)
    x = x + 1e-3 * rng.normal(size=L.nx)  # any state, not only consistent ones
    tau = rng.normal(size=L.ntau) * 5
    q, U = x[L.x["q"]], x[L.x["U"]]
    pairs = [(getattr(ps, n)(q, U), getattr(ms, n)(q, U)) for n in ("A", "A3", "S1", "S2")]
    for n in ("f", "g", "energy", "dynamics_terms", "residuals"):
        pairs.append((getattr(ps, n)(x), getattr(ms, n)(x)))
    pairs.append((ps.contact_forces(x, tau), ms.contact_forces(x, tau)))
    pairs.append((ps.xdot(x, tau), ms.xdot(x, tau)))
    for a, b in pairs:
        a = a if isinstance(a, (tuple, list)) else [a]
        b = b if isinstance(b, (tuple, list)) else [b]
        for u, w in zip(a, b, strict=True):
            u, w = _np(u), _np(w)
            assert u.shape == w.shape
            assert np.max(np.abs(u - w)) <= 1e-12 * (1 + np.max(np.abs(u)))
    assert ps.f.n_instructions() == ms.f.n_instructions()


def test_bad_input():
    obj, body = _ball()
    plate = ContactSpec(Plane(), _plate("p"))
    table = ContactSpec(Plane(), FixedSupport())
    with pytest.raises(ValueError, match="at least 2 contacts"):
        MultiContactSystem(obj, body, (plate,))
    with pytest.raises(ValueError, match="at most one"):
        MultiContactSystem(obj, body, (table, table, plate))
    with pytest.raises(TypeError, match="ContactSpec"):
        MultiContactSystem(obj, body, (plate, "plate"))
    with pytest.raises(ValueError, match="mu must be > 0"):
        ContactSpec(Plane(), _plate("p"), mu=0.0)
    with pytest.raises(TypeError, match="arm"):
        ContactSpec(Plane(), "arm")
    with pytest.raises(ValueError, match="position must be 3 finite"):
        FixedSupport(position=(0.0, math.nan, 0.0))
    with pytest.raises(ValueError, match="gravity must be 3 finite"):
        MultiContactSystem(obj, body, (plate, plate), gravity=(0.0, "down"))
    pair = MultiContactSystem(obj, body, (plate, plate))
    with pytest.raises(ValueError, match=r"X2 .* is needed"):
        pair.consistent_state(None, PHI2, [[0, 0, 1.4, 1.5, 1.5], [0, 0, 1.7, -1.6, -1.5]])
    sys, dirs, eff = _table_system()
    x = _state(sys, dirs, eff)
    R2 = rot_rpy_np(PHI2)
    Uc = [[e[0], e[1], *_sphere_uv(R2.T @ d), e[2]] for d, e in zip(dirs, eff, strict=True)]
    with pytest.raises(ValueError, match="contradicts the support"):
        sys.consistent_state([0.0, 0.0, 0.5], PHI2, Uc)
    # the given position, where it is the support's, is accepted
    X2 = x[sys.layout.x["X2"]]
    assert_allclose(sys.consistent_state(X2, PHI2, Uc), x)
    assert_allclose(X2, [0.02, -0.01, RADIUS], atol=1e-12)  # the ball rests on the table


# ====================================================================== K = 3
def test_k3_state_and_constraints(k3):
    kind, sys, dirs, eff = k3
    L = sys.layout
    assert L.nlam == 12 and L.nU == 15
    assert L.nnu == (6 if kind == "table" else 12)
    for k in range(1, 4):
        assert L.U.size_of(f"contact{k}.U_obj") == 2
    x = _state(sys, dirs, eff, nu=np.random.default_rng(0).normal(size=L.nnu))
    assert max(sys.consistency(x).values()) < 1e-12
    q, U = x[L.x["q"]], x[L.x["U"]]
    A, S1 = _np(sys.A(q, U)), _np(sys.S1(q, U))
    assert A.shape == (12, L.nq) and np.linalg.matrix_rank(A) == 12
    assert np.abs(A @ S1).max() < 1e-13
    assert np.linalg.matrix_rank(S1) == L.nnu


def test_k3_grasp_map_by_hand(k3):
    """The grasp map against one built by hand from the points and normals the state was
    made from: ranks 6, internal forces 4K - 6 = 6 (soft contacts) and 3K - 6 = 3 (point
    contacts with friction); K = 2 (the paper's): 2 and the squeeze alone."""
    _, sys, dirs, eff = k3
    x = _state(sys, dirs, eff)
    c = x[sys.layout.x["X2"]]
    Gm = _np(sys.grasp_map(x))
    lam = lambda_vector(3)
    hand_w, hand_pt = np.zeros((6, 12)), np.zeros((6, 9))
    for k, d in enumerate(dirs):
        p = c + RADIUS * d / np.linalg.norm(d)
        n = d / np.linalg.norm(d)
        r = p - c
        skew = np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])
        force_cols = np.vstack([np.eye(3), skew])  # world force at p
        C = Gm[:3, lam[f"contact{k + 1}"]][:, :3]  # the module's contact frame, world
        assert_allclose(C.T @ C, np.eye(3), atol=1e-12)
        assert_allclose(C[:, 2], n, atol=1e-12)  # z is the object's outward normal
        assert_allclose(Gm[:, lam[f"contact{k + 1}"]][:, :3], force_cols @ C, atol=1e-12)
        assert_allclose(Gm[:, lam.index(f"M{k + 1}z")], np.r_[0, 0, 0, n], atol=1e-12)
        hand_w[:, 4 * k : 4 * k + 3] = force_cols  # index-ok: world columns of the hand map
        hand_w[3:, 4 * k + 3] = n  # index-ok: world columns of the hand map
        hand_pt[:, 3 * k : 3 * k + 3] = force_cols  # index-ok: point-contact hand map
    assert np.linalg.matrix_rank(hand_w) == np.linalg.matrix_rank(Gm) == 6
    assert np.linalg.matrix_rank(hand_pt) == 6
    N, N2 = internal_basis_k(Gm)
    assert N.shape == (12, 12 - 6) and N2.shape == (12, 9 - 6)
    assert np.abs(Gm @ N).max() < 1e-12 and np.abs(Gm @ N2).max() < 1e-12
    assert np.abs(N2[[lam.index(f"M{k}z") for k in (1, 2, 3)], :]).max() < 1e-12


def test_k2_internal_forces(pair):
    ps, ms = pair
    x = ps.consistent_state([0, 0, 0], PHI2, [0.0, 0.0, 1.4, 1.5, 1.5], [0.0, 0.0, 1.7, -1.6, -1.5])
    N, N2 = internal_basis_k(_np(ms.grasp_map(x)))
    assert N.shape == (8, 2) and N2.shape == (8, 1)  # squeeze and twist; the squeeze


def _passive_run(sys, x, h, n):
    xs = ca.SX.sym("x", sys.layout.nx)
    tau = np.zeros(sys.layout.ntau)
    F = sys.xdot
    k1 = F(xs, tau)
    k2 = F(xs + h / 2 * k1, tau)
    k3 = F(xs + h / 2 * k2, tau)
    k4 = F(xs + h * k3, tau)
    step = ca.Function("rk4", [xs], [xs + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
    return _np(step.mapaccum(n)(x)).T


def test_k3_passive_energy_is_conserved(k3):
    """No inputs, gravity on: the total energy stays constant along RK4 (1e-10 relative)
    while kinetic and potential energy trade; the constraints hold to integration error.
    The drift falls ~16x per halving of the step (RK4's h^4: integration error, not
    model error)."""
    kind, sys, dirs, eff = k3
    L = sys.layout
    rng = np.random.default_rng(5)
    nu = rng.normal(size=L.nnu) * (0.3 if kind == "table" else 3.0)
    x = _state(sys, dirs, eff, nu=nu)
    E0 = sum(float(v) for v in sys.energy(x))
    drifts = []
    for h, n in ((5e-4, 500), (2.5e-4, 1000)):
        X = _passive_run(sys, x, h, n)
        E = np.array([[float(v) for v in sys.energy(xx)] for xx in X])
        drifts.append(np.abs(E.sum(axis=1) - E0).max())
        res = sys.consistency(X[-1])
        assert max(res.values()) < 1e-8, res
    kin = E[:, 0]
    assert kin.max() - kin.min() > 1e-2 * abs(E0)  # the energies do trade
    assert drifts[1] < 1e-10 * abs(E0), drifts
    if drifts[0] > 1e-13 * abs(E0):  # above round-off: RK4's order shows
        assert 8 < drifts[0] / drifts[1] < 32, drifts


def _world_contacts(sys, x, lam):
    """(point, force of the effector on the object, Mz, normal) per contact, from the
    object's chart (numpy)."""
    L = sys.layout
    R2 = rot_rpy_np(x[L.x["Phi2"]])
    out = []
    for k in range(1, sys.K + 1):
        Uk, lk = x[L.x[f"contact{k}"]], lam[L.lam[f"contact{k}"]]
        so = sys.obj.evaluate(Uk[2], Uk[3])  # index-ok: U_obj of one contact's 5-vector
        C = R2 @ so["frame"]
        out.append((x[L.x["X2"]] + R2 @ so["p"].ravel(), C @ lk[:3], lk[3], C[:, 2]))
    return out


def test_k3_newton_euler(k3):
    """Every moving body's Newton-Euler equations with the contact forces lambda: motions
    by five-point differences of the flow under a random constant input."""
    kind, sys, dirs, eff = k3
    L = sys.layout
    rng = np.random.default_rng(2)
    x = _state(sys, dirs, eff, nu=rng.normal(size=L.nnu) * 0.3)
    tau = rng.normal(size=L.ntau) * (2.0 if kind == "table" else 0.1)  # 50 g fingertips
    lam = _np(sys.contact_forces(x, tau)[0]).ravel()
    h = 2e-4

    def F(z):
        return _np(sys.xdot(z, tau)).ravel()

    xs = np.array([rk4_flow(F, x, k * h) if k else x for k in (-2, -1, 0, 1, 2)])
    g = np.asarray(sys.gravity)
    contacts = _world_contacts(sys, x, lam)
    scale = max(np.abs(lam).max(), np.abs(tau).max(), 2.0 * 9.81)
    # the object
    body = sys.obj_body
    c, a, R, w, wd = body_motion_fd(xs[:, L.x["X2"]], xs[:, L.x["Phi2"]], h, body.com)
    Iw = R @ np.asarray(body.inertia) @ R.T
    force = body.mass * g + sum(F for _, F, _, _ in contacts)
    moment = sum(np.cross(p - c, F) + Mz * n for p, F, Mz, n in contacts)
    assert np.abs(body.mass * a - force).max() < 1e-6 * scale
    assert np.abs(Iw @ wd + np.cross(w, Iw @ w) - moment).max() < 1e-6 * scale
    # the moving effectors: the contact's reaction, gravity, their inputs [f, W^T m]
    for k, spec in enumerate(sys.contacts):
        if spec.fixed:
            continue
        blk = f"arm{k + 1}"
        poses = xs[:, L.x[blk]]
        pose = x[L.x[blk]]
        tk = tau[L.tau[blk]]
        eb = spec.body.body
        c, a, R, w, wd = body_motion_fd(poses[:, :3], poses[:, 3:], h, eb.com)  # index-ok: pose
        Iw = R @ np.asarray(eb.inertia) @ R.T
        p, Fk, Mz, n = contacts[k]
        f_arm = tk[:3]  # index-ok: a free effector's [force, RPY torque]
        m_arm = np.linalg.solve(rpy_torque_map(pose[3:]).T, tk[3:])  # index-ok: same
        force = eb.mass * g - Fk + f_arm
        mom = np.cross(p - c, -Fk) - Mz * n + m_arm + np.cross(pose[:3] - c, f_arm)  # index-ok
        assert np.abs(eb.mass * a - force).max() < 1e-6 * scale, (kind, k)
        assert np.abs(Iw @ wd + np.cross(w, Iw @ w) - mom).max() < 1e-6 * scale, (kind, k)
    # the flow's acceleration is the model's q''
    qdd = _np(sys.contact_forces(x, tau)[1]).ravel()
    fd = D2_5 @ xs[:, L.x["q"]] / h**2
    assert_allclose(qdd, fd, rtol=0, atol=1e-6 * max(1.0, np.abs(qdd).max()))


# ====================================================================== the distribution
@pytest.mark.parametrize("objective", ["norm", "normal"])
def test_k2_distribution_is_todays_squeeze(pair, objective):
    """K = 2 on the paper's system: the torsion step is the squeeze module's twist step (to
    round-off); with the exact cone the forces are casroll.control.squeeze's (1e-9), and
    the least squeeze of the inscribed / circumscribed pyramids brackets its squeeze,
    closing as 1 - cos(pi / facets). (Both objectives agree here because the least
    squeeze is positive, checked: the least-norm forces pull at one contact.)"""
    ps, ms = pair
    x = ps.consistent_state(
        [0.01, 0.02, 0.03],
        [0.1, -0.2, 0.3],
        [0.03, -0.02, 1.4, 1.5, math.pi / 2],
        [0.01, 0.02, 1.7, -1.6, -math.pi / 2],
    )
    e_s, e_t = internal_basis(ps)
    l0, fmin, mu = ca.SX.sym("l0", 8), ca.SX.sym("fn_min"), ca.SX.sym("mu")
    out = internal_force(l0, e_s, e_t, fmin, mu)
    today = ca.Function(
        "today", [ps.sym.x, l0, fmin, mu], [out["lam_a"], out["s_sq"], out["cone_ok"], e_s]
    )
    G = _np(ms.grasp_map(x))
    N, _ = internal_basis_k(G)
    rng = np.random.default_rng(3)
    for _ in range(3):
        w = np.r_[rng.normal(size=3) * 5 + [0, 0, 19.62], rng.normal(size=3) * 0.3]
        lam0 = wrench_forces(G, w) + N @ rng.normal(size=2) * 3  # any forces with that wrench
        lam_a, s, ok, es = (_np(v).ravel() for v in today(x, lam0, 1.0, 0.4))
        lam_today = lam_a + s[0] * es
        assert ok[0] == 1 and lam_today @ es > 0  # a positive least squeeze
        scale = np.abs(lam_today).max()
        exact = InternalForceQP(2, 8, "exact", objective=objective).solve(G, lam0, 1.0, 0.4)
        assert exact.feasible and exact.violation <= 1e-9 * scale
        assert_allclose(exact.lam, lam_today, rtol=0, atol=1e-9 * scale)
        got = {}
        for cone, nf in itertools.product(("inner", "outer"), (8, 256)):
            r = InternalForceQP(2, nf, cone, objective=objective).solve(G, lam0, 1.0, 0.4)
            assert r.feasible and r.status == "optimal"
            d = r.lam - lam_a
            sm = d @ es / (es @ es)
            assert np.abs(d - sm * es).max() < 1e-9 * np.abs(lam0).max()  # same twist
            assert_allclose(G @ r.lam, w, atol=1e-9)
            got[cone, nf] = sm
        for nf in (8, 256):
            assert got["outer", nf] - 1e-9 <= s[0] <= got["inner", nf] + 1e-9
            gap = got["inner", nf] - got["outer", nf]
            assert gap <= 3 * (1 - math.cos(math.pi / nf)) * s[0] / math.cos(math.pi / nf)
        assert got["inner", 256] - got["outer", 256] < 1e-3 * (got["inner", 8] - got["outer", 8])


def _reference_lp(G, w, K, fn_min, mu, facets):
    """The squeeze step as an LP over lambda itself, written from its definition: the
    object's wrench G lam = w, no normal moments (K >= 3), every inscribed-pyramid face
    and fn >= fn_min; least total normal force. Returns the rows for both references."""
    lam = lambda_vector(K)
    n = 4 * K
    A_eq = np.vstack([G] + [np.eye(n)[lam.index(f"M{k}z")] for k in range(1, K + 1)])
    b_eq = np.r_[w, np.zeros(K)]
    rows, rhs = [], []
    kf = math.cos(math.pi / facets)
    mu = np.broadcast_to(np.asarray(mu, float), (K,))
    for k in range(1, K + 1):
        fz, (ix, iy) = lam.index(f"F{k}z"), lam.indices((f"F{k}x", f"F{k}y"))
        for j in range(facets):
            th = 2 * math.pi * j / facets
            r = np.zeros(n)
            r[ix], r[iy], r[fz] = math.cos(th), math.sin(th), kf * mu[k - 1]  # a.Ft - m fn <= 0
            rows.append(r)
            rhs.append(0.0)
        r = np.zeros(n)
        r[fz] = 1.0  # Fz <= -fn_min
        rows.append(r)
        rhs.append(-fn_min)
    c = np.zeros(n)
    c[[lam.index(f"F{k}z") for k in range(1, K + 1)]] = -1.0  # sum fn
    return c, A_eq, b_eq, np.array(rows), np.array(rhs)


def _brute_force_vertex(c, A_eq, b_eq, A_ub, b_ub):
    """The LP's optimum by enumerating every vertex (no solver): the equalities leave an
    affine space of dimension m; a vertex has m independent active inequality rows."""
    _, sv, Vt = np.linalg.svd(A_eq)
    rank = int(np.sum(sv > 1e-10 * sv[0]))
    x0 = np.linalg.lstsq(A_eq, b_eq, rcond=None)[0]
    Z = Vt[rank:].T
    m = Z.shape[1]
    Ar, br = A_ub @ Z, b_ub - A_ub @ x0
    best, arg = math.inf, None
    for S in itertools.combinations(range(len(br)), m):
        M = Ar[list(S)]
        if abs(np.linalg.det(M)) < 1e-12:
            continue
        y = np.linalg.solve(M, br[list(S)])
        if np.all(Ar @ y <= br + 1e-9):
            v = c @ (x0 + Z @ y)
            if v < best - 1e-12:
                best, arg = v, x0 + Z @ y
    return arg


def _brute_force_qp(A_eq, b_eq, A_ub, b_ub):
    """``min 1/2 |lam|^2`` by enumerating active sets (no solver): for every set S of at
    most m inequality rows (m the dimension the equalities leave), the KKT point with S
    active; the one that is feasible with multipliers >= 0 is the (unique) optimum."""
    n = A_eq.shape[1]
    _, sv, Vt = np.linalg.svd(A_eq)
    rank = int(np.sum(sv > 1e-10 * sv[0]))
    Ae, be = Vt[:rank], np.linalg.lstsq(A_eq, b_eq, rcond=None)[0] @ Vt[:rank].T
    m = n - rank
    for size in range(m + 1):
        for S in itertools.combinations(range(len(b_ub)), size):
            C = np.vstack([Ae, A_ub[list(S)]])
            d = np.r_[be, b_ub[list(S)]]
            K = np.block([[np.eye(n), C.T], [C, np.zeros((len(d), len(d)))]])
            try:
                sol = np.linalg.solve(K, np.r_[np.zeros(n), d])
            except np.linalg.LinAlgError:
                continue
            lam, nu = sol[:n], sol[n:]
            if np.all(A_ub @ lam <= b_ub + 1e-9) and np.all(nu[rank:] >= -1e-9):
                return lam
    raise AssertionError("no KKT point")


def _load(sys, x, seed):
    """``(G, w, lam0)``: the grasp map, a wrench the object needs (gravity and a random
    acceleration) and forces with that wrench plus a random internal part."""
    G = _np(sys.grasp_map(x))
    rng = np.random.default_rng(seed)
    m = sys.obj_body.mass
    w = np.r_[m * (rng.normal(size=3) * 1.5 + [0, 0, 9.81]), rng.normal(size=3) * 0.05]
    return G, w, wrench_forces(G, w) + internal_basis_k(G)[0] @ rng.normal(size=6) * 2


def _self_consistent(r, G, w, fn_min, scale):
    lam = lambda_vector(3)
    assert r.feasible, r.message
    assert_allclose(G @ r.lam, w, atol=1e-9 * scale)
    assert np.abs(r.lam[[lam.index(f"M{k}z") for k in (1, 2, 3)]]).max() < 1e-9 * scale
    assert np.all(r.fn >= fn_min - 1e-9) and np.all(r.cone_use <= 1 + 1e-8)
    assert r.violation <= 1e-9 * scale


@pytest.mark.parametrize("seed", [0, 1])
def test_k3_least_normal_force_against_vertices_and_highs(k3, seed):
    """objective="normal", inscribed pyramid: the LP's optimum by enumerating its vertices
    and by scipy's HiGHS, to 1e-8."""
    from scipy.optimize import linprog

    _, sys, dirs, eff = k3
    G, w, lam0 = _load(sys, _state(sys, dirs, eff), seed)
    fn_min, facets = 1.0, 8
    mu = np.array(sys.mu) * 0.9
    r = InternalForceQP(3, facets, "inner", objective="normal").solve(G, lam0, fn_min, mu)
    c, A_eq, b_eq, A_ub, b_ub = _reference_lp(G, w, 3, fn_min, mu, facets)
    ref = _brute_force_vertex(c, A_eq, b_eq, A_ub, b_ub)
    scale = np.abs(ref).max()
    assert_allclose(r.lam, ref, rtol=0, atol=1e-8 * scale)
    hi = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq, bounds=(None, None), method="highs")
    assert hi.status == 0
    assert_allclose(r.lam, hi.x, rtol=0, atol=1e-8 * scale)
    _self_consistent(r, G, w, fn_min, scale)


@pytest.mark.parametrize("seed", [0, 1])
def test_k3_least_force_against_active_sets_and_scipy(k3, seed):
    """objective="norm" (the default): with the inscribed pyramid against an active-set
    enumeration of the KKT conditions (1e-9) and scipy's SLSQP (1e-7); with the exact cone
    against SLSQP on the circular cones themselves (1e-6)."""
    from scipy.optimize import minimize

    _, sys, dirs, eff = k3
    G, w, lam0 = _load(sys, _state(sys, dirs, eff), seed)
    fn_min, facets = 1.0, 8
    mu = np.array(sys.mu) * 0.9
    _, A_eq, b_eq, A_ub, b_ub = _reference_lp(G, w, 3, fn_min, mu, facets)
    r = InternalForceQP(3, facets, "inner").solve(G, lam0, fn_min, mu)
    ref = _brute_force_qp(A_eq, b_eq, A_ub, b_ub)
    scale = np.abs(ref).max()
    assert_allclose(r.lam, ref, rtol=0, atol=1e-9 * scale)
    _self_consistent(r, G, w, fn_min, scale)
    cons = [
        {"type": "eq", "fun": lambda v: A_eq @ v - b_eq, "jac": lambda v: A_eq},
        {"type": "ineq", "fun": lambda v: b_ub - A_ub @ v, "jac": lambda v: -A_ub},
    ]
    opts = {"ftol": 1e-12, "maxiter": 500}
    sl = minimize(
        lambda v: 0.5 * v @ v, lam0, jac=lambda v: v, constraints=cons, method="SLSQP", options=opts
    )
    assert sl.success
    assert_allclose(r.lam, sl.x, rtol=0, atol=1e-7 * scale)
    # the circular cones
    lam = lambda_vector(3)
    fz = [lam.index(f"F{k}z") for k in (1, 2, 3)]
    ft = [lam.indices((f"F{k}x", f"F{k}y")) for k in (1, 2, 3)]

    def cone(v):
        # mu^2 fn^2 - |Ft|^2 >= 0 (with fn >= fn_min > 0): smooth, the same set
        return np.array([(mu[k] * v[fz[k]]) ** 2 - v[ft[k]] @ v[ft[k]] for k in range(3)])

    cons_x = [
        cons[0],
        {"type": "ineq", "fun": cone},
        {"type": "ineq", "fun": lambda v: -v[fz] - fn_min},
    ]
    ex = InternalForceQP(3, facets, "exact").solve(G, lam0, fn_min, mu)
    _self_consistent(ex, G, w, fn_min, scale)
    sl = minimize(
        lambda v: 0.5 * v @ v,
        lam0,
        jac=lambda v: v,
        constraints=cons_x,
        method="SLSQP",
        options={"ftol": 1e-10, "maxiter": 500},  # tighter stalls its line search
    )
    assert sl.success
    assert_allclose(ex.lam, sl.x, rtol=0, atol=1e-6 * scale)
    # the exact cone allows more than the inscribed pyramid: no larger forces
    assert np.linalg.norm(ex.lam) <= np.linalg.norm(r.lam) + 1e-9 * scale


def test_k3_infeasible_is_said_and_least_bad():
    """Fingers above the ball's equator cannot hold it up with little friction (every
    squeeze pushes it down): the QP says no feasible force exists and returns the
    least-bad one, whose violation is the LP minimum of the uniform violation t (HiGHS)."""
    from scipy.optimize import linprog

    sys, dirs, eff = _finger_system(elevation=0.5)
    x = _state(sys, dirs, eff)
    G = _np(sys.grasp_map(x))
    w = np.r_[0.0, 0.0, sys.obj_body.mass * 9.81, 0.0, 0.0, 0.0]
    fn_min, mu, facets = 1.0, 0.2, 8
    c, A_eq, b_eq, A_ub, b_ub = _reference_lp(G, w, 3, fn_min, mu, facets)
    hi = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq, bounds=(None, None), method="highs")
    assert hi.status == 2  # the reference finds it infeasible too
    r = InternalForceQP(3, facets, "inner").solve(G, wrench_forces(G, w), fn_min, mu)
    assert not r.feasible and r.status == "least_bad"
    assert "no internal force" in r.message and "contact" in r.message
    # least-bad reference: min t over lambda, every face and fn bound relaxed by t >= 0
    n = A_ub.shape[1]
    ct = np.r_[np.zeros(n), 1.0]
    At = np.hstack([A_ub, -np.ones((A_ub.shape[0], 1))])
    Aeq = np.hstack([A_eq, np.zeros((A_eq.shape[0], 1))])
    lb = linprog(
        ct,
        A_ub=At,
        b_ub=b_ub,
        A_eq=Aeq,
        b_eq=b_eq,
        bounds=[(None, None)] * n + [(0, None)],
        method="highs",
    )
    assert lb.status == 0 and lb.x[-1] > 1.0
    assert r.violation == pytest.approx(lb.x[-1], rel=1e-6)
    assert_allclose(G @ r.lam, w, atol=1e-9 * np.abs(r.lam).max())
    # and with enough friction the same grasp holds
    assert InternalForceQP(3, facets, "inner").solve(G, wrench_forces(G, w), fn_min, 2.0).feasible


def test_distribution_bad_input():
    with pytest.raises(ValueError, match="K must be an integer >= 2"):
        InternalForceQP(1)
    with pytest.raises(ValueError, match="facets"):
        InternalForceQP(3, facets=2)
    with pytest.raises(ValueError, match="cone must be"):
        InternalForceQP(3, cone="round")
    with pytest.raises(ValueError, match="not available"):
        InternalForceQP(3, solver="no-such-solver")
    qp = InternalForceQP(3)
    with pytest.raises(ValueError, match="6 x 12"):
        qp.solve(np.zeros((6, 8)), np.zeros(8), 1.0, 0.5)
    with pytest.raises(ValueError, match="mu must be > 0"):
        qp.solve(np.eye(6, 12), np.zeros(12), 1.0, [0.5, 0.0, 0.5])
    with pytest.raises(ValueError, match="not in the range"):
        wrench_forces(np.eye(6, 12) * np.r_[1, 1, 1, 1, 1, 0][:, None], np.ones(6))


@pytest.mark.parametrize(("elevation", "mu"), [(-0.3, 0.6), (0.2, 0.6), (-0.5, 2.0)])
def test_symmetric_three_finger_static_optimum(elevation, mu):
    """Three fingers at azimuths 120 deg apart and elevation b hold the ball (mass m)
    still. The optimum is symmetric (a convex problem invariant under the rotation; unique
    for the force norm) and moment balance keeps each force in its meridian plane: normal
    force fn inward, ft along the meridian with 3 (ft cos b - fn sin b) = m g, so
    ft = (m g / 3 + fn sin b) / cos b, and ft <= mu fn needs fn >= fc = m g / (3 (mu cos b
    - sin b)) (feasible iff mu > tan b). The least total normal force: fn = max(fn_min,
    fc). The least force norm: fn^2 + ft^2 is least at fu = -(m g / 3) sin b, so
    fn = max(fn_min, fc, fu). The exact cone gives both to 1e-9; the inscribed and
    circumscribed pyramids bracket the least total normal force, closing as the facets
    grow."""
    az = tuple(0.1 + 2 * math.pi * k / 3 for k in range(3))
    sys, dirs, eff = _finger_system(elevation, az)
    x = _state(sys, dirs, eff)
    G = _np(sys.grasp_map(x))
    m, g, b, fn_min = sys.obj_body.mass, 9.81, elevation, 1.0
    w = np.r_[0.0, 0.0, m * g, 0.0, 0.0, 0.0]
    fc = m * g / (3 * (mu * math.cos(b) - math.sin(b)))
    fu = -(m * g / 3) * math.sin(b)
    star = {"normal": max(fn_min, fc), "norm": max(fn_min, fc, fu)}
    lam0 = wrench_forces(G, w)
    lam = lambda_vector(3)
    for objective, fn_star in star.items():
        r = InternalForceQP(3, 8, "exact", objective=objective).solve(G, lam0, fn_min, mu)
        assert r.feasible
        assert_allclose(r.fn, fn_star, rtol=1e-9)
        ft = [np.linalg.norm(r.lam[lam[f"Ft{k}"]]) for k in (1, 2, 3)]
        assert_allclose(ft, (m * g / 3 + fn_star * math.sin(b)) / math.cos(b), rtol=1e-9)
    if fu > fc:  # the two objectives differ here
        assert star["norm"] > star["normal"] + 0.1
    sums = {}
    for cone, nf in itertools.product(("inner", "outer"), (8, 512)):
        r = InternalForceQP(3, nf, cone, objective="normal").solve(G, lam0, fn_min, mu)
        assert r.feasible
        sums[cone, nf] = r.fn.sum()
    for nf in (8, 512):
        assert sums["outer", nf] - 1e-9 <= 3 * star["normal"] <= sums["inner", nf] + 1e-9
    assert sums["inner", 512] - sums["outer", 512] <= 1e-3 * (sums["inner", 8] - sums["outer", 8])


def test_k2_joint_arms_are_the_two_arm_system():
    """The PUMA-like pair (joint-space arms): the K-contact system is TwoArmSystem."""
    from casroll.arms.scenes import puma_pair

    ps = puma_pair()
    specs = (ContactSpec(ps.effector1, ps.arm1), ContactSpec(ps.effector2, ps.arm2))
    ms = MultiContactSystem(ps.obj, ps.obj_body, specs, ps.gravity, name="puma")
    L = ps.layout
    for v in ("q", "U", "nu", "tau", "lam"):
        a, b = getattr(L, v), getattr(ms.layout, v)
        assert a.names == b.names and all(b[n] == slice(i, j) for n, i, j in a.blocks)
    x0 = _puma_start(ps)
    rng = np.random.default_rng(0)
    x = x0 + 1e-3 * rng.normal(size=L.nx)
    tau = rng.normal(size=L.ntau)
    for a, b in (
        (ps.f(x), ms.f(x)),
        (ps.g(x), ms.g(x)),
        (ps.contact_forces(x, tau)[0], ms.contact_forces(x, tau)[0]),
    ):
        assert np.max(np.abs(_np(a) - _np(b))) <= 1e-12 * (1 + np.max(np.abs(_np(a))))


def _puma_start(ps):
    """The PUMA pair holding the ball at (0, 0, 0.5) on its +-y sides, rolled 0.4 rad."""
    R2 = rot_rpy_np([0.4, 0.0, 0.0])
    uc1 = [0.04, -0.03, *_sphere_uv(R2.T @ [0, 1, 0]), math.pi / 2]
    uc2 = [-0.03, 0.04, *_sphere_uv(R2.T @ [0, -1, 0]), -math.pi / 2]
    return ps.consistent_state([0.0, 0.0, 0.5], [0.4, 0.0, 0.0], uc1, uc2)


def test_k3_joint_arms_on_a_table_conserve_energy():
    """Two PUMA-like arms (joint torques) roll the ball that rests on a fixed table (the
    support is contact 3): passive energy along RK4 to 1e-9 relative, falling 16x per
    halving of the step; the constraints hold to integration error."""
    from casroll.arms.scenes import puma_pair

    ps = puma_pair()
    table = FixedSupport((0.0, 0.0, 0.5 - RADIUS), name="table")
    specs = (
        ContactSpec(ps.effector1, ps.arm1),
        ContactSpec(ps.effector2, ps.arm2),
        ContactSpec(Plane(), table, 0.8),
    )
    sys = MultiContactSystem(ps.obj, ps.obj_body, specs, ps.gravity, name="puma_table")
    L = sys.layout
    assert (L.nq, L.nnu, L.ntau) == (18, 6, 12) and L.nu["contact3.U_effd"] == slice(0, 2)
    x0 = _puma_start(ps)
    R2 = rot_rpy_np([0.4, 0.0, 0.0])
    Uc = [x0[ps.layout.x["contact1"]], x0[ps.layout.x["contact2"]]]
    Uc.append([0.0, 0.0, *_sphere_uv(R2.T @ [0, 0, -1]), 0.0])
    # Passive arms fall under gravity; seed 1 keeps both wrists clear of their singularity
    # (|sin theta5| > 0.1, asserted below; seeds 0, 2, 3 pass within 1e-2 .. 3e-4 of it,
    # where a fixed-step RK4 cannot resolve the joint rates).
    nu = 0.3 * np.random.default_rng(1).normal(size=L.nnu)
    x = sys.consistent_state([0.0, 0.0, 0.5], [0.4, 0.0, 0.0], Uc, nu=nu)
    assert max(sys.consistency(x).values()) < 1e-12
    E0 = sum(float(v) for v in sys.energy(x))
    drifts = []
    for h, n in ((5e-4, 500), (2.5e-4, 1000)):
        X = _passive_run(sys, x, h, n)
        E = np.array([[float(v) for v in sys.energy(xx)] for xx in X])
        drifts.append(np.abs(E.sum(axis=1) - E0).max())
        assert max(sys.consistency(X[-1]).values()) < 1e-6  # integration error (h^4)
    assert E[:, 0].max() - E[:, 0].min() > 1.0  # [J]: the arms move
    th = ca.SX.sym("theta", 6)
    for k in (1, 2):
        measures, names = ps.arms[k - 1].singularity_measures(th)
        fn = ca.Function("m", [th], [measures])
        wrist = names.index("|sin theta5| (wrist)")
        assert min(float(fn(xx[L.x[f"arm{k}"]])[wrist]) for xx in X) > 0.1
    assert drifts[1] < 1e-9 * abs(E0)
    assert 10 < drifts[0] / drifts[1] < 24, drifts


def test_k3_contact_forces_from_the_constraints_second_derivative(k3):
    """lambda against the classic multiplier formula lambda = (A M^-1 A^T)^-1 (A M^-1 (E tau
    - V - G) + A' q'), A' by central differences of A along the motion: the forces that
    keep d/dt (A q') = 0 (the module solves (A A^T)^-1 A (E tau - V - G - M q'') instead);
    and q'' keeps the constraint at acceleration level, A q'' + A' q' = 0."""
    kind, sys, dirs, eff = k3
    L = sys.layout
    rng = np.random.default_rng(4)
    x = _state(sys, dirs, eff, nu=rng.normal(size=L.nnu) * 0.3)
    tau = rng.normal(size=L.ntau) * (2.0 if kind == "table" else 0.1)
    lam, qdd = (_np(v).ravel() for v in sys.contact_forces(x, tau))
    q, U, nu = x[L.x["q"]], x[L.x["U"]], x[L.x["nu"]]
    qd, Ud = _np(sys.S1(q, U)) @ nu, _np(sys.S2(q, U)) @ nu
    M, V, G, E = (_np(v) for v in sys.dynamics_terms(x))
    A = _np(sys.A(q, U))
    h = 1e-5
    Adot = (_np(sys.A(q + h * qd, U + h * Ud)) - _np(sys.A(q - h * qd, U - h * Ud))) / (2 * h)
    rhs = A @ np.linalg.solve(M, E @ tau - V.ravel() - G.ravel()) + Adot @ qd
    lam_classic = np.linalg.solve(A @ np.linalg.solve(M, A.T), rhs)
    assert_allclose(lam, lam_classic, rtol=0, atol=1e-6 * np.abs(lam).max())
    assert np.abs(A @ qdd + Adot @ qd).max() < 1e-6 * max(1.0, np.abs(qdd).max())


def test_from_two_arm_and_check_state(pair):
    """A K-contact system from a TwoArmSystem (its contacts first, then more): K = 2 is the
    same system; check_state names the cause of an inconsistent state."""
    ps, ms = pair
    same = MultiContactSystem.from_two_arm(ps, mu=(0.4, 0.6))
    assert same.mu == (0.4, 0.6) and same.layout.x.names == ms.layout.x.names
    table = ContactSpec(Plane(), FixedSupport((0.0, 0.0, 0.4), name="table"), 0.8)
    three = MultiContactSystem.from_two_arm(ps, extra=(table,), name="paper_table")
    assert three.K == 3 and three.support == 2 and three.layout.nnu == 6
    sys, dirs, eff = _table_system()
    x = _state(sys, dirs, eff, nu=np.full(sys.layout.nnu, 0.1))
    sys.check_state(x)  # consistent: no error
    with pytest.raises(ValueError, match="shape"):
        sys.check_state(np.r_[x, 0.0])
    bad = x.copy()
    bad[sys.layout.x.index("z2")] += 1e-3  # the ball lifted off the table
    with pytest.raises(ValueError, match=r"inconsistent state.*gap"):
        sys.check_state(bad)
    bad = x.copy()
    bad[sys.layout.x["contact2.U_obj"]] = [0.0, 0.0]  # a chart pole
    with pytest.raises(ValueError, match="contact 2 coordinates U_obj"):
        sys.check_state(bad)


def test_k3_distribution_function_and_its_generated_c(k3):
    """The distribution as one casadi Function of the state (qrqp, daqp) gives the numpy
    QP's forces (1e-9); compiled to C (qrqp, the compile cache) the same numbers; an
    infeasible grasp gives feasible = 0 rather than a quiet answer."""
    from casroll.codegen import compile_functions
    from casroll.control.multi_force import distribution_function

    kind, sys, dirs, eff = k3
    x = _state(sys, dirs, eff)
    mu = np.array(sys.mu) * 0.9
    F = {s: distribution_function(sys, solver=s) for s in ("qrqp", "daqp")}
    for seed in (0, 1):
        G, w, lam0 = _load(sys, x, seed)
        ref = InternalForceQP(3, 8, "inner").solve(G, lam0, 1.0, mu)
        for f in F.values():
            lam, viol, ok = (_np(v).ravel() for v in f(x, w, 1.0, mu))
            assert ok[0] == 1 and viol[0] < 1e-9 * np.abs(ref.lam).max()
            assert_allclose(lam, ref.lam, rtol=0, atol=1e-9 * np.abs(ref.lam).max())
    lib = compile_functions([F["qrqp"]], f"multi_force_{kind}")
    fc = lib.external(F["qrqp"].name())
    for a, b in zip(fc(x, w, 1.0, mu), F["qrqp"](x, w, 1.0, mu), strict=True):
        assert np.abs(_np(a) - _np(b)).max() <= 1e-12 * (1 + np.abs(_np(b)).max())
    # little friction and fingers above the equator: no force exists, and it says so
    up, udirs, ueff = _finger_system(elevation=0.5)
    xu = _state(up, udirs, ueff)
    fu = distribution_function(up)
    _, viol, ok = (_np(v).ravel() for v in fu(xu, [0, 0, 19.62, 0, 0, 0], 1.0, [0.2] * 3))
    assert ok[0] == 0 and viol[0] > 1e-3
    with pytest.raises(ValueError, match="K = 2"):
        distribution_function(MultiContactSystem.from_two_arm(paper_system(name="p2")))


def test_tilted_support_in_the_middle():
    """A ramp (a support tilted 0.3 rad, as contact 2 of 3): the ball rests on it with its
    centre one radius along the ramp's normal from the contact point (closed form), and
    the passive system conserves energy while it rolls down (1e-10 relative)."""
    obj, body = _ball()
    ramp = FixedSupport((0.1, 0.0, 0.05), (0.3, 0.0, 0.0), name="ramp")
    n = ramp.rotation[:, 2]
    specs = (
        ContactSpec(Plane(), _plate("plate 1"), 0.5),
        ContactSpec(Plane(), ramp, 0.8),
        ContactSpec(Plane(), _plate("plate 2"), 0.5),
    )
    sys = MultiContactSystem(obj, body, specs, name="ramp3")
    assert sys.support == 1 and sys.layout.nu["contact2.U_effd"] == slice(0, 2)
    R2 = rot_rpy_np(PHI2)
    Uc = [
        [0.01, 0.0, *_sphere_uv(R2.T @ [0, 1, 0.3]), 0.3],
        [0.02, 0.01, *_sphere_uv(R2.T @ -n), 0.0],
        [0.0, 0.01, *_sphere_uv(R2.T @ [0.2, -1, 0.1]), -0.4],
    ]
    nu = 0.3 * np.random.default_rng(0).normal(size=sys.layout.nnu)
    x = sys.consistent_state(None, PHI2, Uc, nu=nu)
    point = np.asarray(ramp.position) + ramp.rotation @ [0.02, 0.01, 0.0]
    assert_allclose(x[sys.layout.x["X2"]], point + RADIUS * n, atol=1e-12)
    assert max(sys.consistency(x).values()) < 1e-12
    X = _passive_run(sys, x, 2.5e-4, 1000)
    E = np.array([[float(v) for v in sys.energy(xx)] for xx in X])
    assert np.abs(E.sum(axis=1) - E[0].sum()).max() < 1e-10 * abs(E[0].sum())
    assert E[:, 0].max() - E[:, 0].min() > 0.1  # [J]: it rolls
    assert max(sys.consistency(X[-1]).values()) < 1e-10
