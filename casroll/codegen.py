"""C code generation of the controller and the closed loop (issue #5).

What is generated
-----------------
For a :class:`~casroll.control.Tracker` (``model = "<system>_out<output>"``, e.g.
``paper_outI``), :func:`controller_functions` collects these named ``casadi.Function``:

=========================  =====================================================================
``<model>_law``            ``(x[38], yd, yd_dot, yd_ddot [10 each], params[22])
                           -> (tau[12], lambda[8], cone_ok)``: the tracker's control law
``<model>_closed_loop``    same inputs ``-> xdot[38]``
``<model>_rk4_step``       ``(x, r0, r1, r2 [30 each], params) -> x_next``: one RK4 step of
                           ``dt`` (``r = [yd; yd'; yd'']`` at ``t, t + dt/2, t + dt``), the
                           formula of :attr:`Simulator.rk4_step`
``<model>_rollout``        ``(x0, R0, R1, R2 [30 x N each], params[22]) -> X[38 x N]``: ``N``
                           closed-loop RK4 steps (a ``mapaccum``), a whole simulation in C
``<system>_f``, ``_g``,    the system's drift, input matrix and contact forces
``_contact_forces``
=========================  =====================================================================

The law is that of ``Tracker(..., lean=True)``: the same law as the reference formulation
to round-off with 7.9k instead of 39k SX instructions (see ``casroll.control``). Its
*least-bad squeeze* fallback (a 40-step golden-section search, 3.2k instructions, needed
only when no squeeze fits both friction cones) is a ``Function.conditional`` in the
generated code: evaluated only when ``cone_ok = 0``. The compiled law is bitwise the SX
Function ``Tracker(..., lean=True).law`` (same operations in the same order).

Files, under ``generated/<model>/`` (the default model's are committed)::

    <model>_control.c/.h    law, closed_loop, rk4_step, rollout
    <model>_dynamics.c/.h   f, g
    <model>_forces.c/.h     contact_forces
    manifest.json           hash of the model (serialized Functions, sources, options,
                            versions), per-Function and per-file hashes, the definition
                            (masses, surfaces, gravity, output, dt, N), compiler and flags
    build/                  (git-ignored) objects, lib<model>_<key>.so, build.json

Generation is deterministic: an unchanged model regenerates byte-identical files. Every
file is written to a temporary file in its directory and moved into place (``os.replace``),
the manifest and the build stamp last, so an interrupted build never leaves a half file
that is later trusted; the build directory is locked while compiling.

Caching
-------
:func:`generate` builds the sources in memory and compares the new manifest with the one
on disk, logging every changed field (e.g. ``definition.obj_body.mass: 2.0 -> 2.5`` and
the Functions whose hash changed). :func:`compile_sources` reuses the library when
``build/build.json`` matches the sources, the compiler (path and ``--version``) and the
flags, and otherwise logs the changed fields and rebuilds. The library's file name holds
the build key, so a process never mistakes a rebuilt library for one it already loaded.

Loading
-------
:class:`CompiledModel` gives each Function as ``casadi.external(name, library)``
(:meth:`~CompiledModel.external`) or as a :class:`DirectFunction`
(:meth:`~CompiledModel.direct`): a ``ctypes`` call of the generated entry point
``name(arg, res, iw, w, mem)`` with work arrays sized by ``name_work``, on preallocated
ctypes double buffers (with numpy views), so the hot path converts nothing.

Compile flags (measured)
------------------------
gcc 12.2 on 2 shared vCPUs (Xeon, Cooper Lake; other jobs running, so +-10 %): compile
time of ``<model>_control.c`` and, from ``examples/c``, the law's CPU time per call in a
tight loop (``bench_law``, three runs) and the wall time of the 3 s rollout (``main.c``).
``-fPIC`` is always added.

==================================================  =======  ==============  ===========
flags                                               compile  law [ns/call]   rollout 3 s
==================================================  =======  ==============  ===========
``-O1``                                             1.5 s    1330-1430       27-30 ms
``-O2``                                             2.5 s    1280-1570       26-31 ms
``-O3``                                             2.3 s    1315-1330       28 ms
``-O1 -fno-semantic-interposition``                 1.5 s    1395-1410       29 ms
``-O2 -fno-semantic-interposition``                 2.4 s    1315-1395       27-28 ms
``-O3 -fno-semantic-interposition``                 2.5 s    1200-1335       26-29 ms
``-O2 -fno-semantic-interposition -march=native``   1.9 s    720-730         18 ms
==================================================  =======  ==============  ===========

A later session (same machine kind, noisier: the default above then took 1790-1990 ns)
measured ``-O2 -fno-semantic-interposition -march=native -ffp-contract=off`` at
1270-1380 ns, ``-O3`` with the same at 1270-1360 ns and ``-O1`` at 1960-2250 ns:
``-march=native -ffp-contract=off`` (**the default for the control file now**) lets gcc
use the host's vector instructions without contracting ``a*b + c`` into FMAs, so the
compiled law still equals the SX virtual machine to round-off (the tests hold it to
1e-12) and is ~30 % faster. The library is built on the machine that runs it; for a
portable build pass ``flags=`` without ``-march=native``.

The optimisation level hardly matters for this straight-line code; the formulation did:
the reference formulation's law (39k instructions) takes 12.6-13.1 us per call at the
default flags, after 15 s of compiling. ``-fno-semantic-interposition`` lets gcc inline
CasADi's small global helpers (``casadi_sq``...) despite ``-fPIC``, which was worth 5-15 %
on an earlier, larger version of the law. ``-march=native`` contracts ``a*b + c`` into
FMAs: 45 % faster but no longer bitwise equal to the SX virtual machine, so plain
``-march=native`` is opt-in (``flags=``). ``f``, ``g`` and ``contact_forces`` (29k instructions, not
on the control path) compile at ``-O1``: 1.7 s per file vs 2.2-2.5 s at ``-O2`` and 0.5 s
at ``-O0``; the three files compile in parallel (cold build of everything: 7-8 s, of
which 0.5 s generation).
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import fcntl
import hashlib
import json
import logging
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

import casroll
from casroll.control import OUTPUT_I, Tracker, least_bad_squeeze
from casroll.simulate import atomic_write, reference_layout, rk4_step_function
from casroll.system import paper_system

__all__ = [
    "DEFAULT_FLAGS",
    "CodegenError",
    "CompiledModel",
    "CompilerError",
    "DirectFunction",
    "OutputDirError",
    "build",
    "codegen_job",
    "compile_sources",
    "controller_functions",
    "default_model_dir",
    "default_tracker",
    "example_input",
    "generate",
    "load",
    "model_name",
]

log = logging.getLogger("casroll.codegen")

#: Compile flags per source group (``-fPIC`` is always added); see the module docstring.
DEFAULT_FLAGS: dict[str, str] = {
    "control": "-O2 -fno-semantic-interposition -march=native -ffp-contract=off",
    "dynamics": "-O1",
    "forces": "-O1",
}
#: The source groups, in order, and what each holds.
GROUPS = ("control", "dynamics", "forces")
#: Options passed to ``casadi.CodeGenerator`` (recorded in the manifest).
CODEGEN_OPTIONS: dict = {"with_header": True}
#: Version of the manifest layout.
MANIFEST_FORMAT = 1
#: The repository's tree of committed generated code (the default model lives there).
REPO_GENERATED = Path(__file__).resolve().parent.parent / "generated"
#: The committed model: 3 s at 1 kHz.
DEFAULT_DT, DEFAULT_STEPS = 1e-3, 3000
_NAMES_IN = ["x", "yd", "yd_dot", "yd_ddot", "params"]


class CodegenError(RuntimeError):
    """Code generation, compilation or loading failed; the message says why and what to do."""


class CompilerError(CodegenError):
    """The C compiler is missing or failed."""


class OutputDirError(CodegenError, PermissionError):
    """The output directory cannot be written."""


# ====================================================================== Functions
def model_name(tracker: Tracker) -> str:
    """``"<system>_out<output>"``: the prefix of the controller's Functions and files."""
    return f"{tracker.system.name}_out{tracker.output.name}"


