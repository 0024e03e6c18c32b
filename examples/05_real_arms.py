"""Tutorial 5: beyond the paper -- two real 6-DOF arms roll the ball (centering task).

What this shows
---------------
1. Build two PUMA-like 6R arms (:class:`casroll.joint_arm.JointArm`: shoulder 0.3 m above
   the base, 0.4 m upper arm and forearm, spherical wrist, 0.1 m to the effector plate) on
   a table whose top is at z = 0.3 m, facing each other across the ball.
2. Plug them into the unchanged two-arm system in place of the paper's free effectors:
   ``TwoArmSystem(..., arm1=JointArm(...), arm2=JointArm(...))``. The arms' generalised
   forces ``tau`` are now the 12 *joint torques* [N m].
3. Check that the centering task's start is in both workspaces (closed-form inverse
   kinematics, with the joint angles and distances to the singularities logged).
4. Run the paper's feedback-linearising tracker (output I) for the whole task: the
   contacts roll to the plate centres while the ball rises 0.1 m.
5. Follow the joints along the run (inverse kinematics of the recorded effector poses)
   and how close each arm came to its elbow, wrist and shoulder singularities.
6. Plot the joint torques against time (PNG) and write the peak torques (JSON).

Run::

    python3 examples/05_real_arms.py [--out DIR] [--dt 1e-3]

Files go to ``DIR`` (default: a folder under the system temp directory).
Units: metres, radians, seconds, newtons, newton metres.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import tempfile
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from casroll.control import Gains, Tracker
from casroll.geometry import Plane, Sphere
from casroll.joint_arm import JointArm
from casroll.rigid import RigidBody
from casroll.simulate import SimResult, Simulator, atomic_write
from casroll.system import TwoArmSystem
from casroll.tasks import centering_task

log = logging.getLogger("casroll.examples.05")

DEFAULT_OUT = Path(tempfile.gettempdir()) / "casroll-runs" / "05_real_arms"
MU = 0.5  # real friction coefficient of the contacts (the law designs for 0.9 mu)
TABLE_TOP = 0.3  # [m]
BASE_Y = 0.6  # the bases sit at y = +-0.6 m, the ball starts at (0, 0, 0.5) m


def parse_args(argv=None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out", type=Path, default=DEFAULT_OUT, help=f"output folder (default: {DEFAULT_OUT})"
    )
    parser.add_argument("--dt", type=float, default=1e-3, help="RK4 step [s] (default 1e-3)")
    return parser.parse_args(argv)


def joint_history(arm: JointArm, result: SimResult, block: int) -> dict[str, np.ndarray]:
    """Joint angles (K, 6) [rad] and singularity measures (K,) along a run.

    ``block`` is the arm's body index in ``q`` (0 for arm 1, 2 for arm 2).
    """
    K = len(result.t)
    X = result.x[:, 6 * block : 6 * block + 3].T
    Phi = result.x[:, 6 * block + 3 : 6 * block + 6].T
    theta = np.array(arm.ik.map(K)(X, Phi)).T
    measures = arm.singularity_measures.map(K)(X, Phi)
    out = {"theta": np.unwrap(theta, axis=0)}
    for name, value in zip(arm.singularity_measures.name_out(), measures, strict=True):
        out[name] = np.array(value).ravel()
    return out


def plot_joint_torques(result: SimResult, path: Path) -> Path:
    """Joint torques of both arms against time, one panel per arm; returns the path."""
    fig = Figure(figsize=(9, 6.5), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True)
    for c, ax in enumerate(axes):
        for j in range(6):
            ax.plot(result.t, result.tau[:, 6 * c + j], label=f"joint {j + 1}")
        ax.set_ylabel("joint torque tau [N m]")
        ax.set_title(f"arm {c + 1} (base at y = {BASE_Y if c == 0 else -BASE_Y:+.1f} m)")
        ax.grid(True, alpha=0.3)
        ax.legend(ncol=6, fontsize="small", loc="upper right")
    axes[-1].set_xlabel("time t [s]")
    fig.suptitle("Centering task with two PUMA-like arms: joint torques")
    atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=120))
    return path


def main(argv=None) -> dict:
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    args = parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)

    # Step 1: the arms. Each base frame's x axis points at the ball (yaw -+pi/2), so the
    # arm reaches forward (theta1 ~ 0), elbow up; the wrist branch wrist_flip=True keeps
    # theta4 near 0 for a plate facing forward. Link 6 carries the paper's 1 kg plate
    # whose contact face is the effector frame's z = 0 plane.
    arm1 = JointArm.puma_like(
        (0.0, BASE_Y, TABLE_TOP), (0.0, 0.0, -math.pi / 2), wrist_flip=True, name="arm1"
    )
    arm2 = JointArm.puma_like(
        (0.0, -BASE_Y, TABLE_TOP), (0.0, 0.0, math.pi / 2), wrist_flip=True, name="arm2"
    )
    log.info(
        "arms: d1 %.2f m, a2 %.2f m, a3 %.2f m, d6 %.2f m, reach %.2f m, %.1f kg each",
        arm1.d1,
        arm1.a2,
        arm1.a3,
        arm1.d6,
        arm1.reach,
        arm1.total_mass,
    )

    # Step 2: the two-arm system, exactly the paper's ball and flat effectors otherwise.
    system = TwoArmSystem(
        effector1=Plane(),
        obj=Sphere(0.1),
        effector2=Plane(),
        obj_body=RigidBody.solid_sphere(2.0, 0.1),
        arm1=arm1,
        arm2=arm2,
        name="real_arms",
    )

    # Step 3: the task, and its start in joint space (raises a ValueError naming the
    # problem if a pose were out of reach or singular).
    task = centering_task(system)
    for arm, b in ((arm1, 0), (arm2, 2)):
        X, Phi = task.x0[6 * b : 6 * b + 3], task.x0[6 * b + 3 : 6 * b + 6]
        theta = arm.check_pose(X, Phi)
        log.info("%s start: theta = %s rad", arm.name, np.array2string(theta, precision=3))

    # Step 4: the tracker (paper gains: damping 0.65, 2 % settling time 0.5 s) and the run.
    tracker = Tracker(system, task.output)
    params = Tracker.params(Gains(zeta=0.65, settling_time=0.5), fn_min=1.0, mu=MU)
    log.info("cond(Lg Lf h) at the start: %.3g", tracker.check_decoupling(task.x0))
    sim = Simulator(tracker, dt=args.dt)
    result = sim.run(task.x0, task.reference, task.T, params=params, every=10)
    log.info("simulated %.1f s in %.2f s of wall time", result.t[-1], result.meta["wall_time_s"])
    residuals = result.max_residuals()
    log.info("max residuals: %s", ", ".join(f"{k} {v:.1e}" for k, v in residuals.items()))
    log.info("max |tracking error| at the end: %.2e", float(np.abs(result.error[-1]).max()))

    # Step 5: joints along the run and the closest approach to each singularity.
    summary: dict = {
        "T": float(result.t[-1]),
        "dt": args.dt,
        "wall_time_s": result.meta["wall_time_s"],
        "max_residuals": residuals,
        "arms": {},
    }
    for c, (arm, b) in enumerate(((arm1, 0), (arm2, 2))):
        hist = joint_history(arm, result, b)
        tau = result.tau[:, 6 * c : 6 * c + 6]
        k_peak = np.abs(tau).argmax(axis=0)
        info = {
            "peak_joint_torque_Nm": np.abs(tau).max(axis=0).tolist(),
            "peak_time_s": result.t[k_peak].tolist(),
            "final_joint_torque_Nm": tau[-1].tolist(),
            "joint_range_rad": np.ptp(hist["theta"], axis=0).tolist(),
            "min_reach_margin_m": float(hist["reach_margin"].min()),
            "min_abs_sin_theta3": float(hist["sin3"].min()),
            "min_abs_sin_theta5": float(hist["sin5"].min()),
            "min_shoulder_distance_m": float(hist["shoulder"].min()),
        }
        summary["arms"][arm.name] = info
        log.info(
            "%s: peak |tau| = %s N m (joints 1..6); min |sin theta3| %.2f, min |sin theta5| "
            "%.2f, min reach margin %.3f m",
            arm.name,
            np.array2string(np.abs(tau).max(axis=0), precision=2),
            info["min_abs_sin_theta3"],
            info["min_abs_sin_theta5"],
            info["min_reach_margin_m"],
        )

    # Step 6: the figure and the numbers.
    png = plot_joint_torques(result, args.out / "joint_torques.png")
    json_path = args.out / "peak_joint_torques.json"
    text = json.dumps(summary, indent=2)
    atomic_write(json_path, lambda tmp: Path(tmp).write_text(text))
    log.info("wrote %s and %s", png, json_path)
    return summary


if __name__ == "__main__":
    main()
