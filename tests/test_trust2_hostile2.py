"""Trust, second round, hostile input on this wave's additions (scenes from files, the
MuJoCo loop, the estimator): one test per class that was silent, unclear or crashed before
its fix (``docs/bad_input.md``, "Round two, this wave's additions")."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from cli_run import assert_clean_error, run_cli

from casroll.arms.urdf import URDFArm, URDFError, data_file
from casroll.estimator.ekf import RollingEKF
from casroll.model.system import paper_system
from casroll.scenario.tasks import centering_task


def _ur5_copy(tmp_path: Path, edit) -> Path:
    path = tmp_path / "ur5_edited.urdf"
    path.write_text(edit(data_file("ur5_robot.urdf").read_text()))
    return path


# ------------------------------------------------------- a URDF that names a link twice
def _second_upper_arm(text: str) -> str:
    """A second <link name="upper_arm_link"> with another mass, after the first: a name
    lookup kept the last one, so the arm silently carried 1 kg instead of the first's."""
    copy = (
        '  <link name="upper_arm_link"><inertial><mass value="1.0"/>'
        '<origin xyz="0 0 0.28" rpy="0 0 0"/>'
        '<inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.01"/>'
        "</inertial></link>\n"
    )
    return text.replace("</robot>", copy + "</robot>")


def _second_elbow_joint(text: str) -> str:
    start = text.index('<joint name="elbow_joint"')
    end = text.index("</joint>", start) + len("</joint>")
    dup = text[start:end].replace('<child link="forearm_link"/>', '<child link="extra"/>')
    return text.replace("</robot>", '<link name="extra"/>\n' + dup + "\n</robot>")


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (_second_upper_arm, r"1 link name\(s\) declared more than once: 'upper_arm_link'"),
        (_second_elbow_joint, r"1 joint name\(s\) declared more than once: 'elbow_joint'"),
    ],
)
def test_urdf_name_declared_twice_is_refused(tmp_path, edit, match):
    path = _ur5_copy(tmp_path, edit)
    with pytest.raises(URDFError, match=match) as err:
        URDFArm(path, "tool0").n  # noqa: B018 (parses the chain)
    assert "\n" not in str(err.value)
    assert re.search(r"must be unique", str(err.value))


# ------------------------------------------------- casroll mujoco: bad input is exit 2, early
_MUJOCO = pytest.mark.skipif(
    __import__("importlib").util.find_spec("mujoco") is None, reason="needs casroll[mujoco]"
)


@_MUJOCO
@pytest.mark.parametrize(
    ("args", "fragments"),
    [
        (  # was exit 1 after building the model, an INCOMPLETE folder left, naming no key
            ["--set", "simulate.T=0.02", "--set", "mujoco.control_rate=1"],
            ["simulate.T = 0.02 s must be a whole number", "mujoco.control_rate = 1 s"],
        ),
        (  # was exit 0: the pads repeated their first reading for the whole run
            ["--set", "simulate.T=0.02", "--latency", "0.05"],
            ["mujoco.latency = 0.05 s is not shorter than simulate.T = 0.02 s"],
        ),
        (  # was exit 0: the noise and seed were silently ignored (no estimator)
            ["--set", "simulate.T=0.02", "--true-state", "--tactile-noise", "1e-3", "--seed", "3"],
            ["--tactile-noise, --seed set(s) the tactile pads", "--true-state"],
        ),
    ],
)
def test_mujoco_bad_input_exits_2_and_writes_nothing(tmp_path, args, fragments):
    out = tmp_path / "run"
    p = run_cli(["mujoco", "centering", *args, "--out", out], tmp_path, timeout=300)
    assert p.returncode == 2, p.stderr
    assert_clean_error(p.stderr, *fragments)
    assert not out.exists()


# ---------------------------------------------------------------- the EKF and the pads (API)
@pytest.fixture(scope="module")
def paper():
    system = paper_system()
    return system, centering_task(system).x0


def _started(system, x0):
    ekf = RollingEKF(system, 1e-3)
    ekf.start(x0, np.full(x0.size, 1e-12))
    return ekf


@pytest.mark.parametrize(
    ("call", "match"),
    [
        # was a NaN estimate after predict, silently
        (
            lambda s, x: RollingEKF(s, 1e-3).start(
                np.where(np.arange(x.size) == 0, np.nan, x), np.full(x.size, 1e-12)
            ),
            r"RollingEKF.start: x0 must be 38 finite numbers .* got 38 with 1 non-finite",
        ),
        # were accepted silently
        (
            lambda s, x: RollingEKF(s, 1e-3).start(x[:5], np.zeros(5)),  # index-ok: too short
            r"x0 must be 38 finite numbers \(the system's state\), got 5",
        ),
        (
            lambda s, x: RollingEKF(s, 1e-3).start(x, np.ones(5)),
            r"P0 must be 38 finite variances or a finite 38 x 38 covariance, got shape \(5,\)",
        ),
        (lambda s, x: RollingEKF(s, 1e-3).start(x, -np.ones(x.size)), r"P0 must be a covariance"),
        # was a raw broadcasting error
        (
            lambda s, x: _started(s, x).update(np.zeros(7)),
            r"RollingEKF.update: z must be 44 finite numbers \(measurement_layout\), got 7",
        ),
        # was a multi-line CasADi shape error
        (
            lambda s, x: _started(s, x).predict(np.zeros(3)),
            r"RollingEKF.predict: tau must be 12 finite numbers",
        ),
    ],
)
def test_ekf_inputs_checked_by_name(paper, call, match):
    system, x0 = paper
    with pytest.raises(ValueError, match=match):
        call(system, x0)


def test_ekf_before_start_says_so(paper):
    system, _ = paper
    for call in (lambda k: k.update(np.zeros(44)), lambda k: k.predict(np.zeros(12))):
        with pytest.raises(RuntimeError, match=r"before start\(x0, P0\)"):
            call(RollingEKF(system, 1e-3))  # was a CasADi NotImplementedError on None


@_MUJOCO
@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda s, S, P: P(s, 0.0), r"TactilePads: dt must be MuJoCo's step > 0"),  # /0
        (lambda s, S, P: P(s, 1e-4, S(seed=-1)), r"SensorSettings: seed must be an integer"),
        (lambda s, S, P: P(s, 1e-4, S(seed=1.5)), r"SensorSettings: seed must be an integer"),
    ],
)
def test_tactile_pads_inputs_checked_by_name(paper, make, match):
    from casroll.mujoco.sensors import SensorSettings, TactilePads

    with pytest.raises(ValueError, match=match):
        make(paper[0], SensorSettings, TactilePads)
    TactilePads(paper[0], 1e-4, SensorSettings(seed=np.int64(3)))  # numpy integers are fine


# ------------------------------------------------------ a posture for an arm without one
def test_posture_on_a_six_joint_scene_arm_is_refused():
    """``posture`` weights a redundant arm's self-motion output; on a UR5 it was accepted
    and silently dropped (the run's numbers equal those without it)."""
    from casroll.arms.spec import scene_file
    from casroll.base.errors import ConfigError
    from casroll.scenario.config import load_config

    path = scene_file("ur5")
    with pytest.raises(ConfigError, match=r"^model.arm1.posture: the chain has 6 joints") as e:
        load_config(path, overrides=["model.arm1.posture=[1,1,1,1,1,1]"])
    assert "\n" not in str(e.value)
    load_config(scene_file("panda"))  # a 7-joint arm's posture is still taken
