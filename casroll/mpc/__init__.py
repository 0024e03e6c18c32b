"""Closing the loop online: force-aware MPC and integral action on the outputs (docs/MPC.md).

Modules, one idea each:

* :mod:`casroll.mpc.maps` -- the law's forces and torques as affine maps of the commanded
  output acceleration ``v`` and the squeeze (named casadi Function);
* :mod:`casroll.mpc.qp` -- the horizon QP (:class:`MpcQP`) through CasADi's ``conic``;
* :mod:`casroll.mpc.control` -- sampled-data controllers (:class:`TrackerController`,
  :class:`MpcController`, :class:`IntegralAction`);
* :mod:`casroll.mpc.plant` -- the true plant over one period, a push, measurement noise;
* :mod:`casroll.mpc.episode` -- one episode on the true plant and its summary.

Re-planning the nonlinear grasp plan in the loop is :mod:`ocp.replan` (the planner lives in
``ocp``); the robustness scenario that puts the three together is :mod:`ocp.robustness`.
"""

from casroll.mpc.control import (
    Command,
    IntegralAction,
    MpcController,
    ReferenceSource,
    TrackerController,
    check_horizon,
    check_measurement,
)
from casroll.mpc.episode import Episode, run_episode
from casroll.mpc.maps import MAP_OUTPUTS, affine_maps
from casroll.mpc.plant import MeasurementNoise, Push, TruePlant
from casroll.mpc.qp import QP_SOLVERS, MpcQP, QPResult

__all__ = [
    "MAP_OUTPUTS",
    "QP_SOLVERS",
    "Command",
    "Episode",
    "IntegralAction",
    "MeasurementNoise",
    "MpcController",
    "MpcQP",
    "Push",
    "QPResult",
    "ReferenceSource",
    "TrackerController",
    "TruePlant",
    "affine_maps",
    "check_horizon",
    "check_measurement",
    "run_episode",
]
