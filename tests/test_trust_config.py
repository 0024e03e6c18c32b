"""Issue 10, classes 13 and 15 (defaults) and the CLI side of classes 1 and 9.

Every bad value is rejected by ``load_config`` (a ConfigError naming the key and the valid
range; CLI exit status 2, nothing written); a run that fails its checks exits 1 with one
line naming the time, the residual and the cause.
"""

from __future__ import annotations

import inspect
import logging

import pytest

from casroll.base.defaults import DEFAULTS as REGISTRY
from casroll.cli.driver import main
from casroll.control.law import Gains, Tracker
from casroll.model.system import paper_system
from casroll.scenario.config import DEFAULTS, ConfigError, load_config
from casroll.scenario.tasks import centering_task, grasp_adaptation_task
from casroll.sim.checks import Tolerances
from casroll.sim.simulator import Simulator


@pytest.mark.parametrize(
    ("override", "match"),
    [
        ("model.gravity=[0, 0, nan]", r"model.gravity: every entry must be a finite number"),
        ("model.gravity=[0, 0, inf]", r"model.gravity: every entry must be a finite number"),
        ("centering.offset1=[nan, 0.0]", r"centering.offset1: every entry must be a finite"),
        ("model.object_size=[inf]", r"model.object_size: every entry must be a finite"),
        ("control.mu=nan", r"control.mu: expected a value like 0.5"),
        (
            "model.object=torus",
            r"model.object = 'torus' cannot be used by the centering and grasp_adaptation "
            r"tasks: .*usable object types: sphere, ellipsoid",
        ),
        ("model.object=cylinder", r"usable object types: sphere, ellipsoid"),
        ("model.effector=sphere", r"usable effector types: plane, cylinder, torus"),
        ("simulate.every=0", r"every must be a positive integer"),
        ("simulate.T=0.0005", r"shorter than one step"),
        ("simulate.T=1.0005", r"not a whole number of steps"),
        ("control.settling_time=0.002", r"RK4 is unstable on the error dynamics"),
        ("checks.gap=0", r"checks.gap must be positive"),
        ("control.fn_min=-1", r"control.fn_min must be >= 0"),
        ("control.cone_margin=1.5", r"control.cone_margin must be in \(0, 1\]"),
        ("grasp_adaptation.move_time=-1", r"grasp_adaptation.move_time must be >= 0"),
        ("centering.offset1=[0.3, 0.0]", r"puts the contact off the effector's plate"),
    ],
)
def test_bad_values_are_rejected_at_validation(override, match):
    with pytest.raises(ConfigError, match=match):
        load_config(overrides=[override])


def test_torus_for_a_task_free_config_is_allowed():
    cfg = load_config(overrides=["model.object=torus", "model.object_size=[0.3, 0.1]"], tasks=())
    assert cfg["model"]["object"] == "torus"


def test_cli_bad_model_exits_2_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "run"
    rc = main(["simulate", "centering", "--set", "model.object=torus", "--out", str(out), "-q"])
    assert rc == 2
    assert not out.exists()
    err = " ".join(capsys.readouterr().err.split())  # the console wraps long lines
    assert "usable object types: sphere, ellipsoid" in err and "Traceback" not in err


def test_cli_run_that_fails_its_checks_exits_1(tmp_path, capsys):
    """The issue's command: settling time 5 ms, T = 0.5 s, every = 1 used to exit 0 with
    a 1.4 mm gap and 0.32 m/s slip."""
    rc = main(
        [
            "simulate",
            "centering",
            "--set",
            "control.settling_time=0.005",
            "--set",
            "simulate.T=0.5",
            "--set",
            "simulate.every=1",
            "--no-figures",
            "--out",
            str(tmp_path / "run"),
            "-q",
        ]
    )
    assert rc == 1
    err = " ".join(capsys.readouterr().err.split())
    assert "error: contact constraints violated at t = 0.001 s: slip" in err
    assert "Likely cause: the time step dt = 0.001 s is too large for the gains" in err
    assert "Traceback" not in err
    assert not (tmp_path / "run" / "centering.npz").exists()


def test_one_home_for_the_defaults():
    """config.DEFAULTS is the registry, and the library's signatures read it."""
    assert DEFAULTS is REGISTRY
    c, s, m = REGISTRY["control"], REGISTRY["simulate"], REGISTRY["model"]
    p = inspect.signature(Tracker.params).parameters
    assert (p["fn_min"].default, p["mu"].default, p["cone_margin"].default) == (
        c["fn_min"],
        c["mu"],
        c["cone_margin"],
    )
    assert (Gains().zeta, Gains().settling_time) == (c["zeta"], c["settling_time"])
    sim = inspect.signature(Simulator.run).parameters
    assert (sim["method"].default, sim["every"].default) == (s["method"], s["every"])
    assert inspect.signature(Simulator).parameters["dt"].default == s["dt"]
    assert Tolerances().as_dict() == REGISTRY["checks"]
    sys_ = paper_system()
    assert sys_.obj.params["radius"] == m["object_size"][0]
    assert sys_.obj_body.mass == m["object_mass"] and sys_.arm1.body.mass == m["effector_mass"]
    assert list(sys_.gravity) == m["gravity"]
    cen = inspect.signature(centering_task).parameters
    assert list(cen["offset1"].default) == REGISTRY["centering"]["offset1"]
    assert cen["lift"].default == REGISTRY["centering"]["lift"]
    assert cen["T"].default == s["T"]
    gra = inspect.signature(grasp_adaptation_task).parameters
    assert gra["lower"].default == REGISTRY["grasp_adaptation"]["lower"]
    # ... and the codegen, the planner and the plots (mu: the real friction coefficient).
    from casroll import codegen, plots
    from ocp import compare, problem

    dt_codegen, steps = codegen.DEFAULT_DT, codegen.DEFAULT_STEPS
    assert (dt_codegen, steps * dt_codegen) == (s["dt"], s["T"])
    assert inspect.signature(plots.summarize).parameters["mu"].default == c["mu"]
    assert inspect.signature(compare.plan_reference).parameters["dt"].default == s["dt"]
    gp = inspect.signature(problem.grasp_adaptation_problem).parameters
    assert (gp["mu"].default, gp["fn_min"].default) == (c["mu"], c["fn_min"])
    assert gp["N"].default == REGISTRY["plan"]["N"]


def test_coarse_step_warns_at_the_run_not_at_validation(caplog):
    with caplog.at_level(logging.WARNING, logger="casroll"):
        load_config(overrides=["control.settling_time=0.01"])  # |lambda| dt = 0.6
    assert not caplog.records


def test_sampled_data_with_cvodes_is_bad_input(tmp_path, capsys):
    """A control rate (sampled data) with CVODES is a configuration conflict: refused at
    validation (exit 2, nothing written), not after the run started (it was exit 1 with
    an INCOMPLETE folder)."""
    sets = ["simulate.method=cvodes", "simulate.control_rate=500"]
    with pytest.raises(ConfigError, match=r"control_rate = 500 Hz .* needs simulate.method"):
        load_config(overrides=sets)
    out = tmp_path / "run"
    args = ["simulate", "centering", "--out", str(out)]
    for s in sets:
        args += ["--set", s]
    assert main(args) == 2
    assert "needs simulate.method = 'rk4'" in capsys.readouterr().err
    assert not out.exists()
