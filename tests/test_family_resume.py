"""The family's rows are written as draws finish: an interrupted family keeps them, and
``--resume`` runs only the draws it lacks (the scenario replaced by a stand-in: no plan,
no episode, milliseconds)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import casroll.sweep.family as fam

FAMILY = Path(__file__).resolve().parents[1] / "examples" / "sweeps" / "mpc_family.toml"


@pytest.fixture
def stand_in(monkeypatch):
    calls: list[int] = []
    stop: set[int] = set()

    def run_draw(spec, index, compiled=None):
        if index in stop:
            raise KeyboardInterrupt
        calls.append(index)
        return [
            {
                "run": index,
                **fam.draw(spec, index),
                "controller": c,
                "min_cone_margin_N": 1.0,
                "min_normal_force_N": 5.0,
                "final_object_error_mm": 0.1,
                "status": "ok",
                "success": True,
                "draw_wall_s": 0.0,
                "draw_cpu_s": 0.0,
            }
            for c in spec.controllers
        ]

    monkeypatch.setattr(fam, "run_draw", run_draw)
    monkeypatch.setattr(fam, "plot_family", lambda summary, path: path)
    return calls, stop


def test_an_interrupted_family_keeps_its_finished_draws_and_resumes(tmp_path, stand_in, capsys):
    calls, stop = stand_in
    out = tmp_path / "out"
    args = [str(FAMILY), "--out", str(out), "--runs", "5", "--workers", "1"]
    stop.add(3)
    assert fam.main(args) == 130
    assert "--resume" in capsys.readouterr().err
    kept = [json.loads(s) for s in (out / fam.PARTIAL).read_text().splitlines()]
    assert sorted({r["run"] for r in kept}) == [0, 1, 2] and len(kept) == 9  # 3 controllers
    # a crash cut the last line: that draw is incomplete and runs again
    text = (out / fam.PARTIAL).read_text().splitlines()
    (out / fam.PARTIAL).write_text("\n".join(text[:-1]) + "\n" + text[-1][:10])
    stop.clear()
    calls.clear()
    assert fam.main(args) == 2  # the folder is not empty: resume explicitly
    assert "--resume" in capsys.readouterr().err
    assert fam.main([*args, "--resume"]) == 0
    assert calls == [2, 3, 4]
    rows = (out / "runs.csv").read_text().splitlines()
    assert len(rows) == 1 + 5 * 3
    assert not (out / fam.PARTIAL).exists()


def test_resume_without_rows_is_refused(tmp_path, stand_in, capsys):
    out = tmp_path / "none"
    assert fam.main([str(FAMILY), "--out", str(out), "--resume"]) == 2
    assert "nothing to continue" in capsys.readouterr().err
    assert not out.exists()


def test_report_of_rows_from_fewer_controllers(tmp_path, stand_in, capsys):
    """``--report`` on the rows of a family run with ``--controllers`` a subset: without the
    same subset no draw is whole, which is one line and exit 2 (it was a matplotlib
    traceback); with it, the summary counts exactly the draws that ran, and runs nothing."""
    calls, _ = stand_in
    spec = fam.load_family(FAMILY)
    common = {"min_cone_margin_N": 1.0, "min_normal_force_N": 5.0, "status": "ok"}
    common |= {"final_object_error_mm": 0.1, "success": True}
    common |= {"draw_wall_s": 0.0, "draw_cpu_s": 0.0}
    rows = [{"run": k, **fam.draw(spec, k), "controller": "tracker", **common} for k in (0, 2)]
    part = tmp_path / "part"
    part.mkdir()
    (part / fam.PARTIAL).write_text("".join(json.dumps(r) + "\n" for r in rows))
    assert fam.main([str(FAMILY), "--out", str(part), "--report"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--controllers" in err[0] and "no draw" in err[0]
    assert fam.main([str(FAMILY), "--out", str(part), "--report", "--controllers", "tracker"]) == 0
    assert calls == []
    summary = json.loads((part / "summary.json").read_text())
    assert summary["controllers"]["tracker"]["n"] == 2
    assert (part / fam.PARTIAL).exists()  # kept for --resume
