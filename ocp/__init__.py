"""Optimal planning of contact trajectories for :mod:`casroll`.

Modules, one idea each:

* :mod:`ocp.problem` -- what to plan (:class:`GraspPlanProblem`, cost weights, factories);
* :mod:`ocp.terms` -- user-defined cost terms and constraints of the named point;
* :mod:`ocp.collocation` -- generic direct collocation (points, matrices, transcription);
* :mod:`ocp.model` -- rolling kinematics, object Newton-Euler, inverse dynamics (SX);
* :mod:`ocp.solve` -- the NLP and IPOPT (:class:`GraspPlanner`, :func:`solve`);
* :mod:`ocp.compiled` -- the per-interval Functions as compiled C, cached by content;
* :mod:`ocp.fatrop` -- the same NLP on fatrop's stage layout (a comparison);
* :mod:`ocp.guess` -- initial guesses (default, from a plan, from a simulation);
* :mod:`ocp.diagnostics` -- constraint names, progress logging, :class:`PlanError`;
* :mod:`ocp.plan` -- the result (:class:`Plan`, save/load);
* :mod:`ocp.compare` -- plan -> track (with model error) -> compare.

Import it as ``casroll.ocp`` (``import ocp`` works too, with the same modules, but a
user's own ``ocp.py`` can shadow that generic name: see :mod:`casroll.ocp`). The
planner's modules import each other relatively, never as ``ocp.<module>``.
"""

import sys as _sys

if __name__ == "ocp":  # the legacy name: share casroll.ocp's modules (ocp/_alias.py)
    from casroll.ocp._alias import alias_legacy_name

    alias_legacy_name()

from .collocation import Collocation, Transcription
from .diagnostics import PlanError
from .plan import Plan
from .problem import (
    GraspPlanProblem,
    PosePath,
    Weights,
    effector_bounds,
    grasp_adaptation_problem,
    static_hold_problem,
)
from .solve import GraspPlanner, solve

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

if __name__ == "ocp":
    _sys.modules["ocp"] = _sys.modules["casroll.ocp"]
