"""The planner's per-interval Functions as compiled C, cached by content hash.

IPOPT spends its function-evaluation time in four SX Functions of one collocation
interval (:attr:`ocp.collocation.Transcription.blocks`: the interval's constraints and
cost, their Jacobian, the cost gradient and the Hessian of the Lagrangian), each mapped
over the ``N`` intervals. :func:`compile_blocks` compiles them with
:func:`casroll.codegen.cached_library` (one C file per Function, a large one split into
pieces (:data:`PIECE_INSTRUCTIONS`), compiled in parallel, largest first, with flags per
role (:data:`ROLE_FLAGS`); the per-user cache, keyed by the serialized Functions, the
pieces, the flags and the compiler) and returns Functions of the same signatures
(``casadi.external``, or an MX Function stacking the pieces' externals), which
:meth:`~ocp.collocation.Transcription.derivatives` takes in place of the SX ones.

A UR5 pair's blocks took about 110 s of gcc CPU as four files at ``-O1`` (1.1M SX
instructions then; measured on an idle machine: Jacobian 40 s, Hessian 65 s, interval
6 s), the Hessian's file alone longer than the rest, so two processes could not share
it. Now the Hessian is compiled as pieces at ``-O1`` and the Jacobian at ``-Og``:
``benchmarks/bench_planner_compile.py`` (empty temporary cache, AMD EPYC, 2 CPUs shared
with other jobs at load 15-25) measured for a UR5 pair's 0.88M instructions 5 files, 81 s
of compiler CPU in two processes (about 41 s each: the wall time on two idle cores, plus
3-5 s of code generation, which took 57 s of this process at that load), and mapped calls
over N = 20 of 7.1 ms (Jacobian) and 18.1 ms (Hessian) of CPU against 37 and 50 ms in the
SX VM, equal to it to round-off. A second run at load 7-14: 200 s wall, 73 s of compiler
CPU, 7.7 s of code generation; Jacobian 9.9 ms, Hessian 48 ms (the VM 37 and 50 ms: the
Hessian pieces' speed varied 18-48 ms between the runs, not settled); a cold plan at
N = 20 took 1.30 s of CPU compiled against 2.04 s in the VM (15 iterations, the same cost
1.59390438 both ways). The build log states the measured wall time, compiler CPU time,
files, processes and flags.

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

import itertools
import logging
import math
import os
import re
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from casroll.codegen import CodegenError, cached_library
from casroll.codegen.manifest import function_hashes

__all__ = [
    "AUTO_COMPILE_MAX_BLOCK_INSTRUCTIONS",
    "BLOCK_FLAGS",
    "PIECE_INSTRUCTIONS",
    "ROLE_FLAGS",
    "CompiledBlocks",
    "compile_blocks",
    "evaluated_blocks",
    "split_function",
]

log = logging.getLogger("ocp.compiled")  # the same logger under either import name

#: Compile flags of the planner's files (``-fPIC`` is always added), by block role
#: (:data:`ROLE_FLAGS`; the others get these). ``-march=native`` with
#: ``-ffp-contract=off``: host vector instructions, no FMA contraction (equal to the VM).
BLOCK_FLAGS = "-O1 -march=native -ffp-contract=off"
#: Per-role flags, chosen by measurement on a UR5 pair's blocks (AMD EPYC, gcc 12,
#: ``benchmarks/bench_planner_compile.py``; CPU times): the Jacobian block at ``-Og``
#: compiles in about half the CPU time of ``-O1`` (40 s) and its mapped call over N = 20
#: took 17 ms against 14 ms; the Hessian block at ``-Og`` ran 3x slower than at ``-O1``
#: (73 against 24 ms; the VM 54 ms), so it stays at ``-O1``. ``-O0`` compiles fastest but
#: ran 10x slower than ``-O1`` (the Jacobian: 5.4 against 0.53 ms per call, the VM 2.1 ms).
ROLE_FLAGS: dict[str, str] = {"jac": "-Og -march=native -ffp-contract=off"}
#: Per-role piece size [SX instructions]: a block larger than this is compiled as
#: ``ceil(size / PIECE_INSTRUCTIONS[role])`` pieces (:func:`split_function`), one C file
#: each, so that the two compiler processes share the longest job: a UR5 pair's Hessian
#: block (0.64M instructions, about 65 s of gcc CPU at ``-O1`` in one file) becomes 3
#: pieces that repeat about 12 % of its instructions.
PIECE_INSTRUCTIONS: dict[str, int] = {"hess": 250_000}
#: ``GraspPlanner(evaluation="auto")`` compiles the per-interval Functions only up to this
#: many SX instructions in all: the paper's model has 0.2M (~10 s of gcc, once). A UR5
#: pair's 1.1M compile as pieces in about 60 s of compiler CPU (about half of it in wall
#: time on two idle cores, once; ``evaluation="compiled"`` asks for it); by default they
#: run in the VM, so that a short plan does not wait for a minute of gcc. A Panda + UR5
#: pair has 5.5M (73 MB of C for the Hessian block alone: gcc did not finish in 8 min and
#: took 8 GB).
AUTO_COMPILE_MAX_BLOCK_INSTRUCTIONS = 600_000


def split_function(F: ca.Function, pieces: int) -> list:
    """``F`` (SX, one dense output) as ``pieces`` Functions ``[(start, stop, piece), ...]``:
    ``piece`` maps ``F``'s inputs to the nonzeros ``start:stop`` of its output (contiguous
    ranges of equal length) and is named ``<F>_part<k>``, the sub-graph it needs; the
    pieces' outputs stacked are ``F``'s output. ``pieces <= 1``, or a Function with more
    than one output or a sparse one, is one piece (itself)."""
    n = F.nnz_out(0) if F.n_out() == 1 else 0
    if pieces <= 1 or F.n_out() != 1 or not F.sparsity_out(0).is_dense() or n < 2:
        return [(0, n, F)]
    ins = [F.sx_in(i) for i in range(F.n_in())]
    out = ca.vec(F.call(ins)[0])
    cuts = np.linspace(0, n, min(pieces, n) + 1).round().astype(int)
    return [
        (
            int(a),
            int(b),
            ca.Function(
                f"{F.name()}_part{k}", ins, [out[int(a) : int(b)]], F.name_in(), F.name_out()
            ),
        )
        for k, (a, b) in enumerate(itertools.pairwise(cuts))
    ]


def _plan(blocks: Mapping[str, ca.Function], flags, piece_size) -> tuple[dict, dict, dict]:
    """``(pieces per role, group -> (role, k), group -> flags)``: the source groups of
    ``blocks`` without building them (names ``p<rank>_<role>[_<k>]``; rank by estimated
    compile time, the largest first: the compiler driver starts the groups in name order,
    and largest first is the longest-processing-time rule for sharing two cores)."""
    role_flags = {
        role: flags if isinstance(flags, str) else ROLE_FLAGS.get(role, BLOCK_FLAGS)
        for role in blocks
    }
    counts, jobs = {}, []
    for role, F in blocks.items():
        size = F.n_instructions()
        limit = piece_size.get(role)
        k = 1 if not limit or F.n_out() != 1 else max(1, math.ceil(size / limit))
        counts[role] = k
        cost = size / k * (0.5 if "-Og" in role_flags[role].split() else 1.0)
        jobs += [(cost, role, i) for i in range(k)]
    jobs.sort(key=lambda j: (-j[0], j[1], j[2]))
    width = len(str(len(jobs)))
    groups, group_flags = {}, {}
    for rank, (_, role, i) in enumerate(jobs):
        g = f"p{rank:0{width}d}_{role}" + (f"_{i}" if counts[role] > 1 else "")
        groups[g] = (role, i)
        group_flags[g] = role_flags[role]
    return counts, groups, group_flags


def _make_groups(blocks, counts, groups) -> dict:
    """The groups' Functions (:func:`_plan`; called on a cache miss only)."""
    parts = {role: split_function(F, counts[role]) for role, F in blocks.items()}
    return {g: [parts[role][i][2]] for g, (role, i) in groups.items()}


