"""Your own robots (issue 26): identity by content, dropped links, scenes from files."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("adam")

from casroll.arms import scenes
from casroll.arms.urdf import URDFArm, data_file
from casroll.model.identity import model_definition, model_hash
from casroll.model.system import paper_system
from ocp.plan import Plan, PlanModelError

UR5 = data_file("ur5_robot.urdf").read_text()


def _ur5_pair_from(urdf: Path):
    """``scenes.ur5_pair()`` with arm 1 read from ``urdf`` (same base, payload, offset)."""
    a1 = URDFArm(
        urdf,
        tip="tool0",
        root="base_link",
        base_position=(0.0, scenes.UR5_BASE_Y, scenes.UR5_BASE_Z),
        base_rpy=(0.0, 0.0, math.pi / 2),
        payload=scenes.plate(1.0),
        effector_xyz=(0.0, 0.0, scenes.PLATE_THICKNESS),
        home=scenes.UR5_HOME,
        name="ur5_1",
    )
    return paper_system(name="ur5", arm1=a1, arm2=scenes.ur5(-1))


def _plan_for(system) -> Plan:
    """A plan that records ``system`` as its model, as ``ocp.problem`` writes it."""
    e = np.zeros(0)
    meta = {"problem": {"model": model_definition(system), "model_hash": model_hash(system)}}
    return Plan(e, e, e, e, e, e, e, e, e, e, meta=meta)


# ---------------------------------------------------------------- 1. identity by content


def test_editing_a_mass_in_place_changes_the_hash_and_the_plan_is_refused(tmp_path):
    f = tmp_path / "ur5.urdf"
    f.write_text(UR5)
    before = _ur5_pair_from(f)
    assert model_hash(before) == model_hash(scenes.ur5_pair())  # the path is not identity
    plan = _plan_for(before)
    plan.check_model(before)  # the same model passes
    assert 'value="8.393"' in UR5
    f.write_text(UR5.replace('value="8.393"', 'value="25"'))  # upper_arm_link's mass
    after = _ur5_pair_from(f)
    assert model_hash(after) != model_hash(before)
    with pytest.raises(PlanModelError) as err:
        plan.check_model(after)
    msg = str(err.value)
    assert "arm1.links.upper_arm_link.mass: 8.393 (plan) != 25.0 (this model)" in msg
    assert "chain_sha256" not in msg  # the changed entry is named, not only the hash


@pytest.mark.parametrize(
    "old, new, named",
    [
        (
            '<origin rpy="0.0 0.0 0.0" xyz="0.0 0.0 0.089159"/>',
            '<origin rpy="0.0 0.0 0.0" xyz="0.0 0.0 0.09"/>',
            "arm1.joints.shoulder_pan_joint.origin",
        ),
        ('<axis xyz="0 0 1"/>', '<axis xyz="0 0 -1"/>', "arm1.joints.shoulder_pan_joint.axis"),
        ('upper="6.28318530718"', 'upper="3.0"', "arm1.joints.shoulder_pan_joint.limit"),
    ],
)
def test_editing_an_origin_axis_or_limit_is_named(tmp_path, old, new, named):
    assert UR5.count(old) >= 1, old
    f = tmp_path / "ur5.urdf"
    f.write_text(UR5.replace(old, new, 1))
    changes = _plan_for(scenes.ur5_pair()).model_changes(_ur5_pair_from(f))
    assert changes and all(c.startswith(named) for c in changes), changes


def test_a_reformatted_equal_file_has_the_same_hash(tmp_path):
    # Comments, indentation, attribute order, number spelling: the same chain.
    text = UR5.replace("<robot", "<!-- my copy -->\n<robot", 1).replace("  ", "\t")
    text = text.replace('value="8.393"', 'value="8.3930e0"')
    text = text.replace('<axis xyz="0 0 1"/>', '<axis xyz="0.0   0.0  1.000"/>')
    f = tmp_path / "elsewhere" / "reformatted.urdf"
    f.parent.mkdir()
    f.write_text(text)
    assert text != UR5
    assert model_hash(_ur5_pair_from(f)) == model_hash(scenes.ur5_pair())
    assert _ur5_pair_from(f).arm1.definition() == scenes.ur5_pair().arm1.definition()


def test_the_repr_carries_the_chain_hash(tmp_path):
    """The compiled-code cache keys on ``repr(arm)``: an edited file is another key."""
    f = tmp_path / "ur5.urdf"
    f.write_text(UR5.replace('value="8.393"', 'value="25"'))
    a, b = _ur5_pair_from(f).arm1, scenes.ur5(+1)
    assert "chain_sha256=" in repr(a)
    assert repr(a).split("chain_sha256=")[1] != repr(b).split("chain_sha256=")[1]


def test_a_zero_axis_is_refused_by_name(tmp_path):
    f = tmp_path / "ur5.urdf"
    f.write_text(UR5.replace('<axis xyz="0 0 1"/>', '<axis xyz="0 0 0"/>', 1))
    with pytest.raises(ValueError, match=r"joint 'shoulder_pan_joint' has the zero <axis"):
        _ur5_pair_from(f)


# ---------------------------------------------------------------- 2. dropped links


def test_links_off_the_chain_with_mass_are_named_once(tmp_path, caplog):
    f = tmp_path / "panda.urdf"  # a fresh copy: reported once for this model
    f.write_text(data_file("panda.urdf").read_text())
    caplog.set_level(logging.WARNING, logger="casroll.arms.urdf_chain")
    for _ in range(2):
        URDFArm(f, tip="panda_link8", root="panda_link0", payload=scenes.plate(1.0), name="p")
    hits = [r for r in caplog.records if "off the chain" in r.getMessage()]
    assert len(hits) == 1
    msg = hits[0].getMessage()
    for part in ("panda_hand (0.73 kg)", "panda_leftfinger (0.015 kg)", "0.76 kg in all"):
        assert part in msg
    assert "panda_link8" in msg and "payload" in msg


def test_no_warning_when_nothing_with_mass_is_dropped(tmp_path, caplog):
    f = tmp_path / "ur5.urdf"  # ur5's off-chain links (ee_link, base, world) are massless
    f.write_text(UR5)
    caplog.set_level(logging.WARNING, logger="casroll.arms.urdf_chain")
    _ur5_pair_from(f)
    assert not [r for r in caplog.records if "off the chain" in r.getMessage()]


# ---------------------------------------------------------------- 3. scenes from a file

from casroll.arms.spec import ArmSpec, scene_file, scene_text  # noqa: E402
from casroll.base.errors import ConfigError  # noqa: E402
from casroll.scenario.config import build_system, load_config  # noqa: E402


def _dh(q):
    """The UR5's published (standard) DH chain, base -> flange (an independent FK)."""
    d = (0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823)
    a = (0.0, -0.425, -0.39225, 0.0, 0.0, 0.0)
    alpha = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)
    T = np.eye(4)
    for th, di, ai, al in zip(q, d, a, alpha, strict=True):
        ct, st, ca_, sa = math.cos(th), math.sin(th), math.cos(al), math.sin(al)
        T = T @ np.array(
            [
                [ct, -st * ca_, st * sa, ai * ct],
                [st, ct * ca_, -ct * sa, ai * st],
                [0.0, sa, ca_, di],
                [0.0, 0.0, 0.0, 1.0],
            ]
        )
    return T


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_the_shipped_scene_files_are_the_named_scenes():
    s = build_system(load_config(scene_file("ur5")))
    assert model_hash(s) == model_hash(scenes.ur5_pair())
    assert model_hash(s) == model_hash(build_system(load_config(overrides=["model.arms=ur5"])))
    p = build_system(load_config(scene_file("panda")))
    assert model_hash(p) == model_hash(scenes.panda_ur5())
    # The effector's mass still applies to a scene's plates, as to model.arms = "ur5".
    heavy = build_system(load_config(scene_file("ur5"), ["model.effector_mass=2"]))
    named = build_system(load_config(overrides=["model.arms=ur5", "model.effector_mass=2"]))
    assert model_hash(heavy) == model_hash(named) != model_hash(s)


