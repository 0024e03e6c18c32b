"""The one registry of defaults: every default value of casroll lives here.

The run configuration (:mod:`casroll.scenario.config`, which re-exports :data:`DEFAULTS`) starts
from this table, and the library's signatures read their defaults from it
(``Simulator(dt=...)``, ``Tracker.params(mu=..., fn_min=...)``, ``Gains()``,
``paper_system()``, the paper's tasks, the run checks' tolerances), so a default is
written once. The library reads it when it is imported: treat it as read-only (change a
run's values through a config file, ``--set`` or the functions' arguments instead).

This module imports nothing from casroll (it sits below every other module).
"""

from __future__ import annotations

from typing import Any

__all__ = ["DEFAULTS"]

#: The registry: section -> key -> default value (the run configuration's shape).
#:
#: :meta hide-value:
DEFAULTS: dict[str, dict[str, Any]] = {
    "model": {
        "object": "sphere",  # sphere | ellipsoid (the paper tasks); also torus via the API
        "object_size": [0.1],  # sphere [r]; ellipsoid [a, b, c]; cylinder [r]; torus [R, r]
        "object_mass": 2.0,  # kg, a uniform solid of the object's shape
        "object_inertia": [],  # kg m^2: [] derives it from the solid; [Ixx, Iyy, Izz] about the COM
        "effector": "plane",  # plane | cylinder | torus (the paper tasks); also sphere
        "effector_size": [],  # as object_size; empty for the plane
        "effector_mass": 1.0,  # kg
        "effector_inertia": [],  # kg m^2: [] derives it (plane: the plate); [Ixx, Iyy, Izz]
        "plate_size": [0.2, 0.2, 0.01],  # m, [lx, ly, thickness] of a plane effector's plate
        "gravity": [0.0, 0.0, -9.81],  # m/s^2
        "arms": "free",  # free (the paper's effectors) | ur5 | puma | panda (Panda + UR5)
    },
    "control": {
        "zeta": 0.65,
        "settling_time": 0.5,  # s (2 %)
        "fn_min": 1.0,  # N
        "mu": 0.5,
        "cone_margin": 0.9,  # the law keeps |Ft| <= cone_margin * mu * fn
    },
    "simulate": {
        "dt": 1e-3,  # s (RK4 step)
        "T": 3.0,  # s
        "method": "rk4",  # rk4 | cvodes
        "every": 10,  # keep every n-th step
        "compiled": "auto",  # auto (compiled if a C compiler works) | yes | no (SX VM)
        "control_rate": 0.0,  # Hz; 0 = continuous law, else sampled-data (zero-order hold)
    },
    # Checks made while a simulation runs (casroll.sim.checks): at every state of every chunk,
    # each residual of TwoArmSystem.residuals (the largest per-contact Euclidean norm)
    # must stay below its tolerance. A correct run of the paper's tasks at dt = 1e-3 stays
    # 4-7 orders of magnitude below them (RK4 and CVODES; docs/bad_input_core.md).
    "checks": {
        "gap": 1e-6,  # m, distance between the two bodies' contact points
        "normal": 1e-6,  # |n_effector + n_object| (unitless)
        "psi": 1e-6,  # mismatch of (cos psi, sin psi) with the frames' angle (unitless)
        "slip": 1e-4,  # m/s, relative velocity of the two material points
        "spin": 1e-4,  # rad/s, relative angular velocity about the normal
        # Before an RK4 run: warn when the designed error dynamics s^2 + kd s + kp,
        # integrated with the step dt, are off by more than this (relative, over one decay
        # time of the fastest mode); refuse when RK4 is unstable on them.
        "rk4_error_warn": 1e-5,
        # With sampled-data control (simulate.control_rate): refuse a control period the
        # held outer loop is unstable with; warn when its poles differ from the
        # continuous design by more than this per decay time (0.6 % at 1 kHz, paper gains).
        "zoh_error_warn": 0.05,
        # m: a contact this far past its plane effector's plate edge stops the run (a lost
        # grasp); a length larger than the plate (e.g. 1) lets the run go on with a warning
        "plate_overhang": 1e-4,
    },
    "centering": {
        "offset1": [0.04, -0.03],  # m, initial contact on effector 1
        "offset3": [-0.03, 0.04],  # m, initial contact on effector 2
        "lift": 0.1,  # m
        "move_time": 2.0,  # s
    },
    "grasp_adaptation": {
        "lower": 0.5,  # rad the contacts roll down the ball
        "shift": 0.2,  # m sideways
        "move_time": 2.0,  # s
    },
    # casroll simulate reorient: the ball turned by rolling alone between the plates
    # (ocp.global_plan; docs/global_motion.md), planned over the quaternion system, tracked
    "task": {
        # world axis [x, y, z] and angle [deg]; y is the plates' normal
        "rotation": [0.0, 1.0, 0.0, 180.0],
        "rolls": 8,  # straight rolls of the plan's first guess
        "speed": 1.5,  # rad/s, the guess' rolling speed (sets the horizon)
        "seed": 0,  # of the guess' random starts
        "intervals_per_roll": 6,  # collocation intervals per roll
        "dt": 2e-3,  # s, RK4 step of the tracked run
    },
    "plan": {
        "N": 40,
        "degree": 3,
        "scheme": "radau",  # radau | legendre
        "T": 3.0,  # s (the object moves for grasp_adaptation.move_time, then holds)
        "mass_error": 0.1,  # relative error of the tracker's object mass
        # m, the plan keeps the effector contacts this far inside the plates' edges: the
        # tracked contact (mass_error, perturbed start) wanders up to ~5 mm past the plan's
        "edge_margin": 0.01,
    },
    "codegen": {
        "flags": "",  # "" = casroll.codegen.DEFAULT_FLAGS (per source group)
    },
    "crosscheck": {  # MuJoCo replay (casroll crosscheck; docs/crosscheck.md)
        "T": 0.0,  # s replayed from the start (0: the whole recording)
        "dt": 1e-4,  # s, MuJoCo time step
        "time_constant": 5e-4,  # s, contact solref time constant (>= 2 dt)
        "damping_ratio": 1.0,
        "impratio": 100.0,
        "solimp": [0.9, 0.95, 0.001, 0.5, 2.0],
        "cone": "elliptic",  # elliptic | pyramidal
        "condim": 4,  # 3 | 4 (soft finger) | 6
        "friction": 0.0,  # MuJoCo's Coulomb friction (0: control.mu, the model's)
        "torsional": 0.05,  # m, torsional friction (spin moment per newton of fn)
        "noslip_iterations": 0,
        "target_position": 1e-3,  # m
        "target_loci": 2e-3,  # m
        "target_normal_force": 0.05,  # relative
    },
    "mujoco": {  # casroll mujoco: MuJoCo as the plant (casroll.mujoco.run; docs/mujoco_loop.md)
        "estimator": True,  # the law reads the EKF's estimate (False: MuJoCo's true state)
        "tactile_noise": 5e-4,  # m, standard deviation per axis of the tactile pads
        "latency": 1e-3,  # s, tactile delay (a whole number of MuJoCo steps, 0.1 ms)
        "seed": 0,  # of the tactile noise
        "object_mass_scale": 1.0,  # the plant's object mass and inertia / the model's
        "friction_scale": 1.0,  # MuJoCo's friction / control.mu
        "control_rate": 1000.0,  # Hz, zero-order hold (a whole number of MuJoCo steps)
        "skip": 0.01,  # s, start-up the normal-force comparison leaves out
        "compare": True,  # also run casroll's own closed loop and compare
    },
    "mpc": {  # casroll mpc: the robustness scenario (ocp.robustness.Scenario)
        "mass_error": -0.2,  # the model's object mass = model.object_mass (1 + mass_error)
        "mu_factor": 0.9,  # true mu = mu_factor * control.mu
        "push_force": [0.0, 0.0, -5.0],  # N, world axes, through the object's centre
        "push_start": 1.0,  # s
        "push_duration": 0.05,  # s
        "noise_contact": 0.2e-3,  # m, along the surfaces
        "noise_position": 0.5e-3,  # m, object position
        "noise_angle": 0.5e-3,  # rad, object angles
        "seed": 1,
        "control_period": 1e-3,  # s (the controllers run sampled, torques held)
        "integral_time": 0.5,  # s, Ki = Kp / integral_time
        "integral_limit": 5.0,  # largest |Ki xi| (output acceleration units)
        "horizon": 10,  # MPC steps
        "step": 0.01,  # s, MPC step
        "cone_margin": 0.5,  # the MPC's design cone, fraction of control.mu
        "margin": 0.5,  # N, inside the MPC's friction pyramid
        "mu_torsion": 0.02,  # m, torsion cone |Mz| <= mu_torsion fn
        "facets": 8,  # sides of the friction pyramid
        "solver": "daqp",  # conic plugin: daqp | qpoases | osqp | highs | proxqp | ipqp
        "replan": True,
        "replan_period": 0.1,  # s, a whole number of control periods
        "replan_window": 1.0,  # s
        "replan_N": 20,  # intervals of the re-planned window
        "recovery_time": 0.5,  # s, the window's path returns to the task's path
        # The window's IPOPT (ocp.replan.Replanner). What is handed over is decided by the
        # plan check (every row and bound of the window NLP to replan_feas_tol), not by
        # IPOPT's optimality tol: a looser tol costs a stated suboptimality (bench_mpc).
        "replan_tol": 1e-5,  # IPOPT tol of a window
        "replan_constr_viol_tol": 1e-8,  # IPOPT constr_viol_tol (absolute, unscaled rows)
        "replan_mu_init": 1e-6,  # IPOPT mu_init of the warm re-solves
        "replan_max_iter": 30,  # IPOPT iterations per re-plan
        "replan_feas_tol": 1e-6,  # the plan check: largest violation handed over
        "replan_scheme": "radau",  # collocation of the window: radau | legendre
        # collocation degree of the window: 2 re-plans in ~0.6x the time of 3 and hands over
        # contact points within 0.06 mm of degree 3's; the scenario meets its target with
        # either (docs/MPC.md, benchmarks/bench_mpc.py)
        "replan_degree": 2,
        "replan_tail": "integrate",  # warm start past the previous window: integrate | repeat
        # the window without the effectors' poses (ocp.reduced; same solution, ~half the
        # time): auto (when both arms' coordinates are closed-form: free effectors,
        # JointArm) | on | off
        "replan_reduced": "auto",
        # MUMPS' ordering of the reduced window (IPOPT mumps_pivot_order): PORD; METIS (the
        # planner's 5) took 1.4x as long there, AMD / QAMD 1.2x (benchmarks/bench_mpc.py)
        "replan_reduced_pivot_order": 4,
        "controllers": "tracker,tracker+I,mpc+replan",  # + tracker+I@mpc_cone (ablation)
    },
}