def default_tracker() -> Tracker:
    """The committed model: the paper's set-up (:func:`paper_system`), output I, lean law."""
    return Tracker(paper_system(), OUTPUT_I, lean=True)


def default_tracker_layout():
    """The layout of :func:`default_tracker` (without building its SX)."""
    return Tracker(paper_system(), OUTPUT_I, lean=True).layout


def default_model_dir() -> Path:
    """``generated/paper_outI`` of the repository (the committed sources)."""
    return REPO_GENERATED / "paper_outI"


def _lean(tracker: Tracker) -> Tracker:
    if tracker.lean:
        return tracker
    return Tracker(tracker.system, tracker.output, tracker.cond_warn, tracker.cond_max, lean=True)


def _cse_function(name: str, ins, outs, names_in=None, names_out=None) -> ca.Function:
    """An SX Function of ``outs`` after common-subexpression elimination (same values)."""
    outs = ca.cse(list(outs))
    if names_in is None:
        return ca.Function(name, list(ins), outs)
    return ca.Function(name, list(ins), outs, names_in, names_out)


def _squeeze_affine(tracker: Tracker, label: str, pairs: list[tuple]) -> tuple[list, list, ca.MX]:
    """MX of ``base + s_sq * slope`` for each ``(base, slope)`` of the lean expressions.

    ``s_sq = if_else(cone_ok, s_feas, least_bad_squeeze(...))`` with the fallback in a
    ``Function.conditional``: called only when ``cone_ok == 0``. The same operations in
    the same order as the SX of ``Tracker(lean=True)``, hence bitwise its values.
    Returns ``(inputs, values, cone_ok)``.
    """
    m, L = model_name(tracker), tracker.lean_terms
    ins = L.ins
    flat = [e for pair in pairs for e in pair if e is not None]
    lam_a, e_s, s_lo, scale, mu_d = L.fallback
    core = _cse_function(
        f"{m}_{label}_core", ins, [*flat, L.s_feas, L.cone_ok, lam_a, e_s, s_lo, scale, mu_d]
    )
    fallback = ca.Function.conditional(f"{m}_least_bad_squeeze", least_bad_squeeze())
    mx = [ca.MX.sym(n, e.shape[0]) for n, e in zip(_NAMES_IN, ins, strict=True)]
    res = core(*mx)
    k = len(flat)
    s_feas, ok, lam_a, e_s, s_lo, scale, mu_d = res[k : k + 7]
    s_fb = fallback(1 - ok, lam_a, e_s, s_lo, scale, mu_d)
    s_sq = ca.if_else(ok, s_feas, s_fb)
    vals, i = [], 0
    for _base, slope in pairs:
        if slope is None:
            vals.append(res[i])
            i += 1
        else:
            vals.append(res[i] + s_sq * res[i + 1])
            i += 2
    return mx, vals, ok