def test_a_user_file_with_another_base_yaw_gives_the_right_effector_pose(tmp_path):
    yaw = 0.7  # base_rpy yaw of arm 1 (the shipped scene: pi/2)
    text = scene_text("ur5").replace(
        "base_rpy = [0.0, 0.0, 1.5707963267948966]", f"base_rpy = [0.0, 0.0, {yaw!r}]"
    )
    assert f"{yaw!r}]" in text
    (tmp_path / "mine.toml").write_text(text)
    s = build_system(load_config(tmp_path / "mine.toml"))
    ref = scenes.ur5_pair()
    changes = _plan_for(ref).model_changes(s)
    assert changes == [
        f"arm1.base_rpy: [0.0, 0.0, 1.5708] (plan) != [0.0, 0.0, {yaw}] (this model)"
    ]
    # FK of the effector frame against a hand computation: world = base pose o Rz(pi) (the
    # URDF's base_link is the DH base turned by pi) o DH(q) o the 1 cm plate offset.
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.uniform(-math.pi, math.pi, 6)
        T = _dh(q)
        R_base = _rz(yaw) @ _rz(math.pi)
        R = R_base @ T[:3, :3]
        p = np.array([0.0, 0.8, 0.5]) + R_base @ T[:3, 3] + R @ np.array([0.0, 0.0, 0.01])
        pf, Rf = (np.array(v) for v in s.arm1.fk(q))
        np.testing.assert_allclose(pf.ravel(), p, rtol=0, atol=1e-9)
        np.testing.assert_allclose(Rf, R, rtol=0, atol=1e-9)


