"""Plan -> track with MuJoCo as the plant (``casroll mujoco track PLAN.npz``,
``casroll.mujoco.track.track_plan``): a short converged grasp-adaptation plan tracked in
MuJoCo's loop (EKF through the CLI, MuJoCo's state through the API) against casroll's own
tracked loop; every figure of the summary recomputed from the saved files with
independent code (numpy on the arrays, the charts point by point, the plan's own
polynomials); a plan for another model and bad paths refused (exit 2, one line, nothing
written).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")

from casroll.cli.driver import main
from casroll.model.rigid import rot_rpy
from casroll.model.system import paper_system
from casroll.scenario.config import load_config
from casroll.sim.result import SimResult

SHORT = ["--set", "simulate.compiled=no", "-q"]
FILES = {
    "track.npz",
    "track_contacts.npz",
    "track_casroll.npz",
    "track_loci.png",
    "track_locus_error.png",
    "track_forces.png",
    "track_summary.json",
    "summary.json",
}


def _angle(a, b) -> float:
    Ra, Rb = np.array(rot_rpy(a)), np.array(rot_rpy(b))
    return float(np.arccos(np.clip((np.trace(Ra.T @ Rb) - 1) / 2, -1, 1)))


def _points(system, x):
    """(4, K, 3): U1..U4 through their charts, one point at a time."""
    L = system.layout
    out = []
    for srf, blk in zip(
        (system.effector1, system.obj, system.effector2, system.obj),
        ("U1", "U2", "U3", "U4"),
        strict=True,
    ):
        out.append([np.ravel(np.array(srf.point(*xk[L.x[blk]]))) for xk in x])
    return np.array(out)


@pytest.fixture(scope="module")
def plans(tmp_path_factory):
    """A short converged grasp adaptation (0.2 s, N = 6: 1 cm shift in 0.15 s) for the
    configured planning model (2.2 kg, the default mass_error) and a static hold for the
    paper's 2.0 kg model (another model)."""
    from casroll.ocp import GraspPlanner, static_hold_problem
    from casroll.ocp.jobs import planning_model
    from ocp.problem import grasp_adaptation_problem

    cfg = load_config()
    c = cfg["control"]
    d = tmp_path_factory.mktemp("plans")
    ga = grasp_adaptation_problem(
        planning_model(cfg),
        shift=0.01,
        move_time=0.15,
        T=0.2,
        N=6,
        mu=c["mu"],
        fn_min=c["fn_min"],
        edge_margin=cfg["plan"]["edge_margin"],
    )
    out = {"match": GraspPlanner(ga, quiet=True).solve().save(d / "match.npz")}
    hold = static_hold_problem(paper_system(), T=0.1, N=4)
    out["paper"] = GraspPlanner(hold, quiet=True).solve().save(d / "paper.npz")
    return out


@pytest.fixture(scope="module")
def ekf_run(plans, tmp_path_factory):
    """``casroll mujoco track PLAN.npz`` (the EKF in the loop, the default)."""
    out = tmp_path_factory.mktemp("mjt") / "run"
    code = main(["mujoco", "track", str(plans["match"]), "--out", str(out), *SHORT])
    return code, out


@pytest.fixture(scope="module")
def true_run(plans):
    """The API with MuJoCo's reconstructed state."""
    from casroll.mujoco.run import options_from_config
    from casroll.mujoco.track import track_plan

    cfg = load_config(overrides=["simulate.compiled=no"])
    return track_plan(plans["match"], cfg, options_from_config(cfg, estimator=False))


def test_cli_writes_the_folder_and_summary(ekf_run):
    code, out = ekf_run
    assert code == 0
    assert {p.name for p in out.iterdir()} == FILES
    top = json.loads((out / "summary.json").read_text())
    s = json.loads((out / "track_summary.json").read_text())
    assert top["track"] == s and top["config"]["mujoco"]["estimator"] is True
    assert s["state"] == "estimated" and s["estimation"] is not None
    assert s["model_mismatch"] == [] and s["plan_model_hash"] == s["model_hash"]
    # the plan's deliberate model error: the tracker believes 2.2 kg, the plant has 2.0
    assert "object_body.mass: 2.2 (tracker model) != 2.0 (plant)" in s["model_error"]
    assert s["plant"]["object_mass"] == pytest.approx(2.0)
    assert s["plant"]["model_object_mass"] == pytest.approx(2.2)


