"""3-D animation (GIF) of the two effectors rolling the object, from a simulation result.

Each frame draws the object surface and a patch of each effector surface at their poses
in the inertial frame, the contact points, and the object's path so far. Written with
matplotlib's Pillow writer (no external encoder), atomically.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import casadi as ca
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.animation import PillowWriter

from casroll.model.geometry import Surface
from casroll.model.rigid import rot_rpy
from casroll.model.system import TwoArmSystem
from casroll.sim.simulator import atomic_write

__all__ = ["animate", "surface_grid"]

log = logging.getLogger(__name__)

#: Chart ranges drawn for each built-in surface (object: whole body; effector: a patch
#: around the chart origin).
_OBJECT_RANGE = {
    "sphere": ((0.02, math.pi - 0.02), (0.0, 2 * math.pi)),
    "ellipsoid": ((0.02, math.pi - 0.02), (0.0, 2 * math.pi)),
    "torus": ((0.0, 2 * math.pi), (0.0, 2 * math.pi)),
    "cylinder": ((0.0, 2 * math.pi), (-0.1, 0.1)),
}
_EFFECTOR_RANGE = {
    "plane": ((-0.1, 0.1), (-0.1, 0.1)),
    "cylinder": ((-0.4, 0.4), (-0.1, 0.1)),
}


def surface_grid(surface: Surface, ranges, n: int = 20) -> np.ndarray:
    """Points of ``surface`` on an ``n x n`` chart grid: array (3, n, n), body frame [m]."""
    (u0, u1), (v0, v1) = ranges
    uu, vv = np.meshgrid(np.linspace(u0, u1, n), np.linspace(v0, v1, n), indexing="ij")
    pts = np.array(surface.point.map(n * n)(uu.ravel(), vv.ravel()))
    return pts.reshape(3, n, n)


def animate(
    system: TwoArmSystem,
    t: np.ndarray,
    x: np.ndarray,
    path: str | Path,
    frames: int = 40,
    fps: int = 12,
    title: str = "",
) -> Path:
    """Write a GIF of the motion ``x`` (K, 38) on times ``t`` (K,) to ``path``.

    Parameters
    ----------
    system : the model (its surfaces are drawn).
    t, x : the recorded times [s] and states.
    frames : number of frames (evenly spaced in time).
    """
    path = Path(path)
    idx = np.unique(np.linspace(0, len(t) - 1, frames).round().astype(int))
    obj_rng = _OBJECT_RANGE.get(system.obj.name, ((0.0, 1.0), (0.0, 1.0)))
    obj_pts = surface_grid(system.obj, obj_rng, 18)
    effs = []
    for eff in (system.effector1, system.effector2):
        rng = _EFFECTOR_RANGE.get(eff.name, ((-0.1, 0.1), (-0.1, 0.1)))
        effs.append(surface_grid(eff, rng, 8))

    def world(pts, X, Phi):
        R = np.array(rot_rpy(ca.DM(Phi)))
        return np.einsum("ij,jkl->ikl", R, pts) + X[:, None, None]

    Lx = system.layout.x
    X2s = x[:, Lx["X2"]]
    poses = system.effector_poses.map(x.shape[0])(x[:, Lx["q"]].T)
    centre = X2s.mean(axis=0)
    span = 0.17 + 0.5 * np.ptp(X2s, axis=0).max()
    fig = plt.figure(figsize=(6, 5.5))
    ax = fig.add_subplot(projection="3d")
    ax.set_box_aspect((1, 1, 1))

    def draw(k):
        ax.cla()
        xk = x[idx[k]]
        W = world(obj_pts, xk[Lx["X2"]], xk[Lx["Phi2"]])
        ax.plot_wireframe(W[0], W[1], W[2], color="tab:gray", linewidth=0.5)
        for b, (pts, col) in enumerate(zip(effs, ("tab:blue", "tab:orange"), strict=True)):
            pa = np.array(poses[2 * b])[:, idx[k]]
            Ra = np.array(poses[2 * b + 1])[:, 3 * idx[k] : 3 * idx[k] + 3]
            E = np.einsum("ij,jkl->ikl", Ra, pts) + pa[:, None, None]
            ax.plot_surface(E[0], E[1], E[2], color=col, alpha=0.6, linewidth=0)
        for c, col in enumerate(("tab:blue", "tab:orange")):
            uv = xk[Lx["U2" if c == 0 else "U4"]]
            p = np.array(system.obj.point(uv[0], uv[1])).ravel()
            pw = np.array(rot_rpy(ca.DM(xk[Lx["Phi2"]]))) @ p + xk[Lx["X2"]]
            ax.scatter(*pw, color=col, s=25, label=f"contact {c + 1}")
        ax.plot(
            X2s[: idx[k] + 1, 0],
            X2s[: idx[k] + 1, 1],
            X2s[: idx[k] + 1, 2],
            "k--",
            lw=1,
            label="object path",
        )
        for setlim, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre, strict=True):
            setlim(c - span, c + span)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
        ax.set_title(f"{title}  t = {t[idx[k]]:.2f} s")
        ax.view_init(elev=12, azim=-25)
        ax.legend(loc="upper left", fontsize=7)

    def write(tmp):
        # Each frame drawn once, as it is written: FuncAnimation.save also redraws the
        # figure after every frame (draw_idle on the Agg canvas), twice the CPU for the
        # same frames (casroll demo's largest own cost on a first run).
        writer = PillowWriter(fps=fps)
        dpi = plt.rcParams["savefig.dpi"]
        with writer.saving(fig, tmp, fig.dpi if dpi == "figure" else dpi):
            for k in range(len(idx)):
                draw(k)
                writer.grab_frame()

    atomic_write(path.with_suffix(".gif"), write)
    plt.close(fig)
    log.info("wrote animation %s (%d frames)", path.with_suffix(".gif"), len(idx))
    return path.with_suffix(".gif")
