"""Export a run or a plan as CSV and JSON for readers without casroll (hardware, ROS).

:func:`export` writes two files with the same named columns, one row per sample:

* ``<stem>.csv``: a header row ``name [unit]`` then one row per sample (``%.17g``: the
  numbers read back bit for bit);
* ``<stem>.json``: ``{"format": "casroll-export", "version": 1, "conventions": ...,
  "model": ..., "source": ..., "columns": [{"name", "unit", "description"}],
  "data": {name: [values]}}``.

The format is documented in ``docs/export.md``. Column groups (``B`` = ``effector1``,
``object``, ``effector2``; ``k`` = 1, 2)::

    t                                             time [s]
    B.position.{x,y,z}                            body frame origin, world [m]
    B.orientation.{qx,qy,qz,qw}                   unit quaternion body -> world (ROS order)
    B.rpy.{roll,pitch,yaw}                        R = Rz(yaw) Ry(pitch) Rx(roll) [rad]
    B.linear_velocity.{x,y,z}                     of the frame origin, world [m/s]
    B.angular_velocity.{x,y,z}                    world [rad/s]
    armk.force.{x,y,z}, armk.torque.{x,y,z}       wrench of arm k on its effector at the
                                                  frame origin, world [N, N m]
    armk.tau.{0..5}                               casroll's generalised forces tau
                                                  (rigid effector: [N x3, N m x3]; a joint
                                                  arm: joint torques [N m])
    armk.joint.{1..6}                             joint angles [rad] (joint arms only)
    contactk.{effector,object}.{u,v}, contactk.psi   contact coordinates [chart units, rad]
    contactk.point_effector.{x,y,z}               contact point in the effector frame [m]
    contactk.point_object.{x,y,z}                 contact point in the object frame [m]
    contactk.point_world.{x,y,z}                  contact point, world [m]
    contactk.normal_world.{x,y,z}                 object's outward normal there, world
    contactk.force.{Fx,Fy,Fz,Mz}                  casroll's lambda: force [N] and normal
                                                  moment [N m] of arm k on the object in the
                                                  object's contact frame [e1, e2, n]
    contactk.normal_force                         fn = -Fz [N] (> 0 pushes)
    contactk.force_world.{x,y,z}                  that force in world axes [N]
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from casroll.base.files import atomic_write
from casroll.io.recording import Recording, effector_motion
from casroll.model.effector import RigidEffector
from casroll.model.layout import ARM_POSE
from casroll.model.rigid import W_rpy, rot_rpy
from casroll.model.system import TwoArmSystem

__all__ = ["Column", "columns", "export", "read_csv"]

FORMAT, VERSION = "casroll-export", 1


@dataclass(frozen=True)
class Column:
    name: str
    unit: str
    description: str

    @property
    def header(self) -> str:
        return f"{self.name} [{self.unit}]"


def _map(fun: ca.Function, *args: np.ndarray) -> list[np.ndarray]:
    K = args[0].shape[0]
    out = fun.map(K)(*(np.asarray(a, float).T for a in args))
    out = out if isinstance(out, (list, tuple)) else [out]
    return [np.array(o) for o in out]


def _rot_all(phi: np.ndarray) -> np.ndarray:
    s = ca.SX.sym("phi", 3)
    R = np.array(ca.Function("R", [s], [ca.vec(rot_rpy(s))]).map(len(phi))(phi.T))
    return R.T.reshape(-1, 3, 3).transpose(0, 2, 1)


def _W_all(phi: np.ndarray) -> np.ndarray:
    s = ca.SX.sym("phi", 3)
    W = np.array(ca.Function("W", [s], [ca.vec(W_rpy(s))]).map(len(phi))(phi.T))
    return W.T.reshape(-1, 3, 3).transpose(0, 2, 1)


def _quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(qx, qy, qz, qw)`` (K, 4) of rotations (K, 3, 3), ``qw >= 0``."""
    K = R.shape[0]
    q = np.empty((K, 4))
    for k in range(K):
        m = R[k]
        tr = np.trace(m)
        if tr > 0:
            s = 2 * np.sqrt(1 + tr)
            q[k] = [
                (m[2, 1] - m[1, 2]) / s,
                (m[0, 2] - m[2, 0]) / s,
                (m[1, 0] - m[0, 1]) / s,
                s / 4,
            ]
        else:
            i = int(np.argmax(np.diag(m)))
            j, l = (i + 1) % 3, (i + 2) % 3
            s = 2 * np.sqrt(1 + m[i, i] - m[j, j] - m[l, l])
            v = np.empty(3)
            v[i] = s / 4
            v[j] = (m[j, i] + m[i, j]) / s
            v[l] = (m[l, i] + m[i, l]) / s
            q[k] = [*v, (m[l, j] - m[j, l]) / s]
    q *= np.where(q[:, 3:] < 0, -1.0, 1.0)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _effector_frames(arm, theta: np.ndarray, thetad: np.ndarray):
    """``(p (K, 3), R (K, 3, 3), v (K, 3), w (K, 3))`` of an arm's effector frame along
    coordinates ``theta`` and their rates, by the arm's own FK and twist map."""
    th, thd = ca.SX.sym("theta", arm.n), ca.SX.sym("thetad", arm.n)
    p, Rm = arm.effector_pose(th)
    v, w = arm.effector_twist(th, thd)
    K = theta.shape[0]
    f = ca.Function("frames", [th, thd], [p, ca.reshape(Rm, 9, 1), v, w]).map(K)
    P, Rf, V, W = (np.array(a).T for a in f(theta.T, thetad.T))
    # each row holds one R column-major (CasADi's order): R[k] = row.reshape(3, 3).T
    return P, Rf.reshape(K, 3, 3).transpose(0, 2, 1), V, W


