"""Arms from URDF files, through adam-robotics (``pip install 'casroll[urdf]'``).

:class:`URDFArm` is a fixed-base serial arm read from a URDF: the revolute joints on the
chain from ``root`` to ``tip`` are its coordinates ``theta`` [rad] and their torques its
inputs [N m]. adam (``adam.casadi.KinDynComputations``) gives, as CasADi SX:

* ``M_theta`` (CRBA), the bias ``h = C theta' + G`` (RNEA with zero base velocity), FK of the
  effector frame and its Jacobian. adam's default ("mixed") Jacobian is ``[v; w]`` of the
  frame origin in base coordinates; with the base fixed the joint block is
  ``jacobian_fun(frame)(I4, q)[:, 6:]``. casroll rotates both into the world by the base
  pose (``base_position``, ``base_rpy``); gravity is handed to adam in base coordinates.
* The potential energy ``-m g . c`` from the total mass and centre of mass.

The inverse dynamics ``tau = M theta'' + h`` (:meth:`URDFArm.inverse_dynamics`, what the
law needs) is casroll's own recursive Newton-Euler on the same reduced chain
(:mod:`casroll.arms.rnea`: 538 SX instructions for a UR5 against 1,928 for adam's ``M``
and bias; equal to them to 5e-15 on 1,000 random states), and so are FK, the Jacobian and
``J' theta'`` (:meth:`URDFArm.twist_rate`: one outward recursion, 518 instructions against
1,743 for adam's FK and Jacobian with ``J'`` by differentiation; equal to 8e-15).

The model adam sees is a reduced copy of the URDF: the links and joints on the chain from
``root`` to ``tip`` only (off-chain subtrees, e.g. the Panda's fingers, are dropped: their
mass is not modelled), plus an optional ``payload`` (a :class:`~casroll.model.rigid.RigidBody`,
e.g. the paper's effector plate) fixed to the tip, and an ``effector`` frame offset from the
tip (the frame the effector surface is given in). Reducing the tree also avoids a bug of
adam 0.5.0, whose prismatic joints break ``M``, bias and gravity even when they are not
actuated; a prismatic joint *on* the chain is rejected.

Bad input raises :class:`URDFError` naming the file, the link or the joint and the fix: a
missing or malformed file, an unknown link (the root, the tip, a joint's parent), a chain
with fewer than 6 revolute joints (the effector could not move in 6 DOF), joint limits
with ``lower >= upper`` or NaN, and on the chain's links an ``<inertial>`` no body can
have (a mass that is not positive and finite, an inertia that is not symmetric positive
definite or breaks the triangle inequality of its principal moments: the rule of
:func:`casroll.model.rigid.check_inertia`, the same as :class:`RigidBody`'s);
:mod:`casroll.arms.urdf_chain` lists them all. Numerical IK
(:meth:`URDFArm.inverse_kinematics`) reports an unreachable pose with its residual and the
nearest joint limit.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import casadi as ca
import numpy as np

from casroll.arms.rnea import kinematics, read_chain, rnea
from casroll.arms.urdf_chain import URDFError, data_file, joint_origin, parse_chain
from casroll.model.effector import ArmLimitError
from casroll.model.layout import TWIST
from casroll.model.rigid import RigidBody, rot_rpy

__all__ = ["IK_TOL", "PATH_MIN", "URDFArm", "URDFError", "data_file"]

#: A numerical IK whose position error [m] or orientation error [rad] exceeds this fails.
IK_TOL = 1e-9
#: Along a simulation the run stops when the scaled manipulability falls below this
#: (or a joint leaves its limits).
PATH_MIN = 1e-3
#: At a state given to the system, a scaled manipulability below this is singular.
SINGULAR_MIN = 1e-6


@dataclass(frozen=True, eq=False)
class URDFArm:
    """A fixed-base serial arm from a URDF (module docstring).

    Parameters
    ----------
    urdf : str or Path
        The URDF file.
    tip : str
        The link at the end of the chain (e.g. ``"tool0"``).
    root : str
        The base link (fixed in the world at ``base_position``, ``base_rpy``).
    base_position, base_rpy : 3-tuples
        Pose of ``root`` in the world [m, rad] (``R_B = rot_rpy(base_rpy)``).
    payload : RigidBody, optional
        A body rigidly attached to the effector frame (mass properties in that frame).
    effector_xyz, effector_rpy : 3-tuples
        The effector frame relative to ``tip`` [m, rad]: the frame the effector's contact
        surface is given in.
    joint_limits : dict, optional
        ``{joint: (lower, upper)}`` [rad] replacing the URDF's limits.
    home : tuple, optional
        Joint angles [rad] that start the numerical IK (default: the middle of the limits).
    posture : tuple, optional
        For a redundant arm (more than 6 joints): weights ``c`` of its posture output
        ``c . theta`` (default: the joint with the largest self-motion component at
        ``home``; see :meth:`posture_output`).
    name : str
        Prefix of Function names (a valid identifier).
    """

    urdf: str | Path
    tip: str
    root: str = "base_link"
    base_position: tuple = (0.0, 0.0, 0.0)
    base_rpy: tuple = (0.0, 0.0, 0.0)
    payload: RigidBody | None = None
    effector_xyz: tuple = (0.0, 0.0, 0.0)
    effector_rpy: tuple = (0.0, 0.0, 0.0)
    joint_limits: dict | None = None
    home: tuple | None = None
    posture: tuple | None = None
    name: str = "urdf_arm"
    #: The path check's least singularity measure (:meth:`check_path`).
    path_min = PATH_MIN

    def __post_init__(self) -> None:
        if not (isinstance(self.name, str) and self.name.isidentifier()):
            raise URDFError(f"URDFArm: name must be a valid identifier, got {self.name!r}")
        for what in ("base_position", "base_rpy", "effector_xyz", "effector_rpy"):
            v = np.asarray(getattr(self, what), float)
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise URDFError(f"URDFArm {self.name}: {what} must be 3 finite numbers")
            object.__setattr__(self, what, tuple(v.tolist()))
        object.__setattr__(self, "urdf", Path(self.urdf))
        self._chain  # noqa: B018  (parses and validates now)
        if self.home is not None and len(self.home) != self.n:
            raise URDFError(f"URDFArm {self.name}: home needs {self.n} joint angles")

    def definition(self) -> dict:
        """What this arm is made of, JSON-able, for the model's identity
        (:func:`casroll.model.identity.model_definition`): the parsed chain (every joint's
        type, origin, axis and effective limits, every link's inertial, and their SHA-256
        ``chain_sha256``), the base pose, the effector offset, the payload, the IK start and
        the posture weights. The URDF's path, layout and comments are not part of it: the
        same chain read from another file, reformatted, is the same arm; a link's mass
        edited in place is another."""
        c = self._chain["content"]
        b = self.payload
        return {
            "kind": "URDFArm",
            "name": self.name,
            "root": self.root,
            "tip": self.tip,
            "chain_sha256": c["sha256"],
            "joints": c["joints"],
            "links": c["links"],
            "base_position": list(self.base_position),
            "base_rpy": list(self.base_rpy),
            "effector_xyz": list(self.effector_xyz),
            "effector_rpy": list(self.effector_rpy),
            "payload": None
            if b is None
            else {
                "mass": float(b.mass),
                "inertia": [[float(v) for v in row] for row in b.inertia],
                "com": [float(v) for v in b.com],
            },
            "home": None if self.home is None else [float(v) for v in self.home],
            "posture": None if self.posture is None else [float(v) for v in self.posture],
        }

    def __repr__(self) -> str:
        fields = ", ".join(
            f"{k}={getattr(self, k)!r}"
            for k in (
                "urdf",
                "tip",
                "root",
                "base_position",
                "base_rpy",
                "payload",
                "effector_xyz",
                "effector_rpy",
                "joint_limits",
                "home",
                "posture",
                "name",
            )
        )
        return f"URDFArm({fields}, chain_sha256={self._chain['content']['sha256']!r})"

    # ------------------------------------------------------------------ the URDF
    @cached_property
    def _chain(self) -> dict:
        """The chain's joints (name, limits, effort) and the reduced URDF
        (:func:`casroll.arms.urdf_chain.parse_chain`)."""
        return parse_chain(self)

    @cached_property
    def _kindyn(self):
        try:
            from adam.casadi import KinDynComputations
        except ImportError:  # pragma: no cover - depends on the environment
            raise URDFError(
                "URDF arms need adam-robotics: pip install 'casroll[urdf]' "
                "(or pip install 'adam-robotics[casadi]')"
            ) from None
        RB = np.array(rot_rpy(ca.DM(self.base_rpy)))
        return KinDynComputations, RB

    def _model(self, gravity) -> object:
        """adam's model with ``gravity`` (world, m/s^2) in base coordinates."""
        K, RB = self._kindyn
        g = RB.T @ np.asarray(gravity, float).reshape(3)
        return _adam_model(K, self._chain["reduced"], self._chain["joints"], tuple(g.tolist()))

    # ------------------------------------------------------------------ facts
    @property
    def n(self) -> int:
        return len(self._chain["joints"])

    @property
    def redundancy(self) -> int:
        return self.n - 6

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self._chain["joints"]

    @property
    def coordinate_names(self) -> tuple[str, ...]:
        return self.joint_names

    @property
    def coordinate_units(self) -> tuple[str, ...]:
        return ("rad",) * self.n

    @property
    def lower(self) -> np.ndarray:
        return np.array([i[1] for i in self._chain["info"]])

    @property
    def upper(self) -> np.ndarray:
        return np.array([i[2] for i in self._chain["info"]])

    @property
    def torque_limits(self) -> tuple[float, ...] | None:
        """The joints' ``effort`` limits [N m] (None if the URDF gives none)."""
        e = [i[3] for i in self._chain["info"]]
        return None if any(v is None for v in e) else tuple(e)

    @property
    def home_angles(self) -> np.ndarray:
        if self.home is not None:
            return np.asarray(self.home, float)
        lo, hi = self.lower, self.upper
        return np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (lo + hi), 0.0)

    @property
    def reduced_urdf(self) -> str:
        """The URDF text adam is given (the chain, payload and effector frame)."""
        return self._chain["reduced"]

    # ------------------------------------------------------------------ Functions
    @cached_property
    def _fns(self) -> dict[str, ca.Function]:
        """adam's Functions with the base fixed (``H = I``, zero base velocity)."""
        m = self._model((0.0, 0.0, 0.0))
        th = ca.SX.sym("theta", self.n)
        H = ca.SX.eye(4)
        M = m.mass_matrix_fun()(H, th)[6:, 6:]
        # FK and Jacobian: the chain's own recursion (equal to adam's to round-off)
        p, R, Jw, _ = kinematics(
            self._rnea_chain, th, ca.SX.zeros(self.n), self._kindyn[1], self.base_position
        )
        fk = ca.Function(f"{self.name}_fk", [th], [p, R], ["theta"], ["p", "R"])
        jac = ca.Function(f"{self.name}_jacobian", [th], [Jw], ["theta"], ["J"])
        mass = ca.Function(f"{self.name}_mass_matrix", [th], [M], ["theta"], ["M"])
        return {"fk": fk, "jacobian": jac, "M": mass, "total_mass": m.get_total_mass()}

    @cached_property
    def fk(self) -> ca.Function:
        """``theta -> (p (3), R (3x3))``: the effector frame in the world."""
        return self._fns["fk"]

    @cached_property
    def jacobian(self) -> ca.Function:
        """``theta -> J (6 x n)``: ``[v; w] = J theta'`` in the world (frame origin)."""
        return self._fns["jacobian"]

    @cached_property
    def mass_matrix(self) -> ca.Function:
        """``theta -> M_theta (n x n)`` (adam's CRBA)."""
        return self._fns["M"]

    @cached_property
    def _bias(self) -> dict:
        return {}

    def bias_function(self, gravity) -> ca.Function:
        """``(theta, thetad) -> h (n)``: ``C theta' + G`` for ``gravity`` (world)."""
        key = tuple(float(g) for g in gravity)
        if key not in self._bias:
            m = self._model(key)
            th, thd = ca.SX.sym("theta", self.n), ca.SX.sym("thetad", self.n)
            h = m.bias_force_fun()(ca.SX.eye(4), th, ca.SX.zeros(6), thd)[6:]
            c = m.CoM_position_fun()(ca.SX.eye(4), th)
            RB, pB = ca.DM(self._kindyn[1]), ca.DM(self.base_position)
            P = -m.get_total_mass() * ca.dot(ca.DM(key), pB + RB @ c)
            self._bias[key] = ca.Function(
                f"{self.name}_bias", [th, thd], [h, P], ["theta", "thetad"], ["h", "potential"]
            )
        return self._bias[key]

    # ------------------------------------------------------------------ Arm interface
    def effector_pose(self, theta):
        return self.fk(theta)

    def effector_twist(self, theta, thetad):
        t = self.jacobian(theta) @ thetad
        return t[TWIST["v"]], t[TWIST["w"]]

    def twist_rate(self, theta, thetad) -> tuple:
        """``(J, J' theta')``: the Jacobian and the effector's acceleration ``[a; alpha]``
        at ``theta'' = 0``, from the chain's recursion (:func:`casroll.arms.rnea.kinematics`)
        instead of differentiating ``J``."""
        _, _, J, Jd = kinematics(
            self._rnea_chain, theta, thetad, self._kindyn[1], self.base_position
        )
        return J, Jd

    @cached_property
    def _null(self) -> ca.Function:
        """``theta -> n (n)``: unit vector spanning null(J) for a 1-redundant arm."""
        th = ca.SX.sym("theta", self.n)
        J = self.jacobian(th)
        cols = []
        for i in range(self.n):  # generalised cross product: signed 6x6 minors
            Ji = ca.horzcat(J[:, :i], J[:, i + 1 :])
            cols.append((-1) ** i * ca.det(Ji))
        nv = ca.vertcat(*cols)
        return ca.Function(f"{self.name}_null", [th], [nv / ca.norm_2(nv)], ["theta"], ["n"])

    def coordinate_rates(self, theta, v, w, s=None):
        J = self.jacobian(theta)
        tw = ca.vertcat(v, w)
        if self.redundancy == 0:
            return ca.solve(J, tw)
        if self.redundancy != 1:  # pragma: no cover - guarded in the system
            raise URDFError(f"arm {self.name}: only one degree of redundancy is supported")
        # theta' = J^+ [v; w] + n s (J^+ = J^T (J J^T)^-1, n spans null(J)).
        return J.T @ ca.solve(J @ J.T, tw) + self._null(theta) * s[0]

    def posture_weights(self) -> np.ndarray:
        """The posture output's weights ``c`` (``y_p = c . theta``) of a redundant arm."""
        if self.posture is not None:
            c = np.asarray(self.posture, float)
            if c.shape != (self.n,):
                raise URDFError(f"arm {self.name}: posture needs {self.n} weights")
            return c
        nv = np.ravel(np.array(self._null(self.home_angles)))
        c = np.zeros(self.n)
        c[int(np.argmax(np.abs(nv)))] = 1.0
        return c

    def posture_output(self, theta):
        """The posture output of a redundant arm: ``c . theta`` (:meth:`posture_weights`)."""
        return ca.dot(ca.DM(self.posture_weights()), theta)

    def posture_function(self, theta) -> ca.DM:
        return ca.DM(float(np.dot(self.posture_weights(), np.asarray(theta, float))))

    def posture_labels(self, k: int) -> tuple[str, ...]:
        c = self.posture_weights()
        if np.count_nonzero(c) == 1:
            return (f"arm{k}.{self.joint_names[int(np.flatnonzero(c)[0])]} [rad]",)
        return (f"arm{k}.posture [rad]",)

    def terms(self, theta, thetad, gravity):
        """``(M_theta, V, G)``: adam's mass matrix; ``V + G`` is adam's bias ``h`` (split
        by ``G = h(theta, 0)``)."""
        bias = self.bias_function(gravity)
        h = bias(theta, thetad)[0]
        G = bias(theta, 0 * thetad)[0]
        return self.mass_matrix(theta), h - G, G

    def input_map(self, theta):
        return None

    @cached_property
    def _rnea_chain(self):
        """The moving links of the reduced chain (:func:`casroll.arms.rnea.read_chain`)."""
        return read_chain(self._chain["reduced"], self.root)

    def rnea_function(self, gravity) -> ca.Function:
        """``(theta, thetad, thetadd) -> tau``: the inverse dynamics for ``gravity`` (world)
        by casroll's recursive Newton-Euler (:mod:`casroll.arms.rnea`), ``M theta'' + h``."""
        key = ("rnea", *(float(g) for g in gravity))
        if key not in self._bias:
            th, thd, thdd = (ca.SX.sym(n, self.n) for n in ("theta", "thetad", "thetadd"))
            g = self._kindyn[1].T @ np.asarray(key[1:], float)
            tau = rnea(self._rnea_chain, th, thd, thdd, g)
            self._bias[key] = ca.Function(
                f"{self.name}_rnea", [th, thd, thdd], [tau], ["theta", "thetad", "thetadd"], ["tau"]
            )
        return self._bias[key]

    def inverse_dynamics(self, theta, thetad, thetadd, gravity):
        """``tau = M theta'' + h`` by recursive Newton-Euler (:meth:`rnea_function`)."""
        return self.rnea_function(gravity)(theta, thetad, thetadd)

    def energy(self, theta, thetad, gravity):
        M = self.mass_matrix(theta)
        return 0.5 * ca.dot(thetad, M @ thetad), self.bias_function(gravity)(theta, thetad)[1]

    # ------------------------------------------------------------------ measures, checks
    @property
    def reach(self) -> float:
        """A length scale [m]: the distance from the first joint to the tip at ``home``
        along the chain's fixed offsets (sum of the joint origin distances)."""
        return float(self._reach)

    @cached_property
    def _reach(self) -> float:
        tree = ET.fromstring(self._chain["reduced"])
        total = sum(
            float(np.linalg.norm(joint_origin(j, "joint")[0])) for j in tree.findall("joint")
        )
        return max(total, 1e-3)

    def singularity_measures(self, theta):
        """``(manipulability,)``: ``sqrt(det(Js Js^T))`` of the Jacobian with its linear rows
        scaled by ``1 / reach`` (dimensionless; 0 at a singularity)."""
        J = self.jacobian(theta)
        Js = ca.vertcat(J[TWIST["v"], :] / self.reach, J[TWIST["w"], :])
        m = ca.fabs(ca.det(Js)) if self.n == 6 else ca.sqrt(ca.fmax(ca.det(Js @ Js.T), 0))
        return ca.vertcat(m), ("manipulability",)

    def _jac_map(self, n: int) -> ca.Function:
        key = ("jac_map", n)
        if key not in self._bias:
            self._bias[key] = self.jacobian.map(n)
        return self._bias[key]

    def singular_joint(self, theta) -> str:
        """The joint with the largest share of the Jacobian's least singular direction
        (the joint motion the effector follows least): ``"elbow_joint (92 %)"``."""
        J = np.array(self.jacobian(np.asarray(theta, float)))
        Js = np.vstack([J[TWIST["v"]] / self.reach, J[TWIST["w"]]])
        v = np.linalg.svd(Js)[2][-1] if self.n == 6 else np.linalg.svd(Js)[2][5]
        k = int(np.argmax(np.abs(v)))
        return f"{self.joint_names[k]} ({100 * v[k] ** 2 / np.dot(v, v):.0f} %)"

    def limit_report(self, theta) -> str:
        """The joint nearest to its limits: ``"elbow_joint 0.12 rad from its upper limit
        3.1416"``."""
        th = np.asarray(theta, float)
        lo, hi = self.lower, self.upper
        d_lo, d_hi = th - lo, hi - th
        k = int(np.argmin(np.minimum(d_lo, d_hi)))
        side, d, lim = ("lower", d_lo[k], lo[k]) if d_lo[k] < d_hi[k] else ("upper", d_hi[k], hi[k])
        return f"{self.joint_names[k]} {d:.4g} rad from its {side} limit {lim:.5g}"

    def check(self, theta, t: float | None = None) -> None:
        th = np.asarray(theta, float)
        when = "" if t is None else f" at t = {t:.4g} s"
        out = np.nonzero((th < self.lower) | (th > self.upper))[0]
        if out.size:
            k = out[0]
            raise ArmLimitError(
                f"arm {self.name!r}: joint {self.joint_names[k]} = {th[k]:.5g} rad is outside "
                f"its limits [{self.lower[k]:.5g}, {self.upper[k]:.5g}]{when}"
            )
        m = float(np.array(ca.evalf(self.singularity_measures(ca.DM(th))[0])).ravel()[0])
        if m < SINGULAR_MIN:
            raise ArmLimitError(
                f"arm {self.name!r} is singular{when}: manipulability {m:.3g} < {SINGULAR_MIN:g}"
            )

    def check_path(self, theta, measures, t, before=None) -> None:
        """``ArmLimitError`` at the first state beyond a joint limit or below
        :data:`PATH_MIN` manipulability, or where ``det J`` (6 joints) changed sign since
        the state before (``before``, or the previous one of ``theta``: a step that jumped
        across a singularity), naming the joint (or the singularity) and the time."""
        th = np.asarray(theta, float)
        t = np.atleast_1d(t)
        out = np.argwhere((th < self.lower) | (th > self.upper))
        m = np.array(measures, dtype=float)[:, 0]
        if self.n == 6:
            states = th if before is None else np.vstack([np.asarray(before, float), th])
            Js = np.array(self._jac_map(states.shape[0])(states.T))  # 6 x 6K, [J_0 .. J_K-1]
            dets = np.linalg.det(Js.reshape(6, -1, 6).transpose(1, 0, 2))
            flip = np.nonzero(np.sign(dets[1:]) != np.sign(dets[:-1]))[0]
            flip = flip + (0 if before is not None else 1)
            m[flip[flip < m.size]] = 0.0
        sing = np.nonzero(m < PATH_MIN)[0]
        k_lim = out[np.argmin(out[:, 0])] if out.size else None
        if k_lim is not None and (not sing.size or k_lim[0] <= sing[0]):
            k, j = k_lim
            side = "lower" if th[k, j] < self.lower[j] else "upper"
            lim = self.lower[j] if side == "lower" else self.upper[j]
            raise ArmLimitError(
                f"arm {self.name!r}: joint {self.joint_names[j]} crossed its {side} limit "
                f"{lim:.5g} rad at t = {t[k]:.4g} s",
                int(k),
            )
        if sing.size:
            k = sing[0]
            raise ArmLimitError(
                f"arm {self.name!r} reached a singularity at t = {t[k]:.4g} s: manipulability "
                f"{m[k]:.3g} < {PATH_MIN:g}; the joint motion that moves the effector least is "
                f"mostly {self.singular_joint(th[k])} (nearest joint limit: "
                f"{self.limit_report(th[k])})",
                int(k),
            )

    # ------------------------------------------------------------------ IK
    @cached_property
    def _ik_solver(self) -> ca.Function:
        th = ca.SX.sym("theta", self.n)
        pt, Rt = ca.SX.sym("p", 3), ca.SX.sym("R", 3, 3)
        ref = ca.SX.sym("ref", self.n)
        p, R = self.fk(th)
        L = self.reach
        err = ca.sumsqr((p - pt) / L) + 0.5 * ca.sumsqr(R - Rt)
        if self.redundancy:  # the self-motion: as far from the joint limits as it goes
            lo, hi = self.lower, self.upper
            mid = np.where(np.isfinite(lo + hi), 0.5 * (lo + hi), 0.0)
            rng = np.where(np.isfinite(hi - lo), hi - lo, 2 * math.pi)
            f = err + 1e-4 * ca.sumsqr((th - ca.DM(mid)) / ca.DM(rng))
        else:  # picks the solution (the IK branch) nearest the start
            f = err + 1e-10 * ca.sumsqr(th - ref)
        nlp = {"x": th, "p": ca.vertcat(pt, ca.vec(Rt), ref), "f": f}
        opts = {
            "ipopt": {
                "print_level": 0,
                "sb": "yes",
                "tol": 1e-20,
                "max_iter": 300,
                "acceptable_iter": 1000,
            },
            "print_time": False,
        }
        return ca.nlpsol(f"{self.name}_ik", "ipopt", nlp, opts)

    def inverse_kinematics(self, p, R, guess=None) -> np.ndarray:
        """Joint angles that put the effector frame at ``(p, R)`` (world), numerically.

        IPOPT on ``|p - p*|^2 / reach^2 + |R - R*|_F^2 / 2`` within the joint limits, from
        ``guess`` (default :attr:`home_angles`), then Newton steps on the 6 pose equations.
        Raises :class:`ArmLimitError` with the position and orientation residuals and the
        nearest joint limit when the pose is not reached to :data:`IK_TOL`, or when the
        solution is singular.
        """
        p = np.asarray(p, float).reshape(3)
        R = np.asarray(R, float).reshape(3, 3)
        x0 = self.home_angles if guess is None else np.asarray(guess, float).reshape(self.n)
        lo, hi = self.lower, self.upper
        best = None
        starts = [x0] + [x0 + d for d in (0.3, -0.3)]
        for start in starts:
            sol = self._ik_solver(
                x0=np.clip(start, lo, hi), p=np.concatenate([p, R.T.ravel(), x0]), lbx=lo, ubx=hi
            )
            th = np.array(sol["x"]).ravel()
            th = self._newton(th, p, R)
            pe, re = self._pose_error(th, p, R)
            if best is None or pe + re < best[1] + best[2]:
                best = (th, pe, re)
            if pe < IK_TOL and re < IK_TOL:
                break
        th, pe, re = best
        if not (pe < IK_TOL and re < IK_TOL):
            raise ArmLimitError(
                f"arm {self.name!r} (URDF file {self.urdf.name}, {self.root} -> {self.tip}) "
                f"cannot reach the effector pose p = {p.round(4).tolist()} m: "
                f"IK residual {pe:.3g} m in position, {re:.3g} rad in orientation; nearest "
                f"joint limit: {self.limit_report(th)}. Move the arm's base (base_position) "
                f"nearer the pose, or start the task within the arm's reach."
            )
        self.check(th)
        return th

    def _pose_error(self, th, p, R) -> tuple[float, float]:
        pf, Rf = (np.array(v) for v in self.fk(th))
        dR = Rf.T @ R
        w = 0.5 * np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]])
        ang = math.atan2(float(np.linalg.norm(w)), 0.5 * (np.trace(dR) - 1.0))
        return float(np.linalg.norm(pf.ravel() - p)), ang

    def _newton(self, th, p, R, steps: int = 5) -> np.ndarray:
        """A few Newton steps on the pose error (world twist) to machine precision; the
        best iterate is kept (for a pose out of reach the steps diverge: the report then
        shows the nearest joint angles IPOPT found, not 1e9 rad)."""
        best, best_err = th, math.inf
        for i in range(steps + 1):
            pf, Rf = (np.array(v) for v in self.fk(th))
            dR = R @ Rf.T
            w = 0.5 * np.array([dR[2, 1] - dR[1, 2], dR[0, 2] - dR[2, 0], dR[1, 0] - dR[0, 1]])
            e = np.concatenate([p - pf.ravel(), w])
            err = float(np.max(np.abs(e)))
            if not err < best_err:
                break
            best, best_err = th, err
            if err < 1e-15 or i == steps:
                break
            J = np.array(self.jacobian(th))
            th = th + np.linalg.lstsq(J, e, rcond=None)[0]
        return best


_MODELS: dict = {}


def _adam_model(K, urdf: str, joints: tuple, gravity: tuple):
    key = (urdf, joints, gravity)
    if key not in _MODELS:
        _MODELS[key] = K(urdf, list(joints), gravity=np.array([*gravity, 0.0, 0.0, 0.0]))
    return _MODELS[key]
