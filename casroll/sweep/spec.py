"""What a sweep declares, read from TOML and validated before anything runs.

A sweep file holds the sweep's own tables and, optionally, the usual run configuration
(``[model]``, ``[control]``, ``[simulate]``, ``[centering]``, ... of ``casroll.scenario.config``)::

    [sweep]
    task = "centering"        # centering | grasp_adaptation | plan
    controller = "tracker"    # the paper's tracker (the only variant today)
    runs = 1000               # a multiple of the grid size when a parameter is on a grid
    seed = 1
    # plan = "plan.npz"       # task = "plan": a plan from 'casroll plan' (else one is made)

    [parameters.mass_error]   # one table per varied parameter (PARAMETERS lists them)
    dist = "uniform"          # grid | uniform | normal | lhs | choice
    low = -0.2
    high = 0.3

    [fixed]                   # parameters held at a value other than their default
    push_start = 1.0

    [success]                 # what a successful run is (on top of no slip, finite, regular)
    min_cone_margin = -1e-9   # N (default: round-off below 0 still holds)
    max_final_position_error = 0.05   # m, optional
    # the residual bounds are the run checks' tolerances: [checks] gap, slip, ...

    [execution]               # how, not what: never changes a result
    workers = 2
    batch = 8                 # runs per task
    threads = 1               # > 1: Function.map over the batch with that many threads

    [report]
    map = ["mass_error", "mu_error"]
    worst = 10

Every error names the table and key, says what is allowed, and is raised before any run
starts (:class:`SweepError`, a :class:`~casroll.scenario.config.ConfigError`: exit status 2).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

from casroll.base.toml import integer, known_keys, number, parse_override, read_toml
from casroll.scenario.config import ConfigError, load_config
from casroll.sim.checks import Tolerances

__all__ = [
    "CONTROLLERS",
    "DISTRIBUTIONS",
    "MAX_RUNS",
    "PARAMETERS",
    "TASKS",
    "Distribution",
    "Parameter",
    "SweepError",
    "SweepSpec",
    "distribution_args",
    "load_sweep",
]

#: The tasks a sweep can run (``plan``: track an optimal grasp-adaptation plan).
TASKS = ("centering", "grasp_adaptation", "plan")
#: Controller variants a sweep can close the loop with (integral action, MPC: later).
CONTROLLERS = ("tracker",)
SWEEP_SECTIONS = ("sweep", "parameters", "fixed", "success", "execution", "report")
#: The most runs one sweep holds (``[sweep] runs`` and a grid's points): the driver keeps
#: every finished row in memory (about 7 kB each: 0.7 GB at the maximum) to write the
#: table and the summary. A larger study is several sweeps with different seeds.
MAX_RUNS = 100_000


class SweepError(ConfigError):
    """A sweep declaration is invalid (exit status 2, before any run)."""


@dataclass(frozen=True)
class Parameter:
    """A quantity a sweep may vary: default, unit, allowed range and meaning."""

    name: str
    default: float
    unit: str
    doc: str
    low: float = -math.inf  # allowed values: low < v < high (open where noted)
    high: float = math.inf
    closed_low: bool = False


def _p(name, default, unit, doc, low=-math.inf, high=math.inf, closed_low=False):
    return name, Parameter(name, default, unit, doc, low, high, closed_low)


#: Every parameter a sweep can vary. Model errors follow example 07's convention: the
#: model (what the law believes) is the truth times ``1 + error``.
#:
#: :meta hide-value:
PARAMETERS: dict[str, Parameter] = dict(
    [
        _p(
            "mass_error",
            0.0,
            "-",
            "model object mass = true mass (1 + e): the true ball is "
            "the model's scaled by 1/(1 + e), inertia included (homogeneous)",
            -1.0,
        ),
        _p(
            "inertia_error",
            0.0,
            "-",
            "model object inertia = true inertia (1 + e), on top of the mass scaling",
            -1.0,
        ),
        _p("mu_error", 0.0, "-", "law's friction coefficient (control.mu) = true mu (1 + e)", -1.0),
        *[
            _p(
                f"offset_{c}",
                0.0,
                "chart units",
                f"start offset of contact coordinate {c} (an effector chart: m on a plane)",
            )
            for c in ("u1", "v1", "u3", "v3")
        ],
        *[
            _p(
                f"offset_{c}",
                0.0,
                "rad",
                f"start offset of contact coordinate {c} (the object's chart)",
            )
            for c in ("u2", "v2", "u4", "v4")
        ],
        *[_p(f"push_f{a}", 0.0, "N", f"push on the object: force along world {a}") for a in "xyz"],
        *[
            _p(f"push_t{a}", 0.0, "N m", f"push on the object: torque about world {a}")
            for a in "xyz"
        ],
        _p(
            "push_start",
            1.0,
            "s",
            "time the push starts (rounded to the step grid)",
            0.0,
            closed_low=True,
        ),
        _p("push_duration", 0.1, "s", "how long the push lasts", 0.0, closed_low=True),
        _p(
            "noise_position",
            0.0,
            "m",
            "std of white noise on the positions the law sees",
            0.0,
            closed_low=True,
        ),
        _p(
            "noise_angle",
            0.0,
            "rad",
            "std of noise on the roll-pitch-yaw angles",
            0.0,
            closed_low=True,
        ),
        _p(
            "noise_contact",
            0.0,
            "chart units",
            "std of noise on the contact coordinates U",
            0.0,
            closed_low=True,
        ),
        _p("noise_velocity", 0.0, "SI", "std of noise on the velocities nu", 0.0, closed_low=True),
        _p(
            "control_rate",
            0.0,
            "Hz",
            "sampled-data control at this rate with a zero-order "
            "hold (0: the law at every RK4 stage, the continuous loop)",
            0.0,
            closed_low=True,
        ),
    ]
)


@dataclass(frozen=True)
class Distribution:
    """How one parameter is drawn (see :mod:`casroll.sweep.sampling`)."""

    name: str
    dist: str
    args: dict = field(default_factory=dict)


#: Distribution -> (required keys, optional keys).
DISTRIBUTIONS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "grid": ((), ("values", "low", "high", "num")),
    "uniform": (("low", "high"), ()),
    "normal": (("mean", "std"), ("low", "high")),
    "lhs": ((), ("low", "high", "mean", "std")),
    "choice": (("values",), ()),
}


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep (what to run); ``execution`` says how and never changes a result."""

    task: str
    controller: str
    runs: int
    seed: int
    parameters: tuple[Distribution, ...]
    fixed: dict
    success: dict
    execution: dict
    report: dict
    config: dict
    plan: str | None = None
    source: str = ""
    #: The command-line arguments besides the sweep file that made this spec
    #: (``--config FILE``, ``--set ...``): the re-run commands of the report repeat them.
    rerun_args: tuple[str, ...] = ()

    @property
    def tolerances(self) -> Tolerances:
        """The run checks' tolerances (``[checks]`` of the run configuration, defaults
        ``DEFAULTS['checks']``): a run whose residual exceeds one has failed, as the
        single-run :class:`~casroll.sim.simulator.Simulator` raises there."""
        names = {f.name for f in fields(Tolerances)}
        return Tolerances(**{k: v for k, v in self.config["checks"].items() if k in names})

    @property
    def varied(self) -> tuple[str, ...]:
        return tuple(d.name for d in self.parameters)

    def identity(self) -> dict:
        """Everything that decides the results (not ``execution`` or ``report``)."""
        d = asdict(self)
        for k in ("execution", "report", "source", "rerun_args"):
            d.pop(k)
        return d

    def hash(self) -> str:
        return hashlib.sha256(
            json.dumps(self.identity(), sort_keys=True, default=str).encode()
        ).hexdigest()[:16]


