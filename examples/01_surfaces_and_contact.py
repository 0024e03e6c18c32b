"""Tutorial 1: surfaces, their curvature, and a sphere rolling on a plane.

What this shows
---------------
1. Build surfaces from the built-in charts (sphere, triaxial ellipsoid, torus) and read
   their differential geometry from named CasADi Functions.
2. Couple a flat effector (a plane, body 1) and a ball (body 2) in a point contact.
3. Drive the contact point around a closed circle on the plane by pure rolling
   (``Contact.rolling_from_effector``, the paper's eq. 47) and integrate the contact
   coordinates ``U = [u1, v1, u2, v2, psi]`` with CVODES.
4. Plot the contact traces on the plane and on the ball. The trace on the plane closes;
   the one on the ball does not -- rolling is nonholonomic.

Run::

    python3 examples/01_surfaces_and_contact.py [--out DIR]

The numbers go to stdout, the PNG to a new folder under ``<tmp>/casroll-runs`` (its path
is printed at the end; ``--out DIR``: a new or empty folder instead, as the CLI's).
Units: metres, radians, seconds.
"""

from __future__ import annotations

import argparse
import logging
import math
from pathlib import Path

import casadi as ca
import matplotlib
import numpy as np

matplotlib.use("Agg")  # files only, no display needed
import matplotlib.pyplot as plt

from casroll import Contact, Ellipsoid, Plane, Sphere, Torus
from casroll.base.files import InputError
from casroll.io.folders import ResultsFolder, default_base

NAME = "01_surfaces_and_contact"
#: Every run makes a new folder ``<DEFAULT_OUT>/01_surfaces_and_contact-<date>-<time>-<id>``.
DEFAULT_OUT = default_base()


def parse_args(argv=None) -> tuple[argparse.Namespace, argparse.ArgumentParser]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help=f"a new or empty output folder (default: a new folder under {DEFAULT_OUT})",
    )
    return parser.parse_args(argv), parser


def report_curvatures() -> None:
    """Step 1: surfaces and their curvature at one chart point."""
    surfaces = [Sphere(0.1), Ellipsoid(0.12, 0.2, 0.15), Torus(0.3, 0.1)]
    u, v = 1.0, 0.5  # chart coordinates [rad]
    print(f"Curvature at (u, v) = ({u:.2f}, {v:.2f}); paper sign: convex => negative")
    print(f"{'surface':<32s} {'gauss [1/m^2]':>14s} {'mean [1/m]':>12s} {'principal [1/m]':>24s}")
    for s in surfaces:
        q = s.evaluate(u, v)  # checks the chart is regular there, then evaluates everything
        # H is the curvature form in the contact frame; its eigenvalues are the principal
        # curvatures (with the paper's sign), det(H) = gauss, trace(H)/2 = mean.
        k1, k2 = np.linalg.eigvalsh(np.array(q["H"], dtype=float))
        label = s.name + "(" + ", ".join(f"{k}={x:g}" for k, x in s.params.items()) + ")"
        print(
            f"{label:<32s} {q['gauss'].item():14.4f} {q['mean'].item():12.4f} "
            f"{k1:11.4f}, {k2:11.4f}"
        )
    # The same numbers come from the named Function directly, also symbolically.
    K, Hm = Sphere(0.1).curvature(u=u, v=v).values()
    print(f"Sphere(0.1).curvature -> gauss = {float(K):.1f} 1/m^2, mean = {float(Hm):.1f} 1/m")


def roll_sphere_on_plane(rho: float, radius: float, period: float, n_out: int):
    """Steps 2-3: drive the contact around a circle of ``radius`` on the plane."""
    contact = Contact(Plane(), Sphere(rho), name="plane_sphere")
    t = ca.SX.sym("t")
    U = ca.SX.sym("U", 5)
    # Effector contact rate (u1', v1') for a circle of the given radius, one loop per period.
    w = 2 * math.pi / period
    U1dot = ca.vertcat(-radius * w * ca.sin(w * t), radius * w * ca.cos(w * t))
    # Pure rolling with the contact moving that way on body 1: relative angular velocity
    # omega (in the object's contact frame c2, omega_z = 0) and the full rate U'.
    omega, Udot = contact.rolling_from_effector(U, U1dot)
    grid = np.linspace(0.0, period, n_out)
    opts = {"abstol": 1e-10, "reltol": 1e-10}
    F = ca.integrator("roll", "cvodes", {"t": t, "x": U, "ode": Udot}, 0.0, grid[1:], opts)
    # Start on the ball's equator (u2 = pi/2), far from the chart poles u2 = 0, pi.
    U0 = np.array([radius, 0.0, math.pi / 2, 0.0, 0.0])
    Us = np.column_stack([U0, np.array(F(x0=U0)["xf"])]).T
    # The angular velocity that realises it, evaluated along the whole trajectory at once.
    w_fun = ca.Function("omega", [U, t], [omega]).map(n_out)
    omegas = np.array(w_fun(Us.T, grid.reshape(1, -1))).T
    # Keep clear of the singular chart points: the kinematics blow up like csc(u2) there.
    if np.min(np.sin(Us[:, 2])) < 0.1:
        print("warning: the contact came close to a pole of the sphere chart")
    return grid, Us, omegas


