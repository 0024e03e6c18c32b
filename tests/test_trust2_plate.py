"""Trust, second round, item 1: a tracked contact off its effector's plate is a lost grasp.

The demo's tracked contact 3 used to reach v3 = 0.1048 m on the 0.2 m plate (4.8 mm past
its edge) and nothing said so on the CLI path: the configuration's plane effectors had no
plate (domain) to check, and the API's check only warned. Now, by default:

* a run stops with ``SimulationError`` when a contact passes its plate's edge by more than
  ``Tolerances.plate_overhang`` (``checks.plate_overhang``, 0.1 mm), naming the contact,
  the time, the coordinate and the edge; an initial state that far off is refused; the
  opt-out (``plate_overhang = inf``, or any length past the plate in a configuration)
  keeps the former warning;
* the grasp-adaptation planner keeps the effector contacts ``plan.edge_margin`` (10 mm)
  inside the plates, so the demo's tracked run (10 % mass error, perturbed start) stays
  on them;
* the compare and simulate summaries state each effector contact's closest approach to
  its plate's edge, recomputed here from the saved files by hand.
"""

from __future__ import annotations

import json
import logging
import math
import re

import numpy as np
import pytest
from matplotlib.figure import Figure

from casroll.base.defaults import DEFAULTS
from casroll.cli.driver import main
from casroll.control.law import Tracker
from casroll.model.system import paper_system
from casroll.scenario.config import ConfigError, build_system, load_config
from casroll.scenario.tasks import centering_task, grasp_adaptation_task
from casroll.sim.checks import SimulationError, Tolerances
from casroll.sim.simulator import SimResult, Simulator
from ocp import Plan
from ocp.compare import draw_plate_edges
from ocp.problem import effector_bounds, grasp_adaptation_problem, plate_bounds

HALF = 0.1  # the paper's plate: 0.2 x 0.2 m, the contact coordinates in metres
OVER = DEFAULTS["checks"]["plate_overhang"]
MARGIN = DEFAULTS["plan"]["edge_margin"]
#: Columns of the state x holding u1, v1, u3, v3 (the paper's layout; checked below).
EFF = {"U1 (effector 1)": (18, 19), "U3 (effector 2)": (23, 24)}


def _run(argv, capsys, monkeypatch):
    """``(exit status, stderr)`` of the CLI, lines unwrapped."""
    monkeypatch.setenv("COLUMNS", "1000")  # rich wraps log lines at the console width
    capsys.readouterr()
    rc = main([str(a) for a in argv])
    return rc, capsys.readouterr().err


def _margin_by_hand(x, t, cols) -> tuple[float, str, float, float]:
    """``(margin [mm], coordinate, value, time)`` of the contact coordinates ``x[:, cols]``
    closest to (or furthest past) the +-0.1 m plate's edges."""
    names = {18: "u1", 19: "v1", 23: "u3", 24: "v3"}
    best = None
    for c in cols:
        d = HALF - np.abs(x[:, c])  # distance inside the nearer edge
        k = int(np.argmin(d))
        if best is None or d[k] < best[0]:
            best = (float(d[k]), names[c], float(x[k, c]), float(t[k]))
    return 1e3 * best[0], *best[1:]


@pytest.fixture(scope="module")
def system():
    s = paper_system()
    idx = s.layout.x.indices(("u1", "v1", "u3", "v3"))
    assert list(idx) == [18, 19, 23, 24]  # EFF
    return s


