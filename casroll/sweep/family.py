"""The robustness scenario of ``casroll mpc`` over a declared family of conditions (issue 25).

:func:`ocp.robustness.run_scenario` is one tuned case (model mass 20 % low, friction 10 %
low, a 5 N downward push, one noise seed). A family draws many cases and runs every
controller of the scenario on each: the same offline plan (made on the draw's wrong model),
the same true plant, push and noise for all controllers of a draw. Parameters (``[parameters]``
of the family file, each a distribution of :mod:`casroll.sweep.sampling`: ``grid``,
``uniform``, ``normal``, ``lhs``, ``choice``; run ``k`` is drawn alone from ``seed`` and
``k``, exactly as a sweep's):

* ``mass_error``: the model's object mass is the true mass times ``1 + e`` (the
  scenario's convention; the true ball stays 2 kg);
* ``friction_error``: the TRUE friction coefficient is the model's (``control.mu``) times
  ``1 + e`` (the scenario's ``mu_factor = 1 + e``; -0.1 is the tuned case);
* ``push_force`` [N] and ``push_angle`` [deg]: a push ``P (cos a, 0, sin a)`` in world
  axes, i.e. in the x-z plane, the plane free of the contact normals (the paper's plates
  face each other along world y) and containing the vertical (-90 deg: straight down, the
  tuned push; 0: along the object's motion);
* the measurement noise seed of run ``k`` is :func:`casroll.sweep.sampling.noise_seed`.

Every other scenario number is a field of :class:`ocp.robustness.Scenario`, set in
``[scenario]`` (e.g. ``T``, ``push_start``). A run of a controller succeeds when its least
cone margin over every RK4 step (true forces, true mu) is at least ``[success]
min_cone_margin`` (0 N: no slip) and its least normal force above ``min_normal_force`` (0 N:
no contact lost), and the episode finished (a run that raises is ``error``).

``[family] plant = "mujoco"`` runs the same draws with MuJoCo as the true plant, slip
measured by MuJoCo (``[mujoco]`` and its ``[success]`` keys:
:mod:`casroll.sweep.mujoco_family`).

Why a dedicated driver and not ``casroll sweep``'s runner: a sweep run is one call of a
compiled closed loop of the tracker (no Python per step); the scenario's controllers are a
Python loop of periods (the MPC's QP, the re-planner's IPOPT) with an offline plan per
model. What is shared: the distributions and their seeded draws (:class:`Sampler`), the
noise seeds and the Wilson interval (:func:`casroll.sweep.report.wilson`).

Compiled code: the plan's, re-planner's and MPC step's C takes the object's mass and inertia
as inputs (:class:`ocp.model.PlanningModel`, :mod:`casroll.mpc.step`), so one build serves
every ``mass_error``: a new mass loads them from the cache. What is still generated per
model mass are the controllers' compiled law and force maps (``mpc_law``,
``mpc_law_maps``: about 25 s on a loaded machine, cached by content afterwards).
"""

from __future__ import annotations

import argparse
import ast
import csv
import io
import json
import logging
import math
import os
import re
import shlex
import signal
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, field, fields
from multiprocessing import get_context
from pathlib import Path
from typing import Any

import numpy as np

from casroll.base.files import atomic_write, write_json, write_text
from casroll.base.toml import integer, known_keys, number, read_toml
from casroll.scenario.config import ConfigError
from casroll.sweep.report import wilson
from casroll.sweep.sampling import Sampler, noise_seed
from casroll.sweep.spec import (
    MAX_RUNS,
    Distribution,
    _grid_values,
    distribution_args,
)
from ocp.robustness import ABLATION, CONTROLLERS, ESTIMATED, Scenario, run_scenario

__all__ = [
    "FAMILY_PARAMETERS",
    "FamilyError",
    "FamilySpec",
    "classify_row",
    "combine_folders",
    "draw",
    "load_family",
    "main",
    "read_rows",
    "run_draw",
    "run_family",
    "scenario_of",
    "summarize_family",
]

log = logging.getLogger(__name__)


class FamilyError(ConfigError):
    """A family declaration is invalid (exit status 2, before any run)."""


#: The family's parameters: default (the tuned scenario's), allowed open/closed range, meaning.
FAMILY_PARAMETERS: dict[str, tuple[float, float, float, bool, str]] = {
    "mass_error": (-0.2, -1.0, math.inf, False, "model object mass = true mass (1 + e)"),
    "friction_error": (-0.1, -1.0, math.inf, False, "true mu = control.mu (1 + e)"),
    "push_force": (5.0, 0.0, math.inf, True, "push magnitude [N]"),
    "push_angle": (-90.0, -360.0, 360.0, True, "push direction in the x-z plane [deg from +x]"),
}
_SECTIONS = ("family", "parameters", "scenario", "success", "execution", "report", "mujoco")
#: ``[family] plant``: casroll's rigid rolling plant, or MuJoCo (casroll.sweep.mujoco_family).
PLANTS = ("ideal", "mujoco")
_SUCCESS = {"min_cone_margin": 0.0, "min_normal_force": 0.0}
#: Row fields that are timings (differ between two runs of the same draw).
TIMING_FIELDS = (
    "controller_ms_median",
    "controller_ms_p90",
    "controller_ms_max",
    "controller_setup_ms",
    "controller_cpu_ms_median",
    "controller_cpu_ms_p90",
)


