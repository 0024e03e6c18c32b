"""End-to-end tests of the ``casroll`` console script (fresh temporary folders)."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import numpy as np
import pytest
from numpy.testing import assert_allclose
from oracles import locus_error_bounds

from casroll.cli.driver import main
from casroll.control.law import OUTPUT_II, Gains, Tracker
from casroll.scenario.config import ConfigError, build_system, load_config
from casroll.sim.simulator import SimResult
from ocp import Plan


def _run(argv, capsys, monkeypatch):
    """``(exit status, what was printed on stderr)`` of the CLI, lines unwrapped."""
    monkeypatch.setenv("COLUMNS", "1000")  # rich wraps log lines at the console width
    capsys.readouterr()
    rc = main(argv)
    return rc, " ".join(capsys.readouterr().err.split())


def _margins(lam, mu):
    """Normal forces and cone margins (K, 2) of lam (K, 8), by hand."""
    lam = np.asarray(lam).reshape(-1, 2, 4)
    fn = -lam[..., 2]  # index-ok: lam reshaped (K, 2, 4), one contact's [Fx, Fy, Fz, Mz]
    ft = np.hypot(lam[..., 0], lam[..., 1])  # index-ok: the same per-contact 4-vector
    return fn, mu * fn - ft


def test_bad_config_key_is_rejected_and_nothing_is_written(tmp_path, capsys, monkeypatch):
    out = tmp_path / "run"
    argv = ["simulate", "centering", "--out", str(out), "--set", "control.muu=0.6", "-q"]
    rc, err = _run(argv, capsys, monkeypatch)
    assert rc == 2
    assert not out.exists()
    # One line that names the bad key and the valid ones (the fix).
    assert "control.muu" in err and "unknown" in err.lower()
    assert re.search(r"valid keys.*\bmu\b", err), err


def test_bad_config_file_is_rejected_with_a_clear_message(tmp_path):
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[control]\nmu = 'lots'\n")
    with pytest.raises(ConfigError, match=r"control\.mu: expected a value like 0\.5"):
        load_config(cfg)
    cfg.write_text("[contrl]\nmu = 0.4\n")
    with pytest.raises(ConfigError, match=r"unknown section \[contrl\]; valid sections"):
        load_config(cfg)
    cfg.write_text("[model]\nobject = 'cube'\n")
    with pytest.raises(ConfigError, match=r"unknown surface 'cube'"):
        load_config(cfg)
    with pytest.raises(ConfigError, match=r"does not exist"):
        load_config(tmp_path / "missing.toml")
    out = tmp_path / "run"
    rc = main(["simulate", "centering", "--config", str(cfg), "--out", str(out), "-q"])
    assert rc == 2
    assert not out.exists()


def test_overrides_are_typed_and_validated():
    cfg = load_config(overrides=["control.mu=0.7", "simulate.method=cvodes", "plan.N=10"])
    assert cfg["control"]["mu"] == 0.7
    assert cfg["simulate"]["method"] == "cvodes"
    assert cfg["plan"]["N"] == 10
    with pytest.raises(ConfigError, match=r"section\.key=value"):
        load_config(overrides=["mu=0.7"])
    with pytest.raises(ConfigError, match=r"rk4' or 'cvodes"):
        load_config(overrides=["simulate.method=euler"])
    with pytest.raises(ConfigError, match=r"positive"):
        load_config(overrides=["model.object_mass=-1"])


def test_unwritable_results_folder_is_a_clear_error(tmp_path, capsys, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("")
    argv = ["simulate", "centering", "--out", str(blocker / "sub"), "-q"]
    rc, err = _run(argv, capsys, monkeypatch)
    assert rc == 2
    # Says which folder cannot be written and how to choose another.
    assert str(blocker / "sub") in err and "--out" in err, err
    assert blocker.read_text() == ""  # nothing written in its place


@pytest.mark.slow
def test_simulate_command_writes_data_figures_and_a_summary_that_agree(tmp_path):
    out = tmp_path / "run"
    rc = main(
        [
            "simulate",
            "grasp_adaptation",
            "--out",
            str(out),
            "-q",
            "--set",
            "simulate.T=1.0",
            "--set",
            "control.mu=0.6",
        ]
    )
    assert rc == 0
    summary = json.loads((out / "grasp_adaptation_summary.json").read_text())
    for name in summary["files"]:
        assert (out / name).stat().st_size > 1000
    assert any(name.endswith("_forces.png") for name in summary["files"])
    res = SimResult.load(out / summary["data"])
    assert_allclose(res.t[-1], 1.0, rtol=0, atol=1e-12)
    fn, margin = _margins(res.lam, 0.6)
    assert_allclose(summary["min_normal_force"], fn.min(axis=0), rtol=1e-12)
    assert_allclose(summary["min_cone_margin"], margin.min(axis=0), rtol=1e-12)
    assert_allclose(summary["max_final_error"], np.abs(res.error[-1]).max(), rtol=1e-12)
    assert summary["normal_force_above_min"] is True
    top = json.loads((out / "summary.json").read_text())
    assert top["config"]["control"]["mu"] == 0.6
    # Nothing half-written is left behind.
    assert not list(out.glob(".*"))


def test_console_script_help_runs():
    proc = subprocess.run(
        [sys.executable, "-m", "casroll.cli.driver", "--help"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0
    for cmd in ("demo", "simulate", "codegen", "plan", "compare", "bench"):
        assert cmd in proc.stdout


@pytest.mark.slow
def test_demo_runs_both_tasks_and_the_plan_comparison(tmp_path):
    out = tmp_path / "demo"
    assert main(["demo", "--no-animation", "--out", str(out), "-q"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    for task in ("centering", "grasp_adaptation"):
        s = summary[task]
        for name in s["files"]:
            assert (out / name).stat().st_size > 1000
        res = SimResult.load(out / s["data"])
        fn, margin = _margins(res.lam, summary["config"]["control"]["mu"])
        assert_allclose(s["min_normal_force"], fn.min(axis=0), rtol=1e-12)
        assert_allclose(s["min_cone_margin"], margin.min(axis=0), rtol=1e-12)
        assert s["max_final_error"] < 1e-8
        assert s["cone_ok_min"] == 1.0
        assert max(s["max_residuals"].values()) < 1e-9
    cmp = summary["plan_track_compare"]
    assert cmp["sim"]["fn_ok"] and cmp["sim"]["cone_ok"]
    # The loci stay within the bounds derived from the error dynamics and the rolling
    # kinematics (tests/oracles.py; see test_plan_track_compare_with_model_error).
    cfg = summary["config"]
    plant = build_system(cfg)
    model = build_system(
        cfg, object_mass=cfg["model"]["object_mass"] * (1 + cfg["plan"]["mass_error"])
    )
    gains = Gains(cfg["control"]["zeta"], cfg["control"]["settling_time"])
    bounds, _, _ = locus_error_bounds(
        Plan.load(out / "plan.npz"),
        SimResult.load(out / "tracked.npz"),
        Tracker(model, OUTPUT_II),
        plant,
        gains.kp[0],
        gains.kd[0],
    )
    for label, mm in bounds.items():
        assert cmp["loci"][label]["max_mm"] <= mm < 10.0, (label, cmp["loci"][label], mm)
    for name in cmp["figures"]:
        assert (out / name).is_file()
    plan = json.loads((out / "plan_summary.json").read_text())
    assert plan["status"] == "Solve_Succeeded"
    assert not list(out.glob(".*"))


def test_animation_writes_a_gif(tmp_path):
    from PIL import Image

    from casroll import paper_system
    from casroll.scenario.tasks import centering_task
    from casroll.show.animate import animate

    system = paper_system()
    x0 = centering_task(system).x0
    x = np.stack([x0, x0])
    path = animate(system, np.array([0.0, 1.0]), x, tmp_path / "a", frames=2)
    with Image.open(path) as im:
        assert im.format == "GIF"
        assert im.n_frames == 2
