"""Optimal planning of contact trajectories (issue #6) for :mod:`casroll`.

Modules, one idea each:

* :mod:`ocp.problem` -- what to plan (:class:`GraspPlanProblem`, cost weights, factories);
* :mod:`ocp.collocation` -- generic direct collocation (points, matrices, transcription);
* :mod:`ocp.model` -- rolling kinematics, object Newton-Euler, inverse dynamics (SX);
* :mod:`ocp.solve` -- the NLP and IPOPT (:class:`GraspPlanner`, :func:`solve`);
* :mod:`ocp.compiled` -- the per-interval Functions as compiled C, cached by content;
* :mod:`ocp.fatrop` -- the same NLP on fatrop's stage layout (a comparison);
* :mod:`ocp.guess` -- initial guesses (default, from a plan, from a simulation);
* :mod:`ocp.diagnostics` -- constraint names, progress logging, :class:`PlanError`;
* :mod:`ocp.plan` -- the result (:class:`Plan`, save/load);
* :mod:`ocp.compare` -- plan -> track (with model error) -> compare.
"""

from ocp.collocation import Collocation, Transcription
from ocp.diagnostics import PlanError
from ocp.plan import Plan
from ocp.problem import (
    GraspPlanProblem,
    PosePath,
    Weights,
    effector_bounds,
    grasp_adaptation_problem,
    static_hold_problem,
)
from ocp.solve import GraspPlanner, solve

__all__ = [
    "Collocation",
    "GraspPlanProblem",
    "GraspPlanner",
    "Plan",
    "PlanError",
    "PosePath",
    "Transcription",
    "Weights",
    "effector_bounds",
    "grasp_adaptation_problem",
    "solve",
    "static_hold_problem",
]
