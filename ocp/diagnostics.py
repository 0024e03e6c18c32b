"""Diagnostics of the planner: constraint names, violation units, progress log, PlanError.

Every constraint row of the NLP gets a human name (``"friction cone at contact 1,
interval 12, collocation point 2"``), so a failed solve can say what went wrong.
"""

from __future__ import annotations

import logging
import re

import casadi as ca
import numpy as np

from casroll.model.layout import Layout

from .plan import Plan

__all__ = [
    "POSE_LABELS",
    "STATE_LABELS",
    "TAU_LABELS",
    "IterationLog",
    "NlpIterationCallback",
    "PlanError",
    "state_labels",
    "tau_labels",
    "violation_unit",
]

log = logging.getLogger("ocp.solve")


_POSE_NAME = re.compile(r"^(x|y|z|roll|pitch|yaw)([123])$")
_BODY = {"1": "effector 1", "2": "the object", "3": "effector 2"}


def _coordinate_label(name: str) -> str:
    m = _POSE_NAME.match(name)
    if m:
        return f"{m.group(1)} of {_BODY[m.group(2)]}"
    if name.startswith(("arm1.", "arm2.")):
        return f"{name[5:]} of arm {name[3]}"
    return name


def state_labels(layout: Layout) -> list[str]:
    """A label per state row: ``"x of effector 1"``, ``"elbow_joint of arm 2"``,
    ``"u2 (contact 1)"``, ``"nu[0] (x2')"``."""
    X = layout.x
    out = []
    for i, name in enumerate(X.names):
        if i < X["q"].stop:
            out.append(_coordinate_label(name))
        elif i < X["U"].stop:
            k = 1 if i < X["contact1"].stop else 2
            out.append(f"{name} (contact {k})")
        else:
            out.append(f"nu[{i - X['nu'].start}] ({name})")
    return out


def tau_labels(layout: Layout) -> list[str]:
    """A label per arm input: ``"arm 1 force x"``, ``"arm 1 torque roll"`` (free effector),
    ``"arm 2 torque of elbow_joint"`` (joint-space arm)."""
    out = []
    for blk, k in (("arm1", 1), ("arm2", 2)):
        for name in layout.q.names_of(blk):
            m = _POSE_NAME.match(name)
            if m:
                c = m.group(1)
                out.append(f"arm {k} {'force' if c in 'xyz' else 'torque'} {c}")
            else:
                out.append(f"arm {k} torque of {_coordinate_label(name)[: -len(' of arm 1')]}")
    return out


#: Labels of the paper's set-up (free effectors), for reference.
_PAPER = Layout.build(
    (tuple(f"{c}1" for c in ("x", "y", "z", "roll", "pitch", "yaw")), ("m",) * 3 + ("rad",) * 3),
    (tuple(f"{c}3" for c in ("x", "y", "z", "roll", "pitch", "yaw")), ("m",) * 3 + ("rad",) * 3),
    ("m", "m", "rad", "rad", "rad") * 2,
)
#: Names of the state's elements, paper's set-up.
STATE_LABELS = state_labels(_PAPER)
#: Names of the arm inputs' elements, paper's set-up.
TAU_LABELS = tau_labels(_PAPER)
#: Names of a pose's coordinates (position, roll-pitch-yaw).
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


class NlpIterationCallback(ca.Callback):
    """Base of casroll's IPOPT iteration callbacks (``iteration_callback``): its inputs are
    the solver's outputs at the iterate (``x``, ``f``, ``g``, ``lam_x``, ``lam_g``,
    ``lam_p`` sized ``nx``, ``ng``, ``npar``), its one output the stop flag (``ret``,
    1 stops IPOPT). A subclass gives ``eval``; ``lbg``, ``ubg`` are the rows' bounds."""

    def __init__(self, name: str, nx: int, ng: int, npar: int, lbg, ubg) -> None:
        ca.Callback.__init__(self)
        self.nx, self.ng, self.npar = nx, ng, npar
        self.lbg, self.ubg = np.asarray(lbg, float), np.asarray(ubg, float)
        self._name = name

    def _construct(self) -> None:
        self.construct(self._name, {})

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


class IterationLog(NlpIterationCallback):
    """IPOPT iteration callback: logs cost and largest constraint violation.

    Every ``every``-th iteration at ``level`` (INFO by default), the others at DEBUG.
    IPOPT itself prints nothing (``print_level = 0``).
    """

    def __init__(self, nx: int, ng: int, npar: int, lbg, ubg, every: int, level: int) -> None:
        super().__init__("plan_iteration_log", nx, ng, npar, lbg, ubg)
        self.every, self.level = max(1, every), level
        self.iter = 0
        self._construct()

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