# ---------------------------------------------------------------------- the checks
def test_rolling_off_the_plate_stops_the_run_at_the_crossing(system):
    """lower = 1.2 rolls the ball 0.12 m along the 0.2 m plates. The run stops at the first
    state past the edge by more than plate_overhang -- found independently on the same
    run made with the opt-out, every RK4 step kept -- naming contact, time, coordinate,
    value and edge."""
    task = grasp_adaptation_task(system, lower=1.2)
    tracker = Tracker(system, task.output)
    free = Simulator(tracker, tolerances=Tolerances(plate_overhang=math.inf))
    res = free.run(task.x0, task.reference, 0.4, every=1)
    over = HALF + OVER - np.abs(res.x[:, system.layout.x.indices(["u1", "v1", "u3", "v3"])])
    k = int(np.argmax((over < 0).any(axis=1)))
    assert k > 0 and over[k].min() < 0 and (over[:k] >= 0).all()
    col = [18, 19, 23, 24][int(np.argmin(over[k] >= 0))]  # the first contact off
    name = {18: "u1", 19: "v1", 23: "u3", 24: "v3"}[col]
    label = "U1 (effector 1)" if col < 20 else "U3 (effector 2)"
    with pytest.raises(SimulationError) as err:
        Simulator(tracker).run(task.x0, task.reference, 0.4)
    msg = str(err.value)
    assert "\n" not in msg
    m = re.match(
        rf"contact {re.escape(label)} went off its plate at t = ([0-9.]+) s: {name} = "
        rf"(-?[0-9.]+) m is ([0-9.]+) mm past the plate's edge {name} = ([+-]0\.1) m "
        rf"\(more than checks\.plate_overhang = 0\.0001 m\)",
        msg,
    )
    assert m, msg
    assert float(m[1]) == pytest.approx(res.t[k], abs=1e-9)
    assert float(m[2]) == pytest.approx(res.x[k, col], abs=1e-4)
    assert float(m[3]) == pytest.approx(1e3 * (abs(res.x[k, col]) - HALF), abs=1e-3)
    assert float(m[4]) == math.copysign(HALF, res.x[k, col])
    assert "checks.plate_overhang = 1 (Tolerances(plate_overhang=math.inf))" in msg


def test_the_opt_out_from_a_configuration_warns_instead(system, caplog):
    """checks.plate_overhang = 1 (a length past any plate) keeps the former warning."""
    cfg = load_config(overrides=["checks.plate_overhang=1"])
    tol = Tolerances(**cfg["checks"])
    assert tol.plate_overhang == 1.0
    task = grasp_adaptation_task(system, lower=1.2)
    with caplog.at_level(logging.WARNING, logger="casroll"):
        res = Simulator(Tracker(system, task.output), tolerances=tol).run(
            task.x0, task.reference, 0.4
        )
    assert [w["contact"] for w in res.meta["warnings"]] == ["U1 (effector 1)", "U3 (effector 2)"]
    v13 = res.x[:, system.layout.x.indices(["v1", "v3"])]
    assert np.abs(v13).max() > HALF + 0.01  # it did go off, by centimetres
    assert any("left at t = 0.18" in r.getMessage() for r in caplog.records)


def test_a_start_off_the_plate_is_refused(system):
    task = centering_task(system, offset1=(0.3, 0.0))
    with pytest.raises(
        ValueError,
        match=r"contact U1 \(effector 1\) is off its plate at the initial state: u1 = 0\.3 m "
        r"is 200 mm past the plate's edge u1 = \+0\.1 m",
    ):
        Simulator(Tracker(system, task.output)).run(task.x0, task.reference, 0.05)


def test_tolerance_values(system):
    assert Tolerances().plate_overhang == OVER == 1e-4
    assert Tolerances(plate_overhang=math.inf).plate_overhang == math.inf
    for bad in (0.0, -1e-3, math.nan, -math.inf):
        with pytest.raises(ValueError, match="plate_overhang"):
            Tolerances(plate_overhang=bad)
    with pytest.raises(ConfigError, match=r"checks\.plate_overhang"):
        load_config(overrides=["checks.plate_overhang=0"])


def test_the_configuration_s_effectors_carry_their_plate():
    """The CLI's systems (effector bodies given) had no plate to check: domain None."""
    s = build_system(load_config())
    assert s.effector1.domain == s.effector2.domain == ((-0.1, 0.1), (-0.1, 0.1))
    s = build_system(load_config(overrides=["model.plate_size=[0.3, 0.24, 0.01]"]))
    assert s.effector1.domain == ((-0.15, 0.15), (-0.12, 0.12))


