"""The MuJoCo loop against casroll's own closed loop of the same task (same law, same rate).

casroll's loop is :class:`~casroll.sim.simulator.Simulator` with the same control rate
(zero-order hold) and RK4 substeps; both start from the same state and track the same
reference. Compared on the control grid:

* ``object_position_mm``: the object's position difference;
* ``object_angle_mrad``: the angle of ``R_casroll^T R_mujoco``;
* ``loci_mm``: each of the four contact points (``U1`` on effector 1, ``U2`` on the object
  at contact 1, ``U3``, ``U4``) mapped through its chart into its body's frame, the
  distance between the two loops' points;
* ``normal_force_rel``: ``|fn_mujoco - fn_casroll| / fn_casroll`` per contact, after the
  start-up (``skip`` seconds: MuJoCo starts at zero penetration, so at zero force);
* MuJoCo's slip distance and contact loss (:class:`~casroll.mujoco.loop.ContactLog`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from casroll.model.system import TwoArmSystem
from casroll.mujoco.loop import MujocoRun, _rot
from casroll.sim.result import SimResult
from casroll.sim.simulator import Simulator

__all__ = ["JOINT_ARM_TARGETS", "LoopTargets", "casroll_loop", "compare_loops", "loop_targets"]


@dataclass(frozen=True)
class LoopTargets:
    """The issue's targets: object [mm], loci [mm], normal force [relative], slip [mm]."""

    object_mm: float = 0.5
    loci_mm: float = 1.0
    normal_force_rel: float = 0.02
    slip_mm: float = 0.1


#: The targets with joint-space arms (twice the free effectors': object 1 mm, loci 2 mm,
#: normal force 4 %, slip 0.2 mm).
JOINT_ARM_TARGETS = LoopTargets(1.0, 2.0, 0.04, 0.2)


def loop_targets(system: TwoArmSystem) -> LoopTargets:
    """:class:`LoopTargets` for ``system``: the free effectors' or, when an arm is a
    joint-space arm, :data:`JOINT_ARM_TARGETS`."""
    free = all(hasattr(getattr(a, "body", None), "inertia") for a in system.arms)
    return LoopTargets() if free else JOINT_ARM_TARGETS


def casroll_loop(
    tracker,
    x0,
    reference,
    T: float,
    control_rate: float,
    params=None,
    dt: float | None = None,
    compiled: bool | None = None,
) -> SimResult:
    """casroll's own sampled-data closed loop on the same grid (every control period; RK4
    substeps of ``dt``, default a quarter period)."""
    period = 1.0 / control_rate
    dt = period / 4 if dt is None else dt
    sim = Simulator(tracker, dt=dt, control_rate=control_rate, compiled=compiled)
    return sim.run(x0, reference, T, params=params, every=1)


def _points(system: TwoArmSystem, x: np.ndarray) -> np.ndarray:
    """(K, 4, 3) the contact points U1..U4 in their bodies' frames [m]."""
    L = system.layout
    surfs = (system.effector1, system.obj, system.effector2, system.obj)
    out = np.zeros((x.shape[0], 4, 3))
    for j, (srf, b) in enumerate(zip(surfs, ("U1", "U2", "U3", "U4"), strict=True)):
        uv = x[:, L.x[b]]
        out[:, j] = np.array(srf.point.map(x.shape[0])(uv[:, 0], uv[:, 1])).T
    return out


def _judge(out: dict, loci_mm: float, targets: LoopTargets, lost: dict | None) -> dict:
    """``out`` (a comparison's metrics: ``object_position_mm``, ``normal_force_rel`` per
    contact, None where the run ended within the start-up, ``slip_distance_mm`` per contact)
    with its verdict against ``targets``: ``out["checks"]`` ({name: {value, target, ok}}:
    the object's position, the largest contact-locus difference ``loci_mm``, the normal
    force, MuJoCo's slip distance, no contact lost) and ``out["ok"]``. One verdict for the
    two-contact, K-contact and global loops' comparisons."""
    checks = {
        "object_position": (out["object_position_mm"], targets.object_mm),
        "contact_loci": (loci_mm, targets.loci_mm),
        "normal_force": (
            max((v for v in out["normal_force_rel"] if v is not None), default=None),
            targets.normal_force_rel,
        ),
        "slip_distance": (max(out["slip_distance_mm"]), targets.slip_mm),
    }
    out["checks"] = {
        n: {"value": v, "target": t, "ok": v is not None and bool(v <= t)}
        for n, (v, t) in checks.items()
    }
    out["checks"]["no_contact_lost"] = {"value": lost is None, "target": True, "ok": lost is None}
    out["ok"] = all(c["ok"] for c in out["checks"].values())
    return out


def compare_loops(
    system: TwoArmSystem,
    run: MujocoRun,
    ref: SimResult,
    skip: float = 0.01,
    targets: LoopTargets | None = None,
) -> dict:
    """Differences of the MuJoCo loop from casroll's (module docstring) and the checks
    against ``targets`` (default :func:`loop_targets`): ``{metric: value, ..., "checks":
    {name: {value, target, ok}}}``."""
    targets = targets or loop_targets(system)
    L = system.layout
    mr = run.result
    K = min(mr.t.size, ref.t.size)
    if not np.allclose(mr.t[:K], ref.t[:K], atol=1e-9):
        raise ValueError("the two loops are not on the same time grid")
    xm, xc = mr.x[:K], ref.x[:K]
    dpos = np.linalg.norm(xm[:, L.x["X2"]] - xc[:, L.x["X2"]], axis=1)
    ang = np.zeros(K)
    for k in range(K):
        Rm, Rc = _rot(xm[k, L.x["Phi2"]]), _rot(xc[k, L.x["Phi2"]])
        ang[k] = np.arccos(np.clip((np.trace(Rc.T @ Rm) - 1) / 2, -1, 1))
    loci = np.linalg.norm(_points(system, xm) - _points(system, xc), axis=2)
    fn_m = -mr.lam[:K][:, [2, 6]]
    fn_c = -ref.lam[:K][:, [2, 6]]
    late = mr.t[:K] >= skip
    rel = np.abs(fn_m - fn_c)[late] / np.maximum(np.abs(fn_c[late]), 1e-9)
    cs = run.contacts.summary()
    out = {
        "T": float(mr.t[K - 1]),
        "object_position_mm": float(1e3 * dpos.max()),
        "object_angle_mrad": float(1e3 * ang.max()),
        "loci_mm": [float(1e3 * loci[:, j].max()) for j in range(4)],
        "normal_force_rel": [float(rel[:, k].max()) if rel.size else None for k in range(2)],
        "normal_force_rms_rel": [
            float(np.sqrt(np.mean(rel[:, k] ** 2))) if rel.size else None for k in range(2)
        ],
        "slip_distance_mm": cs["slip_distance_mm"],
        "max_slip_speed_mm_s": cs["max_slip_speed_mm_s"],
        "contact_lost": run.lost,
        "skip_s": skip,
        "series": {
            "t": mr.t[:K],
            "object_position_m": dpos,
            "object_angle_rad": ang,
            "loci_m": loci,
            "fn_mujoco": fn_m,
            "fn_casroll": fn_c,
        },
    }
    return _judge(out, max(out["loci_mm"]), targets, run.lost)
