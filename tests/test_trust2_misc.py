"""Trust, second round: stale build leftovers, ``bench --out``, ``[mpc]`` ranges, one model
identity rule, the MPC's output hygiene.

Each test here failed before its fix (the commit that added it says how).
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from cli_run import cli_env

from casroll import codegen
from casroll.codegen import compiler
from casroll.codegen.sources import generate_sources

REPO = Path(__file__).resolve().parent.parent


# ====================================================================== item 10
def _groups() -> dict[str, list[ca.Function]]:
    x = ca.SX.sym("x", 3)
    return {
        "a": [ca.Function("st_F", [x], [ca.sin(x) * 2.0])],
        "b": [ca.Function("st_G", [x], [ca.cumsum(x)])],
    }


@pytest.fixture
def sources(tmp_path, monkeypatch) -> Path:
    monkeypatch.setenv("CASROLL_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "src"
    generate_sources(_groups(), "st", out)
    return out


def _slow_cc(path: Path, marker: Path) -> Path:
    """A 'compiler' that writes its output, records its pid and then sleeps (a long
    compile: the moment to kill the build)."""
    path.write_text(
        textwrap.dedent(
            f"""\
            #!/bin/sh
            [ "$1" = "--version" ] && {{ echo "slowcc 1.0"; exit 0; }}
            while [ $# -gt 0 ]; do [ "$1" = "-o" ] && out="$2"; shift; done
            echo partial > "$out"
            echo $$ >> {marker}
            sleep 60
            """
        )
    )
    path.chmod(0o755)
    return path


def _start_build(src: Path, cc: Path, tmp_path: Path) -> subprocess.Popen:
    code = f"from casroll import codegen; codegen.compile_sources({str(src)!r}, flags='-O2')"
    env = cli_env(tmp_path, CC=str(cc), CASROLL_CACHE=str(tmp_path / "cache"))
    return subprocess.Popen(
        [sys.executable, "-c", code], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )


def _wait_for(marker: Path, proc: subprocess.Popen, n: int = 1) -> list[int]:
    deadline = time.monotonic() + 120
    while not (marker.exists() and len(marker.read_text().split()) >= n):
        assert proc.poll() is None, proc.stderr.read()
        assert time.monotonic() < deadline, "the slow compiler did not start"
        time.sleep(0.05)
    return [int(p) for p in marker.read_text().split()]


def _leftovers(build: Path) -> list[str]:
    return sorted(p.name for p in build.iterdir() if p.name.startswith(".compile-"))


def _kill(pids) -> None:
    for pid in pids:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)


def test_a_build_killed_with_sigkill_leaves_a_folder_the_next_build_removes(
    sources, tmp_path, caplog
):
    """Before: ``build/.compile-*`` of a ``kill -9``-ed compile stayed forever (the next
    build made its own beside it)."""
    marker = tmp_path / "cc-started"
    proc = _start_build(sources, _slow_cc(tmp_path / "slowcc", marker), tmp_path)
    cc_pids = _wait_for(marker, proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    _kill(cc_pids)  # the compilers run in their own process groups: orphans now
    build = sources / "build"
    left = _leftovers(build)
    assert len(left) == 1, left
    assert compiler._owner(left[0]) == (compiler._host_tag(), proc.pid)
    (build / left[0] / "partial.o").write_text("x")  # a non-empty folder, as after a real cc
    caplog.set_level("INFO", logger="casroll.codegen")
    lib, hit = codegen.compile_sources(sources, flags="-O0")  # the real compiler
    assert not hit and lib.is_file()
    assert _leftovers(build) == []
    assert "stale leftover" in caplog.text and left[0] in caplog.text


def test_a_live_compile_keeps_its_folder_and_old_or_orphaned_leftovers_go(sources, tmp_path):
    """The cleaning never touches a compile that runs (its owner's pid is alive), even if
    called without the folder's lock; ownerless, other hosts' and stamp leftovers go by
    age (an hour), orphans of this host at once."""
    marker = tmp_path / "cc-started"
    proc = _start_build(sources, _slow_cc(tmp_path / "slowcc", marker), tmp_path)
    try:
        _wait_for(marker, proc)
        build = sources / "build"
        (live,) = _leftovers(build)
        host = compiler._host_tag()
        gone_pid = _ended_pid()
        planted = {
            f".compile-{host}-{gone_pid}-abcd": "orphan of this host",
            ".compile-old12345": "ownerless, old",
            ".compile-new12345": "ownerless, fresh",
            f".compile-ffffffff-{gone_pid}-efgh": "another host's, fresh",
            f".compile-eeeeeeee-{gone_pid}-ijkl": "another host's, old",
        }
        for name in planted:
            (build / name).mkdir()
        stamp_old = build / ".build.json.x1y2z3.json"
        stamp_new = build / ".libst_0123.json.a1b2c3.json"
        for f in (stamp_old, stamp_new):
            f.write_text("{")
        old = time.time() - compiler.STALE_AFTER_S - 60
        for name in (".compile-old12345", f".compile-eeeeeeee-{gone_pid}-ijkl"):
            os.utime(build / name, (old, old))
        os.utime(stamp_old, (old, old))
        removed = {p.name for p in compiler.clean_stale(build)}
        assert removed == {
            f".compile-{host}-{gone_pid}-abcd",
            ".compile-old12345",
            f".compile-eeeeeeee-{gone_pid}-ijkl",
            stamp_old.name,
        }
        assert live in _leftovers(build) and (build / live).is_dir()  # the running compile
        assert stamp_new.exists() and (build / ".compile-new12345").is_dir()
        assert proc.poll() is None  # still compiling
    finally:
        proc.kill()
        proc.wait(timeout=30)
        _kill([int(p) for p in marker.read_text().split()] if marker.exists() else [])


def _ended_pid() -> int:
    """The pid of a process that has ended (and been reaped)."""
    p = subprocess.Popen(["true"])
    p.wait()
    return p.pid


# ====================================================================== item 17
@pytest.fixture(scope="module")
def plan10(tmp_path_factory) -> Path:
    """A valid plan of the default model on a coarse grid (``plan.N = 10``)."""
    from casroll.cli.driver import main

    out = tmp_path_factory.mktemp("plan10") / "p"
    assert main(["plan", "--set", "plan.N=10", "--out", str(out), "-q"]) == 0
    return out / "plan.npz"


def test_one_identity_rule_for_compare_crosscheck_and_export(plan10, tmp_path):
    """Before: ``crosscheck`` and ``export`` refused this plan ('its states break this
    model's contacts (0.000352 m contact gap)': a residual test on the collocation points)
    while ``compare`` accepted it (its recorded definition); now all three ask the
    recorded definition (``casroll.model.identity.recorded_model_changes``)."""
    from dataclasses import replace

    from casroll.cli.driver import main
    from casroll.io.recording import GAP_TOL, load_recording, model_mismatch
    from casroll.ocp import Plan
    from casroll.ocp.jobs import grasp_planner, planning_model
    from casroll.scenario.config import build_system, load_config

    cfg = load_config(overrides=["plan.N=10"])
    rec = load_recording(plan10)
    system = build_system(cfg, object_mass=rec.object_mass)

    def gap_of(r) -> float:
        res = system.residuals.map(r.t.size)(r.x.T)
        return float(abs(res[system.residuals.name_out().index("gap")]).full().max())

    # The reason for the old refusal, measured independently: a plan of the full NLP
    # (effectors' poses collocated) meets the contacts only to the collocation's accuracy
    # (between the nodes, at its points); the default (reduced NLP) plan lifts the poses
    # from the contacts, exactly at its points -- the residual test would pass it.
    full = replace(grasp_planner(cfg), formulation="full", quiet=True).solve()
    rec_full = load_recording(full.save(tmp_path / "full.npz"))
    assert gap_of(rec_full) > GAP_TOL
    assert model_mismatch(rec_full, system) is None  # the recorded definition: accepted
    assert gap_of(rec) < 1e-12
    plan = Plan.load(plan10)
    assert plan.model_changes(planning_model(cfg)) == []  # compare's rule
    assert model_mismatch(rec, system) is None  # crosscheck's and export's rule
    out = tmp_path / "export"
    assert main(["export", str(plan10), "--set", "plan.N=10", "--out", str(out), "-q"]) == 0
    assert (out / "summary.json").is_file()
    # Another model: both rules refuse it and name the same difference.
    other = load_config(overrides=["plan.N=10", "model.object_size=[0.11]"])
    changes = plan.model_changes(planning_model(other))
    why = model_mismatch(rec, build_system(other, object_mass=rec.object_mass))
    assert changes and changes[0].startswith("object: Sphere(radius=0.1) (plan) != ")
    assert why is not None and why.startswith("object: Sphere(radius=0.1) (file) != ")
    bad = tmp_path / "bad"
    args = ["--set", "model.object_size=[0.11]", "--out", str(bad)]
    assert main(["export", str(plan10), *args]) == 2 and not bad.exists()
    assert main(["crosscheck", str(plan10), *args]) == 2 and not bad.exists()


def test_a_plan_without_its_model_is_refused_by_every_consumer(plan10, tmp_path):
    """A plan file that records no model: ``compare`` refused it, ``crosscheck`` and
    ``export`` judged it by the residual test (which cannot tell for plans)."""
    import json

    import numpy as np

    from casroll.io.recording import load_recording, model_mismatch
    from casroll.ocp import Plan
    from casroll.ocp.jobs import planning_model
    from casroll.scenario.config import build_system, load_config

    with np.load(plan10) as d:
        arrays = {k: d[k] for k in d.files}
    meta = json.loads(str(arrays["meta"]))
    del meta["problem"]["model"], meta["problem"]["model_hash"]
    arrays["meta"] = np.array(json.dumps(meta))
    old = tmp_path / "old.npz"
    np.savez(old, **arrays)
    cfg = load_config(overrides=["plan.N=10"])
    assert "records no model" in Plan.load(old).model_changes(planning_model(cfg))[0]
    rec = load_recording(old)
    why = model_mismatch(rec, build_system(cfg, object_mass=rec.object_mass))
    assert why is not None and "records no model" in why


# ====================================================================== item 16
_BAD_MPC = {
    "mass_error": -1.0,
    "mu_factor": 0.0,
    "push_force": "[1.0, 2.0]",
    "push_start": -0.5,
    "push_duration": -0.1,
    "noise_contact": -1e-4,
    "noise_position": -1e-4,
    "noise_angle": -1e-4,
    "seed": -1,
    "control_period": 0.0,
    "integral_time": 0.0,
    "integral_limit": -1.0,
    "horizon": 0,
    "step": -0.01,
    "cone_margin": 1.5,
    "margin": -0.5,
    "mu_torsion": 0.0,
    "facets": 2,
    "replan_period": -0.1,
    "replan_window": 0.0,
    "replan_N": 1,
    "recovery_time": 0.0,
    "replan_tol": 0.0,
    "replan_constr_viol_tol": -1e-8,
    "replan_mu_init": 0.0,
    "replan_max_iter": 0,
    "replan_feas_tol": 0.0,
    "replan_degree": 10,
}


def test_every_numeric_mpc_key_has_its_range_checked_at_load():
    """Before, 12 of these loaded and failed only inside ``casroll mpc`` (after the plan:
    exit 1) or were taken silently (``cone_margin = 1.5``: a design cone wider than the
    model's friction); the others were refused by the scenario with messages that did not
    always name the key (``mass, mu_model and mu_factor must be positive``)."""
    from casroll.base.defaults import DEFAULTS
    from casroll.base.errors import ConfigError
    from casroll.scenario.config import MPC_RANGES, load_config

    numeric = {k for k, v in DEFAULTS["mpc"].items() if not isinstance(v, (str, bool))}
    numeric.discard("replan_reduced_pivot_order")  # a choice (MUMPS orderings): the scenario's
    assert numeric == set(MPC_RANGES) == set(_BAD_MPC)
    for key, value in _BAD_MPC.items():
        with pytest.raises(ConfigError, match=rf"^mpc\.{key} must be .*, got "):
            load_config(overrides=[f"mpc.{key}={value}"])
    load_config(overrides=["mpc.noise_contact=0.0", "mpc.seed=0", "mpc.cone_margin=1.0"])


def test_relations_of_mpc_keys_are_checked_before_planning():
    from casroll.base.errors import ConfigError
    from casroll.ocp.jobs_mpc import scenario_from_config
    from casroll.ocp.robustness import Scenario
    from casroll.scenario.config import load_config

    for sets, fragment in (
        (["mpc.control_period=0.007", "mpc.replan_period=0.105"], "the episode (plan T) 3 s"),
        (["mpc.replan_period=0.5", "mpc.replan_window=0.2"], "replan_period 0.5 s is longer"),
        (["mpc.push_start=3.0"], "the push would never act"),
        (['mpc.solver="nope"'], "solver must be one of daqp"),
    ):
        with pytest.raises(ConfigError, match=fragment.replace("(", r"\(").replace(")", r"\)")):
            scenario_from_config(load_config(overrides=sets))
    scenario_from_config(load_config(overrides=["mpc.push_start=3.0", "mpc.push_duration=0"]))
    with pytest.raises(ValueError, match=r"^mpc_cone_margin must be in \(0, 1\]"):
        Scenario(mpc_cone_margin=2.0)  # the API names its own field
    with pytest.raises(ValueError, match=r"^seed must be an integer >= 0"):
        Scenario(seed=-1)


@pytest.mark.parametrize(
    ("setting", "key"), [("mpc.noise_contact=-1e-4", "noise_contact"), ("mpc.seed=-1", "seed")]
)
def test_casroll_mpc_refuses_bad_mpc_values_before_planning(tmp_path, setting, key):
    """Before: exit 1 after the offline plan (``MeasurementNoise.contact must be >= 0`` /
    numpy's ``expected non-negative integer``), its results folder marked INCOMPLETE."""
    from cli_run import assert_clean_error, run_cli

    out = tmp_path / "mpc"
    p = run_cli(["mpc", "--set", setting, "--out", out], tmp_path, timeout=300)
    assert p.returncode == 2, p.stderr
    assert_clean_error(p.stderr, f"mpc.{key} must be")
    assert not out.exists() and not (tmp_path / "casroll-runs").exists()
    assert "offline plan" not in p.stderr  # refused before the plan


# ====================================================================== item 11
def test_bench_out_writes_the_table_and_its_numbers(tmp_path):
    """Before: ``casroll bench --out DIR`` printed the table and wrote nothing (DIR was not
    even made): ``--out`` was silently ignored."""
    import json

    from cli_run import run_cli

    out = tmp_path / "bench"
    p = run_cli(["bench", "--out", out, "-q"], tmp_path, timeout=600)
    assert p.returncode == 0, p.stderr
    table = p.stdout.strip()
    assert (out / "bench.txt").read_text().strip() == table
    summary = json.loads((out / "summary.json").read_text())
    rows = summary["bench"]
    assert [r["path"] for r in rows] == [
        "SX VM, reference law",
        "SX VM, lean law",
        "casadi.external",
        "buffer() call",
    ]
    printed = [float(line.split()[-1]) for line in table.splitlines()[1:]]
    assert printed == [round(r["us_per_call"], 2) for r in rows]
    assert all(r["us_per_call"] > 0 for r in rows)
    assert not (out / "INCOMPLETE").exists() and sorted(os.listdir(out)) == [
        "bench.txt",
        "summary.json",
    ]


def test_bench_out_into_a_used_folder_is_refused_before_measuring(tmp_path):
    from cli_run import assert_clean_error, run_cli

    used = tmp_path / "used"
    used.mkdir()
    (used / "keep.txt").write_text("mine")
    p = run_cli(["bench", "--out", used], tmp_path, timeout=600)
    assert p.returncode == 2, p.stderr
    assert_clean_error(p.stderr, f"results folder {used} is in use")
    assert sorted(os.listdir(used)) == ["keep.txt"] and p.stdout == ""


# ====================================================================== item 20
def _qp(**kw):
    from casroll.control.law import Gains
    from casroll.mpc import MpcQP

    g = Gains()
    return MpcQP(5, 0.01, g.kp, g.kd, mu=0.35, fn_min=5.0, mu_torsion=0.02, **kw)


def test_building_the_qpoases_fallback_prints_nothing(capfd, caplog):
    """Before: every qpOASES solver built printed its 10-line licence banner on stdout
    (whatever ``printLevel``), into ``casroll mpc``'s output."""
    caplog.set_level("DEBUG", logger="casroll.mpc.qp")
    qp = _qp(solver="qpoases")
    qp.prepare()
    out, err = capfd.readouterr()
    assert out == "" and "qpOASES" not in err
    assert "qpOASES -- An Implementation of the Online Active Set Strategy" in caplog.text


def test_nothing_is_built_inside_a_control_period(monkeypatch):
    """Before: the controllers built their law functions in their first period (22 s of
    compiling in a cold cache, counted in ``controller_ms_max``), the MPC's Python path its
    solver at its first period and the qpOASES fallback at the first period that needed it
    (385 ms warm, 8.2 s cold). Now the controllers' ``reset`` (before the loop) builds
    them. Here every QP try fails the (impossible) KKT check, so each MPC period runs daqp
    and the fallback."""
    from casroll import paper_system
    from casroll.control.law import Tracker
    from casroll.mpc import MpcController, MpcQP, TrackerController, TruePlant, run_episode
    from casroll.mpc import control as mpc_control
    from casroll.scenario.tasks import centering_task

    builds, where = [], {"in_period": False}
    real_conic, real_fns = MpcQP._conic, mpc_control.compiled_or_vm

    def conic(self, name, extra):
        builds.append((name, where["in_period"]))
        return real_conic(self, name, extra)

    def fns(functions, tag, compiled):
        builds.append((tag, where["in_period"]))
        return real_fns(functions, tag, compiled)

    def in_period(cls):
        real = cls.__call__

        def call(self, *args):
            where["in_period"] = True
            try:
                return real(self, *args)
            finally:
                where["in_period"] = False

        monkeypatch.setattr(cls, "__call__", call)

    monkeypatch.setattr(MpcQP, "_conic", conic)
    monkeypatch.setattr(mpc_control, "compiled_or_vm", fns)
    in_period(MpcController)
    in_period(TrackerController)
    system = paper_system()
    task = centering_task(system, offset1=(0.01, -0.005), offset3=(-0.005, 0.01), lift=0.02)
    tr = Tracker(system, task.output)
    p = Tracker.params()
    plant = TruePlant(system, 1e-3, compiled=False)
    tc = TrackerController(tr, task.reference, p, compiled=False)
    run_episode(tc, plant, task.x0, 0.002)
    mc = MpcController(tr, task.reference, _qp(kkt_tol=1e-300), p, compiled=False, fast=False)
    ep = run_episode(mc, plant, task.x0, 0.003)
    assert ep.qp_failed.all()  # the fallback was tried in every period
    assert sorted(builds) == [
        ("daqp", False),
        ("mpc_law", False),
        ("mpc_law_maps", False),
        ("qpoases", False),
    ]
    row = ep.summary(0.5, ep.x[-1, system.layout.x["X2"]])
    assert row["controller_setup_ms"] >= 0 and "controller_ms_max" in row


def test_slip_is_judged_at_every_integrator_step():
    """Before: the summary judged the forces at the control samples only, so a slip
    inside a period (here at the end of its second RK4 step) was not seen."""
    from casroll import paper_system
    from casroll.control.forces import force_measures
    from casroll.mpc import Episode

    K, s, mu = 4, 2, 0.5
    inside = np.array([0.0, 0.0, -10.0, 0.0, 0.0, 0.0, -10.0, 0.0])  # fn 10 N, no Ft
    lam = np.tile(inside, (K, 1))
    steps = np.tile(inside, (K, s, 1))
    steps[2, 1, 0] = 6.0  # contact 1 at the end of period 2: |Ft| 6 N > mu fn = 5 N
    assert force_measures(steps[2, 1][None], mu)["cone_margin"][0, 0] == pytest.approx(-1.0)
    system = paper_system()
    period = 1e-3
    ep = Episode(
        name="synthetic",
        t=np.arange(K + 1) * period,
        x=np.zeros((K + 1, 38)),
        x_measured=np.zeros((K, 38)),
        tau=np.zeros((K, 12)),
        lam=lam,
        y_ref=np.zeros((K, 10)),
        cone_ok=np.ones(K, bool),
        qp_violated=np.zeros(K, bool),
        qp_failed=np.zeros(K, bool),
        qp_binding=np.zeros(K, bool),
        replanned=np.zeros(K, int),
        solve_s=np.zeros(K),
        wall_s=np.zeros(K),
        layout=system.layout,
        lam_steps=steps,
    )
    row = ep.summary(mu, np.zeros(3))
    assert row["slip"] and row["min_cone_margin_N"] == pytest.approx(-1.0)
    # one RK4 step (h = period / 2) slips: the second of period 2 (its end is outside)
    assert row["slip_time_s"] == pytest.approx(period / s)
    at_samples = ep.margins(mu)
    assert (at_samples > 0).all()  # what the control samples alone showed


def test_the_episode_records_the_forces_of_every_rk4_step():
    """The forces at the end of each RK4 step (2 per period here) are those of an
    independent integration with half the period (one RK4 step each), the torques held."""
    from casroll import paper_system
    from casroll.control.law import Tracker
    from casroll.mpc import TrackerController, TruePlant, run_episode
    from casroll.scenario.tasks import centering_task

    system = paper_system()
    task = centering_task(system, offset1=(0.01, -0.005), offset3=(-0.005, 0.01), lift=0.02)
    tr = Tracker(system, task.output)
    plant = TruePlant(system, 2e-3, substeps=2, compiled=False)
    ep = run_episode(
        TrackerController(tr, task.reference, Tracker.params(), compiled=False),
        plant,
        task.x0,
        0.01,
    )
    half = TruePlant(system, 1e-3, compiled=False)
    w = np.zeros(6)
    for k in range(ep.tau.shape[0]):
        mid = half.step(ep.x[k], ep.tau[k], w)
        end = half.step(mid, ep.tau[k], w)
        assert np.abs(end - ep.x[k + 1]).max() < 1e-12
        for j, state in enumerate((mid, end)):
            lam = half.forces(state, ep.tau[k], w)
            assert np.abs(lam - ep.lam_steps[k, j]).max() <= 1e-9 * np.abs(lam).max()
    assert ep.forces_along().shape == (5, 3, 8)


@pytest.mark.slow
def test_replans_record_their_cpu_time(tmp_path):
    """Before: ``ReplanStats`` and the summary had wall-clock times only."""
    from casroll import paper_system
    from casroll.ocp.problem import grasp_adaptation_problem
    from casroll.ocp.replan import Replanner
    from casroll.ocp.solve import GraspPlanner

    problem = grasp_adaptation_problem(paper_system(), shift=0.05, move_time=0.5, T=0.6, N=12)
    plan = GraspPlanner(problem, quiet=True).solve()
    rp = Replanner(problem, plan, 1e-3, period=0.05, window=0.3, N=6)
    rp.setup()
    rp.reset()
    x = plan.state([0.0])[0]
    for k in range(101):  # re-plans at t = 0.05 and 0.1
        rp.update(1e-3 * k, plan.state([1e-3 * k])[0] if k else x)
    st = rp.stats
    assert st.ok + st.failed == 2
    assert len(st.total_cpu_s) == len(st.total_s) == 2
    assert len(st.solve_cpu_s) == len(st.solve_s) >= st.ok
    assert all(0 < c < math.inf for c in st.total_cpu_s + st.solve_cpu_s)
    d = st.as_dict()
    assert d["replan_all_in_cpu_ms_median"] == pytest.approx(1e3 * np.median(st.total_cpu_s))
    assert d["replan_all_in_cpu_ms_max"] == pytest.approx(1e3 * max(st.total_cpu_s))
    assert d["replan_cpu_ms_median"] == pytest.approx(1e3 * np.median(st.solve_cpu_s))
