"""The simulator's compiled Functions: a chunked closed-loop rollout and the checks.

:func:`simulator_library` returns, generated, compiled and cached in the per-user cache
(``<cache>/simulators/sim_<model>-<key>``), the Functions that
:class:`~casroll.sim.simulator.Simulator` evaluates, with the same inputs and outputs as their
SX counterparts:

============================  ==========================================================
``rollout``                   ``(x0, R0[, R1, R2], params) -> X``: ``chunk`` steps; a
                              continuous law (RK4 on the closed loop, references at the
                              three stage times) or sampled-data control (the law once
                              per period, torques held, the plant by RK4 substeps)
``residuals``,                the simulated system's (the plant's) consistency
``singularity_measures``      residuals and singularity measures (every state)
``law``                       the tracker's law (bitwise the lean SX law)
``output``, ``lie``           the tracker's ``output_fn`` and ``lie`` (stored states)
``contact_forces``            the plant's (model-error runs only)
============================  ==========================================================

In the rollout the law's (or closed loop's) core and the plant's dynamics take the sines
and cosines of their angles from one vectorised loop
(:func:`~casroll.codegen.trig.hoist_trig`; ``trig="libm"`` keeps libm's calls): on the
paper's model about a fifth less time per step, the states equal to round-off (a 3 s
run: 7e-16 continuous, 6e-15 at 1 kHz); the steps where the law's cone check fails (the
fallback squeeze, whose search turns on the last bit of the state) use libm's, bitwise.
The per-state checks (``state_checks``, evaluated on every state of a run) take theirs
from the same loop (their values equal to round-off, fed to no law).

The cache key hashes the serialized SX Functions the compiled ones are made from (the
tracker's law and closed loop, the plant's dynamics, the checks), the step, chunk and
control period, and the source of the modules that build the generated set, so a changed
model or a changed casroll gets a new library and an unchanged one loads at once (no
Functions are generated on a warm start).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

import casadi as ca

from casroll.codegen.compiler import DEFAULT_FLAGS
from casroll.codegen.functions import (
    NAMES_IN,
    cse_copy,
    cse_function,
    forward_dynamics,
    law_functions,
    lean_tracker,
    model_name,
)
from casroll.codegen.library import cached_library
from casroll.codegen.loader import CompiledLibrary
from casroll.codegen.manifest import sha256
from casroll.codegen.paths import cache_root
from casroll.codegen.rollouts import rk4_step_function, rollout_function, zoh_step_function
from casroll.codegen.trig import hoist_trig
from casroll.control.law import Tracker
from casroll.model.system import TwoArmSystem

__all__ = [
    "AUTO_COMPILE_MAX_INSTRUCTIONS",
    "ROLLOUT_FLAGS",
    "TRIG_MODES",
    "SimulatorSpec",
    "decoupling_function",
    "field_size",
    "plant_field",
    "simulator_functions",
    "simulator_library",
]

#: The rollout group's flags: :data:`~casroll.codegen.compiler.FAST_FLAGS` at ``-O3
#: -funroll-loops``. Measured on the paper's model (the 3 s sampled-data rollout alone,
#: interleaved in one process, best of 25, 2 shared vCPUs under load): 9.29-9.50 ms
#: against 9.76-10.14 ms at ``-O2`` (about 5 % faster), bitwise the same states; 0.6 s
#: more compiler CPU on a cold build. ``-fno-math-errno`` is *not* bitwise here (states
#: differ by 7e-15; gain within noise), ``-Os``/``-O1`` are slower.
ROLLOUT_FLAGS = DEFAULT_FLAGS["control"].replace("-O2", "-O3 -funroll-loops", 1)
#: Flags of the two source groups: ``rollout`` (the rollout and the checks of every state:
#: residuals, singularity measures, the state checks and their map over a chunk) on the
#: hot path; ``results`` (law, output, Lie derivatives, plant forces: evaluated once per
#: *stored* state, and the Lie derivatives once per chunk) at -O1: measured on the
#: paper's model, 1.2 s more compiler CPU than -O0 for 2.5-3x faster law and Lie
#: evaluations (the result of a 3 s run: 3.5 ms -> 1.1 ms).
SIM_FLAGS = {"rollout": ROLLOUT_FLAGS, "results": "-O1"}
#: ``Simulator(compiled=None)`` compiles on its own only models up to this size (SX
#: instructions of the simulated vector field): the paper's has 10k, and its cold build
#: takes ~10 s; a 68k joint-arm model would take minutes, for runs the VM does in seconds.
AUTO_COMPILE_MAX_INSTRUCTIONS = 40_000
log = logging.getLogger("casroll.codegen")
_RECIPE = ("functions.py", "plant.py", "rollouts.py", "simulation.py", "trig.py")


@dataclass(frozen=True)
class SimulatorSpec:
    """What a simulator's rollout is: the step [s], the steps per chunk and, for
    sampled-data control, the control period [s] (``None``: a continuous law)."""

    dt: float
    chunk: int
    control_period: float | None = None

    @property
    def substeps(self) -> int:
        """RK4 substeps of ``dt`` per control period (1 for a continuous law)."""
        if self.control_period is None:
            return 1
        return max(1, round(self.control_period / self.dt))

    @property
    def step(self) -> float:
        """The length of one rollout step: ``dt`` or the control period."""
        return self.dt if self.control_period is None else self.control_period


def plant_field(tracker: Tracker, plant: TwoArmSystem) -> ca.Function:
    """``(x, yd, yd_dot, yd_ddot, params) -> xdot``: ``tracker``'s law closed around
    ``plant`` (the plant's :func:`forward_dynamics` under the law's torques), SX."""
    L = tracker.layout
    if plant.layout.x.names != L.x.names or plant.layout.ntau != L.ntau:
        raise ValueError(
            "Simulator: the plant's state and input layout differ from the tracker's "
            "model; model error must keep the same arms and surfaces"
        )
    x = ca.SX.sym("x", L.nx)
    r = [ca.SX.sym(n, L.ny) for n in ("yd", "yd_dot", "yd_ddot")]
    p = ca.SX.sym("params", L.nparams)
    tau = tracker.law(x, *r, p)[0]
    return ca.Function(
        f"{plant.name}_under_{tracker._name('law')}",
        [x, *r, p],
        [forward_dynamics(plant)(x, tau)],
        NAMES_IN,
        ["xdot"],
    )


def decoupling_function(tracker: Tracker) -> ca.Function:
    """``x -> LgLfh``: the decoupling matrix alone (``tracker.lie``'s second output, about
    2/3 of its instructions), SX after common-subexpression elimination."""
    x = tracker.lie.sx_in()
    return cse_function(tracker._name("decoupling"), x, [tracker.lie.call(x)[1]], ["x"], ["LgLfh"])


def _name(tracker: Tracker, plant: TwoArmSystem | None) -> str:
    m = model_name(tracker)
    return f"sim_{m}" if plant is None else f"sim_{m}_on_{plant.name}"


def _uses_plant_dynamics(plant, spec: SimulatorSpec) -> bool:
    return plant is not None or spec.control_period is not None


def simulator_functions(
    tracker: Tracker,
    plant: TwoArmSystem | None,
    spec: SimulatorSpec,
    fd: ca.Function | None = None,
    checks: ca.Function | None = None,
) -> dict[str, list[ca.Function]]:
    """The Functions of :func:`simulator_library`, by source group (``rollout``, ``results``).

    The law and closed loop are the lean formulation's (``law_functions``: the fallback
    squeeze evaluated only when needed); the plant's dynamics :func:`forward_dynamics`
    (``fd``, made if not given); ``checks`` (``x -> c``, optional) with its map over a
    chunk (``<name>_chunk``, a loop in C).
    """
    tr = lean_tracker(tracker)
    m = model_name(tr)
    law, cl = law_functions(tr)
    system = tr.system if plant is None else plant
    tag = f"{spec.chunk}"
    if fd is None and _uses_plant_dynamics(plant, spec):
        fd = forward_dynamics(system)
    if spec.control_period is None:
        if plant is None:
            field = cl
        else:
            L = tr.layout
            sizes = (L.nx, L.ny, L.ny, L.ny, L.nparams)
            mx = [ca.MX.sym(n, k) for n, k in zip(NAMES_IN, sizes, strict=True)]
            field = ca.Function(
                f"{m}_on_{plant.name}_field", mx, [fd(mx[0], law(*mx)[0])], NAMES_IN, ["xdot"]
            )
        step = rk4_step_function(field, spec.dt, f"{m}_sim_step", sym=ca.MX)
    else:
        step = zoh_step_function(
            law, fd, spec.control_period, spec.substeps, f"{m}_zoh_step", ca.MX
        )
        tag += "_zoh"
    rollout = rollout_function(step, spec.chunk, f"{m}_sim_rollout{tag}")
    results = [law, cse_copy(tr.output_fn), cse_copy(tr.lie), decoupling_function(tr)]
    if plant is not None:
        results.append(cse_copy(plant.contact_forces))
    per_state = [cse_copy(system.residuals), cse_copy(system.singularity_measures)]
    if checks is not None:
        c = cse_copy(checks)
        per_state += [c, c.map(_chunk_name(checks, spec), "serial", spec.chunk, [], [])]
    return {"rollout": [rollout, *per_state], "results": results}


def _chunk_name(checks: ca.Function, spec: SimulatorSpec) -> str:
    return f"{checks.name()}_chunk{spec.chunk}"


def field_size(tracker: Tracker, plant: TwoArmSystem | None, spec: SimulatorSpec) -> int:
    """SX instructions of what the rollout evaluates per step (the law and the plant's
    dynamics, or the closed loop): the measure :data:`AUTO_COMPILE_MAX_INSTRUCTIONS`
    bounds."""
    tr = lean_tracker(tracker)
    if plant is None and spec.control_period is None:
        return tr.closed_loop.n_instructions()
    system = tr.system if plant is None else plant
    return tr.law.n_instructions() + system.xdot.n_instructions()


def _hoisted_names(
    tracker: Tracker, system: TwoArmSystem, spec: SimulatorSpec, plant: TwoArmSystem | None
) -> set[str]:
    """The SX Functions of the rollout whose sines and cosines :func:`hoist_trig` computes
    in one loop: the law's (or closed loop's) core and the plant's dynamics."""
    m = model_name(tracker)
    names = {f"{m}_closed_loop_core", f"{m}_law_core"}
    if _uses_plant_dynamics(plant, spec):
        names.add(f"{system.name}_fd")
    return names


