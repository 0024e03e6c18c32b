"""Bad URDFs and unreachable scenes given through a scene file: one line naming the file,
the element and the fix; the CLI exits 2 and leaves nothing.

Each case edits a copy of the shipped UR5 URDF (or the shipped ur5 scene) the way a user
might get it wrong; the load-time ones are read by ``load_config`` in-process (what every
command does before any folder exists), and two go through the CLI as a subprocess: a
floating joint (refused when the config is read) and a base too far for the IK to reach
the task's start (refused when the task's initial state is built: it used to exit 1 and
keep a results folder marked INCOMPLETE, its message quoting a joint 9e9 rad from its
limit after diverging Newton steps).
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

pytest.importorskip("adam")

from casroll.arms.spec import scene_text
from casroll.arms.urdf import data_file
from casroll.base.errors import ConfigError
from casroll.base.files import InputError
from casroll.model.states import StartUnreachableError
from casroll.scenario.config import build_system, load_config
from casroll.scenario.tasks import centering_task

UR5 = data_file("ur5_robot.urdf").read_text()


def _element(tag: str, name: str, edit) -> str:
    """The UR5 URDF with ``edit`` applied to the text of its ``<tag name=NAME>`` element."""
    pat = re.compile(rf'<{tag} name="{name}".*?</{tag}>', re.S)
    out = pat.sub(lambda m: edit(m.group(0)), UR5, count=1)
    assert out != UR5, (tag, name)
    return out


CASES = {
    "missing_file": (
        None,
        r"^model\.arm1\.urdf: .*arm\.urdf is not a file .*give the URDF's path relative to "
        r"the config file",
    ),
    "bad_xml": (
        UR5[: len(UR5) // 2],
        r"^model\.arm1\.urdf: URDF file .*arm\.urdf is not valid XML: ",
    ),
    "prismatic": (
        _element("joint", "elbow_joint", lambda s: s.replace('"revolute"', '"prismatic"')),
        r"^model\.arm1\.urdf: URDF file .*arm\.urdf: joint 'elbow_joint' on the chain .* is "
        r"prismatic; only revolute, continuous and fixed joints are supported",
    ),
    "floating": (
        _element("joint", "elbow_joint", lambda s: s.replace('"revolute"', '"floating"')),
        r"^model\.arm1\.urdf: URDF file .*arm\.urdf: joint 'elbow_joint' .* is floating; .*"
        r"start the chain \(root\) after it",
    ),
    "missing_link": (
        re.sub(r'<link name="forearm_link">.*?</link>', "", UR5, count=1, flags=re.S),
        r"^model\.arm1\.urdf: URDF file .*arm\.urdf: joint '\w+' names the parent link "
        r"'forearm_link', which the file does not declare; add <link name='forearm_link'>",
    ),
    "negative_inertia": (
        _element("link", "forearm_link", lambda s: re.sub(r'ixx="', 'ixx="-', s, count=1)),
        r"^model\.arm1\.urdf: URDF file .*arm\.urdf: link 'forearm_link': <inertia> .* must "
        r"be positive definite .*; fix the link's <inertial>",
    ),
    "zero_mass_with_inertia": (
        _element(
            "link", "forearm_link", lambda s: re.sub(r'<mass value="[^"]+"', '<mass value="0"', s)
        ),
        r"^model\.arm1\.urdf: URDF file .*arm\.urdf: link 'forearm_link': mass 0 with a "
        r"nonzero <inertia>",
    ),
    "lower_above_upper": (
        _element(
            "joint",
            "elbow_joint",
            lambda s: re.sub(r'lower="([-0-9.]+)" upper="([-0-9.]+)"', r'lower="\2" upper="\1"', s),
        ),
        r"^model\.arm1\.urdf: URDF file .*arm\.urdf: joint 'elbow_joint' <limit>: the lower "
        r"limit 3\.14159 rad is above the upper limit -3\.14159 rad, .*swap them if reversed\), "
        r"or \[model\.arm1\.joint_limits\] elbow_joint = \[lower, upper\] to override the file",
    ),
}


def _scene(tmp_path: Path, urdf_text: str | None, **replace) -> Path:
    """The shipped ur5 scene with arm 1 read from ``arm.urdf`` beside it."""
    if urdf_text is not None:
        (tmp_path / "arm.urdf").write_text(urdf_text)
    text = scene_text("ur5").replace('"casroll:ur5_robot.urdf"', '"arm.urdf"', 1)
    for old, new in replace.items():
        assert text.count(old) >= 1, old
        text = text.replace(old, new, 1)
    f = tmp_path / "scene.toml"
    f.write_text(text)
    return f


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_bad_urdf_in_a_scene_is_one_line_naming_file_element_and_fix(tmp_path, case):
    text, message = CASES[case]
    with pytest.raises(ConfigError, match=message) as err:
        load_config(_scene(tmp_path, text))
    assert "\n" not in str(err.value)


def test_a_tip_off_the_chain_is_named(tmp_path):
    f = _scene(tmp_path, UR5, **{'tip = "tool0"': 'tip = "world"'})
    with pytest.raises(
        ConfigError,
        match=r"^model\.arm1\.tip: URDF file .*arm\.urdf: link "
        r"'world' is not below 'base_link'",
    ) as err:
        load_config(f)
    assert "\n" not in str(err.value)


def test_an_unreachable_start_is_bad_input_naming_the_arm_and_the_fix(tmp_path):
    """The base 3 m away: the IK's residual and the nearest joint limit are sensible numbers
    (the joint angles stay within their limits), and the error is bad input."""
    f = _scene(
        tmp_path, UR5, **{"base_position = [0.0, 0.8, 0.5]": "base_position = [0.0, 3.0, 0.5]"}
    )
    system = build_system(load_config(f))
    with pytest.raises(StartUnreachableError) as err:
        centering_task(system)
    msg = str(err.value)
    assert isinstance(err.value, InputError) and "\n" not in msg
    m = re.search(
        r"^arm 1: arm 'ur5_1' \(URDF file arm\.urdf, base_link -> tool0\) cannot reach the "
        r"effector pose .*: IK residual ([0-9.]+) m in position, .*nearest joint limit: \w+ "
        r"([0-9.e+-]+) rad from its (lower|upper) limit .*Move the arm's base "
        r"\(base_position\) nearer the pose",
        msg,
    )
    assert m, msg
    assert 1.5 < float(m.group(1)) < 2.5  # ~3 m away, minus the UR5's ~0.9 m reach
    assert 0 <= float(m.group(2)) <= 2 * 3.15  # a joint angle within its limits


@pytest.mark.parametrize("case", ["floating", "unreachable"])
def test_cli_exits_2_with_one_line_and_leaves_nothing(tmp_path, case):
    from cli_run import run_cli

    if case == "floating":
        f = _scene(tmp_path, CASES["floating"][0])
        expect = "joint 'elbow_joint'"
    else:
        far = {"base_position = [0.0, 0.8, 0.5]": "base_position = [0.0, 3.0, 0.5]"}
        f = _scene(tmp_path, UR5, **far)
        expect = "cannot reach the effector pose"
    out = tmp_path / "out"
    r = run_cli(["simulate", "centering", "--config", f, "--out", out], tmp_path)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("casroll: error: ") and expect in lines[0]
    assert not out.exists()
    runs = tmp_path / "casroll-runs"
    assert not runs.exists() or not any(runs.iterdir())
