"""The K-contact law in MuJoCo's loop (casroll.mujoco.multi) against casroll's own loop.

MuJoCo integrates its own rigid bodies with soft contacts (an independent simulator of the
same scene); casroll's loop is ``MultiSimulator`` (RK4 of the continuous closed loop).
Checked on short runs of both K-contact tasks (three fingertips turning a ball; two plates
rolling a ball on a table):

* the state rebuilt from MuJoCo's bodies at the start is casroll's initial state (the
  scene's poses and velocities, the contact fit through the charts, ``q' = S1 nu``);
* the two loops agree within the two-contact loop's targets (object 0.5 mm, every
  contact locus 1 mm, normal forces 2 % after the 10 ms start-up, MuJoCo's slip 0.1 mm,
  no contact lost), and the comparison's figures are the arrays' own;
* MuJoCo's contact forces, read into casroll's layout, move the object as Newton says
  (their resultant against the mass times the rebuilt positions' second difference);
* ``casroll mujoco table``: the folder, the summary recomputed from the files; bad input
  exits 2 with nothing written.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("mujoco")

from casroll.cli.driver import main
from casroll.crosscheck.scene import SceneError
from casroll.model.multi import lambda_vector
from casroll.mujoco.loop import _rot
from casroll.mujoco.multi import (
    MultiMujocoLoop,
    build_multi_model,
    compare_multi,
    run_multi_task,
)

T = 0.04  # s: 40 control periods, 30 of them after the start-up


@pytest.fixture(scope="module", params=["three_finger", "table"])
def task_run(request):
    return run_multi_task(request.param, T=T)


def test_the_start_is_rebuilt_from_mujocos_bodies(task_run):
    from casroll.scenario.multi_tasks import table_task, three_finger_task

    task = three_finger_task() if task_run.name == "three_finger" else table_task()
    x0 = task.x0
    assert np.abs(task_run.run.x[0] - x0).max() < 1e-9 * (1 + np.abs(x0).max())
    assert np.allclose(task_run.ref.x[0], x0, atol=0, rtol=0)


def test_the_loops_agree_within_the_two_contact_targets(task_run):
    cmp = task_run.comparison
    assert cmp["ok"], cmp["checks"]
    assert cmp["object_position_mm"] < 0.5 and cmp["object_angle_mrad"] < 1.0
    assert max(max(c) for c in cmp["loci_mm"]) < 1.0
    assert max(cmp["normal_force_rel"]) < 0.02
    assert task_run.run.lost is None and task_run.run.contacts.found[1:].all()
    assert task_run.run.cone_ok.min() == 1.0
    # the figures are the arrays' own
    run, ref = task_run.run, task_run.ref
    L = lambda_vector(run.lam.shape[1] // 4)
    K = run.lam.shape[1] // 4
    late = run.t >= cmp["skip_s"]
    cols = [L.index(f"F{k + 1}z") for k in range(K)]
    fm, fc = -run.lam[late][:, cols], -ref.lam_plant[late][:, cols]
    assert np.allclose(cmp["normal_force_rel"], (np.abs(fm - fc) / fc).max(axis=0), rtol=1e-12)
    slip = run.contacts.slip_speed.sum(axis=0) * 1e-4
    assert np.allclose(cmp["slip_distance_mm"], 1e3 * slip, rtol=1e-12)
    # a comparison with a shifted object is seen (the check can fail)
    moved = type(run)(run.t, run.x.copy(), run.tau, run.lam, run.cone_ok, run.contacts)
    from casroll.scenario.multi_tasks import table_task, three_finger_task

    task = three_finger_task() if task_run.name == "three_finger" else table_task()
    Xs = task.system.layout.x
    moved.x[:, Xs["X2"]] += [6e-4, 0.0, 0.0]
    bad = compare_multi(task.system, moved, ref)
    assert not bad["checks"]["object_position"]["ok"] and not bad["ok"]


def test_mujocos_forces_move_the_object(task_run):
    """Newton from MuJoCo's side alone: the resultant of MuJoCo's contact forces on the
    object, mapped from the object's contact frames (as the comparison maps them), equals
    ``m (a - g)`` with ``a`` the second difference of the object's rebuilt positions, to
    2 % of the weight, after the start-up."""
    from casroll.scenario.multi_tasks import table_task, three_finger_task

    task = three_finger_task() if task_run.name == "three_finger" else table_task()
    system = task.system
    Xs = system.layout.x
    run = task_run.run
    m, g = system.obj_body.mass, np.asarray(system.gravity)
    h = run.t[1] - run.t[0]
    L = lambda_vector(system.K)
    for i in np.flatnonzero(run.t >= 0.01)[:-1]:
        x = run.x[i]
        R2 = _rot(x[Xs["Phi2"]])
        F = np.zeros(3)
        for k in range(system.K):
            uo = x[Xs[f"contact{k + 1}.U_obj"]]
            C = R2 @ np.array(system.obj.frame(uo[0], uo[1]))
            F += C @ run.lam[i, L[f"contact{k + 1}"]][:3]
        p = run.x[i - 1 : i + 2, Xs["X2"]]
        a = (p[2] - 2 * p[1] + p[0]) / h**2
        assert np.linalg.norm(F - m * (a - g)) < 0.02 * m * np.linalg.norm(g), (run.t[i], F)


def test_bad_input_is_refused():
    from casroll.scenario.multi_tasks import three_finger_task

    task = three_finger_task()
    loop = MultiMujocoLoop(task.tracker)
    with pytest.raises(ValueError, match="whole number of control periods"):
        loop.run(task.x0, task.reference, 0.0105, task.params)
    with pytest.raises(ValueError, match="params must have"):
        loop.run(task.x0, task.reference, 0.01, task.params[:-1])
    with pytest.raises(TypeError, match="MultiTracker"):
        MultiMujocoLoop(object())
    with pytest.raises(ValueError, match="unknown K-contact task"):
        run_multi_task("four_fingers")


def test_a_joint_space_arm_is_refused_by_name():
    from casroll.arms.joint import JointArm
    from casroll.model.geometry import Plane
    from casroll.model.multi import ContactSpec, MultiContactSystem
    from casroll.scenario.multi_tasks import three_finger_task

    s = three_finger_task().system
    arm = JointArm.puma_like()
    contacts = (*s.contacts[:2], ContactSpec(Plane(), arm, 1.0))
    other = MultiContactSystem(s.obj, s.obj_body, contacts, name="joint3")
    with pytest.raises(SceneError, match=r"contact 3 \(JointArm\) is not a free effector"):
        build_multi_model(other, {}, None, 1.0)


def test_cli_table_writes_the_folder_and_its_summary(tmp_path):
    out = tmp_path / "run"
    assert main(["mujoco", "table", "--out", str(out), "--set", "simulate.T=0.02", "-q"]) == 0
    names = {p.name for p in out.iterdir()}
    assert names == {
        "table.npz",
        "table_contacts.npz",
        "table_casroll.npz",
        "table_summary.json",
        "summary.json",
    }
    s = json.loads((out / "table_summary.json").read_text())
    assert s["versus_casroll"]["ok"] and s["K"] == 3 and s["T"] == pytest.approx(0.02)
    with np.load(out / "table.npz") as m, np.load(out / "table_casroll.npz") as c:
        from casroll.scenario.multi_tasks import table_task

        X = table_task().system.layout.x
        d = np.linalg.norm(m["x"][:, X["X2"]] - c["x"][:, X["X2"]], axis=1)
        assert s["versus_casroll"]["object_position_mm"] == pytest.approx(1e3 * d.max(), rel=1e-9)
    with np.load(out / "table_contacts.npz") as d:
        assert d["found"].shape[1] == 3 and d["found"].all()


@pytest.mark.parametrize(
    "extra, words",
    [
        (["--estimator"], "--estimator not used: the K-contact law reads"),
        (["--tactile-noise", "1e-3"], "--tactile-noise not used"),
        (["--set", "model.arms=ur5"], "model.arms is not used"),
        (
            ["--set", "mujoco.control_rate=400", "--set", "simulate.T=0.001"],
            "simulate.T = 0.001 s must be a positive whole number of control periods",
        ),
    ],
)
def test_cli_bad_input_exit_2_nothing_written(tmp_path, capsys, extra, words):
    out = tmp_path / "run"
    assert main(["mujoco", "three_finger", "--out", str(out), *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and err.count("\n") == 0, err
    assert not out.exists()