@dataclass(frozen=True)
class FamilySpec:
    """A validated family: what to run (``execution`` and ``report`` never change a row)."""

    runs: int
    seed: int
    controllers: tuple[str, ...]
    parameters: tuple[Distribution, ...]
    scenario: dict
    success: dict
    execution: dict
    report: dict
    source: str = ""
    plant: str = "ideal"
    mujoco: dict = field(default_factory=dict)

    @property
    def fixed(self) -> dict:  # the Sampler's interface: nothing held off its default
        return {}

    @property
    def varied(self) -> tuple[str, ...]:
        return tuple(d.name for d in self.parameters)


def _distribution(name: str, table: Any) -> Distribution:
    where = f"[parameters.{name}]"
    if name not in FAMILY_PARAMETERS:
        raise FamilyError(
            f"[parameters]: unknown parameter {name!r}; valid: {', '.join(FAMILY_PARAMETERS)}"
        )
    dist, out = distribution_args(where, table, FamilyError, "lhs")
    if dist == "grid" and ("values" in out) == all(k in out for k in ("low", "high", "num")):
        raise FamilyError(f"{where}: a grid takes either values = [...] or low, high, num")
    if dist == "grid" and "values" not in out and not all(k in out for k in ("low", "high", "num")):
        raise FamilyError(f"{where}: a grid without values needs low, high and num")
    if dist in ("normal", "lhs") and "std" in out and not out["std"] > 0:
        raise FamilyError(f"{where}: std must be positive, got {out['std']}")
    uni, nor = {"low", "high"} & set(out), {"mean", "std"} & set(out)
    if dist == "lhs" and ((uni and nor) or (uni != {"low", "high"} and nor != {"mean", "std"})):
        raise FamilyError(f"{where}: lhs takes low and high, or mean and std")
    if dist == "normal" and not ("low" in out and "high" in out):
        raise FamilyError(f"{where}: a normal draw needs its truncation low and high")
    if "low" in out and "high" in out and not out["low"] < out["high"]:
        raise FamilyError(f"{where}: need low < high, got low={out['low']}, high={out['high']}")
    _, lo, hi, closed, doc = FAMILY_PARAMETERS[name]
    for v in [*out.get("values", []), *(out[k] for k in ("low", "high") if k in out)]:
        if not ((v >= lo if closed else v > lo) and v <= hi):
            raise FamilyError(
                f"{where}: {name} ({doc}) must be {'>=' if closed else '>'} {lo:g}"
                f"{f' and <= {hi:g}' if math.isfinite(hi) else ''}, got {v:g}"
            )
    return Distribution(name, dist, out)