def _rpy(Rk: np.ndarray) -> np.ndarray:
    """Roll-pitch-yaw of one rotation matrix (R = Rz Ry Rx)."""
    return np.array(
        [
            np.arctan2(Rk[2, 1], Rk[2, 2]),
            np.arctan2(-Rk[2, 0], np.hypot(Rk[0, 0], Rk[1, 0])),
            np.arctan2(Rk[1, 0], Rk[0, 0]),
        ]
    )


def _table(system: TwoArmSystem, rec: Recording) -> tuple[list[Column], np.ndarray]:
    K = rec.t.size
    x, tau, lam = rec.x, rec.tau, rec.lam
    L = system.layout
    P, PHI = ARM_POSE["X"], ARM_POSE["Phi"]  # a pose's position and roll-pitch-yaw
    mot = effector_motion(system, rec)
    cols: list[Column] = [Column("t", "s", "time")]
    data: list[np.ndarray] = [rec.t]

    def add(name, unit, desc, values):
        values = np.asarray(values, float).reshape(K, -1)
        for i, sub in enumerate(name):
            cols.append(Column(sub, unit, desc))
            data.append(values[:, i])

    R = {}
    # the bodies' frames: the object's from its pose coordinates, each effector's from its
    # arm's kinematics (a free effector's coordinates are its pose; a joint arm's are joint
    # angles, its effector frame and twist come from its FK and Jacobian)
    for block, label in (("arm1", "effector1"), ("object", "object"), ("arm2", "effector2")):
        coords, rates = x[:, L.x[block]], mot["qd"][:, L.q[block]]
        arm = None if block == "object" else system.arms[int(block[-1]) - 1]
        if arm is None or isinstance(arm, RigidEffector):  # its coordinates are its pose
            pos, phi, vel = coords[:, P], coords[:, PHI], rates[:, P]
            R[label] = _rot_all(phi)
            w = np.einsum("kij,kj->ki", _W_all(phi), rates[:, PHI])
        else:
            pos, R[label], vel, w = _effector_frames(arm, coords, rates)
            phi = np.array([_rpy(Rk) for Rk in R[label]])
        add([f"{label}.position.{c}" for c in "xyz"], "m", "frame origin, world", pos)
        add(
            [f"{label}.orientation.{c}" for c in ("qx", "qy", "qz", "qw")],
            "1",
            "unit quaternion body -> world, (x, y, z, w) as in ROS",
            _quat(R[label]),
        )
        add([f"{label}.rpy.{c}" for c in ("roll", "pitch", "yaw")], "rad", "R = Rz Ry Rx", phi)
        add(
            [f"{label}.linear_velocity.{c}" for c in "xyz"],
            "m/s",
            "velocity of the frame origin, world",
            vel,
        )
        add([f"{label}.angular_velocity.{c}" for c in "xyz"], "rad/s", "world", w)
    for k, arm in enumerate((system.arm1, system.arm2), start=1):
        t6, pose = tau[:, L.tau[f"arm{k}"]], x[:, L.x[f"arm{k}"]]
        if isinstance(arm, RigidEffector):  # tau is a wrench in RPY coordinates
            force, gen_torque = tau[:, L.tau[f"arm{k}_force"]], tau[:, L.tau[f"arm{k}_torque"]]
            torque = np.linalg.solve(
                np.transpose(_W_all(pose[:, PHI]), (0, 2, 1)), gen_torque[:, :, None]
            )[:, :, 0]
            add([f"arm{k}.force.{c}" for c in "xyz"], "N", "arm force at the origin", force)
            add([f"arm{k}.torque.{c}" for c in "xyz"], "N m", "about the frame origin", torque)
            units = ["N"] * 3 + ["N m"] * 3
            for i in range(6):
                add([f"arm{k}.tau.{i}"], units[i], "generalised force conjugate to q", t6[:, i])
        else:  # a joint arm: its coordinates are the joint angles, tau the joint torques
            n = pose.shape[1]
            add([f"arm{k}.joint.{i + 1}" for i in range(n)], "rad", "joint angle", pose)
            add([f"arm{k}.tau.{i}" for i in range(t6.shape[1])], "N m", "joint torque", t6)
    effs = (system.effector1, system.effector2)
    for k in range(2):
        # contact k + 1: U1 (effector 1) and U2 (object), psi1; U3, U4, psi2
        ue, uo = x[:, L.x[f"U{2 * k + 1}"]], x[:, L.x[f"U{2 * k + 2}"]]
        psi = x[:, L.x.index(f"psi{k + 1}")]
        eff_label = "effector1" if k == 0 else "effector2"
        c = f"contact{k + 1}"
        add([f"{c}.effector.u", f"{c}.effector.v"], "chart", effs[k].name, ue)
        add([f"{c}.object.u", f"{c}.object.v"], "chart", system.obj.name, uo)
        add([f"{c}.psi"], "rad", "contact angle", psi)
        pe = _map(effs[k].point, ue[:, 0], ue[:, 1])[0].T
        po = _map(system.obj.point, uo[:, 0], uo[:, 1])[0].T
        frame = _map(system.obj.frame, uo[:, 0], uo[:, 1])[0].T.reshape(K, 3, 3).transpose(0, 2, 1)
        C = np.einsum("kij,kjl->kil", R["object"], frame)
        pw = x[:, L.x["X2"]] + np.einsum("kij,kj->ki", R["object"], po)
        add([f"{c}.point_effector.{a}" for a in "xyz"], "m", f"in the {eff_label} frame", pe)
        add([f"{c}.point_object.{a}" for a in "xyz"], "m", "in the object frame", po)
        add([f"{c}.point_world.{a}" for a in "xyz"], "m", "world", pw)
        add([f"{c}.normal_world.{a}" for a in "xyz"], "1", "object's outward normal", C[:, :, 2])
        # the force [Fx, Fy, Fz]: the blocks Ft (tangential) and Fn (normal), consecutive
        F = lam[:, L.lam[f"Ft{k + 1}"].start : L.lam[f"Fn{k + 1}"].stop]
        add(
            [f"{c}.force.{a}" for a in ("Fx", "Fy", "Fz")],
            "N",
            "in the object contact frame",
            F,
        )
        add([f"{c}.force.Mz"], "N m", "moment about the normal", lam[:, L.lam.index(f"M{k + 1}z")])
        add([f"{c}.normal_force"], "N", "fn = -Fz, > 0 pushes", -lam[:, L.lam.index(f"F{k + 1}z")])
        add(
            [f"{c}.force_world.{a}" for a in "xyz"],
            "N",
            "on the object, world",
            np.einsum("kij,kj->ki", C, F),
        )
    return cols, np.stack(data, axis=1)


