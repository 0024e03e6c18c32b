"""The paper's two tasks (Sec. VII) as ready-made initial states and references.

Both use the paper's set-up (:func:`casroll.model.system.paper_system`): the ball's chart has its
poles on the object's z axis, the contacts sit on the object's +y (contact 1) and -y
(contact 2) sides, where the flat effectors' roll-pitch-yaw angles stay far from gimbal
lock, with ``psi1 = pi/2`` and ``psi2 = -pi/2`` (effector 1's u axis along world x, its v
axis along world z). Gravity is along -z.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from casroll.base.defaults import DEFAULTS
from casroll.control.law import OUTPUT_I, OUTPUT_II, Gains, Output, Tracker
from casroll.control.references import Quintic
from casroll.model.solids import builtin_kind
from casroll.model.system import TwoArmSystem

__all__ = [
    "EQUATOR_U",
    "START_X2",
    "TASKS",
    "TASK_EFFECTORS",
    "TASK_OBJECTS",
    "Task",
    "centering_task",
    "check_task_surfaces",
    "grasp_adaptation_task",
    "law_params",
    "make_task",
    "simulator_options",
]

#: The paper's tasks.
TASKS = ("centering", "grasp_adaptation")
#: Built-in surfaces the tasks can use (both tasks place the contacts alike).
TASK_OBJECTS = ("sphere", "ellipsoid")
#: Built-in effector surfaces the tasks can use.
TASK_EFFECTORS = ("plane", "cylinder", "torus")
TASK_SURFACES_WHY = {
    "object": (
        "the tasks put the contacts at the object chart's (u, v) = (pi/2, +-pi/2), the "
        "+-y sides of a ball's or ellipsoid's chart (elsewhere on a torus, off a cylinder)"
    ),
    "effector": (
        "the tasks put the contacts at or near the effector chart's (0, 0), a pole of a "
        "sphere's or ellipsoid's chart"
    ),
}
_C, _G = DEFAULTS["centering"], DEFAULTS["grasp_adaptation"]
_T = DEFAULTS["simulate"]["T"]


def check_task_surfaces(system: TwoArmSystem, task: str) -> None:
    """Refuse built-in surfaces a paper task cannot use (user charts are not judged here)."""
    for label, surface, usable, why in (
        ("object", system.obj, TASK_OBJECTS, TASK_SURFACES_WHY["object"]),
        ("effector 1", system.effector1, TASK_EFFECTORS, TASK_SURFACES_WHY["effector"]),
        ("effector 2", system.effector2, TASK_EFFECTORS, TASK_SURFACES_WHY["effector"]),
    ):
        kind = builtin_kind(surface)
        if kind is not None and kind not in usable:
            raise ValueError(
                f"the {task} task cannot use a {kind} as the {label}: {why}; usable: "
                f"{', '.join(usable)} (or build the initial state and reference yourself)"
            )


HALF_PI = 0.5 * math.pi
#: Start position of the object in both tasks (and the planning problems) [m].
START_X2 = (0.0, 0.0, 0.5)
#: Contact coordinates ``U`` (10) with both contacts on the ball's equator -- contact 1 on
#: the object's +y side, contact 2 on its -y side -- at the effectors' chart origins.
EQUATOR_U = (0.0, 0.0, HALF_PI, HALF_PI, HALF_PI, 0.0, 0.0, HALF_PI, -HALF_PI, -HALF_PI)


@dataclass(frozen=True, eq=False)
class Task:
    """A closed-loop task: output, initial state, reference and duration."""

    name: str
    output: Output
    x0: np.ndarray
    reference: Quintic
    T: float
    description: str


def _with_posture(system: TwoArmSystem, x0, ref: Quintic) -> Quintic:
    """``ref`` extended by the posture outputs of redundant arms, held at their start."""
    extra = []
    L = system.layout
    for k, arm in enumerate(system.arms):
        if arm.redundancy:
            th = x0[L.x[f"arm{k + 1}"]]
            extra += list(np.ravel(np.array(arm.posture_function(th))))
    if not extra:
        return ref
    n = len(extra)
    return Quintic.make(
        [*ref.start, *extra], [*ref.goal, *extra], [*ref.t0, *[0.0] * n], [*ref.t1, *[0.0] * n]
    )


def centering_task(
    system: TwoArmSystem,
    offset1=tuple(_C["offset1"]),
    offset3=tuple(_C["offset3"]),
    lift: float = _C["lift"],
    T: float = _T,
    move_time: float = _C["move_time"],
) -> Task:
    """Centering the contact (paper Figs. 6-8, output I).

    The contacts start ``offset1`` / ``offset3`` [m] away from the effector centres and are
    driven to them (a step reference: the designed second-order response) while the object
    rises ``lift`` [m] along a vertical line (a quintic over ``move_time`` s).
    """
    check_task_surfaces(system, "centering")
    L = system.layout
    X2 = np.array(START_X2)
    U = np.array(EQUATOR_U)
    U[L.U["U1"]], U[L.U["U3"]] = offset1, offset3
    x0 = system.consistent_state(X2, np.zeros(3), U[L.U["contact1"]], U[L.U["contact2"]])
    y0 = np.concatenate([X2, np.zeros(3), offset1, offset3])
    y1 = np.concatenate([X2 + [0, 0, lift], np.zeros(3), np.zeros(4)])
    t1 = np.array([move_time] * 6 + [0.0] * 4)
    ref = _with_posture(system, x0, Quintic.make(y0, y1, 0.0, t1))
    return Task(
        "centering",
        OUTPUT_I,
        x0,
        ref,
        T,
        "contacts rolled to the effector centres while the object rises",
    )


def grasp_adaptation_task(
    system: TwoArmSystem,
    lower: float = _G["lower"],
    shift: float = _G["shift"],
    T: float = _T,
    move_time: float = _G["move_time"],
) -> Task:
    """Grasp adaptation (paper Figs. 9-11, output II).

    The contacts start on the ball's equator, where friction alone carries the weight
    (normal force at least ``m g / (2 mu)``), and roll ``lower`` rad down the ball on both
    sides (a step reference), where the effectors support the ball from below, while the
    object moves ``shift`` [m] along a horizontal line (quintic over ``move_time`` s).
    """
    check_task_surfaces(system, "grasp_adaptation")
    L = system.layout
    X2 = np.array(START_X2)
    U = np.array(EQUATOR_U)
    x0 = system.consistent_state(X2, np.zeros(3), U[L.U["contact1"]], U[L.U["contact2"]])
    y0 = np.concatenate([X2, np.zeros(3), U[L.U["U2"]], U[L.U["U4"]]])
    U1 = U.copy()
    U1[L.U.indices(("u2", "u4"))] += lower
    y1 = np.concatenate([X2 + [shift, 0, 0], np.zeros(3), U1[L.U["U2"]], U1[L.U["U4"]]])
    t1 = np.array([move_time] * 6 + [0.0] * 4)
    ref = _with_posture(system, x0, Quintic.make(y0, y1, 0.0, t1))
    return Task(
        "grasp_adaptation",
        OUTPUT_II,
        x0,
        ref,
        T,
        "contacts rolled below the equator while the object moves sideways",
    )


def make_task(system, name: str, cfg: dict) -> Task:
    """One of the paper's tasks with the parameters of ``cfg``."""
    if name == "centering":
        c = cfg["centering"]
        return centering_task(
            system,
            tuple(c["offset1"]),
            tuple(c["offset3"]),
            c["lift"],
            cfg["simulate"]["T"],
            c["move_time"],
        )
    if name == "grasp_adaptation":
        g = cfg["grasp_adaptation"]
        return grasp_adaptation_task(
            system, g["lower"], g["shift"], cfg["simulate"]["T"], g["move_time"]
        )
    raise ValueError(f"unknown task {name!r}; choose one of {', '.join(TASKS)}")


def simulator_options(cfg: dict) -> dict:
    """``compiled`` and ``control_rate`` of :class:`~casroll.sim.simulator.Simulator` from
    ``cfg["simulate"]``."""
    s = cfg["simulate"]
    rate = float(s.get("control_rate", 0.0))
    compiled = {"auto": None, "yes": True, "no": False}[s.get("compiled", "auto")]
    return {"compiled": compiled, "control_rate": rate if rate > 0 else None}


def law_params(cfg: dict, tracker: Tracker | None = None) -> np.ndarray:
    """The law's parameters from ``cfg["control"]``, laid out for ``tracker`` (its outputs:
    11 with a redundant arm's posture output) or for the paper's 10 outputs."""
    c = cfg["control"]
    params = Tracker.params if tracker is None else tracker.params
    return params(Gains(c["zeta"], c["settling_time"]), c["fn_min"], c["mu"], c["cone_margin"])