def test_a_relative_urdf_path_starts_from_the_config_file(tmp_path, monkeypatch):
    robots, configs, elsewhere = (tmp_path / d for d in ("robots", "configs", "elsewhere"))
    for d in (robots, configs, elsewhere):
        d.mkdir()
    (robots / "my_ur5.urdf").write_text(UR5)
    text = scene_text("ur5").replace('"casroll:ur5_robot.urdf"', '"../robots/my_ur5.urdf"')
    assert text.count("../robots/my_ur5.urdf") == 2
    (configs / "scene.toml").write_text(text)
    monkeypatch.chdir(elsewhere)  # not the config's folder
    cfg = load_config(Path("..") / "configs" / "scene.toml")
    assert cfg["model"]["arm1"]["urdf"] == str((robots / "my_ur5.urdf").resolve())
    # The same chain from another file: the same model (identity by content).
    assert model_hash(build_system(cfg)) == model_hash(scenes.ur5_pair())
    # An override's path starts from the working folder.
    monkeypatch.chdir(robots)
    cfg = load_config(configs / "scene.toml", ["model.arm2.urdf=my_ur5.urdf"])
    assert cfg["model"]["arm2"]["urdf"] == str((robots / "my_ur5.urdf").resolve())
    monkeypatch.chdir(elsewhere)
    with pytest.raises(ConfigError, match=r"^model\.arm2\.urdf: .*my_ur5\.urdf is not a file"):
        load_config(configs / "scene.toml", ["model.arm2.urdf=my_ur5.urdf"])


def test_a_payload_table_is_the_plate_or_the_body_it_names(tmp_path):
    base = scene_text("ur5")
    plate = base + "\n[model.arm1.payload]\nsize = [0.2, 0.2, 0.01]\nmass = 1.5\n"
    plate = plate.replace('payload = "effector"', "", 1)
    (tmp_path / "a.toml").write_text(plate)
    s = build_system(load_config(tmp_path / "a.toml"))
    assert s.arm1.payload == scenes.plate(1.5)
    body = base.replace('payload = "effector"', "", 1) + (
        "\n[model.arm1.payload]\nmass = 2.0\ninertia = [0.01, 0.02, 0.025]\ncom = [0, 0, -0.02]\n"
    )
    (tmp_path / "b.toml").write_text(body)
    b = build_system(load_config(tmp_path / "b.toml")).arm1.payload
    assert b.mass == 2.0 and b.com == (0.0, 0.0, -0.02)
    np.testing.assert_array_equal(np.asarray(b.inertia), np.diag([0.01, 0.02, 0.025]))
    none = build_system(load_config(tmp_path / "a.toml", ["model.arm2.payload=none"]))
    assert none.arm2.payload is None


def test_armspec_from_python_is_the_scene():
    spec = scenes.ur5_spec(+1)
    assert isinstance(spec, ArmSpec) and spec.urdf == "casroll:ur5_robot.urdf"
    s = scenes.scene_system(scenes.ur5_spec(+1), scenes.ur5_spec(-1), name="ur5")
    assert model_hash(s) == model_hash(scenes.ur5_pair())