def controller_functions(
    tracker: Tracker, dt: float = DEFAULT_DT, n_steps: int = DEFAULT_STEPS
) -> dict[str, list[ca.Function]]:
    """The Functions to generate, by source group (``control``, ``dynamics``, ``forces``).

    Parameters
    ----------
    tracker : Tracker
        Its lean formulation is used (made if ``tracker.lean`` is False).
    dt : float
        RK4 step [s] of ``rk4_step`` and ``rollout``.
    n_steps : int
        Steps ``N`` of ``rollout``.
    """
    if not (dt > 0 and int(n_steps) >= 1):
        raise ValueError(f"need dt > 0 and n_steps >= 1, got dt={dt}, n_steps={n_steps}")
    tr = _lean(tracker)
    m, L = model_name(tr), tr.lean_terms
    mx, (tau, lam), ok = _squeeze_affine(tr, "law", [(L.tau_a, L.t_s), (L.lam_a, L.e_s)])
    law = ca.Function(f"{m}_law", mx, [tau, lam, ok], _NAMES_IN, ["tau", "lambda", "cone_ok"])
    mx, (qd, Ud, nud), _ = _squeeze_affine(
        tr, "closed_loop", [(L.qdot, None), (L.Udot, None), (L.n_a, L.n_s)]
    )
    cl = ca.Function(f"{m}_closed_loop", mx, [ca.vertcat(qd, Ud, nud)], _NAMES_IN, ["xdot"])
    # One RK4 step: the formula of Simulator.rk4_step, calling the closed loop (MX).
    step = rk4_step_function(cl, dt, f"{m}_rk4_step", sym=ca.MX)
    lay = tr.layout
    x = ca.MX.sym("x", lay.nx)
    p = ca.MX.sym("params", lay.nparams)
    N = int(n_steps)
    acc = step.mapaccum(f"{m}_rk4_steps", N, [0], [0])
    R = [ca.MX.sym(f"R{i}", 3 * lay.ny, N) for i in range(3)]
    rollout = ca.Function(
        f"{m}_rollout",
        [x, *R, p],
        [acc(x, *R, ca.repmat(p, 1, N))],
        ["x0", "R0", "R1", "R2", "params"],
        ["X"],
    )

    def cse_copy(F: ca.Function) -> ca.Function:
        ins = F.sx_in()
        return _cse_function(F.name(), ins, F.call(ins), F.name_in(), F.name_out())

    s = tr.system
    return {
        "control": [law, cl, step, rollout],
        "dynamics": [cse_copy(s.f), cse_copy(s.g)],
        "forces": [cse_copy(s.contact_forces)],
    }


def _definition(tracker: Tracker, dt: float, n_steps: int) -> dict:
    """What the model is made of, for people reading the manifest and its change log."""
    s = tracker.system
    b = s.obj_body
    return {
        "system": s.name,
        "effector1": repr(s.effector1),
        "object": repr(s.obj),
        "effector2": repr(s.effector2),
        "obj_body": {"mass": b.mass, "inertia": [list(r) for r in b.inertia], "com": list(b.com)},
        "arm1": repr(s.arm1),
        "arm2": repr(s.arm2),
        "gravity": list(s.gravity),
        "output": tracker.output.name,
        "dt": float(dt),
        "n_steps": int(n_steps),
    }


# ====================================================================== generation
def _sha256(data: str | bytes) -> str:
    if isinstance(data, str):
        data = data.encode()
    return hashlib.sha256(data).hexdigest()


