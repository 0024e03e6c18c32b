"""The robustness scenario on the MuJoCo plant, model error that the checks can see, and a
lost grasp that keeps its results.

References independent of the code under test: the conservation of linear momentum (a push
on the object through ``xfrc_applied`` changes the total momentum of the three free bodies
by exactly its impulse when the effector forces are the same); casroll's own layout of the
contact forces (``lam``, projected on the object's contact frames) for the cone margins the
run reports from MuJoCo's contact frames; numpy on the saved arrays for every figure of the
summary; casroll's own closed loop for the model-error figure.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from casroll.cli.driver import main  # noqa: E402
from casroll.control.forces import force_measures  # noqa: E402
from casroll.control.law import Tracker  # noqa: E402
from casroll.estimator.ekf import EKFNoise, RollingEKF  # noqa: E402
from casroll.model.system import paper_system  # noqa: E402
from casroll.mujoco.loop import LoopSettings, MujocoLoop  # noqa: E402
from casroll.mujoco.sensors import EstimatorSource, SensorSettings, TactilePads  # noqa: E402
from casroll.scenario.tasks import centering_task  # noqa: E402
from casroll.sim.result import SimResult  # noqa: E402

#: A short robustness scenario: a 0.4 s plan (N = 10), the push at 0.1 s.
SHORT = [
    "--set",
    "plan.T=0.4",
    "--set",
    "plan.N=10",
    "--set",
    "grasp_adaptation.move_time=0.3",
    "--set",
    "mpc.push_start=0.1",
    "-q",
]


@pytest.fixture(scope="module")
def centering():
    system = paper_system()
    task = centering_task(system)
    return system, task, Tracker(system, task.output)


# ------------------------------------------------------------------ the loop's hooks
def test_a_push_adds_its_impulse_to_the_total_momentum(centering):
    """Open loop (the same held effector wrench in both runs, through ``controller``): the
    total linear momentum of the three free bodies differs between a run with a 5 N push
    on the object over [5, 15) ms and one without by the push's impulse, 0.05 N s along
    the push (contact forces are internal; gravity and the effector forces are equal),
    measured to 4e-8 N s."""
    _, task, tracker = centering
    tau0 = np.array(tracker.law(task.x0, *task.reference.at(0.0), tracker.params())[0]).ravel()
    push = np.array([5.0, 0.0, 0.0, 0.0, 0.0, 0.0])

    def momentum(wrench):
        seen = []

        def source(k, t, view):
            mujoco.mj_subtreeVel(view.model, view.data)
            m = float(np.sum(view.model.body_mass))
            seen.append(m * view.data.subtree_linvel[0].copy())
            return view.x_true

        MujocoLoop(tracker).run(
            task.x0,
            task.reference,
            0.02,
            state_source=source,
            controller=lambda k, t, x: (tau0, True),
            object_wrench=wrench,
        )
        return np.array(seen)

    def pushed(t):
        return push if 0.005 <= t < 0.015 - 1e-12 else np.zeros(6)

    free = momentum(None)
    dp = momentum(pushed) - free
    assert np.allclose(dp[:6], 0.0, atol=1e-12)  # before the push: the same motion
    assert dp.shape[0] == 21 and dp[-1] == pytest.approx([0.05, 0.0, 0.0], abs=1e-6)


def _ekf_loop(centering, hold: float, drop: tuple[float, float]):
    """Centering with the EKF in the loop; tactile pad 2 reads no contact while
    ``drop[0] <= MuJoCo's time < drop[1]`` (MuJoCo keeps the contact)."""
    system, task, tracker = centering
    dt = 1e-4
    pads = TactilePads(system, dt, SensorSettings(hold=hold))
    sample = pads.sample

    def failing(view):
        if drop[0] - 1e-12 <= view.data.time < drop[1] - 1e-12:
            keep = view.pair_of_geom
            view.pair_of_geom = {g: k for g, k in keep.items() if k != 1}
            try:
                sample(view)
            finally:
                view.pair_of_geom = keep
            return
        sample(view)

    pads.sample = failing
    ekf = RollingEKF(system, 1e-3, noise=EKFNoise())
    source = EstimatorSource(ekf, pads, task.x0)
    return MujocoLoop(tracker, LoopSettings()).run(
        task.x0, task.reference, 0.01, state_source=source
    )