def _assembled(F: ca.Function, parts: list[ca.Function]) -> ca.Function:
    """``F``'s signature evaluated by its compiled pieces (an MX Function stacking their
    outputs); ``F``'s own external when it was compiled whole."""
    if len(parts) == 1 and parts[0].name() == F.name():
        return parts[0]
    ins = [ca.MX.sym(F.name_in(i), F.sparsity_in(i)) for i in range(F.n_in())]
    out = ca.vertcat(*[P.call(ins)[0] for P in parts])
    out = ca.reshape(out, F.size1_out(0), F.size2_out(0))
    return ca.Function(F.name(), ins, [out], F.name_in(), F.name_out())


@dataclass(frozen=True)
class CompiledBlocks:
    """Result of :func:`compile_blocks`.

    Attributes
    ----------
    functions : role -> ``casadi.external`` of the compiled library (same signature).
    library : the shared library.
    cache_hit : whether it was already in the cache (no code generation, no compiler).
    seconds : time spent hashing, generating and compiling (on a miss) and loading [s].
    timings : the codegen library's own timings, and on a miss ``compiler_cpu_s`` (the
        compiler processes' CPU time), ``files`` and ``processes``.
    pieces : role -> number of compiled pieces (:func:`split_function`).
    """

    functions: dict[str, ca.Function]
    library: Path
    cache_hit: bool
    seconds: float
    timings: dict = field(default_factory=dict)
    pieces: dict[str, int] = field(default_factory=dict)