def _canonical(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"))


def _sources(functions: dict[str, list[ca.Function]], model: str) -> dict[str, str]:
    """The C text of each group: ``{file name: text}`` (``.c`` and ``.h``)."""
    out = {}
    with tempfile.TemporaryDirectory(prefix="casroll-codegen-") as tmp:
        for group in GROUPS:
            stem = f"{model}_{group}"
            cg = ca.CodeGenerator(f"{stem}.c", dict(CODEGEN_OPTIONS))
            for F in functions[group]:
                cg.add(F)
            cg.generate(tmp + os.sep)
            for ext in (".c", ".h"):
                out[stem + ext] = Path(tmp, stem + ext).read_text()
    return out


def _manifest(model: str, definition: dict, functions: dict, src_hash: dict | None) -> dict:
    """The manifest; ``src_hash`` None leaves out the sources and the hash (to compare)."""
    fn_hash = {F.name(): _sha256(F.serialize()) for g in GROUPS for F in functions[g]}
    body = {
        "format": MANIFEST_FORMAT,
        "model": model,
        "definition": definition,
        "functions": fn_hash,
        "groups": {g: [F.name() for F in functions[g]] for g in GROUPS},
        "codegen_options": CODEGEN_OPTIONS,
        "casadi_version": ca.__version__,
        "casroll_version": casroll.__version__,
    }
    build = {"compiler": "cc (or $CC)", "flags": dict(DEFAULT_FLAGS)}
    if src_hash is None:
        return {**body, **build}
    body["sources"] = dict(sorted(src_hash.items()))
    return {**body, "hash": _sha256(_canonical(body)), **build}


def _flatten(d, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _changes(old: dict, new: dict) -> list[str]:
    """Human-readable ``field: old -> new`` lines (long values shortened)."""
    a, b = _flatten(old), _flatten(new)

    def short(v):
        s = json.dumps(v) if not isinstance(v, str) else v
        return s if len(s) <= 40 else s[:12] + "..."

    return [
        f"{k}: {short(a.get(k, '(none)'))} -> {short(b.get(k, '(none)'))}"
        for k in sorted(set(a) | set(b))
        if a.get(k) != b.get(k)
    ]


def _writable_dir(path: Path) -> Path:
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".write-test-"):
            pass
    except OSError as err:
        raise OutputDirError(
            f"cannot write generated code to {path}: {err.strerror or err}. Choose another "
            f"output directory (out_dir=..., or 'casroll codegen --out DIR')."
        ) from None
    return path


def _write_text(path: Path, text: str) -> None:
    def write(tmp):
        Path(tmp).write_text(text)

    try:
        atomic_write(path, write)
    except PermissionError as err:
        raise OutputDirError(
            f"cannot write {path.name} to {path.parent}: {err.strerror or err}. Choose another "
            f"output directory (out_dir=...)."
        ) from None


def _read_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def _resolve_out_dir(out_dir, tracker: Tracker, dt: float, n_steps: int) -> Path:
    if out_dir is not None:
        return Path(out_dir).expanduser().resolve()
    default = default_tracker()
    if _definition(tracker, dt, n_steps) != _definition(default, DEFAULT_DT, DEFAULT_STEPS):
        raise CodegenError(
            f"no out_dir given: only the default model (paper_outI, dt = {DEFAULT_DT}, "
            f"N = {DEFAULT_STEPS}) is generated into the repository's {REPO_GENERATED}; pass "
            f"out_dir=... for {model_name(tracker)}."
        )
    return default_model_dir()


@dataclass(frozen=True)
class Generated:
    """Result of :func:`generate`: where, the manifest, and whether anything changed."""

    out_dir: Path
    manifest: dict
    changed: list[str]
    seconds: float


def generate(
    tracker: Tracker | None = None,
    out_dir: str | Path | None = None,
    dt: float = DEFAULT_DT,
    n_steps: int = DEFAULT_STEPS,
) -> Generated:
    """Write the C sources and ``manifest.json`` of ``tracker`` to ``out_dir``.

    Parameters
    ----------
    tracker : Tracker, optional
        Default :func:`default_tracker` (its lean formulation is generated).
    out_dir : path, optional
        Default ``generated/<model>`` of the repository, for the default model only.
    dt, n_steps : float, int
        RK4 step [s] and rollout length.

    Files are rewritten only if their content changes; every changed manifest field is
    logged. Raises :class:`OutputDirError` if ``out_dir`` cannot be written.
    """
    tic = time.perf_counter()
    tracker = default_tracker() if tracker is None else tracker
    model = model_name(tracker)
    out = _resolve_out_dir(out_dir, tracker, dt, n_steps)
    functions = controller_functions(tracker, dt, n_steps)
    definition = _definition(tracker, dt, n_steps)
    old = _read_json(out / "manifest.json")
    if old is not None and "sources" in old:
        # The sources are a function of the Functions, the options and the versions: when
        # none of these changed and the files on disk are intact, skip the C generation.
        partial = _manifest(model, definition, functions, None)
        same = {k: v for k, v in old.items() if k not in ("sources", "hash")} == partial
        if same and all(_file_hash(out / n) == h for n, h in old["sources"].items()):
            log.info("%s: sources in %s are up to date (hash %s)", model, out, old["hash"][:12])
            return Generated(out, old, [], time.perf_counter() - tic)
    sources = _sources(functions, model)
    src_hash = {name: _sha256(text) for name, text in sources.items()}
    manifest = _manifest(model, definition, functions, src_hash)
    changed = [] if old is None else _changes(old, manifest)
    stale = [n for n, h in src_hash.items() if _file_hash(out / n) != h]
    if old is None:
        log.info("%s: no manifest in %s: generating %d files", model, out, len(sources))
    elif changed:
        log.info("%s: model changed (%s): regenerating", model, "; ".join(changed))
    elif stale:
        log.info("%s: sources missing or modified on disk (%s): rewriting", model, stale)
    if old is None or changed or stale:
        _writable_dir(out)
        for name in stale:
            _write_text(out / name, sources[name])
        if old is not None:
            for name in set(old.get("sources", {})) - set(sources):
                (out / name).unlink(missing_ok=True)
        _write_text(out / "manifest.json", json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    else:
        log.info("%s: sources in %s are up to date (hash %s)", model, out, manifest["hash"][:12])
    return Generated(
        out, manifest, changed if old is not None else ["(new)"], time.perf_counter() - tic
    )


def _file_hash(path: Path) -> str | None:
    try:
        return _sha256(path.read_bytes())
    except FileNotFoundError:
        return None


# ====================================================================== compiling
def _compiler(cc: str | None) -> tuple[list[str], str, str]:
    """``(command, resolved path, version line)`` of the C compiler."""
    origin = "argument cc"
    if cc is None and os.environ.get("CC"):
        cc, origin = os.environ["CC"], "the CC environment variable"
    if cc is None:
        for cand in ("cc", "gcc"):
            if shutil.which(cand):
                cc, origin = cand, "PATH"
                break
        else:
            raise CompilerError(
                "no C compiler found (tried cc and gcc on PATH). Install gcc (e.g. "
                "'apt-get install gcc') or set CC to a C compiler."
            )
    cmd = shlex.split(cc)
    path = shutil.which(cmd[0]) if cmd else None
    if path is None:
        raise CompilerError(
            f"C compiler {cc!r} (from {origin}) not found. Install gcc (e.g. "
            f"'apt-get install gcc') or set CC to a working C compiler."
        )
    try:
        v = subprocess.run(
            [*cmd, "--version"], capture_output=True, text=True, timeout=30, check=False
        )
        version = (v.stdout or v.stderr).strip().splitlines()[0] if v.returncode == 0 else "?"
    except (OSError, subprocess.TimeoutExpired, IndexError):
        version = "?"
    return cmd, path, version


@contextlib.contextmanager
def _locked(directory: Path) -> Iterator[None]:
    with open(directory / ".lock", "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _run_parallel(jobs: list[tuple[list[str], Path, Path]], n_jobs: int, cc: str) -> None:
    """Run compile commands (``cmd, tmp output, final output``), ``n_jobs`` at a time."""
    pending, running = list(jobs), []
    failed = None
    try:
        while pending or running:
            while pending and len(running) < n_jobs and failed is None:
                cmd, tmp, final = pending.pop(0)
                log.debug("compiling: %s", shlex.join(cmd))
                try:
                    proc = subprocess.Popen(
                        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
                    )
                except OSError as err:
                    raise CompilerError(
                        f"cannot run the C compiler {cc!r}: {err}. Install gcc or set CC."
                    ) from None
                running.append((proc, cmd, tmp, final))
            if failed is not None and not running:
                break
            proc, cmd, tmp, final = running.pop(0)
            _, err = proc.communicate()
            if proc.returncode != 0:
                failed = failed or (cmd, err)
                tmp.unlink(missing_ok=True)
            else:
                os.replace(tmp, final)
    finally:
        for proc, _, tmp, _ in running:
            proc.kill()
            proc.wait()
            tmp.unlink(missing_ok=True)
    if failed is not None:
        cmd, err = failed
        tail = "\n".join(err.strip().splitlines()[-30:])
        raise CompilerError(
            f"the C compiler {cc!r} failed (exit status != 0) on:\n  {shlex.join(cmd)}\n"
            f"{tail}\nCheck the compiler installation (install gcc, or set CC) and the flags."
        )


def _tmp_name(directory: Path, name: str) -> Path:
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{name}.", suffix=Path(name).suffix)
    os.close(fd)
    return Path(tmp)


def compile_sources(
    out_dir: str | Path,
    cc: str | None = None,
    flags: str | dict[str, str] | None = None,
    jobs: int | None = None,
) -> tuple[Path, bool]:
    """Compile the sources of ``out_dir`` into ``out_dir/build/lib<model>_<key>.so``.

    Parameters
    ----------
    out_dir : path
        A directory written by :func:`generate` (holds ``manifest.json``).
    cc : str, optional
        C compiler command; default ``$CC``, else ``cc`` or ``gcc`` on PATH.
    flags : str or dict, optional
        Flags for every group, or per group (see :data:`DEFAULT_FLAGS`, the default).
    jobs : int, optional
        Parallel compiler processes (default: the number of CPUs).

    Returns
    -------
    (library, cache_hit) : (Path, bool)

    Raises
    ------
    CompilerError
        The compiler is missing or fails (its stderr is in the message).
    OutputDirError
        ``out_dir/build`` cannot be written.
    CodegenError
        No manifest, or sources that do not match it (regenerate them).
    """
    out = Path(out_dir).expanduser().resolve()
    manifest = _read_json(out / "manifest.json")
    if manifest is None:
        raise CodegenError(f"no manifest.json in {out}: run casroll.codegen.generate first")
    bad = [n for n, h in manifest["sources"].items() if _file_hash(out / n) != h]
    if bad:
        raise CodegenError(
            f"sources in {out} do not match manifest.json (missing or modified: "
            f"{', '.join(bad)}); regenerate them with casroll.codegen.generate"
        )
    cmd, cc_path, cc_version = _compiler(cc)
    per_group = dict(DEFAULT_FLAGS)
    if isinstance(flags, str):
        per_group = dict.fromkeys(GROUPS, flags)
    elif flags is not None:
        per_group.update(flags)
    model = manifest["model"]
    stamp = {
        "model_hash": manifest["hash"],
        "sources": manifest["sources"],
        "compiler": shlex.join(cmd),
        "compiler_path": cc_path,
        "compiler_version": cc_version,
        "flags": {g: per_group[g] for g in GROUPS},
    }
    key = _sha256(_canonical(stamp))[:12]
    build_dir = _writable_dir(out / "build")
    lib = build_dir / f"lib{model}_{key}.so"
    with _locked(build_dir):
        old = _read_json(build_dir / "build.json")
        if old is not None and old.get("library") == lib.name and lib.is_file():
            log.info("%s: cache hit, %s", model, lib)
            return lib, True
        if old is None:
            log.info("%s: no previous build in %s: compiling", model, build_dir)
        else:
            what = _changes({k: old.get(k) for k in stamp}, stamp) or ["library missing"]
            log.info("%s: library out of date (%s): rebuilding", model, "; ".join(what))
        tic = time.perf_counter()
        compile_jobs, objects = [], []
        for g in GROUPS:
            src = out / f"{model}_{g}.c"
            obj = build_dir / f"{model}_{g}.o"
            tmp = _tmp_name(build_dir, obj.name)
            cflags = shlex.split(per_group[g])
            compile_jobs.append(
                ([*cmd, *cflags, "-fPIC", "-c", str(src), "-o", str(tmp)], tmp, obj)
            )
            objects.append(obj)
        n_jobs = max(1, jobs or os.cpu_count() or 1)
        _run_parallel(compile_jobs, n_jobs, shlex.join(cmd))
        tmp = _tmp_name(build_dir, lib.name)
        link = [*cmd, "-shared", "-o", str(tmp), *map(str, objects), "-lm"]
        _run_parallel([(link, tmp, lib)], 1, shlex.join(cmd))
        for stale in build_dir.glob(f"lib{model}_*.so"):
            if stale != lib:
                stale.unlink(missing_ok=True)
        _write_text(
            build_dir / "build.json",
            json.dumps({**stamp, "library": lib.name}, indent=2, sort_keys=True) + "\n",
        )
        log.info("%s: compiled %s in %.1f s", model, lib.name, time.perf_counter() - tic)
    return lib, False


# ====================================================================== loading
_c_int = ctypes.c_longlong  # casadi_int (the generated default: long long int)
_c_real_p = ctypes.POINTER(ctypes.c_double)


def _sparsity(ptr) -> tuple[int, int, np.ndarray | None, np.ndarray | None]:
    """``(nrow, ncol, colind, row)`` of a compressed CasADi pattern (None, None: dense)."""
    nrow, ncol = int(ptr[0]), int(ptr[1])
    if ptr[2] == 1:  # compact dense [nrow, ncol, 1]
        return nrow, ncol, None, None
    colind = np.array([ptr[2 + j] for j in range(ncol + 1)], dtype=np.int64)
    row = np.array([ptr[3 + ncol + k] for k in range(int(colind[-1]))], dtype=np.int64)
    return nrow, ncol, colind, row


class DirectFunction:
    """A generated Function called through ``ctypes`` on preallocated buffers.

    ``inputs[i]`` / ``outputs[j]`` are ctypes double arrays of the nonzeros (column-major
    for matrices); ``in_np`` / ``out_np`` are numpy views on the same memory. The hot path
    is :meth:`call`: write the inputs (``fn.in_np[0][:] = x``, or ``ctypes.memmove``), call,
    read the outputs; nothing is allocated or converted. ``fn(*args)`` copies numpy
    arguments in and returns dense numpy copies of the outputs. Not thread-safe (one set
    of buffers); make one instance per thread.

    Parameters
    ----------
    library : path
        The shared library.
    name : str
        Full name of the generated Function.
    """

    def __init__(self, library: str | Path, name: str) -> None:
        self.name = name
        self._lib = ctypes.CDLL(str(library))
        lib = self._lib
        try:
            fn = getattr(lib, name)
        except AttributeError:
            raise CodegenError(f"{library} has no function {name!r}") from None
        for suffix, res in (("n_in", _c_int), ("n_out", _c_int)):
            getattr(lib, f"{name}_{suffix}").restype = res
        for suffix in ("sparsity_in", "sparsity_out"):
            f = getattr(lib, f"{name}_{suffix}")
            f.restype, f.argtypes = ctypes.POINTER(_c_int), [_c_int]
        for suffix in ("name_in", "name_out"):
            f = getattr(lib, f"{name}_{suffix}")
            f.restype, f.argtypes = ctypes.c_char_p, [_c_int]
        self.n_in = int(getattr(lib, f"{name}_n_in")())
        self.n_out = int(getattr(lib, f"{name}_n_out")())
        self.name_in = [getattr(lib, f"{name}_name_in")(i).decode() for i in range(self.n_in)]
        self.name_out = [getattr(lib, f"{name}_name_out")(i).decode() for i in range(self.n_out)]
        self.sparsity_in = [
            _sparsity(getattr(lib, f"{name}_sparsity_in")(i)) for i in range(self.n_in)
        ]
        self.sparsity_out = [
            _sparsity(getattr(lib, f"{name}_sparsity_out")(i)) for i in range(self.n_out)
        ]
        sz = [_c_int() for _ in range(4)]
        if getattr(lib, f"{name}_work")(*map(ctypes.byref, sz)):
            raise CodegenError(f"{name}_work failed")
        n_arg, n_res, n_iw, n_w = (int(s.value) for s in sz)

        def nnz(sp):
            return sp[0] * sp[1] if sp[2] is None else int(sp[2][-1])

        self.inputs = [(ctypes.c_double * max(nnz(sp), 1))() for sp in self.sparsity_in]
        self.outputs = [(ctypes.c_double * max(nnz(sp), 1))() for sp in self.sparsity_out]
        self.in_np = [
            np.ctypeslib.as_array(b)[: nnz(sp)]
            for b, sp in zip(self.inputs, self.sparsity_in, strict=True)
        ]
        self.out_np = [
            np.ctypeslib.as_array(b)[: nnz(sp)]
            for b, sp in zip(self.outputs, self.sparsity_out, strict=True)
        ]
        self._arg = (_c_real_p * max(n_arg, self.n_in))()
        self._res = (_c_real_p * max(n_res, self.n_out))()
        for i, b in enumerate(self.inputs):
            self._arg[i] = ctypes.cast(b, _c_real_p)
        for j, b in enumerate(self.outputs):
            self._res[j] = ctypes.cast(b, _c_real_p)
        self._iw = (_c_int * max(n_iw, 1))()
        self._w = (ctypes.c_double * max(n_w, 1))()
        getattr(lib, f"{name}_incref")()
        checkout = getattr(lib, f"{name}_checkout")
        checkout.restype = ctypes.c_int
        self._mem = int(checkout())
        fn.restype = ctypes.c_int
        fn.argtypes = [
            ctypes.POINTER(_c_real_p),
            ctypes.POINTER(_c_real_p),
            ctypes.POINTER(_c_int),
            ctypes.POINTER(ctypes.c_double),
            ctypes.c_int,
        ]
        self._fn = fn
        self._call_args = (self._arg, self._res, self._iw, self._w, self._mem)
        self._closed = False

    def call(self) -> None:
        """Evaluate on the current input buffers (the hot path)."""
        if self._fn(*self._call_args):
            raise CodegenError(f"{self.name} returned an error")

    def __call__(self, *args) -> tuple[np.ndarray, ...]:
        """Copy ``args`` (array-likes; ``None`` keeps a buffer) in, call, return outputs.

        Returns dense numpy arrays (copies) of shape ``(nrow, ncol)``, or ``(n,)`` for
        column vectors.
        """
        if len(args) > self.n_in:
            raise ValueError(f"{self.name} takes {self.n_in} inputs, got {len(args)}")
        for i, a in enumerate(args):
            if a is None:
                continue
            buf = self.in_np[i]
            if type(a) is np.ndarray and a.ndim == 1 and a.size == buf.size:
                buf[:] = a  # the common case: a dense vector
                continue
            nrow, ncol, colind, _ = self.sparsity_in[i]
            if colind is not None:
                raise ValueError(f"{self.name}: sparse input {self.name_in[i]!r} not supported")
            v = np.asarray(a, dtype=float)
            if v.size != nrow * ncol:
                raise ValueError(
                    f"{self.name}: input {self.name_in[i]!r} needs {nrow}x{ncol} values, "
                    f"got shape {v.shape}"
                )
            buf[:] = v.reshape(-1, order="F") if v.ndim == 2 else v.ravel()
        self.call()
        outs = []
        for buf, (nrow, ncol, colind, row) in zip(self.out_np, self.sparsity_out, strict=True):
            if colind is None:
                outs.append(buf.copy() if ncol == 1 else buf.reshape(ncol, nrow).T.copy())
                continue
            dense = np.zeros((nrow, ncol))
            for j in range(ncol):
                dense[row[colind[j] : colind[j + 1]], j] = buf[colind[j] : colind[j + 1]]
            outs.append(dense.ravel() if ncol == 1 else dense)
        return tuple(outs)

    def close(self) -> None:
        """Release the generated function's memory (also done on garbage collection)."""
        if not self._closed:
            self._closed = True
            getattr(self._lib, f"{self.name}_release")(self._mem)
            getattr(self._lib, f"{self.name}_decref")()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):
            self.close()


@dataclass(frozen=True)
class CompiledModel:
    """A compiled model: the library and its manifest.

    Attributes
    ----------
    model : str
    out_dir : Path
        The sources and ``manifest.json``.
    library : Path
        The shared library (in ``out_dir/build``).
    manifest : dict
    cache_hit : bool
        Whether the library was reused.
    timings : dict
        Seconds spent generating and compiling.
    """

    model: str
    out_dir: Path
    library: Path
    manifest: dict
    cache_hit: bool = False
    timings: dict = field(default_factory=dict)

    @property
    def names(self) -> list[str]:
        """Full names of the generated Functions."""
        return [n for g in GROUPS for n in self.manifest["groups"][g]]

    def full_name(self, name: str) -> str:
        """``"law"`` -> ``"<model>_law"``; ``"f"`` -> ``"<system>_f"``; full names pass."""
        if name in self.names:
            return name
        for cand in (f"{self.model}_{name}", f"{self.manifest['definition']['system']}_{name}"):
            if cand in self.names:
                return cand
        raise KeyError(f"{name!r} is not generated; available: {', '.join(self.names)}")

    def external(self, name: str) -> ca.Function:
        """The Function from the library as ``casadi.external``."""
        return ca.external(self.full_name(name), str(self.library))

    def direct(self, name: str) -> DirectFunction:
        """The Function as a :class:`DirectFunction` (ctypes, preallocated buffers)."""
        return DirectFunction(self.library, self.full_name(name))


def load(out_dir: str | Path) -> CompiledModel:
    """The compiled model of ``out_dir`` without regenerating or compiling.

    Raises :class:`CodegenError` if the library is missing or does not match the sources.
    """
    out = Path(out_dir).expanduser().resolve()
    manifest = _read_json(out / "manifest.json")
    stamp = _read_json(out / "build" / "build.json")
    if manifest is None or stamp is None:
        raise CodegenError(f"no compiled model in {out}: run casroll.codegen.build first")
    lib = out / "build" / stamp["library"]
    if stamp.get("model_hash") != manifest["hash"] or not lib.is_file():
        raise CodegenError(f"the library in {out / 'build'} is stale or missing: rebuild")
    return CompiledModel(manifest["model"], out, lib, manifest, cache_hit=True)


def build(
    tracker: Tracker | None = None,
    out_dir: str | Path | None = None,
    dt: float = DEFAULT_DT,
    n_steps: int = DEFAULT_STEPS,
    cc: str | None = None,
    flags: str | dict[str, str] | None = None,
    jobs: int | None = None,
) -> CompiledModel:
    """Generate (if changed) and compile (if needed) ``tracker``'s controller; load it.

    See :func:`generate` and :func:`compile_sources` for the parameters and errors.
    """
    gen = generate(tracker, out_dir, dt, n_steps)
    tic = time.perf_counter()
    lib, hit = compile_sources(gen.out_dir, cc, flags, jobs)
    return CompiledModel(
        gen.manifest["model"],
        gen.out_dir,
        lib,
        gen.manifest,
        cache_hit=hit and not gen.changed,
        timings={"generate_s": gen.seconds, "compile_s": time.perf_counter() - tic},
    )


# ====================================================================== examples
def example_input(
    x0: Sequence[float],
    params: Sequence[float],
    reference,
    dt: float = DEFAULT_DT,
    title: str = "",
    layout=None,
) -> str:
    """The input file of ``examples/c`` (``main.c``, ``bench_law.c``): plain numbers.

    ``x0`` (nx), ``params`` (nparams), ``dt`` and one line ``start goal t0 t1`` per output
    of a :class:`~casroll.references.Quintic` reference (ny lines); ``#`` starts a comment.
    ``layout`` (default: the paper model's, 38 / 23 / 10) gives the sizes and names.
    """
    lay = default_tracker_layout() if layout is None else layout
    x0, params = np.asarray(x0, float).ravel(), np.asarray(params, float).ravel()
    if x0.size != lay.nx or params.size != lay.nparams or reference.n != lay.ny:
        raise ValueError(
            f"example_input: need x0 ({lay.nx}), params ({lay.nparams}) and a "
            f"{lay.ny}-output reference"
        )
    lines = [f"# casroll C example input{': ' + title if title else ''}", f"# x0 ({lay.nx})"]
    lines += [f"{v:.17g}" for v in x0]
    lines += [
        f"# params ({lay.nparams}): {', '.join(lay.params.block_names)}",
        *[f"{v:.17g}" for v in params],
    ]
    lines += ["# dt [s]", f"{dt:.17g}", "# reference (quintic), per output: start goal t0 t1"]
    for row in zip(reference.start, reference.goal, reference.t0, reference.t1, strict=True):
        lines.append(" ".join(f"{v:.17g}" for v in row))
    return "\n".join(lines) + "\n"


# ====================================================================== CLI hooks
def _cfg_tracker(cfg: dict) -> tuple[Tracker, float, int]:
    from casroll.config import build_system

    s = cfg["simulate"]
    dt = float(s["dt"])
    return Tracker(build_system(cfg), OUTPUT_I, lean=True), dt, int(round(s["T"] / dt))


def codegen_job(cfg: dict, out: Path | None = None, steps=None) -> dict:
    """The ``casroll codegen`` job: build the configured model's controller.

    Without ``out`` the default model goes to the repository's ``generated/paper_outI``
    and any other model to a folder under the system temp dir (never the cwd).
    """
    tracker, dt, n = _cfg_tracker(cfg)
    flags = cfg.get("codegen", {}).get("flags") or None  # "" -> DEFAULT_FLAGS
    if out is None:
        try:
            _resolve_out_dir(None, tracker, dt, n)
        except CodegenError:
            key = _sha256(_canonical(_definition(tracker, dt, n)))[:8]
            out = Path(tempfile.gettempdir()) / "casroll-codegen" / f"{model_name(tracker)}-{key}"
    ctx = steps("code generation") if steps is not None else contextlib.nullcontext()
    try:
        with ctx:
            cm = build(tracker, out, dt, n, flags=flags)
    except OutputDirError as err:
        from casroll.config import ConfigError

        raise ConfigError(str(err)) from None
    except CodegenError as err:
        raise ValueError(str(err)) from None
    return {
        "model": cm.model,
        "library": str(cm.library),
        "sources": str(cm.out_dir),
        "hash": cm.manifest["hash"],
        "cache_hit": cm.cache_hit,
        **cm.timings,
    }


def _time_per_call(fn, n: int) -> float:
    fn()
    tic = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - tic) / n


def bench_table(cfg: dict, steps=None) -> str:
    """A quick timing table of the law's call paths (``casroll bench``)."""
    info = codegen_job(cfg, None, steps)
    tracker = _cfg_tracker(cfg)[0]
    cm = load(info["sources"])
    from casroll.jobs import law_params, make_task

    task = make_task(tracker.system, "centering", cfg)
    r = task.reference.sample([0.0])[:, 0]
    iy, iyd, iydd = reference_layout(tracker.layout)
    args = [task.x0, r[iy], r[iyd], r[iydd], law_params(cfg)]
    ref = Tracker(tracker.system, OUTPUT_I, lean=False)
    ext, d = cm.external("law"), cm.direct("law")
    for buf, a in zip(d.in_np, args, strict=True):
        buf[:] = a
    rows = [
        ("SX VM, reference law", _time_per_call(lambda: ref.law(*args), 200)),
        ("SX VM, lean law", _time_per_call(lambda: tracker.law(*args), 500)),
        ("casadi.external", _time_per_call(lambda: ext(*args), 2000)),
        ("ctypes direct", _time_per_call(d.call, 20000)),
    ]
    lines = [f"{'control law path':28s} {'us/call':>10s}"]
    lines += [f"{name:28s} {1e6 * t:10.2f}" for name, t in rows]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``python -m casroll.codegen``: regenerate (and compile) the default model."""
    ap = argparse.ArgumentParser(prog="python -m casroll.codegen", description=main.__doc__)
    ap.add_argument("--out", help="output directory (default: the repository's generated/)")
    ap.add_argument("--no-compile", action="store_true", help="only write the sources")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    try:
        if args.no_compile:
            gen = generate(out_dir=args.out)
            log.info("sources in %s (hash %s)", gen.out_dir, gen.manifest["hash"][:12])
        else:
            cm = build(out_dir=args.out)
            log.info("library %s", cm.library)
    except CodegenError as err:
        log.error("%s", err)
        return 1
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
