"""The paper's two tasks (Sec. VII) as ready-made initial states and references.

Both use the paper's set-up (:func:`casroll.system.paper_system`): the ball's chart has its
poles on the object's z axis, the contacts sit on the object's +y (contact 1) and -y
(contact 2) sides, where the flat effectors' roll-pitch-yaw angles stay far from gimbal
lock, with ``psi1 = pi/2`` and ``psi2 = -pi/2`` (effector 1's u axis along world x, its v
axis along world z). Gravity is along -z.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from casroll.control import OUTPUT_I, OUTPUT_II, Output
from casroll.defaults import DEFAULTS
from casroll.references import Quintic
from casroll.solids import builtin_kind
from casroll.system import TwoArmSystem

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
]

#: The paper's tasks.
TASKS = ("centering", "grasp_adaptation")
#: Built-in surfaces the tasks can use (both tasks place the contacts alike).
TASK_OBJECTS = ("sphere", "ellipsoid")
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
    X2 = np.array(START_X2)
    x0 = system.consistent_state(
        X2,
        np.zeros(3),
        [*offset1, *EQUATOR_U[2:5]],
        [*offset3, *EQUATOR_U[7:10]],
    )
    y0 = np.concatenate([X2, np.zeros(3), offset1, offset3])
    y1 = np.concatenate([X2 + [0, 0, lift], np.zeros(3), np.zeros(4)])
    t1 = np.array([move_time] * 6 + [0.0] * 4)
    ref = Quintic.make(y0, y1, 0.0, t1)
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
    X2 = np.array(START_X2)
    x0 = system.consistent_state(
        X2,
        np.zeros(3),
        EQUATOR_U[:5],
        EQUATOR_U[5:],
    )
    y0 = np.concatenate([X2, np.zeros(3), EQUATOR_U[2:4], EQUATOR_U[7:9]])
    y1 = np.concatenate(
        [X2 + [shift, 0, 0], np.zeros(3), [HALF_PI + lower, HALF_PI, HALF_PI + lower, -HALF_PI]]
    )
    t1 = np.array([move_time] * 6 + [0.0] * 4)
    ref = Quintic.make(y0, y1, 0.0, t1)
    return Task(
        "grasp_adaptation",
        OUTPUT_II,
        x0,
        ref,
        T,
        "contacts rolled below the equator while the object moves sideways",
    )