@pytest.mark.parametrize(
    "override, message",
    [
        ("model.arm1.base_rpy=[0, 1]", r"^model\.arm1\.base_rpy: expected 3 numbers"),
        ("model.arm1.base_position=[0, 0, nan]", r"^model\.arm1\.base_position: every entry"),
        ("model.arm1.tip=flange", r"^model\.arm1\.tip: URDF file .* has no link 'flange'"),
        ("model.arm1.root=shoulder_link", r"^model\.arm1\.root: .* has 5 revolute joints"),
        ("model.arm1.root=ee_link", r"^model\.arm1\.tip: .*'tool0' is not below 'ee_link'"),
        ("model.arm1.colour=3", r"^model\.arm1: unknown key model\.arm1\.colour; valid keys"),
        ("model.arm1.tip=3", r"^model\.arm1\.tip: expected a link \(a string\), got 3"),
        ("model.arm1.payload=3", r"^model\.arm1\.payload: expected \"effector\""),
        ("model.arm1.home=[1, 2]", r"^model\.arm1\.home: URDFArm ur5_1: home needs 6"),
        ("model.arm1.name=1x", r"^model\.arm1\.name: '1x' is not an identifier"),
        ("model.arm1.joint_limits.elbow_joint=[2, 1]", r"joint_limits\.elbow_joint: .*lower <"),
        ("model.arm1.joint_limits.knee=[1, 2]", r"^model\.arm1\.joint_limits: .*no joint 'knee'"),
        ("model.arm1.urdf=nowhere.urdf", r"^model\.arm1\.urdf: .*nowhere\.urdf is not a file"),
        ("model.arm1.urdf=casroll:ur10.urdf", r"^model\.arm1\.urdf: no shipped URDF 'ur10.urdf'"),
        ("model.arms=ur5", r"given with model\.arms = 'ur5'.*model\.arms = \"scene\""),
        ("model.arm1.payload.mass=2", r"model\.arm1\.payload is 'effector', not a table"),
    ],
)
def test_bad_scene_input_is_one_line_naming_the_key(override, message):
    with pytest.raises(ConfigError, match=message) as err:
        load_config(scene_file("ur5"), [override])
    assert "\n" not in str(err.value)


def test_bad_payload_tables_and_missing_tables(tmp_path):
    base = scene_text("ur5").replace('payload = "effector"', "", 1)
    for extra, message in (
        ("mass = 1.0\n", r"^model\.arm1\.payload: a body needs mass and inertia"),
        ("size = [0.2, 0.2]\nmass = 1.0\n", r"^model\.arm1\.payload\.size: expected 3 numbers"),
        (
            "mass = 1.0\ninertia = [1, 1, 5]\n",
            r"^model\.arm1\.payload\.inertia must be moments .* 1 \+ 1 < 5",
        ),
        ("mass = -1.0\ninertia = [1, 1, 1]\n", r"^model\.arm1\.payload\.mass: expected a pos"),
    ):
        f = tmp_path / "p.toml"
        f.write_text(base + "\n[model.arm1.payload]\n" + extra)
        with pytest.raises(ConfigError, match=message):
            load_config(f)
    with pytest.raises(ConfigError, match=r'model\.arms = "scene" needs .*missing: \[model\.arm1'):
        load_config(overrides=["model.arms=scene"])
    only = tmp_path / "only.toml"
    only.write_text(scene_text("ur5").split("\n[model.arm2]\n")[0])
    with pytest.raises(ConfigError, match=r"missing: \[model\.arm2\]"):
        load_config(only)
    (tmp_path / "tip.toml").write_text(scene_text("ur5").replace('tip = "tool0"', "", 1))
    with pytest.raises(ConfigError, match=r"^model\.arm1\.tip is missing"):
        load_config(tmp_path / "tip.toml")


def test_cli_scene_prints_the_file_and_bad_scenes_exit_2(tmp_path):
    from cli_run import run_cli

    r = run_cli(["scene", "ur5"], tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout == scene_text("ur5")
    listing = run_cli(["scene"], tmp_path)
    assert listing.returncode == 0 and "ur5" in listing.stdout and "panda" in listing.stdout
    bad = run_cli(["scene", "ur10"], tmp_path)
    assert bad.returncode == 2 and "no shipped scene 'ur10'" in bad.stderr
    f = tmp_path / "mine.toml"
    f.write_text(r.stdout.replace('tip = "tool0"', 'tip = "flange"', 1))
    plan = run_cli(["plan", "--config", f], tmp_path)
    assert plan.returncode == 2
    err = plan.stderr.strip().splitlines()
    assert len(err) == 1 and "model.arm1.tip:" in err[0] and "no link 'flange'" in err[0]
    assert not (tmp_path / "casroll-runs").exists() or not any(
        (tmp_path / "casroll-runs").iterdir()
    )