def load_family(path: str | Path | dict, overrides: dict | None = None) -> FamilySpec:
    """Read and validate a family file (or a dict of its tables); ``overrides`` replaces
    whole tables' keys (``{"family": {"runs": 4}}``). Every draw's scenario is built (and so
    checked) here, before anything runs."""
    if isinstance(path, dict):
        data, source = json.loads(json.dumps(path)), "<dict>"
    else:
        data, source = read_toml(path, "family file", FamilyError), str(Path(path))
    for section, table in (overrides or {}).items():
        data.setdefault(section, {}).update(table)
    known_keys("family file", data, _SECTIONS, FamilyError)
    f = data.get("family")
    if not isinstance(f, dict):
        raise FamilyError(f"{source}: no [family] table (it says runs, seed, controllers)")
    known_keys("[family]", f, ("runs", "seed", "controllers", "plant"), FamilyError)
    plant = f.get("plant", "ideal")
    if plant not in PLANTS:
        raise FamilyError(f"[family] plant = {plant!r}; use one of {', '.join(PLANTS)}")
    mj: dict = {}
    if plant == "mujoco":
        from casroll.sweep.mujoco_family import MUJOCO_SUCCESS, check_mujoco_table

        mj = check_mujoco_table(data.get("mujoco", {}), FamilyError)
    elif "mujoco" in data:
        raise FamilyError('[mujoco] is for [family] plant = "mujoco"; drop it or set the plant')
    seed = integer("[family] seed", f.get("seed", 0), 0, FamilyError)
    names = f.get("controllers", list(CONTROLLERS))
    if isinstance(names, str):
        names = [w.strip() for w in names.split(",") if w.strip()]
    known = (*CONTROLLERS, ESTIMATED, ABLATION)
    bad = [w for w in names if w not in known] if isinstance(names, list) else 1
    if bad or not names:
        raise FamilyError(
            f"[family] controllers: unknown {bad if isinstance(bad, list) else names!r}; use a "
            f"list (or comma-separated string) of {', '.join(known)}"
        )
    params = data.get("parameters", {})
    if not isinstance(params, dict) or not params:
        raise FamilyError("[parameters] must hold one table per varied parameter")
    dists = tuple(_distribution(n, t) for n, t in params.items())
    grid = math.prod(len(_grid_values(d)) for d in dists if d.dist == "grid")
    if "runs" not in f:
        raise FamilyError("[family] runs is missing (how many draws)")
    runs = integer("[family] runs", f["runs"], 1, FamilyError)
    if runs > MAX_RUNS:
        raise FamilyError(f"[family] runs = {runs} is more than {MAX_RUNS}")
    if runs % grid:
        raise FamilyError(
            f"[family] runs = {runs} is not a multiple of the grid's {grid} points (each grid "
            f"point gets runs / {grid} draws of the other parameters)"
        )
    sc = data.get("scenario", {})
    allowed = {fl.name for fl in fields(Scenario)} - {
        "mass_error",
        "mu_factor",
        "push_force",
        "seed",
    }
    if not isinstance(sc, dict):
        raise FamilyError("[scenario] must be a table of ocp.robustness.Scenario fields")
    for k in sc:
        if k not in allowed:
            raise FamilyError(
                f"[scenario] {k}: not a settable field (mass_error, friction, push and seed are "
                f"the family's [parameters]); valid: {', '.join(sorted(allowed))}"
            )
    succ = dict(_SUCCESS if plant == "ideal" else MUJOCO_SUCCESS)
    for k, v in data.get("success", {}).items():
        known_keys(f"[success] (plant {plant})", {k: v}, succ, FamilyError)
        succ[k] = number(f"[success] {k}", v, FamilyError)
    ex = {"workers": 1}
    for k, v in data.get("execution", {}).items():
        known_keys("[execution]", {k: v}, ex, FamilyError)
        ex[k] = integer(f"[execution] {k}", v, 0, FamilyError)
    rep = {"map": ["mass_error", "friction_error"], "bins": 4}
    for k, v in data.get("report", {}).items():
        known_keys("[report]", {k: v}, rep, FamilyError)
        rep[k] = v
    if not (
        isinstance(rep["map"], list)
        and len(rep["map"]) == 2
        and all(n in FAMILY_PARAMETERS for n in rep["map"])
    ):
        raise FamilyError(
            f"[report] map takes two of {', '.join(FAMILY_PARAMETERS)}, e.g. "
            f'map = ["mass_error", "friction_error"]'
        )
    rep["bins"] = integer("[report] bins", rep["bins"], 1, FamilyError)
    spec = FamilySpec(runs, seed, tuple(names), dists, dict(sc), succ, ex, rep, source, plant, mj)
    for k in range(runs):  # every draw's scenario is valid, or nothing runs
        try:
            scenario_of(spec, k)
        except (ValueError, TypeError) as err:
            raise FamilyError(f"run {k}: {err}") from None
    return spec


def draw(spec: FamilySpec, index: int) -> dict[str, float]:
    """The family parameters of run ``index`` (defaults where not varied) and its noise seed."""
    vals = Sampler(spec).values(index)  # type: ignore[arg-type]  (duck-typed spec)
    # Only the varied ones come from the Sampler (its defaults are the sweep's, e.g. a 0
    # mass error); the others are the tuned scenario's (FAMILY_PARAMETERS).
    out = {
        n: float(vals[n]) if n in spec.varied else FAMILY_PARAMETERS[n][0]
        for n in FAMILY_PARAMETERS
    }
    out["noise_seed"] = noise_seed(spec.seed, index)
    return out


def scenario_of(spec: FamilySpec, index: int) -> Scenario:
    """The :class:`Scenario` of run ``index``."""
    d = draw(spec, index)
    a = math.radians(d["push_angle"])
    kw = dict(spec.scenario)
    if "push_force" in kw:  # pragma: no cover - refused by load_family
        raise ValueError("push_force is a family parameter")
    return Scenario(
        **kw,
        mass_error=d["mass_error"],
        mu_factor=1.0 + d["friction_error"],
        push_force=(d["push_force"] * math.cos(a), 0.0, d["push_force"] * math.sin(a)),
        seed=int(d["noise_seed"]),
    )


def classify_row(row: dict, success: dict) -> str:
    """``ok``, ``slip`` (least cone margin below the bound), ``contact_lost`` (least normal
    force at or below its bound) or ``error`` (the episode raised)."""
    if row.get("error"):
        return "error"
    if not row["min_normal_force_N"] > success["min_normal_force"]:
        return "contact_lost"
    if row["min_cone_margin_N"] < success["min_cone_margin"]:
        return "slip"
    return "ok"


