"""``casroll mujoco TASK`` end to end (issue 24, stage 3): the folder, the summary's numbers
recomputed from the saved files by independent code (numpy on the arrays, casroll's own
rotation and chart maps), bad input (exit 2, nothing written), a lost grasp (exit 1, the
results kept and marked), a missing mujoco package.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")

from casroll.cli.driver import main
from casroll.model.rigid import rot_rpy
from casroll.model.system import paper_system
from casroll.sim.result import SimResult

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"

SHORT = ["--set", "simulate.T=0.05", "--set", "simulate.compiled=no", "-q"]


def _angle(a, b) -> float:
    Ra, Rb = np.array(rot_rpy(a)), np.array(rot_rpy(b))
    return float(np.arccos(np.clip((np.trace(Ra.T @ Rb) - 1) / 2, -1, 1)))


def _points(system, x):
    L = system.layout
    out = []
    for srf, blk in zip(
        (system.effector1, system.obj, system.effector2, system.obj),
        ("U1", "U2", "U3", "U4"),
        strict=True,
    ):
        out.append([np.ravel(np.array(srf.point(*xk[L.x[blk]]))) for xk in x])
    return np.array(out)  # (4, K, 3)


@pytest.fixture(scope="module")
def centering_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("mj") / "run"
    code = main(["mujoco", "centering", "--out", str(out), *SHORT])
    return code, out


def test_run_writes_the_folder_and_summary(centering_run):
    code, out = centering_run
    assert code == 0
    names = {p.name for p in out.iterdir()}
    assert names == {
        "centering.npz",
        "centering_contacts.npz",
        "centering_casroll.npz",
        "centering_summary.json",
        "summary.json",
    }
    top = json.loads((out / "summary.json").read_text())
    assert top["config"]["mujoco"]["estimator"] is True
    assert top["centering"] == json.loads((out / "centering_summary.json").read_text())


def test_summary_numbers_are_the_saved_files(centering_run):
    """Every figure of the summary recomputed from the npz files."""
    _, out = centering_run
    s = json.loads((out / "centering_summary.json").read_text())
    system = paper_system()
    L = system.layout
    m, c = SimResult.load(out / "centering.npz"), SimResult.load(out / "centering_casroll.npz")
    assert m.meta["plant"] == "mujoco" and m.meta["task"] == "centering"
    K = m.t.size
    assert np.allclose(m.t, c.t[:K]) and m.t[-1] == pytest.approx(0.05)
    v = s["versus_casroll"]
    dpos = np.linalg.norm(m.x[:, L.x["X2"]] - c.x[:K, L.x["X2"]], axis=1)
    assert v["object_position_mm"] == pytest.approx(1e3 * dpos.max(), rel=1e-9)
    ang = [_angle(a, b) for a, b in zip(c.x[:K, L.x["Phi2"]], m.x[:, L.x["Phi2"]], strict=True)]
    assert v["object_angle_mrad"] == pytest.approx(1e3 * max(ang), rel=1e-6, abs=1e-9)
    loci = np.linalg.norm(_points(system, m.x) - _points(system, c.x[:K]), axis=2)
    assert np.allclose(v["loci_mm"], 1e3 * loci.max(axis=1), rtol=1e-9)
    late = m.t >= v["skip_s"]
    fm, fc = -m.lam[late][:, [2, 6]], -c.lam[:K][late][:, [2, 6]]
    assert np.allclose(v["normal_force_N"], np.abs(fm - fc).max(axis=0), rtol=1e-9)
    assert np.allclose(v["normal_force_rel"], (np.abs(fm - fc) / np.abs(fc)).max(axis=0))
    with np.load(out / "centering_contacts.npz") as d:
        dt = float(d["t"][1] - d["t"][0])
        assert dt == pytest.approx(1e-4)
        slip = d["slip_speed"].sum(axis=0) * dt
        x_law = d["x_law"]
        assert d["found"].all()
    assert np.allclose(s["contacts"]["slip_distance_mm"], 1e3 * slip, rtol=1e-9)
    assert s["contacts"]["lost"] is None
    e = s["estimation"]
    err = np.linalg.norm(m.x[:, L.x["X2"]] - x_law[:, L.x["X2"]], axis=1)
    assert e["object_position_mm"] == pytest.approx(1e3 * err.max(), rel=1e-9)
    ange = [_angle(a, b) for a, b in zip(m.x[:, L.x["Phi2"]], x_law[:, L.x["Phi2"]], strict=True)]
    assert e["object_angle_mrad"] == pytest.approx(1e3 * max(ange), rel=1e-6, abs=1e-9)
    pts = np.linalg.norm(_points(system, m.x) - _points(system, x_law), axis=2)
    assert np.allclose(e["contact_points_mm"], 1e3 * pts.max(axis=1), rtol=1e-9)
    # the estimate is not MuJoCo's state copied, and the loop meets the targets
    assert 1e-6 < e["object_position_mm"] < 0.5 and e["object_angle_mrad"] < 5
    assert v["object_position_mm"] < 0.5 and max(v["loci_mm"]) < 1.0
    assert max(s["contacts"]["slip_distance_mm"]) < 0.1


def test_saved_run_exports(centering_run, tmp_path):
    """``casroll export`` reads the MuJoCo run (it records the model the law was made with)."""
    _, out = centering_run
    assert main(["export", str(out / "centering.npz"), "--out", str(tmp_path / "e"), "-q"]) == 0
    assert (tmp_path / "e" / "centering.csv").is_file()


@pytest.mark.parametrize(
    "extra, words",
    [
        (
            ["--set", "model.object=ellipsoid", "--set", "model.object_size=[0.12,0.1,0.09]"],
            "model.object = 'ellipsoid' is not supported",
        ),
        (
            ["--config", str(EXAMPLES / "egg_object.toml")],
            "model.object = a chart table (name 'egg') is not supported",
        ),
        (["--tactile-noise=-1e-3"], "--tactile-noise must be >= 0"),
        (["--latency", "0.00015"], "whole number of MuJoCo steps"),
        (["--set", "mujoco.friction_scale=0"], "mujoco.friction_scale must be a number > 0"),
    ],
)
def test_bad_input_exit_2_nothing_written(tmp_path, capsys, extra, words):
    out = tmp_path / "run"
    assert main(["mujoco", "centering", "--out", str(out), *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert words in err and err.count("\n") == 0
    assert not out.exists()


def test_missing_mujoco_is_bad_input(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", None)  # import mujoco -> ImportError
    out = tmp_path / "run"
    assert main(["mujoco", "centering", "--out", str(out)]) == 2
    assert "casroll[mujoco]" in capsys.readouterr().err
    assert not out.exists()


def test_lost_grasp_exit_1_results_kept_and_marked(tmp_path, capsys):
    """MuJoCo's friction 0.3x the model's: the plates slide off, contact 1 is lost at
    1.1 ms; the run stops there, exit 1 naming the time and the contact."""
    out = tmp_path / "run"
    code = main(["mujoco", "centering", "--friction-scale", "0.3", "--out", str(out), *SHORT])
    assert code == 1
    err = capsys.readouterr().err
    assert "contact 1 lost at t = 0.0011 s" in err and "marked INCOMPLETE" in err
    assert (out / "INCOMPLETE").is_file() and not (out / "summary.json").exists()
    s = json.loads((out / "centering_summary.json").read_text())
    lost = s["contacts"]["lost"]
    assert lost["contact"] == 1 and lost["t"] == pytest.approx(1.1e-3)
    with np.load(out / "centering_contacts.npz") as d:
        found, t = d["found"], d["t"]
        i = int(np.argmin(np.abs(t - lost["t"])))
        assert not found[i, 0] and found[:i].all()  # contact 1 missing first at the lost step
        assert t[-1] < lost["t"] + 1e-3  # the log ends with that control period
    assert SimResult.load(out / "centering.npz").t[-1] < 0.05
