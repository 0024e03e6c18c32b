"""Diagnostics of the planner: constraint names, violation units, progress log, PlanError.

Every constraint row of the NLP gets a human name (``"friction cone at contact 1,
interval 12, collocation point 2"``), so a failed solve can say what went wrong.
"""

from __future__ import annotations

import logging

import casadi as ca
import numpy as np

from .plan import Plan

__all__ = [
    "POSE_LABELS",
    "STATE_LABELS",
    "TAU_LABELS",
    "IterationLog",
    "PlanError",
    "violation_unit",
]

log = logging.getLogger("ocp.solve")

STATE_LABELS = (
    [
        f"{name} of {body}"
        for body in ("effector 1", "the object", "effector 2")
        for name in ("x", "y", "z", "roll", "pitch", "yaw")
    ]
    + [
        f"{c} (contact {k})"
        for k, names in (
            (1, ("u1", "v1", "u2", "v2", "psi1")),
            (2, ("u3", "v3", "u4", "v4", "psi2")),
        )
        for c in names
    ]
    + [f"nu[{i}]" for i in range(10)]
)
TAU_LABELS = [
    f"arm {k} {c}"
    for k in (1, 2)
    for c in ("force x", "force y", "force z", "torque roll", "torque pitch", "torque yaw")
]
POSE_LABELS = ("x", "y", "z", "roll", "pitch", "yaw")


def violation_unit(name: str) -> str:
    """Unit of the violation of a constraint (see the module docstring for the scaling)."""
    if name.startswith("object Newton-Euler"):
        return "object weights"
    if "cone" in name:
        return "object weights squared"
    if name.startswith("torque bound"):
        return "x tau_max"
    if name.startswith("object path"):
        return "m or rad"
    if name.startswith("collocation defect"):
        return "state units per s"
    return "state units"


class PlanError(RuntimeError):
    """The planner failed (infeasible problem, iteration limit, ...).

    Attributes
    ----------
    plan : Plan
        The last iterate (``plan.success`` is False).
    status : str
        IPOPT's return status.
    violations : list of (name, value)
        The most violated constraints, worst first (value in the constraint's scaled
        units: see :mod:`ocp.solve`).
    binding : list of (name, count)
        Inequality constraints at their bounds at the last iterate, by kind.
    """

    def __init__(
        self, message: str, plan: Plan, status: str, violations: list, binding: list
    ) -> None:
        super().__init__(message)
        self.plan = plan
        self.status = status
        self.violations = violations
        self.binding = binding


class IterationLog(ca.Callback):
    """IPOPT iteration callback: logs cost and largest constraint violation.

    Every ``every``-th iteration at ``level`` (INFO by default), the others at DEBUG.
    IPOPT itself prints nothing (``print_level = 0``).
    """

    def __init__(self, nx: int, ng: int, npar: int, lbg, ubg, every: int, level: int) -> None:
        ca.Callback.__init__(self)
        self.nx, self.ng, self.npar = nx, ng, npar
        self.lbg, self.ubg = np.asarray(lbg), np.asarray(ubg)
        self.every, self.level = max(1, every), level
        self.iter = 0
        self.construct("plan_iteration_log", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        n = ca.nlpsol_out(i)
        if n == "f":
            return ca.Sparsity.scalar()
        if n in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx)
        if n in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng)
        if n == "lam_p":
            return ca.Sparsity.dense(self.npar)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        g = np.array(arg[ca.nlpsol_out().index("g")]).ravel()
        viol = np.max(np.maximum(self.lbg - g, 0) + np.maximum(g - self.ubg, 0), initial=0.0)
        level = self.level if self.iter % self.every == 0 else logging.DEBUG
        if log.isEnabledFor(level):
            log.log(
                level,
                "IPOPT iter %3d  cost %.6g  max violation %.3g",
                self.iter,
                float(arg[ca.nlpsol_out().index("f")]),
                viol,
            )
        self.iter += 1
        return [0]
