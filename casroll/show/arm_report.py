"""What the arms did along a run: joint torques against their limits, singularity measures.

:func:`arm_summary` gives JSON-able numbers per arm (peak ``|tau|`` per joint and its time,
the URDF effort limits and the peak/limit ratio, the smallest singularity measures) and
the run's largest condition number of the decoupling matrix; :func:`plot_joint_torques`
draws each arm's joint torques with their limits (PNG, atomic).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from casroll.base.files import atomic_write
from casroll.model.system import TwoArmSystem
from casroll.sim.simulator import SimResult

__all__ = ["arm_lines", "arm_summary", "plot_joint_torques"]


def arm_summary(system: TwoArmSystem, result: SimResult) -> dict:
    """Per arm: ``joints``, ``peak_abs_tau`` [N m or N], ``peak_time_s``, ``torque_limits``
    (None for a free effector), ``peak_over_limit`` (max ratio), ``within_limits``, and
    ``min_measures`` (the arm's singularity measures), for arms with joint limits
    ``min_joint_margin`` (per joint, the smallest distance to either limit along the run
    [rad]) and ``nearest_limit``; plus ``max_cond_decoupling``."""
    L = system.layout
    K = len(result.t)
    sm = system.singularity_measures.map(K)(result.x.T)
    out: dict = {"max_cond_decoupling": result.meta.get("max_cond_decoupling")}
    for k, arm in enumerate(system.arms):
        blk = f"arm{k + 1}"
        tau = np.abs(result.tau[:, L.tau[blk]])
        lim = getattr(arm, "torque_limits", None)
        names = system.arm_measure_names[k]
        meas = np.array(sm[3 + k])
        info = {
            "name": arm.name,
            "joints": list(L.q.names_of(blk)),
            "peak_abs_tau": tau.max(axis=0).tolist(),
            "peak_time_s": result.t[tau.argmax(axis=0)].tolist(),
            "torque_limits": None if lim is None else list(lim),
            "min_measures": {n: float(meas[i].min()) for i, n in enumerate(names)},
            "min_measure_time_s": {
                n: float(result.t[int(meas[i].argmin())]) for i, n in enumerate(names)
            },
        }
        lo, hi = getattr(arm, "lower", None), getattr(arm, "upper", None)
        if lo is not None and hi is not None:  # joint-space arms: distance to the limits
            th = result.x[:, L.x[blk]]
            margin = np.minimum(th - np.asarray(lo), np.asarray(hi) - th).min(axis=0)
            info["min_joint_margin"] = margin.tolist()
            info["nearest_limit"] = {
                "joint": info["joints"][int(np.argmin(margin))],
                "margin": float(margin.min()),
            }
        if lim is not None:
            ratio = tau.max(axis=0) / np.asarray(lim)
            info["peak_over_limit"] = float(ratio.max())
            info["within_limits"] = bool(ratio.max() <= 1.0)
        out[blk] = info
    return out


def arm_lines(summary: dict) -> list[str]:
    """One line per joint-space arm of an :func:`arm_summary`: its nearest joint limit along
    the run and its peak torque against the limits (``"arm 1 (panda_1): nearest joint limit
    panda_joint7 0.403 rad; peak torque 1.81 x the limit (panda_joint6)"``)."""
    out = []
    for k in (1, 2):
        a = summary.get(f"arm{k}") or {}
        if "nearest_limit" not in a:
            continue
        near = a["nearest_limit"]
        line = (
            f"arm {k} ({a['name']}): nearest joint limit {near['joint'].split('.')[-1]} "
            f"{near['margin']:.3g} rad"
        )
        if a.get("torque_limits") is not None:
            j = int(np.argmax(np.asarray(a["peak_abs_tau"]) / np.asarray(a["torque_limits"])))
            line += (
                f"; peak torque {a['peak_over_limit']:.2f} x the limit "
                f"({a['joints'][j].split('.')[-1]})"
            )
        out.append(line)
    return out


def plot_joint_torques(system: TwoArmSystem, result: SimResult, path) -> Path:
    """Each arm's joint torques against time with the URDF limits (dashed); the PNG path."""
    from matplotlib.figure import Figure

    L = system.layout
    fig = Figure(figsize=(9, 7), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    for k, (ax, arm) in enumerate(zip(axes, system.arms, strict=True)):
        blk = f"arm{k + 1}"
        lim = getattr(arm, "torque_limits", None)
        for j, name in enumerate(L.q.names_of(blk)):
            (line,) = ax.plot(result.t, result.tau[:, L.tau[blk]][:, j], label=name.split(".")[-1])
            if lim is not None:
                for s in (1, -1):
                    ax.axhline(s * lim[j], color=line.get_color(), ls="--", lw=0.7)
        ax.set_ylabel("joint torque [N m]")
        ax.set_title(f"arm {k + 1} ({arm.name})" + ("" if lim is None else ": limits dashed"))
        ax.grid(True, alpha=0.3)
        ax.legend(ncol=3, fontsize="small", loc="upper right")
    axes[-1].set_xlabel("time t [s]")
    path = Path(path)
    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=120))
    return path