def _check_summary_against_files(s: dict, out, plan_path) -> None:
    """Every figure of ``s`` recomputed from the files in ``out`` and the plan."""
    from ocp.plan import Plan

    system = paper_system()
    L = system.layout
    m, c = SimResult.load(out / "track.npz"), SimResult.load(out / "track_casroll.npz")
    assert m.meta["plant"] == "mujoco" and m.meta["task"] == "track"
    K = m.t.size
    assert np.allclose(m.t, c.t[:K]) and m.t[-1] == pytest.approx(s["plan_T"])
    assert np.allclose(m.x[0], c.x[0])  # the same (perturbed) start
    # MuJoCo vs casroll
    v = s["mujoco_vs_casroll"]
    loci = np.linalg.norm(_points(system, m.x) - _points(system, c.x[:K]), axis=2)
    assert np.allclose(v["loci_mm"], 1e3 * loci.max(axis=1), rtol=1e-9)
    dpos = np.linalg.norm(m.x[:, L.x["X2"]] - c.x[:K, L.x["X2"]], axis=1)
    assert v["object_position_mm"] == pytest.approx(1e3 * dpos.max(), rel=1e-9)
    ang = [_angle(a, b) for a, b in zip(c.x[:K, L.x["Phi2"]], m.x[:, L.x["Phi2"]], strict=True)]
    assert v["object_angle_mrad"] == pytest.approx(1e3 * max(ang), rel=1e-6, abs=1e-9)
    late = m.t >= v["skip_s"]
    fn_rows = L.lam.indices(("F1z", "F2z"))
    fm, fc = -m.lam[late][:, fn_rows], -c.lam[:K][late][:, fn_rows]
    assert np.allclose(v["normal_force_N"], np.abs(fm - fc).max(axis=0), rtol=1e-9)
    assert np.allclose(v["normal_force_rel"], (np.abs(fm - fc) / np.abs(fc)).max(axis=0))
    # planned vs tracked, both runs: the plan's own state polynomial at the run's times
    plan = Plan.load(plan_path)
    for who, run in (("mujoco", m), ("casroll", c)):
        p = s[f"planned_vs_{who}"]
        xp = plan.state(run.t)
        d = np.linalg.norm(_points(system, run.x) - _points(system, xp), axis=2)
        assert np.allclose(p["loci_max_mm"], 1e3 * d.max(axis=1), rtol=1e-9)
        assert np.allclose(p["loci_rms_mm"], 1e3 * np.sqrt((d**2).mean(axis=1)), rtol=1e-9)
        # closest approach of the effector contacts to their plates' edges: the plate is
        # model.plate_size [lx, ly] centred on the frame (the configured 0.2 m x 0.2 m)
        half = 0.5 * np.array(load_config()["model"]["plate_size"][:2])
        inside = []
        for label, blk in (("U1 (effector 1)", "U1"), ("U3 (effector 2)", "U3")):
            uv = run.x[:, L.x[blk]]
            m_k = float((half - np.abs(uv)).min())
            assert p["plate"][label]["margin_mm"] == pytest.approx(1e3 * m_k, rel=1e-9)
            inside.append(m_k)
        assert p["min_plate_margin_mm"] == pytest.approx(1e3 * min(inside), rel=1e-9)
        # the least normal force and cone margin of the tracked run (Ft from its lam rows)
        lam = run.lam
        ft = np.stack([np.hypot(*lam[:, L.lam.indices((f"F{k}x", f"F{k}y"))].T) for k in (1, 2)], 1)
        fn = -lam[:, fn_rows]
        assert p["min_fn_N"] == pytest.approx(fn.min(), rel=1e-12)
        mu = load_config()["control"]["mu"]
        assert p["min_cone_margin_N"] == pytest.approx((mu * fn - ft).min(), rel=1e-9, abs=1e-12)
        late = run.t >= s["mujoco_vs_casroll"]["skip_s"]
        assert p["min_fn_after_skip_N"] == pytest.approx(fn[late].min(), rel=1e-12)
        assert p["min_cone_margin_after_skip_N"] == pytest.approx(
            (mu * fn - ft)[late].min(), rel=1e-9
        )
    # MuJoCo's contacts per step
    with np.load(out / "track_contacts.npz") as d:
        dt = float(d["t"][1] - d["t"][0])
        slip = d["slip_speed"].sum(axis=0) * dt
        x_law = d["x_law"]
        assert d["found"].all()
    assert np.allclose(s["contacts"]["slip_distance_mm"], 1e3 * slip, rtol=1e-9)
    assert s["contacts"]["lost"] is None
    e = s["estimation"]
    if e is not None:
        err = np.linalg.norm(m.x[:, L.x["X2"]] - x_law[:, L.x["X2"]], axis=1)
        assert e["object_position_mm"] == pytest.approx(1e3 * err.max(), rel=1e-9)
        pts = np.linalg.norm(_points(system, m.x) - _points(system, x_law), axis=2)
        assert np.allclose(e["contact_points_mm"], 1e3 * pts.max(axis=1), rtol=1e-9)