# ---------------------------------------------------------------------- the planner
def test_plate_bounds_follow_the_plates_and_the_margin():
    s = paper_system(plate=(0.3, 0.24, 0.01))
    lo, hi = plate_bounds(s, 0.01)
    U = s.layout.U
    for name, h in (("u1", 0.14), ("v1", 0.11), ("u3", 0.14), ("v3", 0.11)):
        assert (lo[U.index(name)], hi[U.index(name)]) == pytest.approx((-h, h), abs=1e-15)
    for name in ("u2", "v2", "psi1", "u4", "v4", "psi2"):
        assert (lo[U.index(name)], hi[U.index(name)]) == (-math.inf, math.inf)
    assert effector_bounds(0.1, 0.01)[1][U.index("v3")] == pytest.approx(0.09, abs=1e-15)
    pb = grasp_adaptation_problem(s, N=4)
    assert pb.U_bounds()[1][U.index("u1")] == pytest.approx(0.15 - MARGIN, abs=1e-15)
    for bad, what in ((0.12, "leaves no room"), (-0.01, "edge_margin"), (math.nan, "edge_margin")):
        with pytest.raises(ValueError, match=what):
            plate_bounds(s, bad)
    with pytest.raises(ValueError, match="'plate', a half width"):
        grasp_adaptation_problem(s, N=4, effector_half_width="plates")
    for bad in ("plan.edge_margin=-0.001", "plan.edge_margin=0.1"):
        with pytest.raises(ConfigError, match=r"plan\.edge_margin must be >= 0 and below half"):
            load_config(overrides=[bad])


# ---------------------------------------------------------------------- the figures
def test_the_loci_axes_draw_the_plate_edges_within_reach():
    ax = Figure().subplots()
    ax.plot([0.0, 0.002, 0.0], [0.0, -0.09, -0.09])
    draw_plate_edges(ax, [[-0.1, 0.1], [-0.1, 0.1]])
    drawn = [(tuple(line.get_xdata()), tuple(line.get_ydata())) for line in ax.lines[1:]]
    assert drawn == [((0, 1), (-0.1, -0.1))]  # the near edge; +-0.1 in u, +0.1 out of reach
    ax = Figure().subplots()
    draw_plate_edges(ax, [[-0.1, 0.1], [-0.2, 0.2]], whole=True)
    assert list(ax.lines[0].get_xdata()) == [-0.1, 0.1, 0.1, -0.1, -0.1]
    assert list(ax.lines[0].get_ydata()) == [-0.2, -0.2, 0.2, 0.2, -0.2]


# ---------------------------------------------------------------------- the CLI
def test_simulate_off_the_plate_exits_1_with_one_line_and_nothing_partial(
    tmp_path, capsys, monkeypatch
):
    out = tmp_path / "run"
    argv = ["simulate", "grasp_adaptation", "--set", "grasp_adaptation.lower=1.2"]
    rc, err = _run([*argv, "--no-figures", "--out", out, "-q"], capsys, monkeypatch)
    assert rc == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("casroll: error: contact U1 (effector 1) ")
    assert "went off its plate at t = 0.183 s: v1 = -0.1004 m" in lines[0]
    assert sorted(p.name for p in out.iterdir()) == ["INCOMPLETE"]
    # the opt-out: the run goes on, warns, and its summary says how far off it went
    ok = tmp_path / "ok"
    more = ["--set", "checks.plate_overhang=1", "--no-figures", "--out", ok, "-q"]
    rc, err = _run([*argv, *more], capsys, monkeypatch)
    assert rc == 0, err
    assert "U1 (effector 1) left at t = 0.183 s" in err
    s = json.loads((ok / "grasp_adaptation_summary.json").read_text())
    res = SimResult.load(ok / "grasp_adaptation.npz")
    for label, cols in EFF.items():
        mm, name, value, t = _margin_by_hand(res.x, res.t, cols)
        got = s["plate"][label]
        assert got["margin_mm"] == pytest.approx(mm, abs=1e-9) and mm < -10.0
        assert (got["coordinate"], got["value_m"], got["t_s"]) == (name, value, t)


