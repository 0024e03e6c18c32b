"""The scenario family on the MuJoCo plant (casroll/sweep/mujoco_family.py), slip measured
by MuJoCo.

The runner's rows and summary are checked against the per-run results they aggregate: every
figure recomputed with numpy from the MuJoCo runs' own arrays (contact forces per MuJoCo
step, slip distance and speed, the steps without contact), the status classified here by
hand, the success counts and Wilson intervals summed here. A draw with a known outcome
fails by MuJoCo's slip for every controller: a 400 N push down for 50 ms on the 2 kg ball,
where the two contacts' friction can hold at most 2 x 0.45 x 200 N = 180 N (the MPC's force
bound 200 N per axis caps each normal force; the tracker's squeeze is far less). The same
draw without the push holds under the MPC with the model-error estimator.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")

import casroll.mujoco.robust as robust
import casroll.sweep.family as fam
from casroll.sweep.family import FamilyError, load_family, run_family, summarize_family
from casroll.sweep.mujoco_family import MUJOCO_SUCCESS
from casroll.sweep.report import wilson

# A short scenario (0.4 s plan, N = 10, the push at 0.1 s, no re-planning: its own tests are
# tests/test_mpc_replan.py), the tuned model and friction error (-20 %, -10 %), the push
# straight down: 0 N and 400 N.
SHORT = {"T": 0.4, "plan_N": 10, "move_time": 0.3, "push_start": 0.1, "replan": False}
PUSHES = [0.0, 400.0]


def _family(**extra) -> dict:
    return {
        "family": {
            "runs": 2,
            "seed": 3,
            "controllers": ["tracker+I", "mpc+est"],
            "plant": "mujoco",
        },
        "parameters": {"push_force": {"dist": "grid", "values": PUSHES}},
        "scenario": dict(SHORT),
        "execution": {"workers": 1},
        "report": {"map": ["push_force", "friction_error"], "bins": 2},
        **extra,
    }


@pytest.fixture(scope="module")
def family_run():
    """The family's rows, and every MuJoCo result the runner aggregated (caught on the way)."""
    seen = []
    real = robust.run_robustness

    def catch(*args, **kw):
        res = real(*args, **kw)
        seen.append(res)
        return res

    mp = pytest.MonkeyPatch()
    mp.setattr(robust, "run_robustness", catch)
    try:
        spec = load_family(_family())
        rows = run_family(spec)
    finally:
        mp.undo()
    return spec, rows, seen


def _by_hand(res, name: str, skip: float) -> dict:
    """A controller's figures from its MuJoCo run's arrays, and its status."""
    r = res.runs[name]
    f, c = r.forces, r.run.contacts
    late = f.t > skip
    fn, ft = f.normal[late], f.tangential[late]
    use = np.divide(ft, f.mu * fn, out=np.zeros_like(ft), where=fn > 0)  # no contact: 0
    out = {
        "max_cone_use": float(use.max()),
        "min_cone_margin_N": float((f.mu * f.normal[late] - f.tangential[late]).min()),
        "min_normal_force_N": float(f.normal[late].min()),
        "slip_distance_mm": float(1e3 * c.slip_distance[-1].max()),
        "max_slip_speed_mm_s": float(1e3 * c.slip_speed.max()),
        "dropout_steps": int((~c.found[1:]).sum(axis=0).max()),
        "lost": r.run.lost,
    }
    s = MUJOCO_SUCCESS
    lost = (
        out["lost"] is not None
        or out["dropout_steps"] > 0
        or not out["min_normal_force_N"] > s["min_normal_force"]
    )
    slip = (
        out["max_cone_use"] >= s["max_cone_use"]
        or out["slip_distance_mm"] > s["max_slip_distance"]
        or out["max_slip_speed_mm_s"] > s["max_slip_speed"]
    )
    out["status"] = "contact_lost" if lost else "slip" if slip else "ok"
    return out