def compile_blocks(
    blocks: Mapping[str, ca.Function],
    name: str,
    flags: str | None = None,
    cache_dir: str | Path | None = None,
    quiet: bool = False,
    pieces: Mapping[str, int] | None = None,
    jobs: int | None = None,
) -> CompiledBlocks:
    """Compile the per-interval Functions ``blocks`` (role -> SX Function), or load them.

    A role with a piece size (``pieces``, default :data:`PIECE_INSTRUCTIONS`) larger than
    it is compiled as pieces (:func:`split_function`), one C file per piece, the largest
    first, ``jobs`` compiler processes at a time (default: one per CPU); the returned
    Function of such a role stacks its pieces' outputs (an MX Function of the same
    signature and name).

    Parameters
    ----------
    blocks : e.g. :attr:`~casroll.ocp.collocation.Transcription.blocks`; distinct Function names.
    name : C identifier naming the files and the cache folder (e.g. ``paper_plan``).
    flags : compiler flags of every file (default: per role, :data:`ROLE_FLAGS`, else
        :data:`BLOCK_FLAGS`).
    cache_dir : cache root (default ``<per-user cache>/functions``).
    quiet : announce a cold build at DEBUG instead of INFO.
    pieces : role -> piece size in SX instructions (default :data:`PIECE_INSTRUCTIONS`).
    jobs : parallel compiler processes (default: the number of CPUs).

    Raises
    ------
    casroll.codegen.CodegenError
        No compiler or a failing one, an unwritable cache (the message says what to do).
    """
    tic = time.perf_counter()
    fns = list(blocks.values())
    piece_size = dict(PIECE_INSTRUCTIONS if pieces is None else pieces)
    counts, groups, group_flags = _plan(blocks, flags, piece_size)
    key = {
        "planner_blocks": function_hashes(fns),
        "roles": {role: F.name() for role, F in blocks.items()},
        "groups": {g: list(v) for g, v in groups.items()},
    }
    message = (
        "compiling the planner's per-interval functions (one-time for this model and "
        "problem structure; later runs load them from the cache)"
    )
    children = os.times()
    lib = cached_library(
        name,
        key,
        lambda: _make_groups(blocks, counts, groups),
        cache_dir=cache_dir,
        flags=group_flags,
        jobs=jobs,
        cold_message=None if quiet else message,
    )
    names = lib.names
    out, counts = {}, {}
    for role, F in blocks.items():
        mine = [n for n in names if n == F.name() or re.fullmatch(rf"{F.name()}_part\d+", n)]
        mine.sort(key=lambda n: int(n.rsplit("part", 1)[1]) if n != F.name() else -1)
        if not mine:
            raise CodegenError(
                f"the compiled library {lib.library} has no function {F.name()!r}: remove "
                f"its cache folder {lib.directory} and build again"
            )
        out[role] = _assembled(F, [lib.external(n) for n in mine])
        counts[role] = len(mine)
    seconds = time.perf_counter() - tic
    timings = dict(lib.timings)
    if not lib.cache_hit:
        after = os.times()
        cpu = (after.children_user + after.children_system) - (
            children.children_user + children.children_system
        )
        n_proc = max(1, jobs or os.cpu_count() or 1)
        timings.update(compiler_cpu_s=cpu, files=len(names), processes=n_proc)
        log.log(
            logging.DEBUG if quiet else logging.INFO,
            "compiled the planner's functions in %.1f s (measured: %d SX instructions in %d "
            "files, %s; generating %.1f s, compiling %.1f s wall with %d processes, %.1f s "
            "compiler CPU, flags %s): %s",
            seconds,
            sum(F.n_instructions() for F in fns),
            len(names),
            ", ".join(f"{r} {c}" for r, c in counts.items()),
            timings.get("generate_s", float("nan")),
            timings.get("compile_s", float("nan")),
            n_proc,
            cpu,
            ", ".join(sorted(set(group_flags.values()))),
            lib.library,
        )
    return CompiledBlocks(out, Path(lib.library), lib.cache_hit, seconds, timings, counts)


def evaluated_blocks(
    blocks: Mapping[str, ca.Function],
    name: str,
    evaluation: str,
    quiet: bool = False,
    flags: str | None = None,
) -> tuple[dict[str, ca.Function], str, CompiledBlocks | None]:
    """``(functions, mode, built)``: the per-interval Functions ``blocks`` as a planner
    evaluates them (``evaluation``: ``"compiled"``, ``"auto"`` or ``"vm"``; ``flags`` those
    of :func:`compile_blocks`).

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
        built = compile_blocks(blocks, name, flags=flags, quiet=quiet)
    except CodegenError as err:
        log.warning(
            "planner: cannot compile the per-interval functions (%s); evaluating them "
            "in CasADi's SX virtual machine instead (same results, slower)",
            err,
        )
        return dict(blocks), "vm (no compiled code)", None
    return built.functions, "compiled", built