def test_cli_summary_numbers_are_the_saved_files(ekf_run, plans):
    _, out = ekf_run
    s = json.loads((out / "track_summary.json").read_text())
    _check_summary_against_files(s, out, plans["match"])


def test_api_summary_numbers_are_the_saved_files(true_run, plans, tmp_path):
    assert true_run.summary["estimation"] is None and true_run.lost is None
    true_run.save(tmp_path)
    _check_summary_against_files(true_run.summary, tmp_path, plans["match"])


@pytest.mark.parametrize("which", ["true", "ekf"])
def test_mujocos_tracked_loci_within_1_mm_of_casrolls(which, true_run, ekf_run):
    """The issue's 1 mm between MuJoCo's and casroll's tracked loci; the comparison can
    tell runs apart: both tracked runs are 2-3 mm from the plan (the perturbed start)."""
    if which == "true":
        s = true_run.summary
    else:
        s = json.loads((ekf_run[1] / "track_summary.json").read_text())
    v = s["mujoco_vs_casroll"]
    assert max(v["loci_mm"]) < 1.0, v["loci_mm"]
    assert max(s["contacts"]["slip_distance_mm"]) < 0.1
    assert v["checks"]["no_contact_lost"]["ok"]
    for who in ("mujoco", "casroll"):
        assert max(s[f"planned_vs_{who}"]["loci_max_mm"]) > 2.0
    if which == "true":  # the same information: MuJoCo's loop is casroll's to tens of um
        assert max(v["loci_mm"]) < 0.1 and v["object_position_mm"] < 0.05
        assert max(v["normal_force_rel"]) < 0.02


def test_track_run_exports(ekf_run, tmp_path):
    """``casroll export`` reads MuJoCo's tracked run (it records the plant's model)."""
    _, out = ekf_run
    assert main(["export", str(out / "track.npz"), "--out", str(tmp_path / "e"), "-q"]) == 0
    assert (tmp_path / "e" / "track.csv").is_file()


def test_track_run_in_the_viewer(ekf_run, tmp_path):
    """The 3-D viewer (casroll[viewer]) animates MuJoCo's tracked run as any run."""
    pytest.importorskip("meshcat")
    from casroll.io.recording import load_recording
    from casroll.scenario.config import build_system
    from casroll.show.viewer import write_html

    rec = load_recording(ekf_run[1] / "track.npz")
    assert rec.kind == "run"
    path = write_html(build_system(load_config()), rec, tmp_path / "track_3d")
    assert path.is_file() and path.stat().st_size > 10_000


