"""Compare MuJoCo's replay with casroll's recording: errors over time, a summary, figures.

Quantities (per recorded sample; contact ``k`` = 1, 2)
------------------------------------------------------
* object pose: position error ``|X2_mj - X2|`` [m] and the angle of ``R2^T R2_mj`` [rad],
  also halfway between consecutive samples (the recording interpolated there by the cubic
  Hermite polynomials through its poses and rates that drive the effectors); the position
  target applies to the larger of the two;
* contact loci: MuJoCo's contact point (the midpoint of the penetration) in MuJoCo's
  object frame against casroll's chart point ``U2`` / ``U4``, and in MuJoCo's effector
  frame against ``U1`` / ``U3`` [m]; MuJoCo's loci are also mapped back to chart
  coordinates (closest point on the chart) for the loci figure;
* forces: MuJoCo's force and normal moment of each effector on the object
  (``mj_contactForce``) expressed in casroll's object contact frame -- the layout of
  ``lambda`` -- against casroll's ``lambda``: relative normal-force error
  ``|fn_mj - fn| / fn``, tangential-force error ``|Ft_mj - Ft|`` [N] and moment error [N m];
* creep: MuJoCo's accumulated slip of the material points [m] and relative spin [rad]
  (casroll's contacts do not slip: its slip residual is ~1e-11 m/s);
* effector 2's deviation along and about its normal (its free directions).

MuJoCo starts from zero penetration and so from zero contact force: a recording that
starts at rest is first held at its first pose under its first arm wrench while the
contacts load (``ContactSettings.settle``); otherwise the force errors skip the first ten
contact time constants.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np
from matplotlib.figure import Figure

from casroll.base.files import atomic_write
from casroll.crosscheck.motion import recorded_motion
from casroll.crosscheck.replay import Replay, hermite3_rates
from casroll.crosscheck.scene import ContactSettings
from casroll.io.recording import Recording
from casroll.model.rigid import rot_rpy
from casroll.model.system import TwoArmSystem

__all__ = ["Comparison", "Targets", "chart_coordinates", "compare", "plot_comparison"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Targets:
    """Agreement targets: object position [m], contact loci [m], relative normal force."""

    position: float = 1e-3
    loci: float = 2e-3
    normal_force: float = 0.05


@dataclass
class Comparison:
    """Error series (``series``: name -> (K,) or (K, 2) arrays) and the ``summary`` dict."""

    t: np.ndarray
    series: dict
    summary: dict


def _rotations(phi: np.ndarray) -> np.ndarray:
    sym = ca.SX.sym("phi", 3)
    f = ca.Function("R", [sym], [ca.vec(rot_rpy(sym))]).map(len(phi))
    return np.array(f(phi.T)).T.reshape(-1, 3, 3).transpose(0, 2, 1)


def chart_coordinates(surface, points: np.ndarray, uv0: np.ndarray, iters: int = 8):
    """Chart coordinates (K, 2) of the points of ``surface`` nearest ``points`` (K, 3).

    Gauss-Newton from ``uv0`` (K, 2) on ``|f(u, v) - p|^2`` with the chart's basis; NaN
    rows stay NaN.
    """
    uv = np.array(uv0, float)
    ok = np.all(np.isfinite(points), axis=1)
    if not ok.any():
        return np.full_like(uv, np.nan)
    K = int(ok.sum())
    P = np.asarray(points, float)[ok]
    w = uv[ok]
    for _ in range(iters):
        f = np.array(surface.point.map(K)(w[:, 0], w[:, 1])).T
        xu, xv, _n = (np.array(a).T for a in surface.basis.map(K)(w[:, 0], w[:, 1]))
        J = np.stack([xu, xv], axis=2)  # (K, 3, 2)
        r = P - f
        JTJ = np.einsum("kia,kib->kab", J, J)
        w = w + np.linalg.solve(JTJ, np.einsum("kia,ki->ka", J, r)[:, :, None])[:, :, 0]
    out = np.full_like(uv, np.nan)
    out[ok] = w
    return out


def _stat(values, t, scale: float = 1.0) -> dict:
    v = np.asarray(values, float)
    good = np.isfinite(v)
    if not good.any():
        return {"max": None, "rms": None, "at_s": None}
    i = int(np.nanargmax(np.where(good, v, -np.inf)))
    return {
        "max": float(v[i] * scale),
        "rms": float(np.sqrt(np.mean(v[good] ** 2)) * scale),
        "at_s": float(t[i]),
    }


def compare(
    system: TwoArmSystem,
    rec: Recording,
    rp: Replay,
    settings: ContactSettings,
    targets: Targets = Targets(),
    settle: float | None = None,
) -> Comparison:
    """Errors of MuJoCo's replay against casroll's recording (module docstring)."""
    t = rec.t
    K = t.size
    x = rec.x
    if settle is None:  # nothing to skip when the contacts were loaded before the start
        settle = 0.0 if rp.meta.get("settled_s", 0) > 0 else 10 * settings.time_constant
    X, Lam = system.layout.x, system.layout.lam
    done = np.all(np.isfinite(rp.obj_pos), axis=1)  # samples MuJoCo reached
    R2 = _rotations(x[:, X["Phi2"]])
    pos_err = np.linalg.norm(rp.obj_pos - x[:, X["X2"]], axis=1)
    cosang = (np.einsum("kij,kij->k", R2, rp.obj_R) - 1) / 2
    ang_err = np.arccos(np.clip(cosang, -1, 1))

    obj_uv = (x[:, X["U2"]], x[:, X["U4"]])
    eff_uv = (x[:, X["U1"]], x[:, X["U3"]])
    effs = (system.effector1, system.effector2)
    loci_obj, loci_eff, uv_mj_obj, uv_mj_eff = [], [], [], []
    lam_mj = np.zeros((K, Lam.size))
    for k in range(2):
        pc_obj = np.array(system.obj.point.map(K)(*obj_uv[k].T)).T
        pc_eff = np.array(effs[k].point.map(K)(*eff_uv[k].T)).T
        pm = rp.point[:, k]  # NaN where MuJoCo had no contact
        pm_obj = np.einsum("kji,kj->ki", rp.obj_R, pm - rp.obj_pos)
        pm_eff = np.einsum("kji,kj->ki", rp.eff_R[:, k], pm - rp.eff_pos[:, k])
        loci_obj.append(np.linalg.norm(pm_obj - pc_obj, axis=1))
        loci_eff.append(np.linalg.norm(pm_eff - pc_eff, axis=1))
        uv_mj_obj.append(chart_coordinates(system.obj, pm_obj, obj_uv[k]))
        uv_mj_eff.append(chart_coordinates(effs[k], pm_eff, eff_uv[k]))
        # casroll's object contact frame in the world, columns e1 e2 n.
        C = np.einsum(
            "kij,kjl->kil",
            R2,
            np.array(system.obj.frame.map(K)(*obj_uv[k].T)).T.reshape(K, 3, 3).transpose(0, 2, 1),
        )
        F = np.where(rp.found[:, k, None], rp.force[:, k], 0.0)
        M = np.where(rp.found[:, k, None], rp.moment[:, k], 0.0)
        c = k + 1
        lam_mj[:, Lam.indices((f"F{c}x", f"F{c}y", f"F{c}z"))] = np.einsum("kij,ki->kj", C, F)
        lam_mj[:, Lam.index(f"M{c}z")] = np.einsum("ki,ki->k", C[:, :, 2], M)
    lam_mj[~done] = np.nan
    lam = rec.lam
    i_fn, i_mz = Lam.indices(("F1z", "F2z")), Lam.indices(("M1z", "M2z"))
    i_fx, i_fy = Lam.indices(("F1x", "F2x")), Lam.indices(("F1y", "F2y"))
    fn, fn_mj = -lam[:, i_fn], -lam_mj[:, i_fn]
    ft_err = np.hypot(lam_mj[:, i_fx] - lam[:, i_fx], lam_mj[:, i_fy] - lam[:, i_fy])
    loaded = (t - t[0] >= settle)[:, None] & done[:, None]
    fn_err = np.where(loaded, np.abs(fn_mj - fn) / np.maximum(np.abs(fn), 1e-9), np.nan)
    ft_err = np.where(loaded, ft_err, np.nan)
    mz_err = np.where(loaded, np.abs(lam_mj[:, i_mz] - lam[:, i_mz]), np.nan)
    loci_obj, loci_eff = np.stack(loci_obj, 1), np.stack(loci_eff, 1)
    pos_b, ang_b, t_b = _between_errors(system, rec, rp)
    missing = (~rp.found & loaded & (fn > 0)).sum(0)

    # casroll's forces inside MuJoCo's elliptic cone? (a contact outside it must slip)
    mu, mut = settings.friction, settings.torsional
    ftc = np.hypot(lam[:, Lam.indices(("F1x", "F2x"))], lam[:, Lam.indices(("F1y", "F2y"))])
    mzc = np.abs(lam[:, i_mz])
    cone_use = np.sqrt((ftc / mu) ** 2 + (mzc / mut if mut > 0 else np.inf * mzc) ** 2)
    cone_use = cone_use / np.maximum(fn, 1e-12)

    series = {
        "object_position_error_m": pos_err,
        "object_orientation_error_rad": ang_err,
        "t_between": t_b,
        "object_position_error_between_m": pos_b,
        "object_orientation_error_between_rad": ang_b,
        "loci_error_object_m": loci_obj,
        "loci_error_effector_m": loci_eff,
        "normal_force_N": fn,
        "normal_force_mujoco_N": fn_mj,
        "normal_force_error_rel": fn_err,
        "tangential_force_error_N": ft_err,
        "normal_moment_error_Nm": mz_err,
        "lambda_mujoco": lam_mj,
        "creep_m": rp.creep,
        "spin_creep_rad": rp.spin_creep,
        "effector2_free": rp.free,
        "penetration_m": rp.penetration,
        "uv_mujoco_object": np.stack(uv_mj_obj, 1),
        "uv_mujoco_effector": np.stack(uv_mj_eff, 1),
        "uv_casroll_object": np.stack(obj_uv, 1),
        "uv_casroll_effector": np.stack(eff_uv, 1),
    }
    loci_all = np.fmax(_rowmax(loci_obj), _rowmax(loci_eff))
    fn_all = _rowmax(fn_err)
    metrics = {
        "object_position_error_mm": _stat(pos_err, t, 1e3),
        "object_orientation_error_mrad": _stat(ang_err, t, 1e3),
        "object_position_error_between_samples_mm": _stat(pos_b, t_b, 1e3),
        "object_orientation_error_between_samples_mrad": _stat(ang_b, t_b, 1e3),
        "contact_loci_error_mm": {
            "object_contact1": _stat(loci_obj[:, 0], t, 1e3),
            "object_contact2": _stat(loci_obj[:, 1], t, 1e3),
            "effector1": _stat(loci_eff[:, 0], t, 1e3),
            "effector2": _stat(loci_eff[:, 1], t, 1e3),
            "all": _stat(loci_all, t, 1e3),
        },
        "normal_force_error_rel": {
            "contact1": _stat(fn_err[:, 0], t),
            "contact2": _stat(fn_err[:, 1], t),
            "all": _stat(fn_all, t),
        },
        "tangential_force_error_N": _stat(_rowmax(ft_err), t),
        "normal_moment_error_Nm": _stat(_rowmax(mz_err), t),
        "creep_mm": [float(v) * 1e3 for v in _last(rp.creep, done)],
        "spin_creep_mrad": [float(v) * 1e3 for v in _last(rp.spin_creep, done)],
        "effector2_normal_deviation_mm": _stat(np.abs(rp.free[:, 0]), t, 1e3),
        "effector2_twist_deviation_mrad": _stat(np.abs(rp.free[:, 1]), t, 1e3),
        "penetration_um": _stat(_rowmax(rp.penetration), t, 1e6),
        "samples_without_contact": [int(v) for v in missing],
        "casroll_cone_use_max": float(_rowmax(cone_use).max()),
    }
    checks = {
        "object_position": (
            _larger(
                metrics["object_position_error_mm"]["max"],
                metrics["object_position_error_between_samples_mm"]["max"],
            ),
            targets.position * 1e3,
        ),
        "contact_loci": (metrics["contact_loci_error_mm"]["all"]["max"], targets.loci * 1e3),
        "normal_force": (metrics["normal_force_error_rel"]["all"]["max"], targets.normal_force),
    }
    verdicts = {
        name: {"value": v, "target": tgt, "ok": v is not None and v <= tgt}
        for name, (v, tgt) in checks.items()
    }
    if rp.diverged is not None:
        status = "diverged"
        verdict = rp.diverged["message"] + " (errors below are up to that time)"
    elif all(v["ok"] for v in verdicts.values()) and not any(missing):
        status = "agrees"
        verdict = "MuJoCo agrees with casroll within the targets"
    else:
        status = "outside targets"
        bad = [n for n, v in verdicts.items() if not v["ok"]]
        if any(missing):
            bad.append(f"contacts missing in {missing.tolist()} samples")
        verdict = "MuJoCo differs from casroll beyond the targets: " + ", ".join(bad)
    notes = []
    if metrics["casroll_cone_use_max"] >= 0.999:
        notes.append(
            f"casroll's contact forces use {metrics['casroll_cone_use_max']:.4g} of MuJoCo's "
            f"friction cone (mu = {mu:g}, torsional {mut:g} m): a contact at the cone's edge "
            f"slides in MuJoCo; set crosscheck.friction above control.mu to check the rest"
        )
    if any(missing):
        notes.append(f"MuJoCo had no contact in {missing.tolist()} samples where casroll's fn > 0")
    summary = {
        "status": status,
        "verdict": verdict,
        "notes": notes,
        "targets": {
            "object_position_mm": targets.position * 1e3,
            "contact_loci_mm": targets.loci * 1e3,
            "normal_force_rel": targets.normal_force,
        },
        "checks": verdicts,
        "metrics": metrics,
        "diverged": rp.diverged,
        "force_errors_skip_first_s": settle,
        "recording": {
            "file": rec.source,
            "kind": rec.kind,
            "T_s": rec.T,
            "samples": int(K),
            "samples_replayed": int(done.sum()),
        },
        "mujoco": rp.meta,
        "settings": {k: getattr(settings, k) for k in settings.__dataclass_fields__},
    }
    summary["settings"]["solimp"] = list(settings.solimp)
    return Comparison(t=t, series=series, summary=summary)


def _between_errors(system: TwoArmSystem, rec: Recording, rp: Replay):
    """Object position [m] and orientation [rad] errors at ``rp.t_between``, and those times."""
    tb = np.asarray(rp.t_between, float)
    if tb.size == 0:
        return np.zeros(0), np.zeros(0), tb
    Q = system.layout.q
    mot = recorded_motion(system, rec)
    cols = np.r_[np.arange(mot["q"].shape[1])[Q["X2"]], np.arange(mot["q"].shape[1])[Q["Phi2"]]]
    y, _, _ = hermite3_rates(rec.t, mot["q"][:, cols], mot["qd"][:, cols], tb)
    n = Q["X2"].stop - Q["X2"].start  # y holds the object's position, then its angles
    pos = np.linalg.norm(rp.obj_pos_between - y[:, :n], axis=1)
    cosang = (np.einsum("kij,kij->k", _rotations(y[:, n:]), rp.obj_R_between) - 1) / 2
    return pos, np.arccos(np.clip(cosang, -1, 1)), tb


def _larger(a: float | None, b: float | None) -> float | None:
    """The larger of two figures that may be missing (None)."""
    vals = [v for v in (a, b) if v is not None]
    return max(vals) if vals else None


def _rowmax(a: np.ndarray) -> np.ndarray:
    """Largest finite entry of each row (NaN for a row without one), without warnings."""
    a = np.asarray(a, float)
    good = np.isfinite(a)
    return np.where(good.any(axis=1), np.where(good, a, -np.inf).max(axis=1), np.nan)


def _last(arr: np.ndarray, done: np.ndarray) -> np.ndarray:
    idx = np.nonzero(done)[0]
    return arr[idx[-1]] if idx.size else np.full(arr.shape[1:], np.nan)


# ---------------------------------------------------------------------- figures
def _save(fig: Figure, path: Path) -> Path:
    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110))
    return path


def plot_comparison(cmp: Comparison, rec: Recording, out: Path, prefix: str = "") -> list[Path]:
    """Two PNG figures: the errors over time and the contact loci in chart coordinates."""
    out = Path(out)
    t, s = cmp.t, cmp.series
    colors = ("tab:blue", "tab:orange")
    fig = Figure(figsize=(11, 7.5), layout="constrained")
    ax = fig.subplots(2, 3).ravel()
    ax[0].semilogy(t, 1e3 * s["object_position_error_m"], "k", label="position [mm]")
    ax[0].semilogy(t, 1e3 * s["object_orientation_error_rad"], "k:", label="orientation [mrad]")
    ax[0].axhline(cmp.summary["targets"]["object_position_mm"], color="r", lw=0.8, ls="--")
    ax[0].set_title("object pose error (MuJoCo - casroll)")
    ax[0].set_ylabel("[mm], [mrad]")
    for k in range(2):
        ax[1].semilogy(
            t, 1e3 * s["loci_error_object_m"][:, k], color=colors[k], label=f"object {k + 1}"
        )
        ax[1].semilogy(
            t,
            1e3 * s["loci_error_effector_m"][:, k],
            color=colors[k],
            ls=":",
            label=f"eff. {k + 1}",
        )
        ax[2].plot(t, s["normal_force_N"][:, k], color=colors[k], ls="--", label=f"casroll {k + 1}")
        ax[2].plot(
            t, s["normal_force_mujoco_N"][:, k], color=colors[k], lw=0.9, label=f"MuJoCo {k + 1}"
        )
        ax[3].semilogy(t, s["normal_force_error_rel"][:, k], color=colors[k], label=f"fn {k + 1}")
        ax[3].semilogy(
            t,
            s["tangential_force_error_N"][:, k] / np.maximum(s["normal_force_N"][:, k], 1e-9),
            color=colors[k],
            ls=":",
            label=f"|dFt| / fn {k + 1}",
        )
        ax[4].plot(t, 1e3 * s["creep_m"][:, k], color=colors[k], label=f"slip {k + 1} [mm]")
        ax[4].plot(
            t,
            1e3 * s["spin_creep_rad"][:, k],
            color=colors[k],
            ls=":",
            label=f"spin {k + 1} [mrad]",
        )
    ax[1].axhline(cmp.summary["targets"]["contact_loci_mm"], color="r", lw=0.8, ls="--")
    for a in ax[:2]:  # a 1 nm floor: exact zeros at t = 0 would stretch the log axis
        a.set_ylim(bottom=1e-6)
    ax[1].set_title("contact-point loci error")
    ax[1].set_ylabel("[mm]")
    ax[2].set_title("normal forces")
    ax[2].set_ylabel("[N]")
    ax[3].axhline(cmp.summary["targets"]["normal_force_rel"], color="r", lw=0.8, ls="--")
    ax[3].set_title("force errors (relative to fn)")
    ax[4].set_title("MuJoCo's accumulated creep")
    ax[5].plot(t, 1e3 * s["effector2_free"][:, 0], "k", label="along normal [mm]")
    ax[5].plot(t, 1e3 * s["effector2_free"][:, 1], "k:", label="about normal [mrad]")
    ax[5].set_title("effector 2: free directions")
    d = cmp.summary.get("diverged")
    for a in ax:
        a.set_xlabel("t [s]")
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
        if d:
            a.axvline(d["t"], color="r", lw=1.5)
    fig.suptitle(f"MuJoCo cross-check: {cmp.summary['verdict']}", fontsize=10)
    paths = [_save(fig, out / f"{prefix}crosscheck_errors.png")]

    fig = Figure(figsize=(11, 3.8), layout="constrained")
    ax = fig.subplots(1, 4)
    blocks = (
        ("effector 1 (U1)", s["uv_casroll_effector"][:, 0], s["uv_mujoco_effector"][:, 0]),
        ("object, contact 1 (U2)", s["uv_casroll_object"][:, 0], s["uv_mujoco_object"][:, 0]),
        ("effector 2 (U3)", s["uv_casroll_effector"][:, 1], s["uv_mujoco_effector"][:, 1]),
        ("object, contact 2 (U4)", s["uv_casroll_object"][:, 1], s["uv_mujoco_object"][:, 1]),
    )
    for a, (title, uv_c, uv_m) in zip(ax, blocks, strict=True):
        a.plot(uv_c[:, 0], uv_c[:, 1], "k--", lw=2, label="casroll")
        a.plot(uv_m[:, 0], uv_m[:, 1], "tab:green", lw=1, label="MuJoCo")
        a.plot(uv_c[0, 0], uv_c[0, 1], "ko", ms=4)
        both = np.vstack([uv_c, uv_m[np.all(np.isfinite(uv_m), axis=1)]])
        mid = 0.5 * (both.max(0) + both.min(0))
        half = 0.55 * max(np.ptp(both, axis=0).max(), 1e-3)  # same scale on u and v
        a.set_xlim(mid[0] - half, mid[0] + half)
        a.set_ylim(mid[1] - half, mid[1] + half)
        a.set_title(title, fontsize=9)
        a.set_xlabel("u")
        a.set_ylabel("v")
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    fig.suptitle("contact-point loci in chart coordinates", fontsize=10)
    paths.append(_save(fig, out / f"{prefix}crosscheck_loci.png"))
    return paths
