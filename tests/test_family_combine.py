"""``--report --from DIR ...``: one report of controllers run separately into several folders
equals, controller by controller and row by row, the reports of the folders alone (the
draws replaced by a stand-in: no plan, no episode, milliseconds)."""

from __future__ import annotations

import json
import math

import pytest

import casroll.sweep.family as fam

ALL = ("tracker", "tracker+I", "mpc+replan", "mpc+est")
TOML = """
[family]
runs = 6
seed = 11
controllers = ["tracker", "tracker+I", "mpc+replan", "mpc+est"]
plant = "mujoco"

[parameters.mass_error]
dist = "lhs"
low = -0.3
high = 0.3

[parameters.friction_error]
dist = "lhs"
low = -0.2
high = 0.0
"""


def _row(spec, index: int, controller: str) -> dict:
    """A MuJoCo family row whose figures depend on the draw and the controller (a row of
    one put in another's place changes the report), with the values a CSV must bring back:
    nan inside a list, None, bools, lists of strings."""
    c = ALL.index(controller)
    h = 0.37 * index + 1.1 * c
    fail = (index + c) % 3 == 0
    cone = [0.5 + 0.05 * h, 0.4 + 0.01 * h] if not fail else [1.0, 0.7]
    return {
        "run": index,
        **fam.draw(spec, index),
        "controller": controller,
        "plant": "mujoco",
        "min_cone_margin_N": 1.0 / 3.0 - 0.1 * h,
        "min_cone_margin_N_per_contact": [1.0 / 3.0 - 0.1 * h, math.nan],
        "min_normal_force_N": 5.0 + h,
        "max_cone_use": max(cone),
        "max_cone_use_per_contact": cone,
        "slip_distance_mm": 0.01 * h,
        "max_slip_speed_mm_s": 0.7 * h,
        "dropout_steps": index % 2,
        "lost": None,
        "final_object_error_mm": 0.3 * h,
        "replans_failed": index + c,
        "status": "slip" if fail else "ok",
        "success": not fail,
        "why": ["cone", "slip_speed"] if fail else [],
        "draw_wall_s": 2.0 + index,
        "draw_cpu_s": 1.5 + 0.1 * index + c,
    }


@pytest.fixture
def stand_in(monkeypatch):
    stop: set[int] = set()

    def run_draw(spec, index, compiled=None):
        if index in stop:
            raise KeyboardInterrupt
        return [_row(spec, index, c) for c in spec.controllers]

    monkeypatch.setattr(fam, "run_draw", run_draw)
    monkeypatch.setattr(fam, "plot_family", lambda summary, path: path)
    return stop