def test_rows_and_summary_are_the_mujoco_runs_they_aggregate(family_run):
    spec, rows, seen = family_run
    assert len(seen) == 2  # one MuJoCo scenario per draw, every controller in it
    assert [(r["run"], r["controller"]) for r in rows] == [
        (k, c) for k in range(2) for c in spec.controllers
    ]
    for k, res in enumerate(seen):
        sc = res.scenario
        assert sc.push_force == pytest.approx((0.0, 0.0, -PUSHES[k]), abs=1e-12)
        assert sc.mu_factor == pytest.approx(0.9) and sc.mass_error == pytest.approx(-0.2)
        assert res.plant["object_mass_scale"] == pytest.approx(1 / 0.8)
        for name in spec.controllers:
            row = next(r for r in rows if r["run"] == k and r["controller"] == name)
            hand = _by_hand(res, name, spec.mujoco["skip"])
            for key in ("max_cone_use", "min_cone_margin_N", "min_normal_force_N"):
                assert row[key] == pytest.approx(hand[key], rel=1e-12, abs=1e-12), key
            for key in ("slip_distance_mm", "max_slip_speed_mm_s"):
                assert row[key] == pytest.approx(hand[key], rel=1e-12, abs=1e-15), key
            assert row["dropout_steps"] == hand["dropout_steps"]
            assert (row["lost"] is None) == (hand["lost"] is None)
            assert row["status"] == hand["status"] and row["success"] == (hand["status"] == "ok")
            assert row["plant"] == "mujoco" and row["push_force"] == PUSHES[k]
    summary = summarize_family(spec, rows, "python3 -m casroll.sweep.family F --out R")
    for name in spec.controllers:
        mine = [r for r in rows if r["controller"] == name]
        ok = sum(r["status"] == "ok" for r in mine)
        c = summary["controllers"][name]
        assert (c["success"], c["n"]) == (ok, 2)
        assert c["wilson95"] == pytest.approx(list(wilson(ok, 2)))
        assert c["min_cone_margin_N"] == pytest.approx(min(r["min_cone_margin_N"] for r in mine))
        assert sorted(f["run"] for f in c["failing"]) == [
            r["run"] for r in mine if r["status"] != "ok"
        ]
        for f in c["failing"]:
            assert f["rerun"].endswith(f"--run {f['run']}") and f["why"]
    json.dumps(summary)  # strict JSON: no NaN
    assert "nan" not in json.dumps(rows, default=float).lower()


def test_a_huge_push_fails_by_mujocos_slip_and_no_push_holds(family_run):
    _, rows, _ = family_run
    pushed = [r for r in rows if r["push_force"] == 400.0]
    assert len(pushed) == 2
    for r in pushed:  # MuJoCo's contact slides: its force on the cone's edge, mm of slip
        assert not r["success"] and "cone" in r["why"], (r["controller"], r["why"])
        assert r["max_cone_use"] > 0.999 and r["slip_distance_mm"] > 0.1
    still = next(r for r in rows if r["push_force"] == 0.0 and r["controller"] == "mpc+est")
    assert still["success"] and still["why"] == [], still["why"]
    assert still["max_cone_use"] < 0.95 and still["slip_distance_mm"] < 0.05
    # (d)'s estimate of the object's mass at the end (truth 2 kg, the model's 1.6 kg)
    assert abs(still["mass_estimate_kg"] - 2.0) < 0.1


@pytest.mark.parametrize(
    ("change", "words"),
    [
        ({"family": {"runs": 2, "plant": "bullet"}}, "plant = 'bullet'"),
        ({"mujoco": {"state": "guess"}}, "state = 'guess'"),
        ({"mujoco": {"skip": -1}}, "skip = -1"),
        ({"mujoco": {"dt": 1}}, "[mujoco] dt: unknown key"),
        ({"success": {"min_cone_margin": 0.0}}, "min_cone_margin"),
    ],
)
def test_bad_mujoco_family_input_is_one_line(change, words):
    data = _family()
    for k, v in change.items():
        data.setdefault(k, {}).update(v)
    with pytest.raises(FamilyError) as err:
        load_family(data)
    assert words in str(err.value) and "\n" not in str(err.value)


def test_mujoco_keys_need_the_mujoco_plant():
    data = _family(mujoco={"state": "ekf"})
    data["family"].pop("plant")
    with pytest.raises(FamilyError, match=r"\[mujoco\] is for \[family\] plant"):
        load_family(data)
    with pytest.raises(FamilyError, match="max_cone_use"):
        data.pop("mujoco")
        data["success"] = {"max_cone_use": 0.9}
        load_family(data)


