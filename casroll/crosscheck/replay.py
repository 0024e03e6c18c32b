"""Replay a recorded casroll motion in MuJoCo: effectors driven, the object free.

Effector 1 follows casroll's recorded pose in all six coordinates; effector 2 in the four
that are not internal-force directions (its slide along and hinge about its contact normal
are free, pushed by the recorded arm wrench). Prescribing both effectors fully would
over-constrain the grasp: the squeeze and the twist, which casroll sets with its spare
inputs, would then be decided by MuJoCo's penetration instead of by the arm forces.

Prescribed joints: before every step their positions and velocities are set to the
recording's (interpolated by quintic Hermite polynomials through ``q, q', q''`` at the
recorded samples: a cubic Hermite polynomial through ``q, q'`` at both ends of each
interval, whose ``q''`` is the recorded trajectory's own acceleration -- not the model's
answer for the recorded forces) and ``qfrc_applied = armature * q''`` gives them that
acceleration within the step; their large armature keeps the contact from pushing them.
The arm wrench of effector 2 (``tau`` block ``arm2``: the force on the frame origin and
the RPY generalised torque, cubic Hermite in time) is applied as a world force
and torque at the effector's centre of mass (``xfrc_applied``).

Joint-space arms (URDF chains, :func:`casroll.crosscheck.scene.arm_chain_xml`): their
joints are prescribed the same way from the recorded joint motion (arm 1 all of them; arm
2 all of them too, its payload keeping the slide and hinge along its contact normal), and
arm 2's payload is pushed by the wrench the arm exerts on it for the recorded motion and
contact force (:func:`casroll.crosscheck.motion.effector_wrench`). Before the first step
MuJoCo's effector frames are checked against casroll's forward kinematics.

Each step is ``mj_step1`` (positions, velocities, contacts at ``t_n``) and ``mj_step2``
(forces, integration). Contacts, poses and contact forces (``mj_contactForce``) are
recorded at the recording's sample times, and the object's pose also halfway between
consecutive samples (``t_between``); the slip of the material points at each contact
(creep) is integrated at every step.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from casroll.crosscheck.motion import effector_wrench, recorded_motion
from casroll.crosscheck.scene import (
    FK_TOL,
    ContactSettings,
    Geom,
    SceneError,
    arm_joint_names,
    arm_kind,
    geom_for,
    payload_of,
    scene_xml,
)
from casroll.io.recording import Recording
from casroll.model.layout import ARM_POSE
from casroll.model.rigid import W_rpy, rot_rpy
from casroll.model.system import TwoArmSystem

__all__ = [
    "DIVERGE_ANGLE",
    "DIVERGE_POSITION",
    "Replay",
    "build_scene",
    "hermite3_rates",
    "replay",
    "require_mujoco",
]

log = logging.getLogger(__name__)

#: Object position [m] and orientation [rad] errors beyond which the MuJoCo run is
#: reported as diverged (the grasp is lost) and stopped.
DIVERGE_POSITION = 0.02
#: The orientation error [rad] beyond which the MuJoCo run is reported as diverged.
DIVERGE_ANGLE = 0.2


def require_mujoco():
    """mujoco, or :class:`~casroll.base.extras.MissingExtraError` naming casroll[mujoco]."""
    from casroll.base.extras import require

    return require("mujoco", "mujoco", "the MuJoCo cross-check")


@dataclass
class Replay:
    """MuJoCo's side of the cross-check on the recording's samples (K of them).

    Arrays: ``t`` (K,) [s]; ``obj_pos`` (K, 3) [m], ``obj_R`` (K, 3, 3); ``eff_pos``
    (K, 2, 3), ``eff_R`` (K, 2, 3, 3) of the two effectors as simulated; ``free`` (K, 2)
    effector 2's deviation along [m] and about [rad] its normal; per contact (axis 1 =
    contact 1, 2): ``found`` (K, 2) bool, ``point`` (K, 2, 3) world contact point [m],
    ``normal`` (K, 2, 3) MuJoCo's normal (effector -> object), ``force`` (K, 2, 3) world
    force of the effector on the object [N], ``moment`` (K, 2, 3) its world moment about
    the contact normal [N m], ``penetration`` (K, 2) [m], ``creep`` and ``spin_creep``
    (K, 2) accumulated slip [m] and relative spin [rad]. ``diverged`` is None or a dict
    ``{t, quantity, value, limit, message}``; ``meta`` holds the scene and timing facts.
    Between the samples: ``t_between`` (J,) the MuJoCo step times halfway between
    consecutive samples, ``obj_pos_between`` (J, 3) and ``obj_R_between`` (J, 3, 3) the
    object's pose there (NaN where MuJoCo did not get there).
    """

    t: np.ndarray
    obj_pos: np.ndarray
    obj_R: np.ndarray
    eff_pos: np.ndarray
    eff_R: np.ndarray
    free: np.ndarray
    found: np.ndarray
    point: np.ndarray
    normal: np.ndarray
    force: np.ndarray
    moment: np.ndarray
    penetration: np.ndarray
    creep: np.ndarray
    spin_creep: np.ndarray
    n_contacts: np.ndarray
    diverged: dict | None = None
    meta: dict = field(default_factory=dict)
    xml: str = ""
    t_between: np.ndarray = field(default_factory=lambda: np.zeros(0))
    obj_pos_between: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    obj_R_between: np.ndarray = field(default_factory=lambda: np.zeros((0, 3, 3)))


# ---------------------------------------------------------------------- interpolation
def hermite5(t: np.ndarray, y, yd, ydd, s: np.ndarray) -> np.ndarray:
    """Quintic Hermite interpolation of samples ``(y, y', y'')`` (K, n) at times ``s``.

    Returns ``(y, y', y'')`` at ``s`` (m, n) each; C2 across samples, exact for quintics.
    """
    k = np.clip(np.searchsorted(t, s, side="right") - 1, 0, len(t) - 2)
    h = (t[k + 1] - t[k])[:, None]
    r = ((s - t[k])[:, None]) / h
    p0, v0, a0 = y[k], yd[k] * h, ydd[k] * h * h
    p1, v1, a1 = y[k + 1], yd[k + 1] * h, ydd[k + 1] * h * h
    # Coefficients of p(r) = sum c_i r^i on [0, 1].
    c3 = 10 * (p1 - p0) - 6 * v0 - 4 * v1 - 1.5 * a0 + 0.5 * a1
    c4 = -15 * (p1 - p0) + 8 * v0 + 7 * v1 + 1.5 * a0 - a1
    c5 = 6 * (p1 - p0) - 3 * (v0 + v1) - 0.5 * (a0 - a1)
    c0, c1, c2 = p0, v0, 0.5 * a0
    pos = c0 + r * (c1 + r * (c2 + r * (c3 + r * (c4 + r * c5))))
    vel = c1 + r * (2 * c2 + r * (3 * c3 + r * (4 * c4 + r * 5 * c5)))
    acc = 2 * c2 + r * (6 * c3 + r * (12 * c4 + r * 20 * c5))
    return pos, vel / h, acc / (h * h)


def hermite3_rates(t: np.ndarray, y, yd, s: np.ndarray) -> np.ndarray:
    """Cubic Hermite interpolation through ``(y, y')`` (K, n) at the samples, at ``s``.

    Returns ``(y, y', y'')`` at ``s`` (m, n) each: on each interval the one cubic with the
    recorded positions and rates at both ends, so its acceleration is the recorded
    motion's own (linear within an interval, free to jump at a sample, as it does where a
    zero-order-hold controller changes its input); exact for cubics.
    """
    k = np.clip(np.searchsorted(t, s, side="right") - 1, 0, len(t) - 2)
    h = (t[k + 1] - t[k])[:, None]
    r = ((s - t[k])[:, None]) / h
    p0, v0, p1, v1 = y[k], yd[k] * h, y[k + 1], yd[k + 1] * h
    c2 = 3 * (p1 - p0) - 2 * v0 - v1
    c3 = -2 * (p1 - p0) + v0 + v1
    pos = p0 + r * (v0 + r * (c2 + r * c3))
    vel = v0 + r * (2 * c2 + r * 3 * c3)
    acc = 2 * c2 + r * 6 * c3
    return pos, vel / h, acc / (h * h)


def hermite3(t: np.ndarray, y: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Cubic Hermite interpolation of ``y`` (K, n) at ``s`` with finite-difference slopes."""
    dy = np.gradient(y, t, axis=0)
    k = np.clip(np.searchsorted(t, s, side="right") - 1, 0, len(t) - 2)
    h = (t[k + 1] - t[k])[:, None]
    r = ((s - t[k])[:, None]) / h
    h00, h10 = 2 * r**3 - 3 * r**2 + 1, r**3 - 2 * r**2 + r
    h01, h11 = -2 * r**3 + 3 * r**2, r**3 - r**2
    return h00 * y[k] + h10 * h * dy[k] + h01 * y[k + 1] + h11 * h * dy[k + 1]


# ---------------------------------------------------------------------- the scene
def _joint_order(q6: np.ndarray) -> np.ndarray:
    """casroll's ``[X, roll, pitch, yaw]`` -> the joints' ``[X, yaw, pitch, roll]``."""
    return q6[..., _JOINT_ORDER]


#: A pose's entries in the order of the MuJoCo scene's joints.
_JOINT_ORDER = ARM_POSE.indices(("x", "y", "z", "yaw", "pitch", "roll"))


def _within(inner: slice, outer: slice) -> slice:
    """``inner`` (a layout slice) relative to the start of ``outer`` (a block holding it)."""
    return slice(inner.start - outer.start, inner.stop - outer.start)


def _rot(phi) -> np.ndarray:
    return np.array(rot_rpy(ca.DM(np.asarray(phi, float))))


def _W_T_inv_times(phi: np.ndarray, g: np.ndarray) -> np.ndarray:
    """World torques ``W(Phi)^-T g`` (n, 3) from RPY generalised torques ``g`` (n, 3)."""
    th, ps = phi[:, 1], phi[:, 2]
    ct, st, cp, sp = np.cos(th), np.sin(th), np.cos(ps), np.sin(ps)
    W = np.zeros((len(phi), 3, 3))
    W[:, 0, 0], W[:, 0, 1] = ct * cp, -sp
    W[:, 1, 0], W[:, 1, 1] = ct * sp, cp
    W[:, 2, 0], W[:, 2, 2] = -st, 1.0
    return np.linalg.solve(np.transpose(W, (0, 2, 1)), g[:, :, None])[:, :, 0]


def build_scene(system: TwoArmSystem, rec: Recording, settings: ContactSettings):
    """``(xml, geoms, free_axis)`` of casroll's scene sized for the recording's loci."""
    x, X = rec.x, system.layout.x
    uv = {
        "effector1": x[:, X["U1"]],
        "object": np.vstack([x[:, X["U2"]], x[:, X["U4"]]]),
        "effector2": x[:, X["U3"]],
    }
    surf = {"effector1": system.effector1, "object": system.obj, "effector2": system.effector2}
    what = {"effector1": "effector 1", "object": "the object", "effector2": "effector 2"}
    geoms: dict[str, Geom] = {k: geom_for(surf[k], uv[k], what[k]) for k in surf}
    u3 = x[0, X["U3"]]
    point = np.array(system.effector2.point(*u3)).ravel()
    normal = np.array(system.effector2.basis(*u3)[2]).ravel()
    return scene_xml(system, geoms, settings, (point, normal)), geoms, (point, normal)


# ---------------------------------------------------------------------- replay
def _check_chain(system: TwoArmSystem, model, data, qadr, qj0, x0) -> None:
    """MuJoCo's effector frames at the first sample equal casroll's FK (:data:`FK_TOL`)."""
    mj = require_mujoco()
    q0 = data.qpos.copy()
    data.qpos[qadr] = qj0
    mj.mj_kinematics(model, data)
    p1, R1, p3, R3 = system.effector_poses(x0[system.layout.x["q"]])
    for k, (p, R) in enumerate(((p1, R1), (p3, R3)), start=1):
        p, R = np.array(p, float), np.array(R, float)
        b = model.body(f"effector{k}").id
        err = max(
            np.abs(data.xpos[b] - p.ravel()).max(),
            np.abs(data.xmat[b].reshape(3, 3) - R).max(),
        )
        if not err <= FK_TOL:
            raise SceneError(
                f"the MuJoCo chain of arm {k} puts effector {k} {err:.3g} (m or rad) away "
                f"from casroll's forward kinematics at the first sample (tolerance "
                f"{FK_TOL:g}); the arm cannot be replayed as written"
            )
    data.qpos[:] = q0
    mj.mj_kinematics(model, data)


def replay(
    system: TwoArmSystem,
    rec: Recording,
    settings: ContactSettings,
    diverge_position: float = DIVERGE_POSITION,
    diverge_angle: float = DIVERGE_ANGLE,
) -> Replay:
    """Run the recording's motion in MuJoCo (module docstring) and record MuJoCo's side."""
    mj = require_mujoco()
    xml, geoms, (p_free, n_free) = build_scene(system, rec, settings)
    tic = time.perf_counter()
    model = mj.MjModel.from_xml_string(xml)
    data = mj.MjData(model)
    compile_s = time.perf_counter() - tic
    dt = settings.dt
    n_steps = int(round(rec.T / dt))
    t0 = rec.t[0]
    ts = t0 + dt * np.arange(n_steps + 1)
    sample_step = np.clip(np.round((rec.t - t0) / dt).astype(int), 0, n_steps)

    mot = recorded_motion(system, rec)
    L = system.layout
    Q, X, Tau = L.q, L.x, L.tau
    kinds = [arm_kind(arm, f"effector {k + 1}") for k, arm in enumerate(system.arms)]
    # The arms' coordinates (q's arm blocks), stacked as tau is (arm1, arm2), so that tau's
    # blocks index these columns too: an arm's coordinates and inputs match.
    cols = np.r_[Q["arm1"], Q["arm2"]]
    E = Tau
    q, qd, qdd = hermite3_rates(rec.t, mot["q"][:, cols], mot["qd"][:, cols], ts)
    com2 = np.asarray(payload_of(system.arm2, "effector 2").com, float)
    if kinds[1] == "free":
        wrench = hermite3(rec.t, rec.tau[:, Tau["arm2"]], ts)  # arm 2's [force, RPY torque]
        f2, t2 = (_within(Tau[b], Tau["arm2"]) for b in ("arm2_force", "arm2_torque"))
        # world torque about the origin, from arm 2's RPY generalised torque at its angles
        torque_origin = _W_T_inv_times(q[:, E["arm2_torque"]], wrench[:, t2])
    else:  # the arm's wrench on its payload, at the centre of mass; torque about the origin
        ew = effector_wrench(system, rec, 2, payload_of(system.arm2, "effector 2"))
        lever = np.einsum("kij,j->ki", ew["R"], com2)
        wrench = hermite3(
            rec.t, np.hstack([ew["force"], ew["torque"] + np.cross(lever, ew["force"])]), ts
        )
        f2, t2 = slice(0, 3), slice(3, 6)
        torque_origin = wrench[:, t2]

    jid = {n: model.joint(n) for n in ("object", "effector2_normal", "effector2_twist")}
    names = []
    for k, (kind, arm) in enumerate(zip(kinds, system.arms, strict=True), start=1):
        if kind == "free":
            names += [f"effector{k}_{a}" for a in ("x", "y", "z", "yaw", "pitch", "roll")]
        else:
            names += [f"arm{k}_{j}" for j in arm_joint_names(arm)]
    qadr = np.array([model.joint(n).qposadr[0] for n in names])
    vadr = np.array([model.joint(n).dofadr[0] for n in names])
    free_q = [int(jid[n].qposadr[0]) for n in ("effector2_normal", "effector2_twist")]
    oq, ov = int(jid["object"].qposadr[0]), int(jid["object"].dofadr[0])
    bid = {n: model.body(n).id for n in ("object", "effector1", "effector2")}
    gid = {model.geom(f"effector{k}").id: k - 1 for k in (1, 2)}
    obj_geom = model.geom("object").id

    # Initial state: casroll's.
    x0 = rec.x[0]
    R2 = _rot(x0[X["Phi2"]])
    data.qpos[oq : oq + 3] = x0[X["X2"]]
    quat = np.empty(4)
    mj.mju_mat2Quat(quat, R2.ravel())
    data.qpos[oq + 3 : oq + 7] = quat
    w2 = np.array(W_rpy(ca.DM(x0[X["Phi2"]]))).reshape(3, 3) @ mot["qd"][0, Q["Phi2"]]
    data.qvel[ov : ov + 3] = mot["qd"][0, Q["X2"]]
    data.qvel[ov + 3 : ov + 6] = R2.T @ w2

    K = rec.t.size
    # Halfway between consecutive samples (when a MuJoCo step lies strictly between).
    mid = (sample_step[:-1] + sample_step[1:]) // 2
    mid = np.unique(mid[(mid > sample_step[:-1]) & (mid < sample_step[1:])])
    between = {
        "t_between": ts[mid],
        "obj_pos_between": np.full((mid.size, 3), np.nan),
        "obj_R_between": np.full((mid.size, 3, 3), np.nan),
    }
    next_mid = 0
    out = {
        "obj_pos": np.full((K, 3), np.nan),
        "obj_R": np.full((K, 3, 3), np.nan),
        "eff_pos": np.full((K, 2, 3), np.nan),
        "eff_R": np.full((K, 2, 3, 3), np.nan),
        "free": np.full((K, 2), np.nan),
        "found": np.zeros((K, 2), bool),
        "point": np.full((K, 2, 3), np.nan),
        "normal": np.full((K, 2, 3), np.nan),
        "force": np.full((K, 2, 3), np.nan),
        "moment": np.full((K, 2, 3), np.nan),
        "penetration": np.full((K, 2), np.nan),
        "creep": np.full((K, 2), np.nan),
        "spin_creep": np.full((K, 2), np.nan),
        "n_contacts": np.zeros(K, int),
    }
    creep, spin = np.zeros(2), np.zeros(2)
    f6 = np.zeros(6)
    bad_warnings = [mj.mjtWarning.mjWARN_BADQACC, mj.mjtWarning.mjWARN_BADQPOS]
    bad_warnings.append(mj.mjtWarning.mjWARN_BADQVEL)
    blocks = [E["arm1"], E["arm2"]]

    def joints(v: np.ndarray) -> np.ndarray:  # the scene's joint order, arm by arm
        return np.hstack(
            [
                _joint_order(v[:, b]) if kd == "free" else v[:, b]
                for kd, b in zip(kinds, blocks, strict=True)
            ]
        )

    qj, qdj = joints(q), joints(qd)
    frc = settings.armature * joints(qdd)
    if set(kinds) != {"free"}:  # the chain as MuJoCo builds it: casroll's FK at the first sample
        _check_chain(system, model, data, qadr, qj[0], x0)
    b2 = bid["effector2"]
    diverged = None
    next_sample = 0
    n = 0
    tic = time.perf_counter()
    # Load the contacts before the motion starts (settings.settle > 0): MuJoCo begins at
    # zero penetration and so at zero contact force. Only a recording that starts in
    # equilibrium (at rest, no acceleration) is held at its first pose under its first arm
    # wrench (the object free, as after); a step reference does not start in equilibrium.
    at_rest = max(abs(rec.x[0, X["nu"]]).max(), 1e-3 * abs(qdd[0]).max()) < 1e-9
    settle_steps = int(np.ceil(settings.settle / dt)) if at_rest else 0
    for _ in range(settle_steps):
        data.qpos[qadr] = qj[0]
        data.qvel[vadr] = 0.0
        mj.mj_step1(model, data)
        data.qfrc_applied[vadr] = 0.0
        R3 = data.xmat[b2].reshape(3, 3)
        data.xfrc_applied[b2, :3] = wrench[0, f2]
        data.xfrc_applied[b2, 3:] = torque_origin[0] - np.cross(R3 @ com2, wrench[0, f2])
        mj.mj_step2(model, data)
    data.time = t0
    for n in range(n_steps + 1):
        data.qpos[qadr] = qj[n]
        data.qvel[vadr] = qdj[n]
        mj.mj_step1(model, data)
        # Contacts at t_n; their slip from MuJoCo's own contact Jacobian (efc_vel rows:
        # normal, two tangential, torsional): the relative velocity of the material
        # points at the contact in the contact frame, and the relative spin.
        cons = []
        for i in range(data.ncon):
            c = data.contact[i]
            g1, g2 = int(c.geom1), int(c.geom2)
            # MuJoCo's frame normal points from geom1 to geom2 and frame^T f is the
            # wrench of geom1 on geom2: sign +1 when the object is geom2.
            if g2 == obj_geom and g1 in gid:
                k, sign = gid[g1], 1.0
            elif g1 == obj_geom and g2 in gid:
                k, sign = gid[g2], -1.0
            else:
                continue
            a = int(c.efc_address)
            if a >= 0:
                v = data.efc_vel[a : a + 4]
                creep[k] += math.hypot(v[1], v[2]) * dt
                spin[k] += abs(v[3]) * dt if settings.condim >= 4 else 0.0
            cons.append((i, k, sign))
        # Drive: prescribed accelerations and effector 2's arm wrench.
        data.qfrc_applied[vadr] = frc[n]
        R3 = data.xmat[b2].reshape(3, 3)
        F = wrench[n, f2]
        lever = R3 @ com2  # origin -> centre of mass
        data.xfrc_applied[b2, :3] = F
        data.xfrc_applied[b2, 3:] = torque_origin[n] - np.cross(lever, F)
        if next_mid < mid.size and mid[next_mid] == n:  # the object between samples
            between["obj_pos_between"][next_mid] = data.xpos[bid["object"]]
            between["obj_R_between"][next_mid] = data.xmat[bid["object"]].reshape(3, 3)
            next_mid += 1
        j0 = next_sample
        while next_sample < K and sample_step[next_sample] == n:  # kinematics of t_n
            j = next_sample
            next_sample += 1
            out["obj_pos"][j] = data.xpos[bid["object"]]
            out["obj_R"][j] = data.xmat[bid["object"]].reshape(3, 3)
            for e, b in enumerate(("effector1", "effector2")):
                out["eff_pos"][j, e] = data.xpos[bid[b]]
                out["eff_R"][j, e] = data.xmat[bid[b]].reshape(3, 3)
            out["free"][j] = data.qpos[free_q]
            out["creep"][j], out["spin_creep"][j] = creep, spin
            out["n_contacts"][j] = len(cons)
        mj.mj_step2(model, data)
        warned = [w for w in bad_warnings if data.warning[w].number > 0]
        if warned or not np.all(np.isfinite(data.qpos)):
            why = "unstable acceleration, reset by MuJoCo" if warned else "non-finite"
            diverged = {"t": float(ts[n]), "quantity": f"MuJoCo state ({why})"}
            diverged |= {"value": None, "limit": None}
            break
        for j in range(j0, next_sample):  # forces of step n (computed in mj_step2)
            for i, k, sign in cons:
                c = data.contact[i]
                mj.mj_contactForce(model, data, i, f6)
                frame = c.frame.reshape(3, 3)
                fw = sign * (frame.T @ f6[:3])  # on the object
                mw = sign * f6[3] * frame[0]  # torque about the normal, on the object
                old = out["found"][j, k]
                p = c.pos
                out["point"][j, k] = p if not old else 0.5 * (out["point"][j, k] + p)
                out["force"][j, k] = fw + (out["force"][j, k] if old else 0.0)
                out["moment"][j, k] = mw + (out["moment"][j, k] if old else 0.0)
                out["normal"][j, k] = sign * frame[0]  # effector -> object
                out["penetration"][j, k] = -float(c.dist)
                out["found"][j, k] = True
            pos_err = float(np.linalg.norm(out["obj_pos"][j] - rec.x[j, X["X2"]]))
            Rc = _rot(rec.x[j, X["Phi2"]])
            cosang = (np.trace(Rc.T @ out["obj_R"][j]) - 1) / 2
            ang_err = float(np.arccos(np.clip(cosang, -1, 1)))
            for value, limit, what, unit in (
                (pos_err, diverge_position, "object position error", "m"),
                (ang_err, diverge_angle, "object orientation error", "rad"),
            ):
                if value > limit and diverged is None:
                    diverged = {"t": float(rec.t[j]), "quantity": what, "value": value}
                    diverged |= {"limit": limit, "unit": unit}
        if diverged is not None:
            break
    wall = time.perf_counter() - tic
    if diverged is not None:
        d = diverged
        val = "" if d.get("value") is None else f" {d['value']:.4g} {d['unit']} > {d['limit']:g}"
        d["message"] = f"MuJoCo diverged at t = {d['t']:.4g} s: {d['quantity']}{val}"
        log.warning("%s", d["message"])
    meta = {
        "settled_s": settle_steps * dt,
        "mujoco_version": mj.__version__,
        "steps": int(n if diverged else n_steps) + 1,
        "compile_s": compile_s,
        "wall_s": wall,
        "real_time_factor": float(ts[min(n, n_steps)] - t0) / wall if wall > 0 else None,
        "geoms": {k: g.note for k, g in geoms.items()},
        "effector2_free_axis": {"point_m": p_free.tolist(), "direction": n_free.tolist()},
    }
    return Replay(t=rec.t.copy(), diverged=diverged, meta=meta, xml=xml, **out, **between)
