"""The robustness scenario over a family (casroll/sweep/family.py, issue 25 part 3).

The family's rows are checked against single ``run_scenario`` runs of the same draws, with
the draws' scenarios built here by hand (push in the x-z plane, mu_factor = 1 + error,
the sweep's noise seed); the Wilson interval against its closed form (the roots of
``(p - k/n)^2 = z^2 p (1 - p) / n``); the Latin hypercube's strata; bad declarations.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from casroll.sweep.family import (
    TIMING_FIELDS,
    FamilyError,
    classify_row,
    draw,
    load_family,
    run_family,
    summarize_family,
)
from casroll.sweep.report import Z95
from casroll.sweep.sampling import noise_seed
from ocp.robustness import Scenario, run_scenario

# Short episodes: a 0.8 s plan, the push at 0.3 s, the MPC without re-planning (the
# re-planner's own tests are tests/test_mpc_replan.py); the tuned model mass (-20 %).
SHORT = {
    "T": 0.8,
    "move_time": 0.6,
    "push_start": 0.3,
    "replan": False,
}


def _family(runs: int = 2, **extra) -> dict:
    return {
        "family": {"runs": runs, "seed": 7, "controllers": ["tracker", "tracker+I", "mpc+replan"]},
        "parameters": {
            "friction_error": {"dist": "lhs", "low": -0.2, "high": 0.0},
            "push_force": {"dist": "lhs", "low": 0.0, "high": 7.5},
            "push_angle": {"dist": "lhs", "low": -180.0, "high": 180.0},
        },
        "scenario": dict(SHORT),
        "execution": {"workers": 1},
        "report": {"map": ["push_force", "friction_error"], "bins": 2},
        **extra,
    }


def _by_hand(spec, k: int) -> Scenario:
    d = draw(spec, k)
    a = d["push_angle"] * math.pi / 180
    P = d["push_force"]
    return Scenario(
        **SHORT,
        mass_error=-0.2,
        mu_factor=1 + d["friction_error"],
        push_force=(P * math.cos(a), 0.0, P * math.sin(a)),
        seed=noise_seed(7, k),
    )


def test_rows_equal_single_runs_of_the_same_draws():
    spec = load_family(_family())
    rows = run_family(spec)
    assert [(r["run"], r["controller"]) for r in rows] == [
        (k, c) for k in range(2) for c in spec.controllers
    ]
    for k in range(2):
        sc = _by_hand(spec, k)
        assert sc.push_force[1] == 0.0 and 0 <= np.linalg.norm(sc.push_force) <= 7.5
        single = run_scenario(sc, spec.controllers).rows
        mine = [r for r in rows if r["run"] == k]
        for a, b in zip(mine, single, strict=True):
            assert a["mu_true"] == pytest.approx(0.5 * (1 + draw(spec, k)["friction_error"]))
            for key, v in b.items():
                if key in TIMING_FIELDS:
                    continue
                if isinstance(v, float):
                    assert a[key] == pytest.approx(v, rel=1e-9, abs=1e-12), (k, key)
                else:
                    assert a[key] == v, (k, key)
            want = (
                "ok"
                if b["min_cone_margin_N"] >= 0 and b["min_normal_force_N"] > 0
                else ("slip" if b["min_normal_force_N"] > 0 else "contact_lost")
            )
            assert a["status"] == want and a["success"] == (want == "ok")
            assert a["slip"] == (b["min_cone_margin_N"] < 0)
    s = summarize_family(spec, rows, "python3 -m casroll.sweep.family F --out D")
    for name in spec.controllers:
        c = s["controllers"][name]
        k = sum(r["success"] for r in rows if r["controller"] == name)
        assert (c["success"], c["n"]) == (k, 2)
        assert sum(e["n"] for line in c["map"] for e in line) == 2
        assert len(c["failing"]) == 2 - k
        assert all(f["rerun"].endswith(f"--run {f['run']}") for f in c["failing"])


@pytest.mark.parametrize(("k", "n"), [(0, 4), (3, 4), (4, 4), (17, 20), (190, 200), (1, 3)])
def test_wilson_interval_is_the_closed_form(k, n):
    rows = [
        {
            "run": i,
            "controller": "tracker",
            "success": i < k,
            "status": "ok" if i < k else "slip",
            "min_cone_margin_N": 0.1 if i < k else -0.1,
            "final_object_error_mm": 0.05,
            "mass_error": -0.2,
            "friction_error": -0.1,
            "push_force": 5.0,
            "push_angle": -90.0,
            "draw_wall_s": 1.0,
            "draw_cpu_s": 1.0,
        }
        for i in range(n)
    ]
    spec = load_family(_family(runs=n, family={"runs": n, "seed": 7, "controllers": ["tracker"]}))
    lo, hi = summarize_family(spec, rows)["controllers"]["tracker"]["wilson95"]
    # The Wilson ends are the roots p of (p - ph)^2 = z^2 p (1 - p) / n in [0, 1].
    ph, z2 = k / n, Z95**2
    roots = np.roots([1 + z2 / n, -(2 * ph + z2 / n), ph * ph])
    assert lo == pytest.approx(min(roots.real), abs=1e-12)
    assert hi == pytest.approx(max(roots.real), abs=1e-12)


def test_draws_are_latin_hypercube_strata():
    spec = load_family(_family(runs=12))
    for name, (low, high) in {
        "friction_error": (-0.2, 0.0),
        "push_force": (0.0, 7.5),
        "push_angle": (-180.0, 180.0),
    }.items():
        u = np.array([(draw(spec, k)[name] - low) / (high - low) for k in range(12)])
        assert sorted(np.floor(u * 12).astype(int)) == list(range(12)), name
    assert len({draw(spec, k)["noise_seed"] for k in range(12)}) == 12
    assert draw(spec, 3) == draw(load_family(_family(runs=12)), 3)  # seeded per index
    # not varied: the tuned scenario's value (not the sweep's default of 0)
    assert {draw(spec, k)["mass_error"] for k in range(12)} == {-0.2}


def test_classify_row():
    s = {"min_cone_margin": 0.0, "min_normal_force": 0.0}
    assert classify_row({"min_cone_margin_N": 0.0, "min_normal_force_N": 3.0}, s) == "ok"
    assert classify_row({"min_cone_margin_N": -1e-6, "min_normal_force_N": 3.0}, s) == "slip"
    assert classify_row({"min_cone_margin_N": 0.0, "min_normal_force_N": 0.0}, s) == (
        "contact_lost"
    )
    assert classify_row({"error": "ValueError: x"}, s) == "error"


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"parameters": {"mass": {"dist": "lhs", "low": 0, "high": 1}}}, "unknown parameter"),
        (
            {"parameters": {"mass_error": {"dist": "grid", "values": [-0.1, 0.1, 0.2]}}},
            "not a multiple of the grid",
        ),
        ({"parameters": {"push_force": {"dist": "lhs", "low": -1.0, "high": 7.5}}}, ">= 0"),
        ({"parameters": {"friction_error": {"dist": "lhs", "low": 0.0, "high": -0.2}}}, "low <"),
        ({"scenario": {**SHORT, "push_start": 2.0}}, "push_start"),
        ({"scenario": {"mu_factor": 0.9}}, "not a settable field"),
        ({"family": {"runs": 2, "controllers": ["pid"]}}, "unknown ['pid']"),
        ({"family": {"seed": 1}}, "runs is missing"),
        ({"sweep": {}}, "sweep"),
    ],
)
def test_bad_declarations_are_refused(change, message):
    data = _family(runs=2)
    for section, table in change.items():
        if section in ("family", "scenario"):
            data[section] = table
        else:
            data.setdefault(section, {}).update(table)
    with pytest.raises(FamilyError, match=message.replace("[", r"\[").replace("]", r"\]")):
        load_family(data)


def test_example_spec_loads():
    path = Path(__file__).resolve().parents[1] / "examples" / "sweeps" / "mpc_family.toml"
    spec = load_family(path)
    assert spec.runs % 5 == 0 and spec.controllers == ("tracker", "tracker+I", "mpc+replan")
    masses = sorted({draw(spec, k)["mass_error"] for k in range(spec.runs)})
    assert masses == pytest.approx([-0.3, -0.25, -0.2, 0.0, 0.3])


def test_cli_bad_input_exits_2_and_writes_nothing(tmp_path, capsys):
    from casroll.sweep.family import main

    bad = tmp_path / "bad.toml"
    bad.write_text(
        '[family]\nruns = 3\n[parameters.mass_error]\ndist = "grid"\nvalues = [0, 0.1]\n'
    )
    out = tmp_path / "out"
    assert main([str(bad), "--out", str(out)]) == 2
    assert "not a multiple of the grid" in capsys.readouterr().err
    assert not out.exists()
    good = Path(__file__).resolve().parents[1] / "examples" / "sweeps" / "mpc_family.toml"
    assert main([str(good), "--out", str(out), "--run", "50"]) == 2
    assert "runs 0..49" in capsys.readouterr().err
    out.mkdir()
    (out / "other.txt").write_text("x")
    assert main([str(good), "--out", str(out)]) == 2
    assert "not a new or empty folder" in capsys.readouterr().err