_SUCCESS = {
    "min_cone_margin": -1e-9,  # N; as example 07 (round-off at a cone held exactly)
    "min_normal_force": 0.0,
    "max_final_position_error": math.inf,
    "max_final_angle_error": math.inf,
    "max_final_contact_error": math.inf,
}
_EXECUTION = {"workers": 0, "batch": 8, "threads": 1}
_REPORT = {"map": [], "worst": 10}


def _num(where: str, v: Any) -> float:
    return number(where, v, SweepError)


def _int(where: str, v: Any, low: int) -> int:
    return integer(where, v, low, SweepError)


def _known(where: str, table: dict, allowed) -> None:
    known_keys(where, table, allowed, SweepError)


def _check_value(where: str, name: str, v: float) -> None:
    p = PARAMETERS[name]
    ok = (v >= p.low if p.closed_low else v > p.low) and v < p.high
    if not ok:
        lo = f"{'>=' if p.closed_low else '>'} {p.low:g}"
        raise SweepError(f"{where}: {name} must be {lo} ({p.doc}), got {v:g}")


def _unknown_parameter(where: str, name: str) -> SweepError:
    return SweepError(
        f"{where}: unknown parameter {name!r}; valid parameters: {', '.join(PARAMETERS)}"
    )


def distribution_args(
    where: str, table: Any, error: type = SweepError, example: str = "uniform"
) -> tuple[str, dict[str, Any]]:
    """``(dist, args)`` of one ``[parameters.NAME]`` table: a table, a known ``dist``, its
    required and optional keys only, numbers finite, ``values`` a non-empty list of numbers,
    ``num`` an integer >= 1 (the checks every declaration of draws shares; the sweep spec
    and the online loop's family add their own)."""
    if not isinstance(table, dict):
        raise error(f'{where} must be a table, e.g. {{ dist = "{example}", low = 0, high = 1 }}')
    dist = table.get("dist")
    if dist not in DISTRIBUTIONS:
        raise error(f"{where}: dist must be one of {', '.join(DISTRIBUTIONS)}, got {dist!r}")
    req, opt = DISTRIBUTIONS[dist]
    args = {k: v for k, v in table.items() if k != "dist"}
    known_keys(where, args, (*req, *opt), error)
    missing = [k for k in req if k not in args]
    if missing:
        raise error(f"{where}: dist = {dist!r} needs {', '.join(missing)}")
    out: dict[str, Any] = {}
    for k, v in args.items():
        if k == "values":
            if not isinstance(v, list) or not v:
                raise error(f"{where}: values must be a non-empty list of numbers")
            out[k] = [number(f"{where} values", x, error) for x in v]
        elif k == "num":
            out[k] = integer(f"{where} num", v, 1, error)
        else:
            out[k] = number(f"{where} {k}", v, error)
    return dist, out