@pytest.mark.slow
def test_plan_with_the_margin_stays_on_the_plates_and_the_edge_plan_stops(
    tmp_path, capsys, monkeypatch
):
    """The CLI's plan -> compare with the demo's settings. With the default edge margin
    the planner's bound holds at every point of the plan, the tracked run stays on the
    plates and the summaries' margins equal those recomputed from the saved files; the
    plan made to the edges (edge_margin = 0) is tracked off the plate: exit 1."""
    plan_dir = tmp_path / "plan"
    rc, err = _run(["plan", "--out", plan_dir, "-q"], capsys, monkeypatch)
    assert rc == 0, err
    plan = Plan.load(plan_dir / "plan.npz")
    X = np.vstack([plan.X, plan.Xc])  # nodes and collocation points
    bound = HALF - MARGIN
    on = max(np.abs(X[:, plan.block(b)]).max() for b in ("U1", "U3"))  # the plate (u, v)
    assert bound - 1e-6 < on <= bound + 1e-8  # active, held to IPOPT's bound relaxation
    ps = json.loads((plan_dir / "plan_summary.json").read_text())
    assert ps["edge_margin_m"] == MARGIN
    t_pts = np.concatenate([plan.t, plan.t_colloc])
    for label, cols in EFF.items():
        mm = _margin_by_hand(X, t_pts, cols)[0]
        assert ps["plate"][label]["margin_mm"] == pytest.approx(mm, abs=1e-9)
        assert mm >= 1e3 * MARGIN - 1e-5

    out = tmp_path / "compare"
    rc, err = _run(["compare", plan_dir / "plan.npz", "--out", out], capsys, monkeypatch)
    assert rc == 0, err
    s = json.loads((out / "compare_summary.json").read_text())
    sim = SimResult.load(out / "tracked.npz")
    for label, cols in EFF.items():
        mm, name, value, t = _margin_by_hand(sim.x, sim.t, cols)
        got = s["plate"][label]
        assert got["edges_m"] == [[-HALF, HALF], [-HALF, HALF]]
        assert got["tracked"]["margin_mm"] == pytest.approx(mm, abs=1e-9)
        assert (got["tracked"]["coordinate"], got["tracked"]["value_m"]) == (name, value)
        assert got["tracked"]["t_s"] == t
        assert got["plan"]["margin_mm"] == pytest.approx(
            _margin_by_hand(X, t_pts, cols)[0], abs=1e-9
        )
        assert f"{label} tracked closest to the plate's edge" in " ".join(err.split())
    assert s["min_plate_margin_mm"] == min(v["tracked"]["margin_mm"] for v in s["plate"].values())
    assert s["min_plate_margin_mm"] > 4.0  # measured 5.4 mm (effector 2)
    assert "warnings" not in sim.meta

    edge_dir = tmp_path / "edge_plan"
    rc, err = _run(
        ["plan", "--set", "plan.edge_margin=0", "--out", edge_dir, "-q"], capsys, monkeypatch
    )
    assert rc == 0, err
    off = tmp_path / "off"
    rc, err = _run(["compare", edge_dir / "plan.npz", "--out", off, "-q"], capsys, monkeypatch)
    assert rc == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert re.match(
        r"casroll: error: contact U3 \(effector 2\) went off its plate at t = 0\.6\d+ s: "
        r"v3 = 0\.1001 m is 0\.1\d* mm past the plate's edge v3 = \+0\.1 m",
        lines[0],
    ), lines[0]
    assert sorted(p.name for p in off.iterdir()) == ["INCOMPLETE"]
