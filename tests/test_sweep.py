"""Sweep declaration, sampling, statistics and bad input (no compiling here)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from casroll.cli.driver import main
from casroll.sim.checks import Tolerances
from casroll.sweep import PARAMETERS, SweepError, load_sweep
from casroll.sweep.report import classify, wilson
from casroll.sweep.sampling import Sampler
from casroll.sweep.spec import _SUCCESS
from casroll.sweep.store import read_table, write_table


def spec_of(params=None, runs=None, **sweep):
    d = {"sweep": {"task": "centering", "seed": 5, **sweep}, "parameters": params or {}}
    if runs is not None:
        d["sweep"]["runs"] = runs
    return load_sweep(d)


@pytest.mark.parametrize(
    ("params", "runs", "match"),
    [
        (
            {"mas_error": {"dist": "uniform", "low": 0, "high": 1}},
            4,
            "unknown parameter 'mas_error'",
        ),
        ({"mass_error": {"dist": "uniform", "low": 0.3, "high": 0.1}}, 4, "low < high"),
        ({"mass_error": {"dist": "normal", "mean": 0, "std": -1, "low": -0.5}}, 4, "std must be"),
        ({"mass_error": {"dist": "normal", "mean": 0, "std": 0.1}}, 4, "truncation low"),
        ({"mass_error": {"dist": "uniform", "low": -2, "high": 0}}, 4, "must be > -1"),
        ({"mass_error": {"dist": "beta", "a": 1}}, 4, "dist must be one of"),
        ({"mass_error": {"dist": "uniform", "low": 0}}, 4, "needs high"),
        ({"mass_error": {"dist": "uniform", "low": 0, "high": 1, "num": 3}}, 4, "unknown key"),
        ({"mass_error": {"dist": "grid", "values": [0, 0.1, 0.2]}}, 4, "not a multiple"),
        ({"mass_error": {"dist": "grid", "low": 0, "high": 1}}, None, "needs low, high and num"),
        ({"mass_error": {"dist": "lhs", "low": 0, "std": 1}}, 4, "lhs takes"),
        ({"noise_angle": {"dist": "choice", "values": [-1e-3, 0]}}, 4, "must be >= 0"),
        ({"control_rate": {"dist": "choice", "values": [0, 100]}}, 4, "must be > 0 Hz"),
        ({}, 0, "at least 1"),
        ({}, None, "runs is missing"),
    ],
)
def test_bad_declarations_name_the_problem(params, runs, match):
    with pytest.raises(SweepError, match=match):
        spec_of(params, runs)


def test_bad_tables_and_config():
    with pytest.raises(SweepError, match="task must be one of"):
        load_sweep({"sweep": {"task": "juggling", "runs": 2}})
    with pytest.raises(SweepError, match="controller 'mpc' is not available"):
        load_sweep({"sweep": {"task": "centering", "runs": 2, "controller": "mpc"}})
    with pytest.raises(SweepError, match="unknown key"):
        load_sweep({"sweep": {"task": "centering", "runs": 2, "rums": 3}})
    with pytest.raises(SweepError, match="also varied"):
        load_sweep(
            {
                "sweep": {"task": "centering", "runs": 2},
                "parameters": {"mu_error": {"dist": "uniform", "low": 0, "high": 0.1}},
                "fixed": {"mu_error": 0.1},
            }
        )
    with pytest.raises(SweepError, match=r"unknown key control\.mew"):  # run config, validated
        load_sweep({"sweep": {"task": "centering", "runs": 2}, "control": {"mew": 0.3}})
    with pytest.raises(SweepError, match="two parameter names"):
        load_sweep({"sweep": {"task": "centering", "runs": 2}, "report": {"map": ["mu_error"]}})


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "sweep.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    "extra",
    [
        ["--set", "sweep.runs=0"],
        ["--set", "parameters.mass_error.high=-0.5"],
        ["--set", "parameters.bogus.dist=uniform"],
        ["--dask", "tcp://127.0.0.1:9"],  # nothing listens on the discard port
    ],
)
def test_cli_bad_input_exits_2_before_any_run(tmp_path, extra):
    src = _write(
        tmp_path,
        '[sweep]\ntask = "centering"\nruns = 4\n'
        '[parameters.mass_error]\ndist = "uniform"\nlow = -0.1\nhigh = 0.1\n',
    )
    out = tmp_path / "out"
    assert main(["sweep", str(src), "--out", str(out), "-q", *extra]) == 2
    assert not out.exists()  # nothing written, nothing compiled or run


def test_cli_missing_file_exits_2(tmp_path):
    assert main(["sweep", str(tmp_path / "none.toml"), "-q"]) == 2


def test_sampling_is_seeded_per_index_and_covers_the_grid():
    params = {
        "mass_error": {"dist": "grid", "values": [-0.1, 0.0, 0.1]},
        "mu_error": {"dist": "grid", "low": 0.0, "high": 0.2, "num": 2},
        "push_fx": {"dist": "uniform", "low": -5, "high": 5},
        "noise_position": {"dist": "choice", "values": [0.0, 1e-4]},
    }
    spec = spec_of(params, runs=12)
    a = [Sampler(spec).values(i) for i in range(12)]
    b = [Sampler(spec).values(i) for i in (7, 3, 11, 0)]  # alone, in another order
    assert [a[i] for i in (7, 3, 11, 0)] == b
    points = {(v["mass_error"], v["mu_error"]) for v in a}
    assert points == {(m, u) for m in (-0.1, 0.0, 0.1) for u in (0.0, 0.2)}
    assert all(-5 <= v["push_fx"] <= 5 for v in a)
    assert {v["noise_position"] for v in a} <= {0.0, 1e-4}
    assert all(v["offset_u1"] == PARAMETERS["offset_u1"].default for v in a)  # not varied
    other = spec_of(params, runs=12, seed=6)
    assert Sampler(other).values(0)["push_fx"] != a[0]["push_fx"]
    with pytest.raises(IndexError, match=r"runs 0\.\.11"):
        Sampler(spec).values(12)


def test_latin_hypercube_has_one_run_per_stratum():
    n = 50
    spec = spec_of(
        {
            "offset_u1": {"dist": "lhs", "low": -0.02, "high": 0.02},
            "mu_error": {"dist": "lhs", "mean": 0.0, "std": 0.1},
        },
        runs=n,
    )
    s = Sampler(spec)
    vals = [s.values(i) for i in range(n)]
    u = np.array([(v["offset_u1"] + 0.02) / 0.04 for v in vals])
    assert sorted(np.floor(u * n).astype(int)) == list(range(n))
    from statistics import NormalDist

    w = np.array([NormalDist(0.0, 0.1).cdf(v["mu_error"]) for v in vals])
    assert sorted(np.floor(w * n).astype(int)) == list(range(n))


def test_truncated_normal_moments():
    n = 4000
    spec = spec_of({"mu_error": {"dist": "normal", "mean": 0.05, "std": 0.1, "low": -0.5}}, n)
    s = Sampler(spec)
    x = np.array([s.values(i)["mu_error"] for i in range(n)])
    assert x.min() >= -0.5  # 5.5 sigma below the mean: the truncation hardly matters
    assert abs(x.mean() - 0.05) < 4 * 0.1 / math.sqrt(n)
    assert abs(x.std() - 0.1) < 0.01
    spec = spec_of(
        {"mu_error": {"dist": "normal", "mean": 0.0, "std": 0.1, "low": 0.0, "high": 0.1}}, n
    )
    s = Sampler(spec)
    x = np.array([s.values(i)["mu_error"] for i in range(n)])
    assert x.min() >= 0.0 and x.max() <= 0.1
    # mean of N(0, 0.1) truncated to [0, 0.1]: sigma (phi(0) - phi(1)) / (Phi(1) - Phi(0))
    phi = [math.exp(-0.5 * z * z) / math.sqrt(2 * math.pi) for z in (0, 1)]
    expect = 0.1 * (phi[0] - phi[1]) / (0.5 * math.erf(1 / math.sqrt(2)))
    assert abs(x.mean() - expect) < 4 * 0.03 / math.sqrt(n)


def test_wilson_interval_matches_scipy():
    stats = pytest.importorskip("scipy.stats")
    for k, n in [(0, 10), (3, 10), (10, 10), (417, 1000), (1, 3)]:
        ci = stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
        assert wilson(k, n) == pytest.approx((ci.low, ci.high), abs=1e-12)
    assert all(math.isnan(v) for v in wilson(0, 0))


def _metrics(**kw):
    row = {
        "min_cone_margin_1": 1.0,
        "min_cone_margin_2": 2.0,
        "min_normal_force": 20.0,
        "t_first_slip": -1.0,
        "t_first_singular": -1.0,
        "t_first_nonfinite": -1.0,
        "final_state_finite": True,
        "min_chart_regularity": 0.9,
        "max_res_gap": 1e-12,
        "max_res_normal": 1e-12,
        "max_res_psi": 1e-12,
        "max_res_slip": 1e-12,
        "max_res_spin": 1e-12,
        "final_position_error": 1e-3,
        "final_angle_error": 1e-3,
        "final_contact_error": 1e-3,
    }
    return {**row, **kw}


def test_classification_order():
    s = dict(_SUCCESS)
    assert classify(_metrics(), s) == ("ok", "")
    assert classify({"error": "ValueError: x"}, s) == ("error", "ValueError: x")
    assert classify(_metrics(min_cone_margin_2=-0.1, t_first_slip=1.5), s)[0] == "slip"
    assert "contact 2" in classify(_metrics(min_cone_margin_2=-0.1), s)[1]
    assert classify(_metrics(t_first_singular=0.3, min_cone_margin_1=-1), s)[0] == "singular"
    assert classify(_metrics(t_first_nonfinite=0.2, t_first_singular=0.1), s)[0] == "diverged"
    assert classify(_metrics(max_res_slip=1e-3), s)[0] == "residual"
    # the bounds are the run checks' Tolerances, per quantity (DEFAULTS['checks'])
    assert classify(_metrics(max_res_slip=5e-5), s)[0] == "ok"  # slip: 1e-4 m/s
    status, msg = classify(_metrics(max_res_gap=2e-6), s)  # gap: 1e-6 m
    assert status == "residual" and "gap" in msg and "1e-06 m (checks.gap)" in msg
    assert classify(_metrics(max_res_gap=2e-6), s, Tolerances(gap=1e-5))[0] == "ok"
    # a run off its constraints: its forces are not trusted, residual ranks above slip
    assert classify(_metrics(max_res_gap=2e-6, min_cone_margin_1=-1), s)[0] == "residual"
    assert (
        classify(_metrics(final_position_error=0.1), {**s, "max_final_position_error": 0.01})[0]
        == "off_target"
    )


def test_table_round_trips_exactly(tmp_path):
    rows = [
        {"index": 0, "a": 0.1 + 0.2, "b": True, "c": "x, y", "d": math.inf},
        {"index": 1, "a": -1e-300, "b": False, "c": "", "d": math.nan},
    ]
    p = write_table(tmp_path / "t.csv", rows, ["index", "a", "b", "c", "d"])
    back = read_table(p)
    assert back[0]["a"] == 0.1 + 0.2 and back[1]["a"] == -1e-300
    assert back[0]["b"] is True and back[1]["b"] is False and back[0]["c"] == "x, y"
    assert back[0]["d"] == math.inf and math.isnan(back[1]["d"])
    pd = pytest.importorskip("pandas")
    df = pd.read_csv(p)
    assert df["a"].tolist() == [0.1 + 0.2, -1e-300] and df["b"].dtype == bool