#: ``trig`` of :func:`simulator_library`: whose sines and cosines are computed in one loop.
TRIG_MODES = ("hoisted", "rollout", "libm")


def _recipe() -> str:
    here = Path(__file__).resolve().parent
    return sha256("".join((here / f).read_text() for f in _RECIPE))


def simulator_library(
    tracker: Tracker,
    plant: TwoArmSystem | None,
    spec: SimulatorSpec,
    *,
    cache_dir: str | Path | None = None,
    cc: str | None = None,
    flags: dict[str, str] | None = None,
    checks: ca.Function | None = None,
    twist_rates: str = "analytic",
    trig: str = "hoisted",
) -> tuple[CompiledLibrary, dict[str, str]]:
    """The compiled simulator Functions (generated on a cold cache), and their names.

    Returns ``(library, names)`` with ``names`` mapping the roles of the module docstring
    (``rollout``, ``law``, ``output``, ...) to the library's Function names; with
    ``checks`` (the per-state check Function ``x -> c`` of :mod:`casroll.sim.checks`) also
    ``state_checks`` and ``state_checks@<chunk>`` (its map over a chunk). Raises
    :class:`~casroll.codegen.errors.CompilerError` when a build is needed and there is
    no working compiler (the simulator then falls back to the SX virtual machine).
    ``twist_rates`` selects the plant's formulation (:func:`forward_dynamics`; ``"ad"``
    the previous one, for comparison). ``trig`` (:data:`TRIG_MODES`): ``"hoisted"``
    (default) computes the sines and cosines of the rollout's law and plant dynamics and
    of the per-state ``checks`` in one vectorised loop
    (:func:`~casroll.codegen.trig.hoist_trig`: about a fifth less time per step on the
    paper's model, states equal to round-off; the checks of a state about a third less
    time, their values equal to round-off); ``"rollout"`` the law and plant only (the
    previous library); ``"libm"`` keeps casadi's calls everywhere (for comparison).
    """
    if trig not in TRIG_MODES:
        raise ValueError(
            f"simulator_library: trig must be one of {', '.join(TRIG_MODES)}, got {trig!r}"
        )
    tic = time.perf_counter()
    tr = lean_tracker(tracker)
    system = tr.system if plant is None else plant
    fns = {
        "law": tr.law,
        "closed_loop": tr.closed_loop,
        "output": tr.output_fn,
        "lie": tr.lie,
        "residuals": system.residuals,
        "singularity_measures": system.singularity_measures,
    }
    fd = forward_dynamics(system, twist_rates) if _uses_plant_dynamics(plant, spec) else None
    if fd is not None:
        fns["plant_dynamics"] = fd
    if plant is not None:
        fns["contact_forces"] = plant.contact_forces
    if checks is not None:
        fns["state_checks"] = checks
    key = {
        "recipe": _recipe(),
        "functions": {k: sha256(F.serialize()) for k, F in fns.items()},
        "plant": None if plant is None else plant.name,
        "spec": {"dt": spec.dt, "chunk": spec.chunk, "control_period": spec.control_period},
    }
    name = _name(tr, plant)
    root = Path(cache_dir) if cache_dir is not None else cache_root() / "simulators"
    mode = (
        "continuous law"
        if spec.control_period is None
        else (f"sampled-data law at {1 / spec.control_period:g} Hz")
    )
    hoisted = _hoisted_names(tr, system, spec, plant) if trig != "libm" else set()
    # the per-state checks (every state of a run: 30 libm calls each otherwise), their
    # values fed to no law: the loop's sines and cosines always
    plain = {checks.name()} if checks is not None and trig == "hoisted" else set()
    hoisted |= plain
    key["hoist_trig"] = sorted(hoisted)

    def rewrite(file_name: str, text: str) -> str:
        """The rollout's law core, plant dynamics and per-state checks with their sines
        and cosines in one vectorised loop (:func:`~casroll.codegen.trig.hoist_trig`);
        the results' Functions as generated (bitwise the SX virtual machine's)."""
        if not hoisted or not file_name.endswith("_rollout.c"):
            return text
        new, done = hoist_trig(text, hoisted, plain)
        log.debug("%s: sines and cosines hoisted in %s", file_name, done)
        return new

    lib = cached_library(
        name,
        key,
        lambda: simulator_functions(tr, plant, spec, fd, checks),
        rewrite=rewrite,
        cache_dir=root,
        flags=flags or SIM_FLAGS,
        cc=cc,
        cold_message=(
            f"compiling the simulator of {name} ({mode}: the rollout with its per-state "
            f"checks, and the law, outputs and Lie derivatives for the results; once per "
            f"model and step, cached in {root}): measured 7 s of compiler CPU for the "
            f"paper's model, 10-40 s wall on a loaded 2-core machine"
        ),
    )
    m = model_name(tr)
    roll = next(iter(lib.manifest["groups"]["rollout"]))
    names = {
        "rollout": roll,
        "law": f"{m}_law",
        "output": tr.output_fn.name(),
        "lie": tr.lie.name(),
        "decoupling": tr._name("decoupling"),
        "residuals": system.residuals.name(),
        "singularity_measures": system.singularity_measures.name(),
    }
    if plant is not None:
        names["contact_forces"] = plant.contact_forces.name()
    if checks is not None:
        names["state_checks"] = checks.name()
        names[f"state_checks@{spec.chunk}"] = _chunk_name(checks, spec)
    lib.timings["setup_s"] = time.perf_counter() - tic
    return lib, names
