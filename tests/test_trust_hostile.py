"""Issue 10: further hostile-but-realistic inputs on the model/simulation side (found while
trying them; each failed or misled before its fix). docs/bad_input_core.md lists them."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest

import casroll as cr
from casroll.control.law import OUTPUT_I, Tracker
from casroll.control.references import Quintic
from casroll.scenario.tasks import START_X2, centering_task, grasp_adaptation_task
from casroll.sim.simulator import SimulationError, Simulator, Tolerances


@pytest.fixture(scope="module")
def setup():
    system = cr.paper_system()
    task = centering_task(system)
    return system, task, Simulator(Tracker(system, task.output))


def test_contact_off_the_plate_at_the_start_warns(setup, caplog):
    """Used to run silently with the contact 0.3 m out on a 0.2 m plate (the config refuses
    such an offset; the API refuses it too -- tests/test_trust2_plate.py -- and only warns
    with the opt-out plate_overhang = inf, as the plane itself stays regular)."""
    system, _, sim = setup
    task = centering_task(system, offset1=(0.3, 0.0))
    sim = Simulator(sim.tracker, tolerances=Tolerances(plate_overhang=math.inf))
    with caplog.at_level(logging.WARNING, logger="casroll"):
        res = sim.run(task.x0, task.reference, 0.05)
    assert any(
        "U1 (effector 1) at the initial state: (u, v) = (0.3, 0) is outside the domain "
        "((-0.1, 0.1), (-0.1, 0.1))" in r.getMessage()
        for r in caplog.records
    )
    assert res.meta["warnings"] == [
        {"contact": "U1 (effector 1)", "t": 0.0, "event": "left the plate"}
    ]


def test_contact_rolling_off_the_plate_warns_with_the_time(setup, caplog):
    """lower = 1.2 rolls the ball 0.12 m along the 0.2 m plate: past its edge at 0.18 s
    (an error by default, tests/test_trust2_plate.py; a warning with the opt-out)."""
    system = setup[0]
    task = grasp_adaptation_task(system, lower=1.2)
    sim = Simulator(Tracker(system, task.output), tolerances=Tolerances(plate_overhang=math.inf))
    with caplog.at_level(logging.WARNING, logger="casroll"):
        res = sim.run(task.x0, task.reference, 0.4)
    msgs = [r.getMessage() for r in caplog.records if "left at" in r.getMessage()]
    assert len(msgs) == 2  # once per contact
    assert "U1 (effector 1) left at t = 0.18" in msgs[0]
    assert [w["contact"] for w in res.meta["warnings"]] == ["U1 (effector 1)", "U3 (effector 2)"]


def test_object_chart_outside_its_domain_is_refused(setup):
    """u2 < 0 on the sphere chart is a regular point whose normal points into the ball."""
    system, task, sim = setup
    x0 = system.consistent_state(
        START_X2,
        np.zeros(3),
        [0.04, -0.03, -math.pi / 2, -math.pi / 2, math.pi / 2],
        [-0.03, 0.04, math.pi / 2, -math.pi / 2, -math.pi / 2],
    )
    with pytest.raises(ValueError, match=r"U2 \(object, contact 1\) at the initial state.*outside"):
        sim.run(x0, task.reference, 0.1)


def test_both_contacts_at_one_point_is_refused(setup):
    system, task, sim = setup
    x0 = system.consistent_state(
        START_X2,
        np.zeros(3),
        [0.0, 0.0, math.pi / 2, math.pi / 2, math.pi / 2],
        [0.0, 0.0, math.pi / 2, math.pi / 2, -math.pi / 2],
    )
    with pytest.raises(ValueError, match="both contacts are at the same point"):
        sim.run(x0, task.reference, 0.1)


def test_half_a_turn_warns_a_whole_turn_refuses(setup, caplog):
    _, task, sim = setup
    ref = task.reference
    for extra, refused in ((4.0, False), (2 * math.pi, True)):
        goal = np.array(ref.goal)
        goal[5] += extra
        r = Quintic.make(np.array(ref.start), goal, 0.0, 0.0)  # a yaw step
        if refused:
            with pytest.raises(ValueError, match=r"yaw2 .*\(1 turns\).* round 1 time"):
                sim.run(task.x0, r, 0.05)
        else:
            with caplog.at_level(logging.WARNING, logger="casroll"):
                sim.run(task.x0, r, 0.05)
            assert any("long way round" in rec.getMessage() for rec in caplog.records)


def test_a_tiny_ball_names_the_fast_motion():
    """A 0.1 mm ball rolled 4 cm turns ~400 rad: the residual error says what moves fast."""
    system = cr.paper_system(radius=1e-4)
    task = centering_task(system)
    with pytest.raises(SimulationError, match=r"Likely cause: a motion too fast for the step"):
        Simulator(Tracker(system, OUTPUT_I)).run(task.x0, task.reference, 0.3)


def test_huge_results_are_refused_before_the_run(setup):
    _, task, sim = setup
    with pytest.raises(ValueError, match=r"would store 1e\+07 states .*every >= 51"):
        sim.run(task.x0, task.reference, 1e5)


def test_a_float32_step_is_fine(setup):
    _, task, sim = setup
    res = Simulator(sim.tracker, dt=np.float32(1e-3)).run(task.x0, task.reference, 0.1)
    assert res.t[-1] == pytest.approx(0.1, rel=1e-6)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"name": "my model"}, r"name 'my model' is not usable as a Function name"),
        ({"object_mass": "2"}, r"object_mass must be a finite number > 0, got '2'"),
        ({"effector_mass": math.nan}, r"effector_mass must be a finite number > 0"),
        ({"radius": -0.1}, r"radius must be a finite number > 0"),
    ],
)
def test_paper_system_arguments_are_validated(kw, match):
    with pytest.raises(ValueError, match=match):
        cr.paper_system(**kw)


def test_simulator_arguments_are_typed(setup):
    _, task, sim = setup
    with pytest.raises(ValueError, match="plant must be a TwoArmSystem"):
        Simulator(sim.tracker, plant="heavier")
    with pytest.raises(ValueError, match="tracker must be a Tracker"):
        Simulator("tracker")
    with pytest.raises(ValueError, match=r"tolerances must be a casroll\.sim\.checks\.Tolerances"):
        Simulator(sim.tracker, tolerances={"gap": 1e-6})
    with pytest.raises(
        ValueError, match=r"reference must be a casroll\.control\.references\.Quintic"
    ):
        sim.run(task.x0, np.zeros(10), 0.1)
    with pytest.raises(ValueError, match=r"reference has non-finite entries"):
        sim.run(task.x0, Quintic.make(np.full(10, np.nan), np.zeros(10)), 0.1)
    with pytest.raises(ValueError, match=r"x0 must be 38 numbers"):
        sim.run(["a"] * 38, task.reference, 0.1)
    with pytest.raises(ValueError, match="gains must be a Gains"):
        Tracker.params(gains="fast")