def _distribution(name: str, table: Any) -> Distribution:
    where = f"[parameters.{name}]"
    if name not in PARAMETERS:
        raise _unknown_parameter("[parameters]", name)
    dist, out = distribution_args(where, table, SweepError)
    if out.get("num", 0) > MAX_RUNS:
        raise SweepError(
            f"{where} num = {out['num']}: a grid of more than {MAX_RUNS} points cannot "
            f"be swept ({MAX_RUNS} runs at most: MAX_RUNS in casroll.sweep.spec)"
        )
    if dist == "grid":
        if ("values" in out) == any(k in out for k in ("low", "high", "num")):
            raise SweepError(f"{where}: a grid takes either values = [...] or low, high, num")
        if "values" not in out:
            if not all(k in out for k in ("low", "high", "num")):
                raise SweepError(f"{where}: a grid without values needs low, high and num")
            if out["num"] > 1 and not out["low"] < out["high"]:
                raise SweepError(f"{where}: need low < high, got {out['low']}, {out['high']}")
    if dist in ("uniform",) and not out["low"] < out["high"]:
        raise SweepError(
            f"{where}: uniform needs low < high, got low={out['low']}, high={out['high']}"
        )
    if dist in ("normal", "lhs") and "std" in out and not out["std"] > 0:
        raise SweepError(f"{where}: std must be positive, got {out['std']}")
    if dist == "normal" and "low" in out and "high" in out and not out["low"] < out["high"]:
        raise SweepError(f"{where}: truncation needs low < high")
    if dist == "lhs":
        uni, nor = {"low", "high"} & set(out), {"mean", "std"} & set(out)
        if (uni and nor) or (uni != {"low", "high"} and nor != {"mean", "std"}):
            raise SweepError(
                f"{where}: lhs takes low and high (uniform marginal) or mean and std (normal)"
            )
        if uni and not out["low"] < out["high"]:
            raise SweepError(f"{where}: lhs needs low < high")
    # The range the draws can take must lie in the parameter's domain.
    for k in ("values", "low", "high"):
        for v in out.get(k, []) if k == "values" else ([out[k]] if k in out else []):
            _check_value(f"{where} {k}", name, v)
    if dist == "normal" and "low" not in out:
        p = PARAMETERS[name]
        if math.isfinite(p.low):
            raise SweepError(
                f"{where}: a normal draw of {name} can leave its domain (must be "
                f"{'>=' if p.closed_low else '>'} {p.low:g}): give a truncation low = ..."
            )
    return Distribution(name, dist, out)