def columns(system: TwoArmSystem, rec: Recording) -> list[Column]:
    """The columns :func:`export` writes for ``rec`` (names, units, descriptions)."""
    return _table(system, rec.head(0.0))[0]


def _surface(s) -> dict:
    return {"name": s.name, "params": dict(s.params)}


def export(system: TwoArmSystem, rec: Recording, out: Path, stem: str | None = None) -> list[Path]:
    """Write ``<stem>.csv`` and ``<stem>.json`` into the folder ``out``; returns the paths."""
    out = Path(out)
    stem = stem or (Path(rec.source).stem if rec.source else "recording")
    cols, table = _table(system, rec)
    if not np.all(np.isfinite(table)):
        i, j = np.argwhere(~np.isfinite(table))[0]
        raise ValueError(f"export: {cols[j].name} is not finite at t = {rec.t[i]:.4g} s")
    csv_path, json_path = out / f"{stem}.csv", out / f"{stem}.json"

    def write_csv(tmp):
        with open(tmp, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow([c.header for c in cols])
            for row in table:
                w.writerow([f"{v:.17g}" for v in row])

    body = system.obj_body
    doc = {
        "format": FORMAT,
        "version": VERSION,
        "conventions": {
            "frames": "world: inertial, z up against gravity; each body's frame as in casroll",
            "quaternion": "(qx, qy, qz, qw), body -> world, qw >= 0 (ROS geometry_msgs order)",
            "rpy": "R = Rz(yaw) Ry(pitch) Rx(roll), body -> world",
            "contact_frame": "object's [e1, e2, n]: e1 = x_u/|x_u|, n outward, e2 = n x e1",
            "lambda": "force and normal moment of each arm on the object, contact frame",
            "gravity_m_s2": list(system.gravity),
        },
        "model": {
            "effector1": _surface(system.effector1),
            "object": _surface(system.obj),
            "effector2": _surface(system.effector2),
            "object_mass_kg": body.mass,
            "object_inertia_kg_m2": [list(r) for r in body.inertia],
            "object_com_m": list(body.com),
        },
        "source": {"file": rec.source, "kind": rec.kind, "meta": rec.meta},
        "columns": [{"name": c.name, "unit": c.unit, "description": c.description} for c in cols],
        "data": {c.name: table[:, j].tolist() for j, c in enumerate(cols)},
    }
    text = json.dumps(doc, indent=1, allow_nan=False)
    atomic_write(csv_path, write_csv)
    atomic_write(json_path, lambda tmp: Path(tmp).write_text(text + "\n"))
    return [csv_path, json_path]


def read_csv(path) -> dict[str, np.ndarray]:
    """Read an exported CSV back: ``{name: values}`` and ``{name: unit}`` under ``"_units"``."""
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    names, units = [], {}
    for h in rows[0]:
        name, unit = h.rsplit(" [", 1)
        names.append(name)
        units[name] = unit[:-1]
    arr = np.array(rows[1:], dtype=float).reshape(-1, len(names))
    out = {n: arr[:, j] for j, n in enumerate(names)}
    out["_units"] = units
    return out