def run_draw(spec: FamilySpec, index: int, compiled: bool | None = None) -> list[dict]:
    """Run every controller of the family on draw ``index``: one row per controller (the
    draw's parameters, the scenario's summary row, ``status``, ``success``, timings)."""
    d = draw(spec, index)
    sc = scenario_of(spec, index)
    if spec.plant == "mujoco":
        from casroll.sweep.mujoco_family import classify_mujoco_row, mujoco_rows

        def rows_of(which):
            return mujoco_rows(sc, which, spec.mujoco, compiled=compiled)

    else:

        def rows_of(which):
            return [dict(r) for r in run_scenario(sc, which, compiled=compiled).rows]

    tic, cpu = time.perf_counter(), time.process_time()
    try:
        rows = rows_of(spec.controllers)
    except Exception as err:  # isolate the controller that raised; the others keep rows
        log.warning("run %d: %s; running its controllers one at a time", index, err)
        rows = []
        for name in spec.controllers:
            try:
                rows += rows_of((name,))
            except Exception as one:  # a row with the message, the family goes on
                rows.append({"controller": name, "error": f"{type(one).__name__}: {one}"})
    wall, cpu = time.perf_counter() - tic, time.process_time() - cpu
    out = []
    for r in rows:
        if spec.plant == "mujoco":
            status, r["why"] = classify_mujoco_row(r, spec.success)
        else:
            status = classify_row(r, spec.success)
        out.append(
            {
                "run": index,
                **d,
                "mu_true": sc.mu_true,
                **r,
                "status": status,
                "success": status == "ok",
                "draw_wall_s": wall,
                "draw_cpu_s": cpu,
            }
        )
    return out


#: The file of finished draws' rows (JSON lines) a running family appends to in ``--out``.
PARTIAL = "runs.partial.jsonl"


def _read_partial(path: Path) -> list[dict]:
    """The rows of the finished draws in ``path`` (a draw whose rows are incomplete -- the
    last line cut by a crash -- is dropped and re-run)."""
    if not path.is_file():
        return []
    rows = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            break
    return rows


#: The table of every row a finished family writes in ``--out`` (read_rows reads it).
RUNS_CSV = "runs.csv"
_NONFINITE = {"nan": "NaN", "inf": "Infinity"}


def _value(text: str) -> Any:
    """A cell of ``runs.csv`` as ``_csv`` wrote it: floats as their ``repr`` (exact),
    lists, ints, bools and ``None`` (an empty cell) as their ``str``, strings as they are."""
    if text == "":
        return None
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        pass
    try:
        return float(text)  # nan, inf, -inf
    except ValueError:
        pass
    if text.startswith("["):  # a list holding nan or inf
        try:
            return json.loads(re.sub(r"\b(nan|inf)\b", lambda m: _NONFINITE[m[1]], text))
        except json.JSONDecodeError:
            pass
    return text


def read_rows(folder: str | Path) -> list[dict]:
    """Every row of the family run in ``folder``: its ``runs.partial.jsonl`` if it has one (a
    family stopped early, or reported with ``--report``), else its ``runs.csv``; a
    :class:`FamilyError` if it has neither."""
    folder = Path(folder)
    if (folder / PARTIAL).is_file():
        return _read_partial(folder / PARTIAL)
    if not (folder / RUNS_CSV).is_file():
        raise FamilyError(
            f"--from {folder}: no {PARTIAL} or {RUNS_CSV} there (not a family's --out)"
        )
    with open(folder / RUNS_CSV, encoding="utf-8", newline="") as fh:
        return [{k: _value(v) for k, v in r.items()} for r in csv.DictReader(fh)]


