"""URDFArm's rigid-body terms against a second implementation written here in numpy.

The URDF is one casroll does not ship (``tests/data/seven_dof_offaxis.urdf``: 7 joints with
rotated origins, axes off the coordinate axes, a fixed joint with a rotation inside the
chain, continuous and revolute joints, offset and rotated inertials with products of
inertia, a massless frame, a fixed flange). The arm is placed with a rolled and pitched
base (so gravity in base coordinates is not -z), carries a payload and has an effector
offset with a rotation, so casroll's composition of adam's terms is checked too.

The reference reads the file with ``xml.etree`` on its own (nothing of casroll's parser or
adam) and computes, in the world frame:

* FK of the effector frame by composing the joint transforms;
* the geometric Jacobian ``[z_j x (p - o_j); z_j]``;
* ``M`` from the kinetic energy, ``sum_b m_b Jv_b^T Jv_b + Jw_b^T I_b Jw_b`` (each body's
  centre-of-mass Jacobian), and again as columns of the inverse dynamics with unit
  accelerations (two formulations that must agree);
* the bias ``h = C theta' + G`` by the recursive Newton-Euler algorithm (outward velocities
  and accelerations with the base accelerating at ``-g``, inward sums of each subtree's
  wrench about the joint axis), and ``G`` also as the gradient of ``-sum m_b g . c_b``.

Each is compared with :class:`casroll.arms.urdf.URDFArm` to 1e-10 (relative to the
quantity's scale). The last test shows the check is not vacuous: dropping one URDF
feature from the reference (the inertial rotation, a fixed joint's rotation, an axis
direction) moves ``M`` or ``h`` by far more than the tolerance.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

pytest.importorskip("adam.casadi")

from casroll.arms.urdf import URDFArm
from casroll.model.rigid import RigidBody

URDF = Path(__file__).resolve().parent / "data" / "seven_dof_offaxis.urdf"
BASE_XYZ = (0.2, -0.3, 0.4)
BASE_RPY = (0.3, -0.2, 1.1)
EFF_XYZ = (0.01, -0.02, 0.03)
EFF_RPY = (0.2, 0.1, -0.3)
PAYLOAD = RigidBody(
    0.9,
    ((0.004, 0.0003, -0.0002), (0.0003, 0.005, 0.0001), (-0.0002, 0.0001, 0.006)),
    (0.01, 0.02, -0.015),
)
GRAVITY = np.array([0.0, 0.0, -9.81])
TOL = 1e-10


# ---------------------------------------------------------------------- the reference
def rot_rpy(r, p, y):
    cr, sr, cp, sp, cy, sy = (f(a) for a in (r, p, y) for f in (math.cos, math.sin))
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def rot_axis(k, q):
    k = np.asarray(k, float) / np.linalg.norm(k)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(q) * K + (1 - math.cos(q)) * K @ K


def _nums(text, default):
    return np.array([float(v) for v in text.split()]) if text else np.array(default, float)


class Reference:
    """The chain root -> tip of a URDF, read here, with rigid-body algorithms in numpy.

    ``drop``: a URDF feature to ignore (for the sensitivity test): ``"inertial_rpy"``,
    ``"fixed_rpy"`` or ``"axis_j4"``.
    """

    def __init__(self, path, root, tip, payload, eff_xyz, eff_rpy, base_xyz, base_rpy, drop=""):
        robot = ET.parse(path).getroot()
        links = {lk.get("name"): lk for lk in robot.findall("link")}
        parent = {j.find("child").get("link"): j for j in robot.findall("joint")}
        chain, link = [], tip
        while link != root:
            j = parent[link]
            chain.append(j)
            link = j.find("parent").get("link")
        chain.reverse()
        self.steps, self.bodies = [], []
        self._add_body(-1, links[root], drop)  # fixed: only the potential's constant
        # Steps: (origin R, origin p, axis or None); bodies: (step index, m, c, I) in the
        # frame after that step (step -1: the root, fixed).
        for j in chain:
            o = j.find("origin")
            xyz = _nums(o.get("xyz") if o is not None else None, (0, 0, 0))
            rpy = _nums(o.get("rpy") if o is not None else None, (0, 0, 0))
            if drop == "fixed_rpy" and j.get("type") == "fixed":
                rpy = np.zeros(3)
            axis = None
            if j.get("type") in ("revolute", "continuous"):
                ax = j.find("axis")
                axis = _nums(ax.get("xyz") if ax is not None else None, (1, 0, 0))
                if drop == "axis_j4" and j.get("name") == "j4":
                    axis = np.array([0.0, 0.0, 1.0])
            self.steps.append((rot_rpy(*rpy), xyz, axis))
            self._add_body(len(self.steps) - 1, links[j.find("child").get("link")], drop)
        self.n = sum(1 for s in self.steps if s[2] is not None)
        Re = rot_rpy(*eff_rpy)
        self.eff = (Re, np.array(eff_xyz, float))
        # The payload: mass properties given in the effector frame.
        self.bodies.append(
            (
                len(self.steps) - 1,
                payload.mass,
                self.eff[1] + Re @ np.array(payload.com, float),
                Re @ np.array(payload.inertia, float) @ Re.T,
            )
        )
        self.base = (rot_rpy(*base_rpy), np.array(base_xyz, float))

    def _add_body(self, step, link, drop):
        inert = link.find("inertial")
        if inert is None:
            return
        m = float(inert.find("mass").get("value"))
        if m == 0:
            return
        o = inert.find("origin")
        c = _nums(o.get("xyz") if o is not None else None, (0, 0, 0))
        rpy = _nums(o.get("rpy") if o is not None else None, (0, 0, 0))
        if drop == "inertial_rpy":
            rpy = np.zeros(3)
        i = {
            k: float(inert.find("inertia").get(k))
            for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
        }
        Ic = np.array(
            [
                [i["ixx"], i["ixy"], i["ixz"]],
                [i["ixy"], i["iyy"], i["iyz"]],
                [i["ixz"], i["iyz"], i["izz"]],
            ]
        )
        Ri = rot_rpy(*rpy)
        self.bodies.append((step, m, c, Ri @ Ic @ Ri.T))

    # -------------------------------------------------------------- kinematics
    def frames(self, q):
        """World ``(R, p)`` after every step, and per moving joint ``(step, z, o)``."""
        R, p = self.base
        out, joints, k = [], [], 0
        for Ro, po, axis in self.steps:
            p = p + R @ po
            R = R @ Ro
            if axis is not None:
                joints.append((len(out), R @ (axis / np.linalg.norm(axis)), p.copy()))
                R = R @ rot_axis(axis, q[k])
                k += 1
            out.append((R, p))
        return out, joints

    def fk(self, q):
        F, _ = self.frames(q)
        R, p = F[-1]
        return p + R @ self.eff[1], R @ self.eff[0]

    def _point_jacobian(self, q, step, point):
        """``(Jv, Jw)`` (3 x n) of a world point fixed to the frame after ``step``."""
        _, joints = self.frames(q)
        Jv, Jw = np.zeros((3, self.n)), np.zeros((3, self.n))
        for k, (s, z, o) in enumerate(joints):
            if s <= step:
                Jv[:, k] = np.cross(z, point - o)
                Jw[:, k] = z
        return Jv, Jw

    def jacobian(self, q):
        p, _ = self.fk(q)
        return np.vstack(self._point_jacobian(q, len(self.steps) - 1, p))

    # -------------------------------------------------------------- dynamics
    def mass_matrix_energy(self, q):
        """``M = sum_b m Jv^T Jv + Jw^T I_w Jw`` (the kinetic energy's Hessian)."""
        F, _ = self.frames(q)
        M = np.zeros((self.n, self.n))
        for step, m, c, Ic in self.bodies:
            R, p = F[step] if step >= 0 else self.base
            Jv, Jw = self._point_jacobian(q, step, p + R @ c)
            M += m * Jv.T @ Jv + Jw.T @ (R @ Ic @ R.T) @ Jw
        return M

    def potential(self, q, g):
        F, _ = self.frames(q)
        F = {**dict(enumerate(F)), -1: self.base}
        return -sum(m * g @ (F[s][1] + F[s][0] @ c) for s, m, c, _ in self.bodies)

    def rnea(self, q, qd, qdd, g):
        """``M qdd + C qd + G`` by recursive Newton-Euler in world coordinates."""
        F, joints = self.frames(q)
        nsteps = len(self.steps)
        w, dw, a = np.zeros(3), np.zeros(3), -np.asarray(g, float)  # base accelerates at -g
        p_prev = self.base[1]
        kin = []  # per step: (w, dw, a of the frame origin, p)
        jk = {s: k for k, (s, _, _) in enumerate(joints)}
        for s in range(nsteps):
            R, p = F[s]
            r = p - p_prev
            a = a + np.cross(dw, r) + np.cross(w, np.cross(w, r))  # origin moves rigidly
            if s in jk:
                k = jk[s]
                z = joints[k][1]
                w_new = w + z * qd[k]
                dw = dw + z * qdd[k] + np.cross(w, z * qd[k])
                w = w_new
            kin.append((w.copy(), dw.copy(), a.copy(), p))
            p_prev = p
        # Each body's force and moment about its centre of mass.
        wrench = []
        for step, m, c, Ic in self.bodies:
            if step < 0:  # the root link does not move
                continue
            w, dw, a, p = kin[step]
            R = F[step][0]
            r = R @ c
            ac = a + np.cross(dw, r) + np.cross(w, np.cross(w, r))
            Iw = R @ Ic @ R.T
            wrench.append((step, p + r, m * ac, Iw @ dw + np.cross(w, Iw @ w)))
        tau = np.zeros(self.n)
        for k, (s, z, o) in enumerate(joints):
            n_o = sum(n + np.cross(pc - o, f) for step, pc, f, n in wrench if step >= s)
            tau[k] = z @ n_o
        return tau

    def mass_matrix_rnea(self, q):
        e = np.eye(self.n)
        z = np.zeros(self.n)
        return np.column_stack([self.rnea(q, z, e[k], np.zeros(3)) for k in range(self.n)])


# ---------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def arm():
    return URDFArm(
        URDF,
        "flange",
        root="base",
        base_position=BASE_XYZ,
        base_rpy=BASE_RPY,
        payload=PAYLOAD,
        effector_xyz=EFF_XYZ,
        effector_rpy=EFF_RPY,
        name="seven_dof",
    )


@pytest.fixture(scope="module")
def ref():
    return Reference(URDF, "base", "flange", PAYLOAD, EFF_XYZ, EFF_RPY, BASE_XYZ, BASE_RPY)


def _states(n, k=6, seed=11):
    rng = np.random.default_rng(seed)
    return [(rng.uniform(-2.5, 2.5, n), rng.normal(size=n), rng.normal(size=n)) for _ in range(k)]


def _np(v):
    return np.array(v, dtype=float)


# ---------------------------------------------------------------------- tests
def test_the_reference_agrees_with_itself(ref):
    """Energy M = inverse-dynamics M; G = gradient of the potential (central differences);
    the Jacobian = derivative of FK: the two halves of the reference are consistent."""
    for q, _, _ in _states(ref.n, 3):
        assert_allclose(ref.mass_matrix_rnea(q), ref.mass_matrix_energy(q), rtol=0, atol=1e-13)
        G = ref.rnea(q, np.zeros(ref.n), np.zeros(ref.n), GRAVITY)
        h = 1e-6
        dP = [
            (ref.potential(q + h * e, GRAVITY) - ref.potential(q - h * e, GRAVITY)) / (2 * h)
            for e in np.eye(ref.n)
        ]
        assert_allclose(G, dP, rtol=0, atol=1e-7)
        J = ref.jacobian(q)
        for k, e in enumerate(np.eye(ref.n)):
            (pp, Rp), (pm, Rm) = ref.fk(q + h * e), ref.fk(q - h * e)
            assert_allclose((pp - pm) / (2 * h), J[:3, k], atol=1e-8)
            W = (Rp - Rm) / (2 * h) @ ref.fk(q)[1].T
            assert_allclose([W[2, 1], W[0, 2], W[1, 0]], J[3:, k], atol=1e-8)


def test_urdf_arm_fk_and_jacobian_match_the_reference(arm, ref):
    assert arm.n == ref.n == 7
    for q, _, _ in _states(arm.n):
        p, R = (_np(v) for v in arm.fk(q))
        pr, Rr = ref.fk(q)
        assert_allclose(p.ravel(), pr, rtol=0, atol=TOL)
        assert_allclose(R, Rr, rtol=0, atol=TOL)
        assert_allclose(_np(arm.jacobian(q)), ref.jacobian(q), rtol=0, atol=TOL)


def test_urdf_arm_mass_matrix_and_bias_match_the_reference(arm, ref):
    """M (CRBA in adam) against the energy M; h = C theta' + G (adam's RNEA) and the split
    V, G of ``terms`` against this RNEA; the potential against the reference's."""
    bias = arm.bias_function(tuple(GRAVITY))
    for q, qd, qdd in _states(arm.n):
        M = _np(arm.mass_matrix(q))
        Mr = ref.mass_matrix_energy(q)
        scale = np.abs(Mr).max()
        assert_allclose(M, Mr, rtol=0, atol=TOL * scale)
        h, P = (_np(v).ravel() for v in bias(q, qd))
        hr = ref.rnea(q, qd, np.zeros(arm.n), GRAVITY)
        assert_allclose(h, hr, rtol=0, atol=TOL * np.abs(hr).max())
        _, V, G = (_np(v).ravel() for v in arm.terms(q, qd, tuple(GRAVITY)))
        Gr = ref.rnea(q, np.zeros(arm.n), np.zeros(arm.n), GRAVITY)
        assert_allclose(G, Gr, rtol=0, atol=TOL * np.abs(Gr).max())
        assert_allclose(V, hr - Gr, rtol=0, atol=TOL * np.abs(hr).max())
        tau = _np(arm.inverse_dynamics(q, qd, qdd, tuple(GRAVITY))).ravel()
        taur = ref.rnea(q, qd, qdd, GRAVITY)
        assert_allclose(tau, taur, rtol=0, atol=TOL * np.abs(taur).max())
        Pr = ref.potential(q, GRAVITY)
        assert float(P[0]) == pytest.approx(Pr, rel=TOL, abs=TOL)


@pytest.mark.parametrize("drop", ["inertial_rpy", "fixed_rpy", "axis_j4"])
def test_each_urdf_feature_matters_to_the_comparison(arm, drop):
    """A reference that ignores one feature of the file disagrees with casroll by far more
    than the tolerance: the features the comparison covers are really exercised."""
    bad = Reference(URDF, "base", "flange", PAYLOAD, EFF_XYZ, EFF_RPY, BASE_XYZ, BASE_RPY, drop)
    q, qd, _ = _states(arm.n, 1)[0]
    dM = np.abs(_np(arm.mass_matrix(q)) - bad.mass_matrix_energy(q)).max()
    dh = np.abs(
        _np(arm.bias_function(tuple(GRAVITY))(q, qd)[0]).ravel()
        - bad.rnea(q, qd, np.zeros(arm.n), GRAVITY)
    ).max()
    assert max(dM, dh) > 1e-4


def _adam_tau(arm, q, qd, qdd):
    """``M theta'' + h`` from adam's CRBA and bias (what ``inverse_dynamics`` was)."""
    M = _np(arm.mass_matrix(q))
    return M @ qdd + _np(arm.bias_function(tuple(GRAVITY))(q, qd)[0]).ravel()


def test_casroll_rnea_matches_adam_and_the_reference_to_1e_12(arm, ref):
    """``inverse_dynamics`` is casroll's own recursive Newton-Euler
    (:mod:`casroll.arms.rnea`: fixed joints composed, bodies lumped per moving link,
    closed-form rotations about coordinate axes, Rodrigues off them); on this off-axis
    chain it equals adam's ``M theta'' + h`` and the numpy reference to 1e-12, and so on the
    UR5 (the law's arm), in fewer operations than adam's terms."""
    from casroll import scenes

    for q, qd, qdd in _states(arm.n, 20, seed=5):
        tau = _np(arm.inverse_dynamics(q, qd, qdd, tuple(GRAVITY))).ravel()
        want = _adam_tau(arm, q, qd, qdd)
        scale = max(1.0, np.abs(want).max())
        assert_allclose(tau, want, rtol=0, atol=1e-12 * scale)
        assert_allclose(tau, ref.rnea(q, qd, qdd, GRAVITY), rtol=0, atol=1e-12 * scale)
    ur5 = scenes.ur5_pair().arms[0]
    for q, qd, qdd in _states(ur5.n, 20, seed=6):
        tau = _np(ur5.inverse_dynamics(q, qd, qdd, tuple(GRAVITY))).ravel()
        want = _adam_tau(ur5, q, qd, qdd)
        assert_allclose(tau, want, rtol=0, atol=1e-12 * max(1.0, np.abs(want).max()))
    import casadi as ca

    th, thd, thdd = (ca.SX.sym(n, ur5.n) for n in ("q", "qd", "qdd"))
    ours = ca.Function("a", [th, thd, thdd], [ca.cse(ur5.inverse_dynamics(th, thd, thdd, GRAVITY))])
    M, h = ur5.mass_matrix(th), ur5.bias_function(tuple(GRAVITY))(th, thd)[0]
    adams = ca.Function("b", [th, thd, thdd], [ca.cse(M @ thdd + h)])
    assert ours.n_instructions() < 0.4 * adams.n_instructions()


def test_twist_rate_is_the_derivative_of_the_jacobian(arm, ref):
    """``twist_rate``: J equals the reference's Jacobian and ``J' theta'`` the central
    difference of ``J(theta + s theta') theta'`` in ``s`` (the chain's recursion against
    the reference's FK differentiated), and adam's Jacobian differentiated by CasADi."""
    import casadi as ca

    th, thd = ca.SX.sym("th", arm.n), ca.SX.sym("thd", arm.n)
    J_s, Jd_s = arm.twist_rate(th, thd)
    rate = ca.Function("rate", [th, thd], [J_s, Jd_s])
    m = arm._model((0.0, 0.0, 0.0))
    Ja = m.jacobian_fun(arm._chain["frame"])(ca.SX.eye(4), th)[:, 6:]
    RB = ca.DM(arm._kindyn[1])
    tw = ca.vertcat(RB @ Ja[0:3, :], RB @ Ja[3:6, :]) @ thd
    adam_rate = ca.Function("adam_rate", [th, thd], [ca.jtimes(tw, th, thd)])
    h = 1e-6
    for q, qd, _ in _states(arm.n, 8, seed=9):
        J, Jd = (_np(v) for v in rate(q, qd))
        assert_allclose(J, ref.jacobian(q), rtol=0, atol=1e-12)
        fd = (ref.jacobian(q + h * qd) - ref.jacobian(q - h * qd)) @ qd / (2 * h)
        assert_allclose(Jd.ravel(), fd, rtol=0, atol=1e-7 * max(1.0, np.abs(fd).max()))
        want = _np(adam_rate(q, qd)).ravel()
        assert_allclose(Jd.ravel(), want, rtol=0, atol=1e-12 * max(1.0, np.abs(want).max()))