def test_a_pad_that_loses_its_contact_ends_the_run_with_the_periods_before(centering):
    """Pad 2 reports no contact from 4 ms on: the run stops at the control period whose
    (1 ms old) reading has none, names contact 2 and that time, and keeps the periods
    before it (MuJoCo itself still had the contact: the pad is what lost it)."""
    run = _ekf_loop(centering, hold=0.0, drop=(0.004, 1.0))
    lost = run.lost
    assert lost is not None and lost["contact"] == 2
    assert 0.004 < lost["t"] <= 0.0061
    assert "tactile pad 2 reports no contact" in lost["message"]
    assert "contact 2 lost at t = " in lost["message"]
    assert run.result.t[-1] == pytest.approx(lost["t"] - 1e-3)
    assert run.contacts.found.all()  # MuJoCo had both contacts throughout


def test_a_pad_bridges_a_dropout_shorter_than_its_hold(centering):
    """The same pad without contact for 0.5 ms, hold 1 ms: it repeats its last reading,
    the run goes to the end; with hold 0 the same dropout ends the run."""
    run = _ekf_loop(centering, hold=1e-3, drop=(0.004, 0.0045))
    assert run.lost is None and run.result.t[-1] == pytest.approx(0.01)
    run0 = _ekf_loop(centering, hold=0.0, drop=(0.004, 0.0045))
    assert run0.lost is not None and run0.lost["contact"] == 2


def test_lost_after_must_be_a_time():
    with pytest.raises(ValueError, match="lost_after must be >= 0"):
        LoopSettings(lost_after=-1e-3)
    with pytest.raises(ValueError, match="hold must be >= 0"):
        SensorSettings(hold=float("nan"))


# ------------------------------------------------------------------ model error is seen
@pytest.fixture(scope="module")
def mass_runs(tmp_path_factory):
    """``casroll mujoco centering --true-state`` for 0.1 s: the exact plant and MuJoCo's
    object 10 % heavier (the model unchanged)."""
    out = {}
    for scale in (1.0, 1.1):
        d = tmp_path_factory.mktemp("mass") / f"m{scale}"
        args = ["mujoco", "centering", "--true-state", "--object-mass-scale", str(scale)]
        assert main([*args, "--out", str(d), "--set", "simulate.T=0.1", "-q"]) == 0
        out[scale] = json.loads((d / "centering_summary.json").read_text())
    return out


def test_a_ten_percent_mass_error_moves_the_reported_figure_tenfold(mass_runs):
    """The summary's object difference against casroll's own loop: >= 10x the exact
    plant's with the object 10 % heavier in MuJoCo, and the target check fails."""
    exact, heavy = (mass_runs[s]["versus_casroll"] for s in (1.0, 1.1))
    assert heavy["object_position_mm"] >= 10 * exact["object_position_mm"]
    ok = [v["checks"]["object_position"]["ok"] for v in (exact, heavy)]
    assert ok == [True, False]  # measured 0.0016 mm against 1.36 mm (0.1 s)
    assert mass_runs[1.1]["plant"]["object_mass"] == pytest.approx(
        1.1 * mass_runs[1.1]["plant"]["model_object_mass"]
    )


# ------------------------------------------------------------------ the scenario
@pytest.fixture(scope="module")
def scenario_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("robust") / "run"
    code = main(
        [
            "mujoco",
            "robustness",
            "--set",
            "mpc.controllers=tracker,tracker+I@mpc_cone",
            "--out",
            str(out),
            *SHORT,
        ]
    )
    return code, out


def test_a_lost_grasp_in_the_scenario_is_exit_1_with_everything_written(scenario_run, capfd):
    """The paper tracker loses contact 1 on the MuJoCo plant (model 20 % light, friction
    10 % low): exit 1, the folder marked, every file written."""
    code, out = scenario_run
    assert code == 1
    assert (out / "INCOMPLETE").is_file() and not (out / "summary.json").exists()
    names = {p.name for p in out.iterdir()}
    for f in (
        "robustness_tracker.npz",
        "robustness_tracker_contacts.npz",
        "robustness_tracker_forces.npz",
        "robustness_table.md",
        "robustness_summary.json",
    ):
        assert f in names
    s = json.loads((out / "robustness_summary.json").read_text())
    assert set(s["files"]) <= names
    row = s["rows"][0]
    assert row["controller"] == "tracker" and row["lost"]["contact"] in (1, 2)
    assert "contact lost" in (out / "robustness_table.md").read_text()