def combine_folders(
    spec: FamilySpec, folders: list[Path], rerun: str = "", default: tuple[str, ...] = ()
) -> tuple[list[dict], dict[str, str], list[dict]]:
    """The rows of ``spec``'s controllers from the families run into ``folders`` (each
    controller's from exactly one folder; of a folder, the draws with a row of each of its
    controllers, as ``--report`` keeps them), checked to be ``spec``'s draws. Returns the
    rows in run order, each controller's re-run prefix (``rerun`` with the folder's
    ``--controllers`` unless they are ``default``, the family file's) and each folder's
    timings. A :class:`FamilyError` names a folder whose rows are of another family, a
    controller found in two folders or in none."""
    owner: dict[str, Path] = {}
    rows: list[dict] = []
    again: dict[str, str] = {}
    timings: list[dict] = []
    for folder in folders:
        rs = read_rows(folder)
        ran: list[str] = []  # the folder's controllers, in the order they ran
        for r in rs:
            if r["controller"] not in ran:
                ran.append(r["controller"])
        count: dict[int, int] = {}
        for r in rs:
            count[r["run"]] = count.get(r["run"], 0) + 1
        rs = [r for r in rs if count[r["run"]] == len(ran)]  # whole draws only
        for r in rs:
            if not 0 <= r["run"] < spec.runs:
                raise FamilyError(
                    f"--from {folder}: run {r['run']} is not one of 0..{spec.runs - 1}"
                )
            if (r.get("plant") or "ideal") != spec.plant:
                raise FamilyError(
                    f"--from {folder}: run {r['run']} ran on the {r.get('plant') or 'ideal'} "
                    f"plant, {spec.source or 'the family'} on the {spec.plant} one"
                )
            d = draw(spec, r["run"])
            bad = [n for n in d if r.get(n) != d[n]]
            if bad:
                raise FamilyError(
                    f"--from {folder}: run {r['run']}'s {bad[0]} is {r.get(bad[0])!r}, draw "
                    f"{r['run']} of {spec.source or 'the family'} has {d[bad[0]]!r}: rows of "
                    f"another family file, seed or --runs"
                )
        mine = [c for c in spec.controllers if c in ran]
        for c in mine:
            if c in owner:
                raise FamilyError(
                    f"--from {folder}: {c} has rows in --from {owner[c]} too; give each "
                    f"controller's folder once (or leave it out of --controllers)"
                )
            owner[c] = folder
            flag = (
                ""
                if tuple(ran) == tuple(default)
                else f" --controllers {shlex.quote(','.join(ran))}"
            )
            again[c] = f"{rerun}{flag}" if rerun else ""
        if mine:
            rows += [r for r in rs if r["controller"] in mine]
            timings.append({"folder": str(folder), "controllers": ran, **_timings(rs)})
    missing = [c for c in spec.controllers if c not in owner]
    if missing:
        raise FamilyError(
            f"--from: no whole draw of {', '.join(missing)} in {', '.join(map(str, folders))}; "
            f"add the folder it ran in, or pass --controllers without it"
        )
    rows.sort(key=lambda r: (r["run"], spec.controllers.index(r["controller"])))
    return rows, again, timings


def _worker(args: tuple) -> list[dict]:
    spec, index = args
    logging.getLogger("ocp").setLevel(logging.ERROR)
    logging.getLogger("casroll").setLevel(logging.ERROR)
    return run_draw(spec, index)


def _quiet_worker() -> None:
    """A worker process ignores Ctrl-C (SIGINT reaches the whole process group): the
    parent stops the pool. An interrupted worker finished its draw's other controllers
    (the interrupt caught as one controller's error) and the draws queued to it, and the
    pool's exit waited for them: a family took minutes to stop."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    """Stop ``pool`` now: the queued draws cancelled, the running workers terminated and
    joined (their draws' rows are lost; the finished draws' are written)."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(5)
        if p.is_alive():
            p.kill()
            p.join()


def run_family(
    spec: FamilySpec, indices: list[int] | None = None, workers: int | None = None, progress=None
) -> list[dict]:
    """Every row of the runs ``indices`` (default all), in run order; ``workers`` local
    processes (default ``[execution] workers``; 1: serial, in this process)."""
    idx = list(range(spec.runs)) if indices is None else list(indices)
    n = spec.execution["workers"] if workers is None else workers
    n = (os.cpu_count() or 1) if n == 0 else n
    rows: list[dict] = []
    if n <= 1:
        for k in idx:
            rows += run_draw(spec, k)
            if progress:
                progress(k, rows)
    else:
        pool = ProcessPoolExecutor(n, mp_context=get_context("spawn"), initializer=_quiet_worker)
        futures = {pool.submit(_worker, (spec, k)): k for k in idx}
        try:
            for fut in as_completed(futures):  # as they finish: progress writes them
                r = fut.result()
                rows += r
                if progress:
                    progress(futures[fut], rows)
        except BaseException:  # Ctrl-C or a dead worker: do not wait for the others
            _stop_pool(pool)
            raise
        pool.shutdown(wait=True)
    return sorted(rows, key=lambda r: (r["run"], spec.controllers.index(r["controller"])))


def _edges(values: list[float], grid: list[float] | None, bins: int) -> list[tuple]:
    if grid is not None:
        return [(v, v) for v in sorted(set(grid))]
    lo, hi = min(values), max(values)
    e = np.linspace(lo, hi, bins + 1)
    return [(float(e[i]), float(e[i + 1])) for i in range(bins)]


def _cells(spec: FamilySpec, rows: list[dict], name: str) -> list[tuple]:
    d = {x.name: x for x in spec.parameters}.get(name)
    grid = _grid_values(d) if d is not None and d.dist in ("grid", "choice") else None
    if d is not None and d.dist == "choice":
        grid = d.args["values"]
    vals = [r[name] for r in rows]
    if not vals:
        return []
    if d is None:
        return [(vals[0], vals[0])]
    if grid is None and "low" in d.args and "high" in d.args:  # the declared range
        vals = [*vals, d.args["low"], d.args["high"]]
    return _edges(vals, grid, spec.report["bins"])


def _inside(v: float, cell: tuple, last: bool) -> bool:
    lo, hi = cell
    if lo == hi:
        return v == lo
    return lo <= v < hi or (last and v == hi)


