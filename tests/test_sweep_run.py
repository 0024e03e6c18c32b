"""Sweeps on the compiled closed loop: against the Python simulator, across executors,
interrupted and resumed, with failing runs, and example 07's mass-error points."""

from __future__ import annotations

import math

import numpy as np
import pytest

from casroll import paper_system
from casroll.cli.jobs import law_params
from casroll.control.forces import force_measures
from casroll.control.law import Tracker
from casroll.sim.simulator import Simulator
from casroll.sweep import load_sweep, rerun, run_sweep
from casroll.sweep.runs import Setup
from casroll.sweep.sampling import Sampler

MIXED = {
    "sweep": {"task": "centering", "runs": 6, "seed": 11},
    "parameters": {
        "mass_error": {"dist": "uniform", "low": -0.15, "high": 0.3},
        "mu_error": {"dist": "normal", "mean": 0.0, "std": 0.05, "low": -0.2},
        "offset_u1": {"dist": "lhs", "low": -0.01, "high": 0.01},
        "push_fy": {"dist": "uniform", "low": -10, "high": 10},
        "noise_angle": {"dist": "choice", "values": [0.0, 1e-4]},
        # a run whose start puts contact 1 on the ball's pole raises: recorded, not fatal
        "offset_u2": {"dist": "choice", "values": [0.0, 0.0, 0.0, -math.pi / 2]},
    },
    "fixed": {"push_start": 0.5, "push_duration": 0.2},
    "execution": {"batch": 2},
}


@pytest.fixture(scope="module")
def mixed():
    return load_sweep(MIXED)