def test_the_scenario_summary_is_the_saved_files(scenario_run):
    """Every figure of the row recomputed from the npz files with numpy; the plant is the
    scenario's truth (2 kg, mu 0.45) and the model the scenario's (1.6 kg)."""
    _, out = scenario_run
    s = json.loads((out / "robustness_summary.json").read_text())
    row = s["rows"][0]
    assert s["plant"]["object_mass_kg"] == pytest.approx(2.0)
    assert s["plant"]["model_object_mass_kg"] == pytest.approx(1.6)
    assert s["plant"]["friction"] == pytest.approx(0.45) == s["mu_true"]
    res = SimResult.load(out / "robustness_tracker.npz")
    assert res.meta["plant_object_mass"] == pytest.approx(2.0)
    assert res.meta["model"] is not None and res.meta["controller"] == "tracker"
    with np.load(out / "robustness_tracker_contacts.npz") as c:
        t, found = c["t"], c["found"]
        slip, fn_log = c["slip_speed"], c["normal_force"]
    with np.load(out / "robustness_tracker_forces.npz") as f:
        ft_t, fn, ft, margin = f["t"], f["normal"], f["tangential"], f["cone_margin"]
    dt = t[1] - t[0]
    assert row["slip_distance_mm"] == pytest.approx(1e3 * slip.sum(axis=0) * dt, rel=1e-9)
    assert row["max_slip_speed_mm_s"] == pytest.approx(1e3 * slip.max(axis=0), rel=1e-9)
    assert np.allclose(fn, fn_log, rtol=0, atol=1e-9)  # two records of the same forces
    assert np.allclose(margin, s["mu_true"] * fn - ft, atol=1e-12)
    late = ft_t > row["skip_s"]
    if late.any():
        assert row["min_normal_force_N"] == pytest.approx(fn[late].min(axis=0).tolist())
        assert row["min_cone_margin_N"] == pytest.approx(margin[late].min(axis=0).tolist())
    assert row["dropout_steps"] == (~found[1:]).sum(axis=0).tolist()
    # lost: the first run of >= 1 ms (lost_after, 10 MuJoCo steps) without the contact
    c = row["lost"]["contact"] - 1
    runs = np.lib.stride_tricks.sliding_window_view(~found[:, c], 10).all(axis=1)
    first = int(np.argmax(runs))
    assert runs.any() and row["lost"]["t"] == pytest.approx(t[first])
    assert row["dropout_steps"][c] > 10  # shorter dropouts came before, not counted as lost
    goal = np.array(s["goal_position_m"])
    X2 = paper_system().layout.x["X2"]
    err = 1e3 * np.linalg.norm(res.x[-1, X2] - goal)
    assert row["last_object_error_mm"] == pytest.approx(err, rel=1e-9)
    assert row["final_object_error_mm"] is None  # the run ended with the lost grasp


def test_the_force_minima_leave_out_the_start_up(scenario_run):
    """The held run (tracker + I with the design cone): its least normal force and cone
    margin are those after ``skip_s`` in its forces file (numpy), and leaving the start-up
    out matters there -- the forces build up from zero, so the minima over the whole run
    are lower."""
    _, out = scenario_run
    s = json.loads((out / "robustness_summary.json").read_text())
    row = s["rows"][1]
    assert row["controller"] == "tracker+I@mpc_cone" and row["lost"] is None
    with np.load(out / "robustness_tracker_I_mpc_cone_forces.npz") as f:
        t, fn, margin = f["t"], f["normal"], f["cone_margin"]
    late = t > row["skip_s"]
    assert late.any() and not late.all()
    assert row["min_normal_force_N"] == pytest.approx(fn[late].min(axis=0).tolist(), rel=1e-12)
    assert row["min_cone_margin_N"] == pytest.approx(margin[late].min(axis=0).tolist(), rel=1e-12)
    assert np.all(margin.min(axis=0) < margin[late].min(axis=0) - 0.1)