def plot_traces(grid, Us, rho: float, path: Path) -> None:
    """Step 4: traces on the plane (metres) and on the sphere (chart angles)."""
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4.5), constrained_layout=True)
    ax1.plot(Us[:, 0] * 1e3, Us[:, 1] * 1e3, color="C0")
    ax1.plot(Us[0, 0] * 1e3, Us[0, 1] * 1e3, "o", color="C2", label="start")
    ax1.plot(Us[-1, 0] * 1e3, Us[-1, 1] * 1e3, "x", color="C3", label="end")
    ax1.set_xlabel("u1 = x on the plane [mm]")
    ax1.set_ylabel("v1 = y on the plane [mm]")
    ax1.set_title("Contact trace on the plane (effector)")
    ax1.set_aspect("equal")
    ax1.grid(True)
    ax1.legend()
    ax2.plot(np.degrees(Us[:, 3]), np.degrees(Us[:, 2]), color="C1")
    ax2.plot(np.degrees(Us[0, 3]), np.degrees(Us[0, 2]), "o", color="C2", label="start")
    ax2.plot(np.degrees(Us[-1, 3]), np.degrees(Us[-1, 2]), "x", color="C3", label="end")
    ax2.set_xlabel("v2 = longitude on the sphere [deg]")
    ax2.set_ylabel("u2 = polar angle on the sphere [deg]")
    ax2.set_title(f"Contact trace on the sphere (rho = {rho * 1e3:.0f} mm)")
    ax2.invert_yaxis()  # north pole (u2 = 0) on top
    ax2.grid(True)
    ax2.legend()
    fig.suptitle(f"Pure rolling, one loop of {grid[-1]:.1f} s")
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None) -> Path:
    logging.basicConfig(level=logging.INFO, format="%(message)s")  # progress: stderr
    args, parser = parse_args(argv)
    try:  # a new folder; --out: a new or empty one (never an earlier run's)
        folder = ResultsFolder.open(args.out, NAME)
    except InputError as err:
        parser.error(str(err))

    report_curvatures()

    rho, radius, period = 0.1, 0.03, 4.0  # ball radius [m], circle radius [m], loop [s]
    grid, Us, omegas = roll_sphere_on_plane(rho, radius, period, n_out=401)

    # A short table of the contact coordinates along the loop.
    heads = ("u1 [m]", "v1 [m]", "u2 [rad]", "v2 [rad]", "psi [rad]", "wx [1/s]", "wy [1/s]")
    print(f"\n{'t [s]':>6s} " + " ".join(f"{h:>9s}" for h in heads))
    for k in range(0, len(grid), 50):
        print(f"{grid[k]:6.2f} " + " ".join(f"{v:9.4f}" for v in (*Us[k], *omegas[k, :2])))
    gap_plane = np.hypot(*(Us[-1, :2] - Us[0, :2]))
    gap_sphere = rho * math.acos(
        np.clip(
            np.sin(Us[0, 2]) * np.sin(Us[-1, 2]) * np.cos(Us[-1, 3] - Us[0, 3])
            + np.cos(Us[0, 2]) * np.cos(Us[-1, 2]),
            -1,
            1,
        )
    )
    psi_turn = Us[-1, 4] - Us[0, 4]
    print(
        f"after one loop: contact back on the plane within {gap_plane:.1e} m, but "
        f"{gap_sphere * 1e3:.1f} mm away from its start on the sphere, and psi turned by "
        f"{psi_turn:.3f} rad (nonholonomy)"
    )

    path = folder.path / "contact_traces.png"
    plot_traces(grid, Us, rho, path)
    folder.finish(
        {
            "example": NAME,
            "loop_gap_on_plane_m": float(gap_plane),
            "loop_gap_on_sphere_m": float(gap_sphere),
            "psi_turn_rad": float(psi_turn),
            "files": [path.name],
        }
    )
    print(f"wrote {path}")
    print(f"results in {folder.path}")
    return path


if __name__ == "__main__":
    main()
