"""Two K-contact tasks: three fingertips rolling a ball to a new orientation, and two
plates rolling a ball on a table.

* :func:`three_finger_task`: three fingertip spheres (free effectors) 120 degrees apart
  below the ball's equator hold it against gravity; the ball turns from ``Phi2 = 0`` to
  ``rotation`` (roll-pitch-yaw, a quintic in time) about its fixed centre while every
  contact stays at its world position, so the contact points move on the ball (and on
  the fingertips): the fingertips roll on it. Output: the object's pose and the contact
  points on the object (:func:`~casroll.control.multi_law.contact_output` ``"obj"``),
  their references in closed form (the ball chart's coordinates of the fixed world
  contact directions in the turning ball's frame).
* :func:`table_task`: two free plates on the ball's +-y sides, the ball resting on a
  fixed table (three contacts, one :class:`~casroll.model.multi.FixedSupport`); the ball
  rolls on the table along a straight line ``shift`` (a quintic), the plates' contact
  points fixed on them (output ``"eff"``: where the ball touches the table and the
  plates' contact points). The ball's final orientation is then a rotation by
  ``|shift| / R`` about ``z x shift`` (rolling without slip or spin on the plane): the
  closed form the tests check against.

Each returns a :class:`MultiTask` (the system, the tracker, the reference Function, the
initial state, the law parameters and the final time).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from casroll.control.law import Gains
from casroll.control.multi_law import MultiTracker, contact_output
from casroll.model import solids
from casroll.model.effector import RigidEffector
from casroll.model.geometry import Plane, Sphere
from casroll.model.multi import ContactSpec, FixedSupport, MultiContactSystem
from casroll.model.rigid import RigidBody, rot_rpy
from casroll.sim.multi_sim import reference_function

__all__ = ["MultiTask", "smooth_step", "table_task", "three_finger_task"]


@dataclass(frozen=True, eq=False)
class MultiTask:
    """A K-contact task: ``tracker`` (its system and output), ``reference`` (``t -> (yd,
    yd_dot, yd_ddot)``), the initial state ``x0``, the law's ``params``, the run's
    ``t_final`` [s] and the goal ``X2``/``Phi2`` of the object (``Phi2_goal`` None where
    the task does not set it)."""

    name: str
    tracker: MultiTracker
    reference: ca.Function
    x0: np.ndarray
    params: np.ndarray
    t_final: float
    X2_goal: np.ndarray
    Phi2_goal: np.ndarray | None

    @property
    def system(self) -> MultiContactSystem:
        return self.tracker.system


def smooth_step(t, duration: float):
    """The quintic ``10 s^3 - 15 s^4 + 6 s^5`` of ``s = t / duration`` clipped to [0, 1]
    (SX or a number): 0 to 1 with zero velocity and acceleration at both ends."""
    s = ca.fmin(ca.fmax(t / duration, 0), 1)
    return s**3 * (10 - 15 * s + 6 * s**2)


def _sphere_chart(d):
    """The ball chart's ``(u, v)`` of a body-frame direction ``d`` (SX or numpy): ``u``
    the polar angle from the body z axis, ``v`` the azimuth."""
    n = ca.norm_2(d)
    return ca.vertcat(ca.acos(d[2] / n), ca.atan2(d[1], d[0]))


def three_finger_task(
    rotation=(0.2, -0.15, 0.35),
    duration: float = 1.0,
    t_final: float = 1.5,
    elevation: float = -0.5,
    radius: float = 0.05,
    mass: float = 0.3,
    tip_radius: float = 0.025,
    tip_mass: float = 0.05,
    mu: float = 1.0,
    fn_min: float = 0.5,
    solver: str = "daqp",
) -> MultiTask:
    """Three fingertips roll a ball to the orientation ``rotation`` (module docstring).

    The fingertips are spheres of radius ``tip_radius`` [m] and mass ``tip_mass`` [kg] at
    azimuths 90, 210 and 330 degrees and ``elevation`` [rad] (negative: below the
    equator) on a ball of ``radius`` [m] and ``mass`` [kg] centred at (0, 0, 0.3) m, each
    contact at its fingertip's chart equator; friction ``mu`` at every contact.
    """
    ball = Sphere(radius)
    tip = RigidBody.solid_sphere(tip_mass, tip_radius)
    specs = tuple(
        ContactSpec(Sphere(tip_radius), RigidEffector(tip, f"finger {k + 1}"), mu) for k in range(3)
    )
    system = MultiContactSystem(ball, solids.object_body(ball, mass), specs, name="fingers3")
    tracker = MultiTracker(system, contact_output(system, "obj"), solver=solver)
    X2 = np.array([0.0, 0.0, 0.3])
    ce, se = math.cos(elevation), math.sin(elevation)
    dirs = [
        np.array([math.cos(a) * ce, math.sin(a) * ce, se])
        for a in (math.pi / 2, math.pi / 2 + 2 * math.pi / 3, math.pi / 2 + 4 * math.pi / 3)
    ]
    goal = np.asarray(rotation, float).reshape(3)

    def expr(t):
        P = smooth_step(t, duration) * ca.DM(goal)
        R = rot_rpy(P)
        parts = [ca.DM(X2), P]
        parts += [_sphere_chart(R.T @ ca.DM(d)) for d in dirs]
        return ca.vertcat(*parts)

    ref = reference_function("fingers3_reference", tracker.ny, expr)
    Uc = []
    for d in dirs:
        uv = np.array(_sphere_chart(ca.DM(d)), float).ravel()
        Uc.append([math.pi / 2, 0.0, uv[0], uv[1], 0.0])
    x0 = system.consistent_state(X2, np.zeros(3), Uc)
    params = tracker.params(Gains(), fn_min=fn_min)
    return MultiTask("three_finger", tracker, ref, x0, params, t_final, X2, goal)


def table_task(
    shift=(0.06, 0.02),
    duration: float = 1.0,
    t_final: float = 1.5,
    radius: float = 0.1,
    mass: float = 1.0,
    plate_mass: float = 0.3,
    mu_table: float = 0.8,
    mu_plates: float = 0.6,
    fn_min: float = 1.0,
    solver: str = "daqp",
) -> MultiTask:
    """Two plates roll a ball on a table by ``shift`` [m] (x, y) (module docstring).

    Plates of ``plate_mass`` [kg] (0.1 x 0.1 x 0.01 m) touch the ball of ``radius`` [m]
    and ``mass`` [kg] at its +-y sides at their centres; the table is the plane z = 0.
    """
    ball = Sphere(radius)
    plate = solids.effector_body(Plane(), plate_mass, (0.1, 0.1, 0.01))
    specs = (
        ContactSpec(Plane(), FixedSupport(name="table"), mu_table),
        ContactSpec(Plane(), RigidEffector(plate, "plate 1"), mu_plates),
        ContactSpec(Plane(), RigidEffector(plate, "plate 2"), mu_plates),
    )
    system = MultiContactSystem(ball, solids.object_body(ball, mass), specs, name="table3")
    tracker = MultiTracker(system, contact_output(system, "eff"), solver=solver)
    shift = np.asarray(shift, float).reshape(2)
    # The ball's chart poles along world +-x (roll and yaw pi/2): far from the table's
    # contact below it and from the plates' at its +-y sides.
    Phi0 = np.array([math.pi / 2, 0.0, math.pi / 2])
    R0 = np.array(rot_rpy(ca.DM(Phi0)), float)
    Uc = []
    for d, psi in (((0, 0, -1), 0.0), ((0, 1, 0), 0.0), ((0, -1, 0), 0.0)):
        uv = np.array(_sphere_chart(ca.DM(R0.T @ np.array(d, float))), float).ravel()
        Uc.append([0.0, 0.0, uv[0], uv[1], psi])
    x0 = system.consistent_state(None, Phi0, Uc)
    L = system.layout
    y0 = np.array(tracker.output_fn(x0)[0], float).ravel()

    def expr(t):
        y = ca.DM(y0)
        return y + smooth_step(t, duration) * ca.DM(np.r_[shift, np.zeros(4)])

    ref = reference_function("table3_reference", tracker.ny, expr)
    params = tracker.params(Gains(), fn_min=fn_min)
    X2_goal = np.array(x0[L.x["X2"]]) + np.r_[shift, 0.0]
    axis = np.cross([0.0, 0.0, 1.0], np.r_[shift, 0.0])
    angle = float(np.linalg.norm(shift)) / radius
    Phi_goal = _rpy_of(_axis_angle(axis / np.linalg.norm(axis), angle) @ R0)
    return MultiTask("table", tracker, ref, x0, params, t_final, X2_goal, Phi_goal)


def _axis_angle(e: np.ndarray, angle: float) -> np.ndarray:
    """Rotation by ``angle`` about the unit axis ``e`` (Rodrigues)."""
    E = np.array([[0, -e[2], e[1]], [e[2], 0, -e[0]], [-e[1], e[0], 0]])
    return np.eye(3) + math.sin(angle) * E + (1 - math.cos(angle)) * E @ E


def _rpy_of(R: np.ndarray) -> np.ndarray:
    """Roll-pitch-yaw of ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (pitch inside +-pi/2)."""
    return np.array(
        [
            math.atan2(R[2, 1], R[2, 2]),
            -math.asin(max(-1.0, min(1.0, R[2, 0]))),
            math.atan2(R[1, 0], R[0, 0]),
        ]
    )