def _timings(rows: list[dict]) -> dict:
    """Wall and CPU time of the draws of ``rows`` (one figure per draw: its controllers ran
    together)."""
    wall = {r["run"]: r["draw_wall_s"] for r in rows}
    cpu = {r["run"]: r["draw_cpu_s"] for r in rows}
    return {
        "draws": len(wall),
        "wall_s_total": float(sum(wall.values())),
        "cpu_s_total": float(sum(cpu.values())),
        "cpu_s_median_per_draw": float(np.median(list(cpu.values()))) if cpu else math.nan,
    }


#: Per-controller extremes of a MuJoCo family's rows (the summary's key: the row's key, max).
_MUJOCO_EXTREMES = {
    "max_cone_use": "max_cone_use",
    "max_slip_distance_mm": "slip_distance_mm",
    "max_slip_speed_mm_s": "max_slip_speed_mm_s",
    "max_dropout_steps": "dropout_steps",
}


def summarize_family(spec: FamilySpec, rows: list[dict], rerun: str | dict[str, str] = "") -> dict:
    """Per controller: successes, rate and 95 % Wilson interval, counts by status, the least
    margin (on the MuJoCo plant also the largest cone use, slip distance and speed and steps
    without contact); the map (success counts per cell of ``[report] map``), and every
    failing run with its parameters (``rerun``: the command prefix that re-runs one draw,
    ``--run K`` added; a dict: one per controller)."""
    out: dict[str, Any] = {"runs": spec.runs, "seed": spec.seed, "controllers": {}}
    a, b = spec.report["map"]
    ca, cb = _cells(spec, rows, a), _cells(spec, rows, b)
    for name in spec.controllers:
        rs = [r for r in rows if r["controller"] == name]
        again = rerun.get(name, "") if isinstance(rerun, dict) else rerun
        k, n = sum(r["success"] for r in rs), len(rs)
        lo, hi = wilson(k, n)
        margins = [r["min_cone_margin_N"] for r in rs if not r.get("error")]
        status: dict[str, int] = {}
        for r in rs:
            status[r["status"]] = status.get(r["status"], 0) + 1
        grid = []
        for i, xa in enumerate(ca):
            line = []
            for j, xb in enumerate(cb):
                cell = [
                    r
                    for r in rs
                    if _inside(r[a], xa, i == len(ca) - 1) and _inside(r[b], xb, j == len(cb) - 1)
                ]
                s = sum(r["success"] for r in cell)
                least = [r["min_cone_margin_N"] for r in cell if not r.get("error")]
                line.append(
                    {"success": s, "n": len(cell), "min_cone_margin_N": min(least, default=None)}
                )
            grid.append(line)
        out["controllers"][name] = {
            "success": k,
            "n": n,
            "rate": k / n if n else math.nan,
            "wilson95": [lo, hi],
            "status": status,
            "min_cone_margin_N": min(margins) if margins else math.nan,
            "median_cone_margin_N": float(np.median(margins)) if margins else math.nan,
            # not part of success (the criterion is the grasp): the task's end
            "final_error_over_1mm": sum(
                1 for r in rs if not r.get("error") and (r.get("final_object_error_mm") or 0) > 1
            ),
            "replans_failed": sum(int(r.get("replans_failed") or 0) for r in rs),
            "map": grid,
            "failing": [
                {
                    "run": r["run"],
                    "status": r["status"],
                    **{p: r[p] for p in FAMILY_PARAMETERS},
                    "min_cone_margin_N": r.get("min_cone_margin_N"),
                    **({"why": r["why"]} if "why" in r else {}),
                    "rerun": f"{again} --run {r['run']}" if again else "",
                }
                for r in rs
                if not r["success"]
            ],
        }
        if spec.plant == "mujoco":
            ran = [r for r in rs if not r.get("error")]
            for key, col in _MUJOCO_EXTREMES.items():
                vals = [r[col] for r in ran if r.get(col) is not None]
                out["controllers"][name][key] = max(vals, default=math.nan)
    out["map"] = {"axes": [a, b], "cells": [ca, cb]}
    out["timings"] = _timings(rows)
    return out


def _cell_label(cell: tuple, pct: bool) -> str:
    f = (lambda v: f"{100 * v:+.0f}") if pct else (lambda v: f"{v:.3g}")
    unit = " %" if pct else ""
    return f(cell[0]) + unit if cell[0] == cell[1] else f"{f(cell[0])}..{f(cell[1])}{unit}"


def _cell_text(e: dict) -> str:
    if not e["n"]:
        return "-"
    m = e.get("min_cone_margin_N")
    return f"{e['success']}/{e['n']}" + ("" if m is None else f" ({m:+.2f} N)")