def test_a_plan_for_another_model_is_refused(plans, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["mujoco", "track", str(plans["paper"]), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0, err
    assert "was made for another model" in err and "object_body.mass: 2.0 (plan)" in err
    assert "casroll mujoco track --allow-model-mismatch" in err
    assert not out.exists()


@pytest.mark.parametrize(
    "args, words",
    [
        (["missing.npz"], "does not exist"),
        (["garbage.npz"], "not an .npz (zip) archive"),
        ([], "needs the plan to track"),
    ],
)
def test_bad_path_exit_2_nothing_written(args, words, tmp_path, capsys):
    (tmp_path / "garbage.npz").write_bytes(b"this is not a plan\n")
    out = tmp_path / "run"
    argv = ["mujoco", "track", *(str(tmp_path / a) for a in args), "--out", str(out)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and err.count("\n") == 0, err
    assert not out.exists()


def test_a_surface_the_plant_cannot_hold_is_refused_by_name(plans, tmp_path, capsys):
    """The same check as ``casroll mujoco TASK`` (``run.check_surfaces``): a chart object is
    named by its table's name, not printed whole."""
    egg = Path(__file__).resolve().parents[1] / "examples" / "egg_object.toml"
    out = tmp_path / "run"
    argv = ["mujoco", "track", str(tmp_path / "missing.npz"), "--config", str(egg)]
    assert main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "casroll mujoco track: model.object = a chart table (name 'egg')" in err, err
    assert err.count("\n") == 0 and not out.exists()


def test_a_plan_with_a_paper_task_is_refused(plans, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["mujoco", "centering", str(plans["match"]), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "takes no plan" in err and err.count("\n") == 0
    assert not out.exists()


def test_lost_grasp_exit_1_results_kept_and_marked(plans, tmp_path, capsys):
    """MuJoCo's friction 0.3x the model's: the plates slide off the ball at once; the run
    stops at the first MuJoCo step without contact 1, exit 1 naming it, files kept."""
    out = tmp_path / "run"
    argv = ["mujoco", "track", str(plans["match"]), "--true-state", "--friction-scale", "0.3"]
    assert main([*argv, "--out", str(out), *SHORT]) == 1
    err = capsys.readouterr().err
    assert "the grasp was lost: contact 1 lost at t = " in err and "marked INCOMPLETE" in err
    assert (out / "INCOMPLETE").is_file() and not (out / "summary.json").exists()
    s = json.loads((out / "track_summary.json").read_text())
    lost = s["contacts"]["lost"]
    assert lost["contact"] == 1
    with np.load(out / "track_contacts.npz") as d:
        found, t = d["found"], d["t"]
    i = int(np.argmin(np.abs(t - lost["t"])))
    assert not found[i, 0] and found[:i].all()  # contact 1 missing first at the lost step
    assert SimResult.load(out / "track.npz").t[-1] < s["plan_T"]


def test_mujocos_object_is_the_configured_one(plans):
    """The MuJoCo model the track builds holds the configured 2.0 kg ball (and its
    inertia, 2/5 m r^2), not the tracker's 2.2 kg: read back from MuJoCo's compiled model."""
    from casroll.mujoco.loop import loop_contact_settings
    from casroll.mujoco.scene import build_model
    from casroll.mujoco.track import prepare_track

    cfg = load_config()
    p = prepare_track(cfg, plans["match"])
    assert p.model.obj_body.mass == pytest.approx(2.2) and p.plant.obj_body.mass == 2.0
    X = p.model.layout.x
    loci = {
        "effector1": p.x0[X["U1"]][None],
        "object": np.vstack([p.x0[X["U2"]], p.x0[X["U4"]]]),
        "effector2": p.x0[X["U3"]][None],
    }
    model = build_model(p.model, loci, loop_contact_settings(0.5), p.plant_model)[0]
    body = model.body("object")
    r = cfg["model"]["object_size"][0]
    assert float(body.mass[0]) == pytest.approx(2.0, rel=1e-12)
    assert np.allclose(body.inertia, 0.4 * 2.0 * r**2, rtol=1e-9)


def test_a_plan_for_another_model_on_purpose(plans, tmp_path):
    """``--allow-model-mismatch``: tracked, the differences listed in the summary."""
    out = tmp_path / "run"
    argv = ["mujoco", "track", str(plans["paper"]), "--allow-model-mismatch", "--true-state"]
    assert main([*argv, "--out", str(out), *SHORT]) == 0
    s = json.loads((out / "track_summary.json").read_text())
    assert any(m.startswith("object_body.mass: 2.0 (plan) != 2.2") for m in s["model_mismatch"])
    assert s["plan_model_hash"] != s["model_hash"]


def test_two_ur5s_track_a_plan_in_mujoco(tmp_path):
    """Joint-space arms: a short grasp-adaptation plan for two UR5s (the shipped URDF),
    tracked with MuJoCo's state: MuJoCo's loop within the doubled targets of casroll's
    (measured 4 um loci, 5 um object), both 2-3 mm from the plan (the perturbed start);
    the tracked run reads back through export."""
    from casroll.mujoco.run import options_from_config
    from casroll.mujoco.track import track_plan
    from casroll.ocp import GraspPlanner
    from casroll.ocp.jobs import planning_model
    from ocp.problem import grasp_adaptation_problem

    cfg = load_config(overrides=["model.arms=ur5", "simulate.compiled=no"])
    c = cfg["control"]
    prob = grasp_adaptation_problem(
        planning_model(cfg), shift=0.01, move_time=0.15, T=0.2, N=6, mu=c["mu"],
        fn_min=c["fn_min"], edge_margin=cfg["plan"]["edge_margin"],
    )  # fmt: skip
    plan = GraspPlanner(prob, quiet=True).solve()
    tr = track_plan(plan, cfg, options_from_config(cfg, estimator=False))
    s, v = tr.summary, tr.summary["mujoco_vs_casroll"]
    assert tr.lost is None and v["ok"], v["checks"]
    assert v["checks"]["contact_loci"]["target"] == 2.0  # the joint-space arms' targets
    assert max(v["loci_mm"]) < 0.1 and v["object_position_mm"] < 0.1
    assert min(s["planned_vs_mujoco"]["loci_max_mm"]) > 2.0
    tr.save(tmp_path)
    argv = ["export", str(tmp_path / "track.npz"), "--set", "model.arms=ur5"]
    assert main([*argv, "--out", str(tmp_path / "e"), "-q"]) == 0