def _same(a, b) -> bool:  # equality with nan equal to nan
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def test_combined_report_equals_the_folders_reports_row_by_row(tmp_path, stand_in, capsys):
    path = tmp_path / "f.toml"
    path.write_text(TOML)
    spec = fam.load_family(path)
    f = str(path)
    d, c, ab, out = (tmp_path / n for n in ("d", "c", "ab", "all"))
    assert fam.main([f, "--out", str(d), "--controllers", "mpc+est"]) == 0
    assert fam.main([f, "--out", str(c), "--controllers", "mpc+replan"]) == 0
    stand_in.add(4)  # (a), (b) stopped at draw 4: draws 0-3 only
    assert fam.main([f, "--out", str(ab), "--controllers", "tracker,tracker+I"]) == 130
    assert fam.main([f, "--out", str(ab), "--report", "--controllers", "tracker,tracker+I"]) == 0
    capsys.readouterr()
    assert (
        fam.main(
            [f, "--out", str(out), "--report", *("--from", str(d), "--from", str(c))]
            + ["--from", str(ab)]
        )
        == 0
    )
    whole = json.loads((out / "summary.json").read_text())
    alone = {
        k: json.loads((p / "summary.json").read_text()) for k, p in (("d", d), ("c", c), ("ab", ab))
    }
    of = {"mpc+est": "d", "mpc+replan": "c", "tracker": "ab", "tracker+I": "ab"}
    assert sorted(whole["controllers"]) == sorted(spec.controllers)
    for name, k in of.items():
        assert _same(whole["controllers"][name], alone[k]["controllers"][name]), name
        assert _same(whole["map"], alone[k]["map"])
    # the runs the folders hold, and the failing draws' re-run commands are the folders'
    assert [whole["controllers"][n]["n"] for n in spec.controllers] == [4, 4, 6, 6]
    failing = whole["controllers"]["tracker"]["failing"]
    assert [e["run"] for e in failing] == [0, 3]
    assert failing[0]["rerun"].endswith("--controllers tracker,tracker+I --run 0")
    # the MuJoCo extremes are the rows' own
    rows = [_row(spec, k, "mpc+est") for k in range(6)]
    e = whole["controllers"]["mpc+est"]
    assert e["max_cone_use"] == max(max(r["max_cone_use_per_contact"]) for r in rows)
    assert e["max_slip_distance_mm"] == max(r["slip_distance_mm"] for r in rows)
    assert e["max_slip_speed_mm_s"] == max(r["max_slip_speed_mm_s"] for r in rows)
    assert e["max_dropout_steps"] == 1
    # row by row: the combined table, each folder's table and the stand-in's rows
    combined = fam.read_rows(out)
    for name, k in of.items():
        mine = [r for r in combined if r["controller"] == name]
        theirs = [
            r for r in fam.read_rows({"d": d, "c": c, "ab": ab}[k]) if r["controller"] == name
        ]
        assert len(mine) == len(theirs) == whole["controllers"][name]["n"]
        assert all(_same(x, y) for x, y in zip(mine, theirs, strict=True)), name
    from_csv = [r for r in fam.read_rows(d)]
    assert all(_same(x, _row(spec, x["run"], "mpc+est")) for x in from_csv)
    assert [r["run"] for r in from_csv] == list(range(6))
    # timings: each folder's, as its own report has them
    for t in whole["timings"]["folders"]:
        k = {str(d): "d", str(c): "c", str(ab): "ab"}[t["folder"]]
        assert {n: t[n] for n in alone[k]["timings"]} == alone[k]["timings"]


def test_bad_combinations_are_one_line_and_write_nothing(tmp_path, stand_in, capsys):
    path = tmp_path / "f.toml"
    path.write_text(TOML)
    f = str(path)
    d, c = tmp_path / "d", tmp_path / "c"
    assert fam.main([f, "--out", str(d), "--controllers", "mpc+est"]) == 0
    assert fam.main([f, "--out", str(c), "--controllers", "mpc+replan,mpc+est"]) == 0
    other = tmp_path / "g.toml"
    other.write_text(TOML.replace("seed = 11", "seed = 12"))
    capsys.readouterr()
    out = tmp_path / "all"
    cases = [
        ([f, "--out", str(out), "--from", str(d)], "--report"),
        ([f, "--out", str(out), "--report", "--from", str(d)], "no whole draw of tracker"),
        (
            [
                f,
                "--out",
                str(out),
                "--report",
                "--controllers",
                "mpc+est",
                "--from",
                str(d),
                "--from",
                str(c),
            ],
            "too",
        ),
        (
            [
                str(other),
                "--out",
                str(out),
                "--report",
                "--controllers",
                "mpc+est",
                "--from",
                str(d),
            ],
            "another family",
        ),
        (
            [
                f,
                "--out",
                str(out),
                "--report",
                "--controllers",
                "mpc+est",
                "--from",
                str(tmp_path / "none"),
            ],
            "not a family's --out",
        ),
        (
            [f, "--out", str(d), "--report", "--controllers", "mpc+est", "--from", str(c)],
            "new or empty",
        ),
    ]
    for argv, words in cases:
        assert fam.main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and words in err[0], (argv, err)
        assert not out.exists()
    # a folder with more controllers than reported: the others are left out
    assert (
        fam.main(
            [f, "--out", str(out), "--report", "--controllers", "mpc+replan", "--from", str(c)]
        )
        == 0
    )
    s = json.loads((out / "summary.json").read_text())
    assert list(s["controllers"]) == ["mpc+replan"] and s["controllers"]["mpc+replan"]["n"] == 6
