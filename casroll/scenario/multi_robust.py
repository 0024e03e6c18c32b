"""The K-contact robustness scenario: three fingertips turning a ball on a wrong model.

:func:`~casroll.scenario.multi_tasks.three_finger_task` run on the true plant
(:class:`casroll.mpc.multi_plant.MultiTruePlant`, sampled-data control at 1 kHz, inputs held)
with what a real hand adds, as the two-contact scenario (:mod:`ocp.robustness`) has it:

* the model's object mass (0.24 kg) ``mass_error`` (20 %) below the true one (0.3 kg);
* the true friction coefficients ``friction_error`` (10 %) below the model's;
* a push of ``push`` N (default 2 N sideways) on the ball for 50 ms at t = 0.5 s;
* measurement noise (contact points 0.1 mm along their surfaces, object 0.2 mm / 0.2 mrad).

Controllers (:func:`make_controller`): ``"law"`` the plain K-contact law (design cone
``cone_margin`` 0.9 of the model's mu, as the task's); ``"law+integral"`` with integral
action on the outputs; ``"mpc"`` the K-contact MPC (:class:`casroll.mpc.multi.MultiMpcController`:
design cone ``design`` 0.5 of the model's mu with a ``margin`` in newtons, input bounds,
integral action); ``"law+integral, design cone"`` the ablation (the law with integral
action and the MPC's design cone, no QP). Each row is judged with the TRUE mu at every RK4
node (:meth:`casroll.mpc.multi_plant.MultiEpisode.summary`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace

import numpy as np

from casroll.control.law import Gains
from casroll.model.rigid import RigidBody
from casroll.mpc.multi import (
    MultiIntegralAction,
    MultiLawController,
    MultiMpcController,
    MultiMpcQP,
)
from casroll.mpc.multi_plant import MultiTruePlant, run_multi_episode
from casroll.mpc.plant import MeasurementNoise, Push
from casroll.scenario.multi_tasks import MultiTask, three_finger_task

__all__ = ["CONTROLLERS", "MultiScenario", "make_controller", "run_multi_scenario", "with_draw"]

#: The controllers a scenario runs (:func:`make_controller`).
CONTROLLERS = ("law", "law+integral", "law+integral, design cone", "mpc")


@dataclass(frozen=True)
class MultiScenario:
    """The scenario's settings (module docstring); every field checked on construction
    (``ValueError`` naming the field)."""

    mass_error: float = 0.2  # the model's mass = (1 - mass_error) * true mass
    friction_error: float = 0.1  # true mu = (1 - friction_error) * model mu
    push: tuple = (2.0, 0.0, 0.0)  # N, world axes
    push_start: float = 0.5  # s
    push_duration: float = 0.05  # s
    noise_contact: float = 0.1e-3  # m
    noise_position: float = 0.2e-3  # m
    noise_angle: float = 0.2e-3  # rad
    seed: int = 1
    T: float = 1.5  # s
    period: float = 1e-3  # s
    substeps: int = 2
    model_mass: float = 0.24  # kg; the true mass is model_mass / (1 - mass_error)
    design: float = 0.5  # the MPC's design cone, fraction of the model's mu
    margin: float = 0.1  # N, inside every pyramid face
    fn_min: float = 0.5  # N
    integral_time: float = 0.2  # s
    integral_limit: float = 5.0  # output acceleration units
    tau_max: tuple = (10.0, 10.0, 10.0, 1.0, 1.0, 1.0)  # per fingertip: N, N m
    N: int = 10
    h: float = 0.01
    controllers: tuple = ("law", "law+integral", "mpc")
    compiled: bool | None = None

    def __post_init__(self) -> None:
        def number(name, lo=None, hi=None, lo_open=False):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"MultiScenario: {name} must be a finite number, got {v!r}")
            if lo is not None and (v <= lo if lo_open else v < lo):
                raise ValueError(
                    f"MultiScenario: {name} must be {'>' if lo_open else '>='} {lo}, got {v!r}"
                )
            if hi is not None and v >= hi:
                raise ValueError(f"MultiScenario: {name} must be < {hi}, got {v!r}")

        number("mass_error", -1.0, 1.0, lo_open=True)
        number("friction_error", 0.0, 1.0)
        for name in ("push_start", "push_duration", "noise_contact", "noise_position"):
            number(name, 0.0)
        number("noise_angle", 0.0)
        for name in ("T", "period", "model_mass", "h", "integral_time", "integral_limit"):
            number(name, 0.0, lo_open=True)
        number("design", 0.0, lo_open=True)
        if self.design > 1:
            raise ValueError(f"MultiScenario: design must be <= 1, got {self.design!r}")
        number("margin", 0.0)
        number("fn_min", 0.0)
        p = np.asarray(self.push, float) if _numbers(self.push) else None
        if p is None or p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f"MultiScenario: push must be 3 finite numbers [N], got {self.push!r}")
        t = np.asarray(self.tau_max, float) if _numbers(self.tau_max) else None
        if t is None or t.shape != (6,) or not np.all(t > 0):
            raise ValueError(
                f"MultiScenario: tau_max must be 6 positive numbers (a fingertip's force [N] "
                f"and torque [N m] bounds), got {self.tau_max!r}"
            )
        for name in ("seed", "substeps", "N"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < (0 if name == "seed" else 1):
                raise ValueError(f"MultiScenario: {name} must be an integer >= 1, got {v!r}")
        bad = [c for c in self.controllers if c not in CONTROLLERS]
        if bad or not self.controllers:
            raise ValueError(
                f"MultiScenario: controllers must be some of {CONTROLLERS}, got "
                f"{list(self.controllers)!r}"
            )
        n = round(self.T / self.period)
        if abs(n * self.period - self.T) > 1e-9 * self.T:
            raise ValueError(
                f"MultiScenario: T = {self.T} s is not a whole number of periods {self.period} s"
            )

    def tasks(self) -> tuple[MultiTask, MultiTask]:
        """``(model, true)``: the task on the model's mass and on the true one (the model
        fixed, so that a family of mass errors shares its compiled controllers)."""
        true = three_finger_task(mass=self.true_mass)
        model = three_finger_task(mass=self.model_mass)
        return model, true

    @property
    def true_mass(self) -> float:
        """The true object's mass [kg]: the model's is ``mass_error`` below it."""
        return self.model_mass / (1 - self.mass_error)

    def mu_true(self, model: MultiTask) -> np.ndarray:
        return (1 - self.friction_error) * np.asarray(model.system.mu, float)


def _numbers(v) -> bool:
    try:
        np.asarray(v, float)
    except (TypeError, ValueError):
        return False
    return True


def make_controller(scn: MultiScenario, model: MultiTask, name: str):
    """The controller ``name`` (:data:`CONTROLLERS`) on the model task."""
    tr = model.tracker
    kp, kd = Gains().vectors(tr.ny)
    integral = MultiIntegralAction.from_time(kp, scn.integral_time, scn.integral_limit)
    mu = np.asarray(model.system.mu, float)
    if name == "law":
        return MultiLawController(tr, model.reference, model.params, compiled=scn.compiled)
    if name == "law+integral":
        return MultiLawController(
            tr, model.reference, model.params, integral=integral, compiled=scn.compiled
        )
    if name == "law+integral, design cone":
        params = tr.params(Gains(), fn_min=scn.fn_min, cone_margin=scn.design)
        return MultiLawController(
            tr, model.reference, params, integral=integral, compiled=scn.compiled
        )
    if name == "mpc":
        qp = MultiMpcQP(
            tr,
            N=scn.N,
            h=scn.h,
            kp=kp,
            kd=kd,
            ki=integral.ki,
            mu=scn.design * mu,
            fn_min=scn.fn_min,
            margin=scn.margin,
            tau_max=list(scn.tau_max) * tr.K,
        )
        return MultiMpcController(qp, model.reference, integral=integral, compiled=scn.compiled)
    raise ValueError(f"make_controller: controller must be one of {CONTROLLERS}, got {name!r}")


def run_multi_scenario(
    scn: MultiScenario,
    model: MultiTask | None = None,
    extra: Mapping[str, Callable] | None = None,
) -> list[dict]:
    """Every controller of ``scn`` on the true plant; one summary row each (the row of
    :meth:`~casroll.mpc.multi_plant.MultiEpisode.summary` plus the scenario's settings).
    ``model`` reuses an already built model task (its tracker's Functions) when it has the
    scenario's model mass; ``extra`` adds rows of controllers made by ``factory(scn,
    model)`` (a layer above: ``ocp.multi_replan.replanning_mpc``)."""
    m, true = scn.tasks()
    if model is not None:
        if not math.isclose(model.system.obj_body.mass, m.system.obj_body.mass, rel_tol=1e-12):
            raise ValueError(
                "run_multi_scenario: the given model task's mass is not the scenario's model "
                f"mass ({model.system.obj_body.mass} vs {m.system.obj_body.mass} kg)"
            )
        m = model
    body: RigidBody = true.system.obj_body
    plant = MultiTruePlant(m.system, scn.period, scn.substeps, body=body, compiled=scn.compiled)
    push = Push(tuple(scn.push), scn.push_start, scn.push_duration)
    noise = MeasurementNoise(scn.noise_contact, scn.noise_position, scn.noise_angle, seed=scn.seed)
    rows = []
    makers = [
        (name, lambda s, mm, name=name: make_controller(s, mm, name)) for name in scn.controllers
    ]
    makers += list((extra or {}).items())
    for name, make in makers:
        ctrl = make(scn, m)
        ep = run_multi_episode(ctrl, plant, true.x0, scn.T, push=push, noise=noise, name=name)
        row = ep.summary(scn.mu_true(m), true.system, true.X2_goal, true.Phi2_goal)
        row["retried_periods"] = int(getattr(ctrl, "retried_steps", 0))
        row.update(
            mass_error=scn.mass_error,
            friction_error=scn.friction_error,
            push_N=list(scn.push),
            seed=scn.seed,
        )
        rows.append(row)
    return rows


def with_draw(scn: MultiScenario, mass_error: float, friction_error: float, push: float):
    """``scn`` with a family draw's mass error, friction error and sideways push [N]."""
    return replace(scn, mass_error=mass_error, friction_error=friction_error, push=(push, 0.0, 0.0))
