"""The planner's per-interval Functions as compiled C, cached by content hash.

IPOPT spends its function-evaluation time in four SX Functions of one collocation
interval (:attr:`ocp.collocation.Transcription.blocks`: the interval's constraints and
cost, their Jacobian, the cost gradient and the Hessian of the Lagrangian), each mapped
over the ``N`` intervals. :func:`compile_blocks` compiles them with
:func:`casroll.codegen.cached_library` (one C file per Function, compiled in parallel;
the per-user cache, keyed by the serialized Functions, the flags and the compiler) and
returns ``casadi.external`` Functions of the same signatures, which
:meth:`~ocp.collocation.Transcription.derivatives` takes in place of the SX ones.

Only these per-interval Functions are compiled, never the expanded NLP (at N = 20 that was
174 MB of C that gcc did not finish in 25 min): the C (5 MB for the paper's model, Radau
degree 3) does not depend on ``N``, and a warm cache loads it without a compiler. A
changed model, problem structure (object path, torsion cones, torque curvature) or
collocation scheme changes the Functions and so the key; weights, friction, the object's
mass and inertia (:class:`ocp.model.PlanningModel`), the path samples and the horizon are
NLP parameters or bounds and share one library: a model that differs only in its object's
mass properties loads the library built for another (a cache hit, no compiler).

The generated C performs the SX Functions' operations in their order (``-ffp-contract=off``:
no fused multiply-adds), so it agrees with the SX virtual machine to round-off
(``tests/test_ocp_compiled.py`` holds them to 1e-12 on random inputs).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca

from casroll.codegen import CodegenError, cached_library
from casroll.codegen.manifest import function_hashes

__all__ = [
    "AUTO_COMPILE_MAX_BLOCK_INSTRUCTIONS",
    "BLOCK_FLAGS",
    "CompiledBlocks",
    "compile_blocks",
    "evaluated_blocks",
]

log = logging.getLogger("ocp.compiled")  # the same logger under either import name

#: Compile flags of the planner's files (``-fPIC`` is always added). ``-O1``: the
#: Jacobian and Hessian files (2-3 MB of straight-line C each) compile in 5-8 s of CPU
#: instead of 35-45 s at ``-O2``, and run as fast (6.5 / 7.6 ms per mapped call at N = 40
#: against 70 / 114 ms in the SX VM, loaded machine). ``-march=native`` with
#: ``-ffp-contract=off``: host vector instructions, no FMA contraction (equal to the VM).
BLOCK_FLAGS = "-O1 -march=native -ffp-contract=off"
#: ``GraspPlanner(evaluation="auto")`` compiles the per-interval Functions only up to this
#: many SX instructions in all: the paper's model has 0.2M (~10 s of gcc, once); a UR5
#: pair 1.0M (~110 s); a Panda + UR5 5.5M (73 MB of C for the Hessian block alone: gcc
#: did not finish in 8 min and took 8 GB). Larger ones run in the VM unless asked.
AUTO_COMPILE_MAX_BLOCK_INSTRUCTIONS = 600_000


@dataclass(frozen=True)
class CompiledBlocks:
    """Result of :func:`compile_blocks`.

    Attributes
    ----------
    functions : role -> ``casadi.external`` of the compiled library (same signature).
    library : the shared library.
    cache_hit : whether it was already in the cache (no code generation, no compiler).
    seconds : time spent hashing, generating and compiling (on a miss) and loading [s].
    timings : the codegen library's own timings.
    """

    functions: dict[str, ca.Function]
    library: Path
    cache_hit: bool
    seconds: float
    timings: dict = field(default_factory=dict)


def compile_blocks(
    blocks: Mapping[str, ca.Function],
    name: str,
    flags: str = BLOCK_FLAGS,
    cache_dir: str | Path | None = None,
    quiet: bool = False,
) -> CompiledBlocks:
    """Compile the per-interval Functions ``blocks`` (role -> SX Function), or load them.

    Parameters
    ----------
    blocks : e.g. :attr:`~casroll.ocp.collocation.Transcription.blocks`; distinct Function names.
    name : C identifier naming the files and the cache folder (e.g. ``paper_plan``).
    flags : compiler flags (default :data:`BLOCK_FLAGS`).
    cache_dir : cache root (default ``<per-user cache>/functions``).
    quiet : announce a cold build at DEBUG instead of INFO.

    Raises
    ------
    casroll.codegen.CodegenError
        No compiler or a failing one, an unwritable cache (the message says what to do).
    """
    tic = time.perf_counter()
    fns = list(blocks.values())
    groups = {role: [F] for role, F in blocks.items()}  # one file each: parallel compile
    key = {
        "planner_blocks": function_hashes(fns),
        "groups": {g: F.name() for g, (F,) in groups.items()},
    }
    message = (
        "compiling the planner's per-interval functions (one-time for this model and "
        "problem structure; later runs load them from the cache)"
    )
    lib = cached_library(
        name,
        key,
        lambda: groups,
        cache_dir=cache_dir,
        flags=flags,
        cold_message=None if quiet else message,
    )
    out = {role: lib.external(F.name()) for role, F in blocks.items()}
    seconds = time.perf_counter() - tic
    if not lib.cache_hit:
        log.log(
            logging.DEBUG if quiet else logging.INFO,
            "compiled the planner's functions in %.1f s: %s",
            seconds,
            lib.library,
        )
    return CompiledBlocks(out, Path(lib.library), lib.cache_hit, seconds, dict(lib.timings))


def evaluated_blocks(
    blocks: Mapping[str, ca.Function], name: str, evaluation: str, quiet: bool = False
) -> tuple[dict[str, ca.Function], str, CompiledBlocks | None]:
    """``(functions, mode, built)``: the per-interval Functions ``blocks`` as a planner
    evaluates them (``evaluation``: ``"compiled"``, ``"auto"`` or ``"vm"``).

    ``"vm"`` keeps the SX Functions; ``"auto"`` compiles them (:func:`compile_blocks`)
    only up to :data:`AUTO_COMPILE_MAX_BLOCK_INSTRUCTIONS` in all, else keeps them with a
    logged message; ``"compiled"`` always compiles. A compiler that fails or is missing
    keeps the SX Functions with a warning (same results, slower). ``mode`` is
    ``"compiled"``, ``"vm"``, ``"vm (too large to compile)"`` or ``"vm (no compiled
    code)"``; ``built`` the :class:`CompiledBlocks` when compiled.
    """
    if evaluation == "vm":
        return dict(blocks), "vm", None
    size = sum(f.n_instructions() for f in blocks.values())
    if evaluation == "auto" and size > AUTO_COMPILE_MAX_BLOCK_INSTRUCTIONS:
        log.info(
            "planner: evaluating the per-interval functions in CasADi's SX virtual "
            "machine: they have %d instructions (> %d), too large to compile without "
            "being asked (minutes of gcc or more); GraspPlanner(evaluation='compiled') "
            "compiles them once",
            size,
            AUTO_COMPILE_MAX_BLOCK_INSTRUCTIONS,
        )
        return dict(blocks), "vm (too large to compile)", None
    try:
        built = compile_blocks(blocks, name, quiet=quiet)
    except CodegenError as err:
        log.warning(
            "planner: cannot compile the per-interval functions (%s); evaluating them "
            "in CasADi's SX virtual machine instead (same results, slower)",
            err,
        )
        return dict(blocks), "vm (no compiled code)", None
    return built.functions, "compiled", built