def test_the_cone_margin_agrees_with_casrolls_force_layout(scenario_run):
    """MuJoCo's forces in casroll's layout (``lam``: on the object's contact frames of the
    state, at the first MuJoCo step of each period) give the same cone margin as the
    per-step record from MuJoCo's own contact frames, at those steps."""
    _, out = scenario_run
    s = json.loads((out / "robustness_summary.json").read_text())
    res = SimResult.load(out / "robustness_tracker.npz")
    with np.load(out / "robustness_tracker_forces.npz") as f:
        margin = f["cone_margin"]
    nsub = 10
    K = min(res.t.size - 1, margin.shape[0] // nsub)
    from_lam = force_measures(res.lam[:K], s["mu_true"])["cone_margin"]
    steps = margin[np.arange(K) * nsub]
    assert np.allclose(from_lam, steps, atol=1e-6 * max(1.0, np.abs(steps).max()))


@pytest.mark.parametrize(
    "extra, words",
    [
        (["--object-mass-scale", "0.9"], "the scenario sets the plant's error"),
        (["--tactile-noise", "1e-3"], "only with --estimator"),
        (["--set", "mpc.controllers=nope"], "mpc.controllers: unknown"),
        (["--set", "model.arms=ur5"], "drives free effectors"),
    ],
)
def test_bad_robustness_input_is_exit_2_nothing_written(tmp_path, capsys, extra, words):
    out = tmp_path / "run"
    assert main(["mujoco", "robustness", "--out", str(out), *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and err.count("\n") == 0
    assert not out.exists()


def test_a_pad_losing_its_contact_through_the_cli_is_exit_1_with_results_kept(
    tmp_path, capsys, monkeypatch
):
    """``casroll mujoco centering`` (the EKF reads the pads): pad 2 reports no contact
    from 4 ms on (MuJoCo keeps it). Before, the estimator's ValueError ended the command
    with exit 1 and nothing written; now exit 1 names contact 2 and the time, the files
    up to then are kept and the folder is marked."""
    sample = TactilePads.sample

    def failing(self, view):
        if view.data.time >= 0.004 - 1e-12:
            keep = view.pair_of_geom
            view.pair_of_geom = {g: k for g, k in keep.items() if k != 1}
            try:
                return sample(self, view)
            finally:
                view.pair_of_geom = keep
        return sample(self, view)

    monkeypatch.setattr(TactilePads, "sample", failing)
    out = tmp_path / "run"
    args = ["mujoco", "centering", "--out", str(out), "--set", "simulate.T=0.02", "-q"]
    assert main(args) == 1
    (err,) = [x for x in capsys.readouterr().err.splitlines() if x.startswith("casroll: error")]
    assert "contact 2 lost at t = " in err and "tactile pad 2 reports no contact" in err
    assert "marked INCOMPLETE" in err
    assert (out / "INCOMPLETE").is_file()
    s = json.loads((out / "centering_summary.json").read_text())
    lost = s["contacts"]["lost"]
    assert lost["contact"] == 2 and 0.004 < lost["t"] <= 0.0061
    res = SimResult.load(out / "centering.npz")
    assert res.t[-1] == pytest.approx(lost["t"] - 1e-3)
    assert (out / "centering_casroll.npz").is_file()


def test_the_conservative_design_cone_holds_where_the_paper_tracker_loses_the_grasp(
    scenario_run,
):
    """The same short scenario (push at 0.1 s): the tracker with integral action and the
    MPC's design cone (0.5 mu) keeps both contacts on MuJoCo with under 1 mm of slip
    (measured 4.8 um per contact in 0.4 s; the full 3 s scenario: 20 um) and a cone margin
    of +1.8 N after the start-up, where the paper tracker loses contact 1 (at 45 ms, after
    0.75 mm of sliding)."""
    _, out = scenario_run
    s = json.loads((out / "robustness_summary.json").read_text())
    a, abl = s["rows"]
    assert abl["controller"] == "tracker+I@mpc_cone" and abl["lost"] is None
    assert abl["T_s"] == pytest.approx(0.4)
    assert max(abl["slip_distance_mm"]) < 1.0 and min(abl["min_cone_margin_N"]) > 0.1
    assert abl["dropout_steps"] == [0, 0]
    assert a["lost"] is not None and a["T_s"] < 0.1
    with np.load(out / "robustness_tracker_I_mpc_cone_contacts.npz") as c:
        assert c["found"].all()