@pytest.fixture(scope="module")
def serial(mixed, tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    return run_sweep(mixed, out, executor="serial", figures=True)


def _csv(res) -> str:
    return (res.out / "runs.csv").read_text()


def test_table_has_one_row_per_run_with_failures_recorded(serial):
    rows = serial.rows
    assert [r["index"] for r in rows] == list(range(6))
    err = [r for r in rows if r["status"] == "error"]
    assert err and all("singular chart" in r["message"] for r in err)
    assert all(r["offset_u2"] == -math.pi / 2 for r in err)
    assert any(r["status"] != "error" for r in rows)  # the sweep went on
    for r in rows:
        if r["status"] != "error":
            assert r["max_res_gap"] < 1e-9 and r["max_res_slip"] < 1e-9
    names = {p.name for p in serial.files}
    assert {"runs.csv", "summary.json", "margins.png", "success_by_parameter.png"} <= names


def test_compiled_run_equals_the_python_simulator(mixed):
    """Run 0's mass and friction error on the TwoArmSystem plant (Lagrangian dynamics,
    SX virtual machine) against the compiled parametric plant (Newton-Euler, C)."""
    spec = load_sweep(
        {**MIXED, "parameters": {k: MIXED["parameters"][k] for k in ("mass_error", "mu_error")}}
    )
    setup = Setup(spec)
    v = Sampler(spec).values(0)
    row, _ = rerun(spec, 0, trace=False)
    plant = paper_system(object_mass=2.0 / (1 + v["mass_error"]), name="plant")
    tracker = Tracker(paper_system(), setup.tracker.output)
    task = setup._task
    res = Simulator(tracker, dt=1e-3, plant=plant).run(
        task[1], task[2], task[3], law_params(spec.config), every=1
    )
    mu_true = 0.5 / (1 + v["mu_error"])
    fm = force_measures(res.lam[:-1], mu_true)  # the compiled metrics are at step starts
    assert row["mu_true"] == pytest.approx(mu_true, rel=1e-15)
    np.testing.assert_allclose(
        [row["min_cone_margin_1"], row["min_cone_margin_2"]],
        fm["cone_margin"].min(axis=0),
        atol=1e-8,
    )
    assert row["min_normal_force"] == pytest.approx(fm["normal"].min(), abs=1e-8)
    assert row["max_normal_force"] == pytest.approx(fm["normal"].max(), abs=1e-8)
    err = res.error[-1]
    assert row["final_position_error"] == pytest.approx(np.linalg.norm(err[:3]), abs=1e-10)


def test_processes_dask_and_batched_map_give_the_same_table(mixed, serial, tmp_path):
    pytest.importorskip("distributed")
    procs = run_sweep(mixed, tmp_path / "p", executor="processes", workers=2, figures=False)
    assert _csv(procs) == _csv(serial)
    dask = run_sweep(mixed, tmp_path / "d", executor="local", workers=2, figures=False)
    assert _csv(dask) == _csv(serial)
    mapped = run_sweep(mixed, tmp_path / "m", executor="serial", batch=3, threads=2, figures=False)
    assert _csv(mapped) == _csv(serial)


def test_interrupted_sweep_resumes_to_the_same_table(mixed, serial, tmp_path):
    def stop(done):
        if done >= 3:
            raise KeyboardInterrupt

    out = tmp_path / "r"
    with pytest.raises(KeyboardInterrupt):
        run_sweep(mixed, out, executor="serial", on_part=stop, figures=False)
    kept = list((out / "parts").glob("part-*.json"))
    import json

    n_kept = sum(len(json.loads(p.read_text())["rows"]) for p in kept)
    assert n_kept == 4 and not (out / "runs.csv").exists()  # 2 batches of 2 were on disk
    res = run_sweep(mixed, out, executor="serial", figures=False)
    assert _csv(res) == _csv(serial)
    other = load_sweep({**MIXED, "sweep": {**MIXED["sweep"], "seed": 12}})
    with pytest.raises(Exception, match="another sweep"):
        run_sweep(other, out, executor="serial")


def test_rerun_alone_reproduces_the_row(mixed, serial, tmp_path):
    k = next(r["index"] for r in serial.rows if r["status"] != "error")
    row, trace = rerun(mixed, k, tmp_path)
    assert row == serial.rows[k]
    # the trajectory (CasADi virtual machine) ends where the compiled run ended
    from casroll.codegen import DirectFunction
    from casroll.sweep.runs import _noise

    setup = Setup(mixed)
    ri = setup.inputs(k, Sampler(mixed).values(k))
    ctx = setup.context(setup.loop.compile())
    d = DirectFunction(ctx.library, ctx.name)
    args = [ri.x0, *ctx.R, _noise(ctx, ri), ctx.params, ri.theta, ri.push, [ri.mu_true]]
    x_end = d(*args, [float(ri.hold)])[0]
    np.testing.assert_allclose(trace["x"][-1], x_end, atol=1e-10)


@pytest.mark.slow
def test_mass_error_map_reproduces_example_07(tmp_path):
    """Example 07's points: the grasp holds from -10 % to +30 % and slips at -20 %."""
    spec = load_sweep(
        {
            "sweep": {"task": "grasp_adaptation", "seed": 0},
            "parameters": {
                "mass_error": {"dist": "grid", "values": [-0.2, -0.1, 0.0, 0.1, 0.2, 0.3]}
            },
        }
    )
    res = run_sweep(spec, tmp_path, executor="serial", figures=False)
    verdict = {r["mass_error"]: r["status"] for r in res.rows}
    assert verdict == {-0.2: "slip", -0.1: "ok", 0.0: "ok", 0.1: "ok", 0.2: "ok", 0.3: "ok"}
    # the single run at -20 % on the Python simulator: same margin, and example 07's verdict
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "examples" / "07_model_error.py"
    mod_spec = importlib.util.spec_from_file_location("example07", path)
    ex07 = importlib.util.module_from_spec(mod_spec)
    mod_spec.loader.exec_module(ex07)
    for e in (-0.2, -0.1):
        assert ex07.run_case(e, 0.5)["grasp_holds"] == (verdict[e] == "ok")


def test_sampled_data_loop_equals_a_python_zero_order_hold(tmp_path):
    """control_rate = 100 Hz: the law every 10 steps, tau held, RK4 on the plant; checked
    against the same recursion written out in Python on the SX Functions."""
    spec = load_sweep(
        {
            "sweep": {"task": "centering", "runs": 2, "seed": 2},
            "parameters": {"control_rate": {"dist": "choice", "values": [100.0, 250.0]}},
            "fixed": {"mass_error": 0.1, "push_fx": 5.0, "push_start": 0.2},
        }
    )
    res = run_sweep(spec, tmp_path, executor="serial", figures=False)
    setup = Setup(spec)
    assert setup.variant == "sampled"
    law, plant = setup.tracker.law, setup.loop.plant
    ctx = setup.context(setup.loop.compile())
    for row in res.rows:
        ri = setup.inputs(row["index"], Sampler(spec).values(row["index"]))
        assert row["hold_steps"] == round(1000 / row["control_rate"])
        assert row["control_rate_actual"] == pytest.approx(row["control_rate"])
        x, h = ri.x0.copy(), setup.dt
        margin = np.inf
        for k in range(setup.n_steps):
            t = k * h
            if k % ri.hold == 0:
                r = ctx.R[0][:, k]
                tau = np.array(law(x, r[:10], r[10:20], r[20:], ctx.params)[0]).ravel()
            w = ri.push[:6] * (ri.push[6] - h / 2 <= t < ri.push[7] - h / 2)

            def f(xx, tau=tau, w=w, th=ri.theta):
                return np.array(plant.xdot(xx, tau, th, w)).ravel()

            lam = np.array(plant.contact_forces(x, tau, ri.theta, w)).ravel()
            fm = force_measures(lam, ri.mu_true)
            margin = min(margin, fm["cone_margin"].min())
            k1 = f(x)
            k2 = f(x + h / 2 * k1)
            k3 = f(x + h / 2 * k2)
            k4 = f(x + h * k3)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        got = min(row["min_cone_margin_1"], row["min_cone_margin_2"])
        assert got == pytest.approx(margin, abs=1e-9)
        Lx = setup.tracker.system.layout.x
        yN = np.concatenate([x[Lx["object"]], x[Lx["U1"]], x[Lx["U3"]]])
        assert row["final_position_error"] == pytest.approx(
            np.linalg.norm(ctx.y_ref_end[:3] - yN[:3]), abs=1e-12
        )