def test_report_summarizes_the_finished_draws_without_running(tmp_path, monkeypatch, capsys):
    """``--report``: the summary of a family stopped early, from its partial file, nothing
    run, the partial file kept for ``--resume``."""
    path = tmp_path / "f.toml"
    path.write_text(
        '[family]\nruns = 4\nseed = 3\ncontrollers = ["tracker"]\nplant = "mujoco"\n'
        '[parameters.push_force]\ndist = "lhs"\nlow = 0.0\nhigh = 7.5\n'
    )
    spec = load_family(path)
    out = tmp_path / "out"
    out.mkdir()
    rows = [
        {
            "run": k,
            **fam.draw(spec, k),
            "controller": "tracker",
            "min_cone_margin_N": 0.1 * k,
            "min_normal_force_N": 5.0,
            "final_object_error_mm": None,
            "status": "ok" if k else "slip",
            "success": bool(k),
            "why": [] if k else ["cone"],
            "draw_wall_s": 1.0,
            "draw_cpu_s": 1.0,
        }
        for k in (0, 2)
    ]
    (out / fam.PARTIAL).write_text("".join(json.dumps(r) + "\n" for r in rows))

    def no_runs(*a, **k):
        raise AssertionError("--report ran a draw")

    monkeypatch.setattr(fam, "run_draw", no_runs)
    monkeypatch.setattr(fam, "plot_family", lambda summary, p: p)
    assert fam.main([str(path), "--out", str(out), "--report"]) == 0
    s = json.loads((out / "summary.json").read_text())
    c = s["controllers"]["tracker"]
    assert (c["success"], c["n"], s["timings"]["draws"]) == (1, 2, 2)
    assert c["failing"][0]["run"] == 0 and c["failing"][0]["why"] == ["cone"]
    assert (out / fam.PARTIAL).is_file()
    capsys.readouterr()
    assert fam.main([str(path), "--out", str(tmp_path / "none"), "--report"]) == 2
    assert "--report" in capsys.readouterr().err


# A family run as a process with 2 workers, its draws replaced by a stand-in (module level,
# so that the spawned workers, which import this script as their main module, have it too):
# draw 0 finishes at once, every other draw takes a minute.
_DRIVER = """
import signal, sys, time
import casroll.sweep.family as fam

# as a terminal starts it: Ctrl-C raises (a process started with SIGINT ignored, e.g. from a
# background job of a non-interactive shell, keeps it ignored)
signal.signal(signal.SIGINT, signal.default_int_handler)

def run_draw(spec, index, compiled=None):
    if index:
        time.sleep(60)
    return [{"run": index, **fam.draw(spec, index), "controller": c, "min_cone_margin_N": 1.0,
             "min_normal_force_N": 5.0, "final_object_error_mm": 0.1, "status": "ok",
             "success": True, "draw_wall_s": 0.0, "draw_cpu_s": 0.0} for c in spec.controllers]

fam.run_draw = run_draw
if __name__ == "__main__":
    sys.exit(fam.main(sys.argv[1:]))
"""


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads the processes from /proc")
def test_ctrl_c_stops_a_family_with_workers_at_once(tmp_path):
    """Ctrl-C (SIGINT to the process group, as a terminal sends it) while 2 workers run
    minute-long draws: exit 130 within seconds, the finished draw's rows kept, no worker
    left. (Before, the workers took the interrupt as a draw's error, ran on and took the
    draws queued to them, and the pool's exit waited: minutes.)"""
    import signal
    import subprocess
    import sys
    import time

    driver = tmp_path / "driver.py"
    driver.write_text(_DRIVER)
    family = Path(__file__).resolve().parents[1] / "examples" / "sweeps" / "mpc_family.toml"
    out = tmp_path / "out"
    args = [str(family), "--out", str(out), "--runs", "5", "--workers", "2"]
    proc = subprocess.Popen(
        [sys.executable, str(driver), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        line = proc.stdout.readline()  # the first draw's line: the workers are running
        assert line.startswith("run 0 done"), line + proc.stderr.read()
        workers = _children(proc.pid)
        assert workers
        tic = time.monotonic()
        os.killpg(proc.pid, signal.SIGINT)
        rc = proc.wait(timeout=60)
        took = time.monotonic() - tic
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    # the old code waited for the queued 60 s draws (minutes); at once is seconds (a loaded
    # 2-core machine can stretch the workers' termination)
    assert rc == 130 and took < 20, (rc, took)
    assert "--resume" in proc.stderr.read()
    kept = [json.loads(s) for s in (out / fam.PARTIAL).read_text().splitlines()]
    assert {r["run"] for r in kept} == {0}
    time.sleep(0.2)
    assert not [p for p in workers if _alive(p)]