def _split(data: dict) -> tuple[dict, list[str]]:
    """Sweep tables, and the run-configuration tables as ``section.key=value`` overrides."""
    sweep, overrides = {}, []
    for section, table in data.items():
        if section in SWEEP_SECTIONS:
            sweep[section] = table
        elif isinstance(table, dict):
            overrides += [f"{section}.{k}={json.dumps(v)}" for k, v in table.items()]
        else:
            raise SweepError(f"top-level key {section!r} must be a table ([{section}])")
    return sweep, overrides


def _apply_overrides(sweep: dict, overrides: list[str]) -> list[str]:
    """Apply ``--set`` overrides of sweep tables (``sweep.runs=10``); return the others."""
    rest = []
    for text in overrides:
        if text.partition("=")[0].strip().split(".")[0] not in SWEEP_SECTIONS:
            rest.append(text)
            continue
        keys, value = parse_override(text, "sweep.runs=10", SweepError)
        d = sweep.setdefault(keys[0], {})
        for k in keys[1:-1]:
            d = d.setdefault(k, {})
        d[keys[-1]] = value
    return rest


def load_sweep(
    path: str | Path | dict, config: str | Path | None = None, overrides: list[str] | None = None
) -> SweepSpec:
    """Read and validate a sweep file (or a dict of its tables).

    ``config`` is an optional run-configuration TOML applied first; the sweep file's run
    tables and then ``overrides`` (``section.key=value``, for sweep tables too, e.g.
    ``sweep.runs=10``) take precedence.
    """
    if isinstance(path, dict):
        data, source = path, "<dict>"
    else:
        data, source = read_toml(path, "sweep file", SweepError), str(Path(path))
    sweep, run_overrides = _split(data)
    rest = _apply_overrides(sweep, list(overrides or []))
    try:
        cfg = load_config(config, [*run_overrides, *rest])
    except SweepError:
        raise
    except ConfigError as err:
        raise SweepError(f"{source}: {err}") from None
    if "sweep" not in sweep:
        raise SweepError(f"{source}: no [sweep] table (it says task, runs, seed)")
    s = sweep["sweep"]
    _known("[sweep]", s, ("task", "controller", "runs", "seed", "plan"))
    task = s.get("task")
    if task not in TASKS:
        raise SweepError(f"[sweep] task must be one of {', '.join(TASKS)}, got {task!r}")
    controller = s.get("controller", "tracker")
    if controller not in CONTROLLERS:
        raise SweepError(
            f"[sweep] controller {controller!r} is not available; available: "
            f"{', '.join(CONTROLLERS)}"
        )
    seed = _int("[sweep] seed", s.get("seed", 0), 0)
    plan = s.get("plan")
    if plan is not None:
        if task != "plan":
            raise SweepError('[sweep] plan = ... is only for task = "plan"')
        if not isinstance(plan, str) or not Path(plan).is_file():
            raise SweepError(f"[sweep] plan: no plan file {plan!r} (make one with 'casroll plan')")
        plan = str(Path(plan).resolve())
    params_table = sweep.get("parameters", {})
    if not isinstance(params_table, dict):
        raise SweepError("[parameters] must hold one table per parameter")
    dists = tuple(_distribution(n, t) for n, t in params_table.items())
    fixed = {}
    for name, v in sweep.get("fixed", {}).items():
        if name not in PARAMETERS:
            raise _unknown_parameter("[fixed]", name)
        if name in params_table:
            raise SweepError(f"[fixed] {name} is also varied in [parameters.{name}]")
        fixed[name] = _num(f"[fixed] {name}", v)
        _check_value("[fixed]", name, fixed[name])
    grid = math.prod(_grid_size(d) for d in dists if d.dist == "grid")
    has_grid = any(d.dist == "grid" for d in dists)
    if grid > MAX_RUNS:
        raise SweepError(
            f"[parameters]: the grid has {grid} points, more than the {MAX_RUNS} runs a sweep "
            f"holds (MAX_RUNS in casroll.sweep.spec): use fewer grid values, or draw some "
            f"parameters (uniform, lhs) instead"
        )
    if "runs" in s:
        runs = _int("[sweep] runs", s["runs"], 1) if s["runs"] != 0 else 0
        if runs == 0:
            raise SweepError("[sweep] runs must be at least 1 (got 0): nothing to run")
        if runs > MAX_RUNS:
            raise SweepError(
                f"[sweep] runs = {runs} is more than the {MAX_RUNS} runs a sweep holds (its "
                f"rows stay in the driver's memory until the table is written; MAX_RUNS in "
                f"casroll.sweep.spec): split the study into sweeps with different seeds"
            )
        if has_grid and runs % grid:
            raise SweepError(
                f"[sweep] runs = {runs} is not a multiple of the grid's {grid} points "
                f"(each grid point gets runs / {grid} draws of the other parameters)"
            )
    elif has_grid:
        runs = grid
    else:
        raise SweepError("[sweep] runs is missing (how many runs to draw)")
    rate = [d for d in dists if d.name == "control_rate"]
    if rate and rate[0].dist in ("normal", "lhs") and "mean" in rate[0].args:
        raise SweepError("[parameters.control_rate]: use grid, choice or uniform draws")
    if rate:
        vals = rate[0].args.get("values", []) + [
            rate[0].args[k] for k in ("low", "high") if k in rate[0].args
        ]
        if any(v <= 0 for v in vals):
            raise SweepError(
                "[parameters.control_rate]: varied rates must be > 0 Hz (0 means the "
                "continuous loop, which is another compiled loop: sweep it separately)"
            )
    succ = dict(_SUCCESS)
    for k, v in sweep.get("success", {}).items():
        if k == "max_residual":
            raise SweepError(
                "[success] max_residual: the residual bounds are the run checks' tolerances, "
                "one per quantity: set them in [checks] (gap, normal, psi, slip, spin; "
                "defaults in casroll.base.defaults DEFAULTS['checks'])"
            )
        _known("[success]", {k: v}, _SUCCESS)
        succ[k] = _num(f"[success] {k}", v) if not (isinstance(v, float) and v == math.inf) else v
    ex = dict(_EXECUTION)
    for k, v in sweep.get("execution", {}).items():
        _known("[execution]", {k: v}, _EXECUTION)
        ex[k] = _int(f"[execution] {k}", v, 0 if k == "workers" else 1)
    rep = dict(_REPORT)
    for k, v in sweep.get("report", {}).items():
        _known("[report]", {k: v}, _REPORT)
        rep[k] = v
    if not isinstance(rep["map"], list) or len(rep["map"]) not in (0, 2):
        raise SweepError(
            '[report] map takes two parameter names, e.g. map = ["mass_error", "mu_error"]'
        )
    for n in rep["map"]:
        if n not in PARAMETERS:
            raise _unknown_parameter("[report] map", n)
    rep["worst"] = _int("[report] worst", rep["worst"], 0)
    return SweepSpec(
        task=task,
        controller=controller,
        runs=runs,
        seed=seed,
        parameters=dists,
        fixed=fixed,
        success=succ,
        execution=ex,
        report=rep,
        config=cfg,
        plan=plan,
        source=source,
        rerun_args=(
            *(("--config", str(config)) if config is not None else ()),
            *(a for o in overrides or () for a in ("--set", o)),
        ),
    )


def _grid_size(d: Distribution) -> int:
    """The number of values of a grid parameter (without building them)."""
    return len(d.args["values"]) if "values" in d.args else int(d.args["num"])


def _grid_values(d: Distribution) -> list[float]:
    a = d.args
    if "values" in a:
        return list(a["values"])
    n = a["num"]
    if n == 1:
        return [a["low"]]
    return [a["low"] + (a["high"] - a["low"]) * i / (n - 1) for i in range(n)]