def summary_markdown(summary: dict) -> str:
    """The rates table and, per controller, the map as Markdown."""
    lines = [
        "| controller | success | rate | 95 % Wilson | by status | least margin [N] "
        "| final error > 1 mm | re-plans failed |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, c in summary["controllers"].items():
        st = ", ".join(f"{k} {v}" for k, v in sorted(c["status"].items()))
        lines.append(
            f"| {name} | {c['success']} / {c['n']} | {c['rate']:.2f} | "
            f"{c['wilson95'][0]:.2f} - {c['wilson95'][1]:.2f} | {st} | "
            f"{c['min_cone_margin_N']:+.3f} | {c['final_error_over_1mm']} | "
            f"{c['replans_failed']} |"
        )
    a, b = summary["map"]["axes"]
    ca, cb = summary["map"]["cells"]
    pa, pb = a.endswith("error"), b.endswith("error")
    for name, c in summary["controllers"].items():
        lines += [
            "",
            f"{name}: successes / draws (least cone margin), {a} (rows) x {b} (columns)",
            "",
        ]
        head = " | ".join(_cell_label(x, pb) for x in cb)
        lines.append(f"| {a} \\ {b} | {head} |")
        lines.append("|---" * (len(cb) + 1) + "|")
        for xa, line in zip(ca, c["map"], strict=True):
            cells = " | ".join(_cell_text(e) for e in line)
            lines.append(f"| {_cell_label(xa, pa)} | {cells} |")
    return "\n".join(lines)


def plot_family(summary: dict, path) -> Path:
    """One panel per controller: the success rate of each map cell (colour; text k/n)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # a controller with no finished draw (a family stopped early, --report) has no panel
    names = [n for n, c in summary["controllers"].items() if c["n"]] or list(
        summary["controllers"]
    )[:1]
    a, b = summary["map"]["axes"]
    ca, cb = summary["map"]["cells"]
    fig, axes = plt.subplots(
        1, len(names), figsize=(4.4 * len(names) + 1, 4.0), squeeze=False, layout="constrained"
    )
    for ax, name in zip(axes[0], names, strict=True):
        m = summary["controllers"][name]["map"]
        rate = np.array([[e["success"] / e["n"] if e["n"] else np.nan for e in ln] for ln in m])
        im = ax.imshow(rate, origin="lower", vmin=0, vmax=1, cmap="RdYlGn", aspect="auto")
        for i, ln in enumerate(m):
            for j, e in enumerate(ln):
                if not e["n"]:
                    continue
                m = e.get("min_cone_margin_N")
                text = f"{e['success']}/{e['n']}" + ("" if m is None else f"\n{m:+.2f} N")
                ax.text(j, i, text, ha="center", va="center", fontsize=7)
        ax.set_xticks(range(len(cb)), [_cell_label(x, b.endswith("error")) for x in cb], fontsize=7)
        ax.set_yticks(range(len(ca)), [_cell_label(x, a.endswith("error")) for x in ca], fontsize=7)
        c = summary["controllers"][name]
        ax.set(
            xlabel=b,
            ylabel=a,
            title=f"{name}: {c['success']}/{c['n']} "
            f"[{c['wilson95'][0]:.2f}, {c['wilson95'][1]:.2f}]",
        )
    fig.colorbar(im, ax=axes[0].tolist(), label="success rate (no slip, no contact lost)")
    path = Path(path)
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=100, format="png"))
    plt.close(fig)
    return path


def _csv(rows: list[dict]) -> str:
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    buf = io.StringIO()
    w = csv.DictWriter(buf, keys, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: repr(v) if isinstance(v, float) else v for k, v in r.items()})
    return buf.getvalue()


def main(argv: list[str] | None = None) -> int:
    """``python3 -m casroll.sweep.family FILE --out DIR [--runs N] [--run K] [--workers W]``:
    run the family, write ``runs.csv``, ``summary.json``, ``summary.md``, ``family_map.png``
    into ``DIR`` (a new or empty folder). ``--report`` writes them from the finished draws in
    ``DIR`` and runs nothing; ``--report --from DIR1 --from DIR2 ...`` from the families run
    into those folders (e.g. each with its own ``--controllers``: :func:`combine_folders`),
    ``--controllers`` naming which of theirs to report. Exit 2 on bad input, 1 on a failed
    run, 130 on Ctrl-C (nothing is written then)."""
    ap = argparse.ArgumentParser(prog="python3 -m casroll.sweep.family")
    ap.add_argument("file")
    ap.add_argument("--out", required=True)
    ap.add_argument("--runs", type=int, help="override [family] runs")
    ap.add_argument("--run", type=int, help="run this draw alone (its rows)")
    ap.add_argument("--workers", type=int)
    ap.add_argument("--controllers", help="override [family] controllers (comma-separated)")
    ap.add_argument(
        "--resume",
        action="store_true",
        help=f"continue an interrupted run in --out: skip the draws in its {PARTIAL}",
    )
    ap.add_argument(
        "--report",
        action="store_true",
        help=f"run nothing: write the summary of the finished draws in --out's {PARTIAL} "
        "(a family stopped early; --resume continues it)",
    )
    ap.add_argument(
        "--from",
        dest="sources",
        action="append",
        metavar="DIR",
        help="with --report: the rows of a family run into DIR (its --out); repeat it for "
        "controllers run separately into several folders: one report of them all, in a new "
        "--out",
    )
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    rerun = shlex.join(["python3", "-m", "casroll.sweep.family", args.file, "--out", "RERUN"])
    if args.runs:
        rerun += f" --runs {args.runs}"
    combined = None
    try:
        over = {"runs": args.runs} if args.runs else {}
        if args.controllers:
            over["controllers"] = args.controllers
        spec = load_family(args.file, {"family": over} if over else None)
        if args.run is not None and not 0 <= args.run < spec.runs:
            raise FamilyError(f"--run {args.run}: the family has runs 0..{spec.runs - 1}")
        out = Path(args.out)
        partial = out / PARTIAL
        if args.sources:
            if not args.report or args.resume or args.run is not None:
                raise FamilyError(
                    "--from DIR reports families already run: pass it with --report (and "
                    "without --resume or --run)"
                )
            if out.exists() and (not out.is_dir() or any(out.iterdir())):
                raise FamilyError(f"--out {out}: the combined report needs a new or empty folder")
            combined = combine_folders(
                spec, [Path(d) for d in args.sources], rerun, load_family(args.file).controllers
            )
        kept = _read_partial(partial) if (args.resume or args.report) and not combined else []
        if (args.resume or args.report) and not combined and not partial.is_file():
            flag = "--report" if args.report else "--resume"
            raise FamilyError(f"{flag}: {partial} does not exist (nothing to continue)")
        fresh = not (args.resume or args.report)
        if fresh and out.exists() and (not out.is_dir() or any(out.iterdir())):
            raise FamilyError(f"--out {out}: not a new or empty folder (or continue: --resume)")
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if combined is not None:
        return _report(spec, out, *combined)
    idx = [args.run] if args.run is not None else list(range(spec.runs))
    count: dict[int, int] = {}
    for r in kept:
        count[r["run"]] = count.get(r["run"], 0) + 1
    kept = [r for r in kept if count[r["run"]] == len(spec.controllers)]  # whole draws only
    finished = {r["run"] for r in kept}
    if args.report and not kept:
        print(
            f"error: --report: no draw in {partial} has a row of each of the controllers "
            f"{', '.join(spec.controllers)}; pass --controllers as the run was started",
            file=sys.stderr,
        )
        return 2
    idx = [k for k in idx if k not in finished and not args.report]
    done = []
    out.mkdir(parents=True, exist_ok=True)

    def progress(k, rows):  # every finished draw's rows appended at once: kept on a crash
        done.append(k)
        lines = "".join(json.dumps(r, default=float) + "\n" for r in rows if r["run"] == k)
        with open(partial, "a", encoding="utf-8") as fh:
            fh.write(lines)
        print(f"run {k} done ({len(done)} of {len(idx)})", flush=True)

    try:
        rows = kept + run_family(spec, idx, args.workers, progress)
    except KeyboardInterrupt:
        print(
            f"interrupted: the finished draws' rows are kept in {partial} (continue with --resume)",
            file=sys.stderr,
        )
        return 130
    except BrokenProcessPool:
        print(
            f"error: a worker process died (killed, or out of memory); the finished draws' "
            f"rows are kept in {partial} (continue with --resume)",
            file=sys.stderr,
        )
        return 1
    if args.controllers:
        rerun += f" --controllers {shlex.quote(args.controllers)}"
    rows = sorted(rows, key=lambda r: (r["run"], spec.controllers.index(r["controller"])))
    code = _report(spec, out, rows, rerun)
    if not args.report:
        partial.unlink(missing_ok=True)  # every row is in runs.csv now
    return code


def _report(
    spec: FamilySpec,
    out: Path,
    rows: list[dict],
    rerun: str | dict[str, str],
    folders: list[dict] | None = None,
) -> int:
    """Write ``rows``' table, summary and map into ``out``; ``folders``: the timings of the
    folders a combined report read (:func:`combine_folders`). Exit 1 if a run raised."""
    summary = summarize_family(spec, rows, rerun)
    if folders is not None:
        summary["timings"] = {
            "folders": folders,
            "wall_s_total": float(sum(f["wall_s_total"] for f in folders)),
            "cpu_s_total": float(sum(f["cpu_s_total"] for f in folders)),
        }
    summary["spec"] = {**asdict(spec), "parameters": [asdict(d) for d in spec.parameters]}
    out.mkdir(parents=True, exist_ok=True)
    write_text(out / RUNS_CSV, _csv(rows))
    write_json(out / "summary.json", summary)
    write_text(out / "summary.md", summary_markdown(summary) + "\n")
    plot_family(summary, out / "family_map.png")
    print(summary_markdown(summary))
    return 0 if not any(r["status"] == "error" for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
