"""One whole MPC control period as one casadi Function -- and as one C function.

:func:`qp_data_function` is :meth:`MpcQP.data` in SX: the measured state (through the
output and the affine maps), the integral state, the reference over the horizon and the
previous squeeze give the QP data ``(g, A, lba, uba)`` and the tracker's free response
``v_free,0``. :func:`step_function` is the whole period in one MX graph::

    x, R, xi, s_ref, w_prev, lam_x_prev, lam_a_prev, warm, p
      -> output, affine maps, QP data (SX)          qp_data_function
      -> the QP (casadi ``conic``, daqp)             warm-started by the shifted previous solution
      -> v = v_free,0 + delta_0                      the command
      -> law(x, y, y', v, p)                          tau, lambda, cone_ok
      -> kkt                                          the QP's KKT residual (a check, below)

daqp and qrqp generate C through CasADi's code generator (qpOASES, HiGHS' and OSQP's C
needs their libraries; daqp's is bundled with CasADi as ``libdaqpstat.a``, linked
statically), so :func:`compile_step` compiles the whole period into one shared library
with :func:`casroll.codegen.compile_functions` (cached by content hash) and calls it
through ``Function.buffer()`` (no per-call allocation).

The object's mass and inertia are an input: ``theta = [m, Ixx, Iyy, Izz, Ixy, Ixz, Iyz]``
(:func:`casroll.sim.plants.theta_of`) enters the affine maps and the law through the
object's Newton-Euler rows (:class:`casroll.mpc.maps.ParametricTracker`), so the step of a
model that differs only in its object's mass properties is the same Function and loads the
same library (``parametric=False`` builds the former step, the model's numbers compiled in:
the reference the parametric step is checked against). :class:`FastStep` passes the model's
``theta`` unless given another (an online estimate, or the model of another draw).

The QP's success is not an output of a ``conic`` call inside a graph; the Function
computes it instead: ``kkt`` is :func:`casroll.mpc.qp.kkt_residual` (the relative
stationarity residual, the bound violations and the complementarity products), the same
definition the Python path checks.
:class:`FastStep` takes the solution only when ``kkt <= kkt_tol``; otherwise the caller
falls back to the Python path (:meth:`MpcQP.solve`, with its qpOASES fallback).
"""

from __future__ import annotations

import hashlib
import logging
import math
import os
import shutil
import tempfile
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path

import casadi as ca
import numpy as np

from casroll.codegen.functions import NAMES_IN, cse_function, law_functions, model_name
from casroll.control.law import N_PARAMS, NY, Tracker
from casroll.control.squeeze import least_bad_squeeze
from casroll.model.system import NX
from casroll.mpc.maps import (
    MAP_OUTPUTS,
    ParametricTracker,
    affine_maps,
    parametric_affine_maps,
)
from casroll.mpc.qp import KKT_TOL, MpcQP, kkt_residual
from casroll.sim.plants import N_THETA, theta_of

__all__ = [
    "C_SOLVERS",
    "PARAMETRIC_STEP_INPUTS",
    "STEP_OUTPUTS",
    "FastStep",
    "SolverDependencies",
    "assemble_a",
    "compile_step",
    "parametric_law",
    "qp_data_function",
    "solver_dependencies",
    "step_function",
    "step_key",
    "step_name",
]

log = logging.getLogger(__name__)

#: Output names of :func:`step_function`, in order.
STEP_OUTPUTS = ("tau", "lambda", "cone_ok", "v", "w", "lam_x", "lam_a", "kkt", "v_free0", "y")
STEP_INPUTS = ("x", "R", "xi", "s_ref", "w_prev", "lam_x_prev", "lam_a_prev", "warm", "p")
#: Inputs of the parametric step: then the object's mass properties and the QP's friction
#: coefficient.
PARAMETRIC_STEP_INPUTS = (*STEP_INPUTS, "theta", "mu")

#: conic plugins whose solve CasADi generates as C that links here (daqp: CasADi's
#: bundled static library; qrqp: CasADi's own C). qpOASES, OSQP, HiGHS, proxqp do not.
C_SOLVERS = ("daqp", "qrqp")

#: Flags of the step's C (daqp's headers from CasADi's include folder).
STEP_FLAGS = "-O2 -march=native -ffp-contract=off"


def _casadi_dir() -> Path:
    return Path(ca.__file__).resolve().parent


def parametric_law(tracker: Tracker) -> ca.Function:
    """``(x, yd, yd_dot, yd_ddot, params, theta) -> (tau, lambda, cone_ok)``: the lean law
    (:func:`casroll.codegen.functions.law_functions`) with the object's mass properties an
    input (:class:`~casroll.mpc.maps.ParametricTracker`), the least-bad squeeze in a
    ``Function.conditional`` as there; equal to the law of the model with that ``theta``
    to round-off."""
    pt = ParametricTracker.of(tracker)
    m, L = model_name(pt), pt.lean_terms
    ins = [*L.ins, pt.theta]
    lam_a, e_s, s_lo, scale, mu_d = L.fallback
    outs = [L.tau_a, L.t_s, L.lam_a, L.e_s, L.s_feas, L.cone_ok, lam_a, e_s, s_lo, scale, mu_d]
    core = cse_function(f"{m}_law_theta_core", ins, outs)
    fallback = ca.Function.conditional(f"{m}_least_bad_squeeze", least_bad_squeeze())
    names = [*NAMES_IN, "theta"]
    mx = [ca.MX.sym(n, e.shape[0]) for n, e in zip(names, ins, strict=True)]
    tau_a, t_s, lam_a, e_s, s_feas, ok, *fb = core(*mx)
    s_sq = ca.if_else(ok, s_feas, fallback(1 - ok, *fb))
    return ca.Function(
        f"{m}_law_theta",
        mx,
        [tau_a + s_sq * t_s, lam_a + s_sq * e_s, ok],
        names,
        ["tau", "lambda", "cone_ok"],
    )


def qp_data_function(
    qp: MpcQP,
    tracker: Tracker,
    parametric: bool = False,
    estimated: bool = False,
    a_blocks: bool = False,
) -> ca.Function:
    """``(x, R, xi, s_ref) -> (g, a, lba, uba, v_free0, y, ydot)``: :meth:`MpcQP.data` at
    the measured state ``x`` (output and affine maps included), in SX; ``parametric``: with
    the object's mass properties ``theta`` (7) and the friction coefficient ``mu`` of the
    QP's pyramid (``qp.mu`` compiled in otherwise) the last inputs; ``estimated`` (with
    ``parametric``): then the force offset ``force_offset`` (8) and the rows' ``tightening``
    (one per force row) as in :meth:`MpcQP.data`, and the affine maps (``lam_c, Lv, e_s,
    tau_c, Tv, t_s``, without the offset) and the force rows ``Wl`` as further outputs.

    ``a_blocks`` (with ``estimated``): instead of ``a`` the blocks it is made of,
    the rows of one step in the commands ``Cv`` and in the squeeze ``cs`` (outputs ``Cv``,
    ``cs``; the same expressions), from which :func:`assemble_a` builds ``a`` in the
    caller's MX graph (row (d)'s compiled period): a few products instead of a line of C
    per entry."""
    if estimated and not parametric:
        raise ValueError("qp_data_function: estimated=True needs parametric=True")
    if a_blocks and not estimated:
        raise ValueError("qp_data_function: a_blocks=True needs estimated=True")
    x = ca.SX.sym("x", NX)
    R = ca.SX.sym("R", 3 * NY, qp.N)
    xi = ca.SX.sym("xi", NY)
    s_ref = ca.SX.sym("s_ref")
    theta = ca.SX.sym("theta", N_THETA)
    mu = ca.SX.sym("mu")
    y, y1 = tracker.output_fn(x)
    maps = None
    if parametric:
        lam_c, Lv, e_s, tau_c, Tv, t_s = parametric_affine_maps(tracker)(x, theta)
        maps = [lam_c, Lv, e_s, tau_c, Tv, t_s]
        Wl, ubf = _rows_of_mu(qp, mu)
        if estimated:
            offset = ca.SX.sym("force_offset", 8)
            tight = ca.SX.sym("tightening", Wl.shape[0])
            lam_c = lam_c + offset
            ubf = ca.DM(ubf) - tight
    else:
        lam_c, Lv, e_s, tau_c, Tv, t_s = affine_maps(tracker)(x)
        Wl, ubf = qp._rows
        Wl = ca.DM(Wl)
    tmax = np.array(qp.tau_max)
    Di = ca.DM(np.diag(1.0 / tmax))
    Cv = ca.vertcat(Wl @ Lv, Di @ Tv, -(Di @ Tv))
    cs = ca.vertcat(Wl @ e_s, Di @ t_s, -(Di @ t_s))
    c0 = ca.vertcat(Wl @ lam_c, Di @ tau_c, -(Di @ tau_c))
    if estimated:
        ub = ca.vertcat(ubf, ca.DM.ones(24))
        lb = np.full(ub.shape[0], -np.inf)
    else:
        ub = np.concatenate([ubf, np.ones(24)])
        lb = np.full(ub.size, -np.inf)
    if qp.v_max is not None:
        vm = np.array(qp.v_max)
        Cv = ca.vertcat(Cv, ca.DM.eye(NY))
        cs = ca.vertcat(cs, ca.DM.zeros(NY))
        c0 = ca.vertcat(c0, ca.DM.zeros(NY))
        if estimated:
            ub, lb = ca.vertcat(ub, ca.DM(vm)), np.concatenate([lb, -vm])
        else:
            ub, lb = np.concatenate([ub, vm]), np.concatenate([lb, -vm])
    nf = Wl.shape[0]
    # the free response (MpcQP.free_response)
    kp, kd, ki = (ca.DM(np.array(g)) for g in (qp.kp, qp.kd, qp.ki))
    yk, y1k, xik = y, y1, xi
    vfree = []
    for k in range(qp.N):
        r, r1, r2 = R[:NY, k], R[NY : 2 * NY, k], R[2 * NY :, k]
        v = r2 + kd * (r1 - y1k) + kp * (r - yk) + ki * xik
        vfree.append(v)
        xik = xik + qp.h * (r - yk)
        yk, y1k = yk + qp.h * y1k + 0.5 * qp.h * qp.h * v, y1k + qp.h * v
    alpha = qp._sensitivity[qp.steps]
    nb, ns, nr = qp.n_blocks, qp.n_steps, qp.rows_per_step
    A_rows, lba, uba = [], [], []
    for i, k in enumerate(qp.steps):
        cols = [Cv * ca.repmat(ca.DM(alpha[i, b]).T, nr, 1) for b in range(nb)]
        S = ca.SX.zeros(nr, ns)
        S[:, i] = cs
        sl = np.zeros((nr, 2))
        sl[:nf, 0] = -1.0
        sl[nf : nf + 24, 1] = -1.0
        A_rows.append(ca.horzcat(*cols, S, ca.DM(sl)))
        shift = Cv @ vfree[int(k)]
        uba.append((ub if estimated else ca.DM(ub)) - c0 - shift)
        lba.append(ca.DM(lb) - c0 - shift)
    g = ca.vertcat(ca.SX.zeros(NY * nb), ca.repmat(-2.0 * qp.eps_s * s_ref, ns, 1), qp.rho, qp.rho)
    if a_blocks:
        A, a_names = [ca.densify(Cv), ca.densify(cs)], ["Cv", "cs"]
    else:
        A, a_names = [ca.densify(ca.vertcat(*A_rows))], ["a"]
    outs = [g, *A, ca.vertcat(*lba), ca.vertcat(*uba), vfree[0], y, y1]
    ins, names = [x, R, xi, s_ref], ["x", "R", "xi", "s_ref"]
    out_names = ["g", *a_names, "lba", "uba", "v_free0", "y", "ydot"]
    if parametric:
        ins, names = [*ins, theta, mu], [*names, "theta", "mu"]
    if estimated:
        ins, names = [*ins, offset, tight], [*names, "force_offset", "tightening"]
        outs, out_names = [*outs, *maps, Wl], [*out_names, *MAP_OUTPUTS, "Wl"]
    tag = f"{'_theta' if parametric else ''}{'_est' if estimated else ''}"
    tag += "_blocks" if a_blocks else ""
    return ca.Function(f"mpc_qp_data_N{qp.N}{tag}", ins, outs, names, out_names)


def assemble_a(qp: MpcQP, Cv, cs):
    """The QP's constraint matrix ``a`` (:func:`qp_data_function`) from its blocks ``Cv``,
    ``cs`` (``a_blocks=True``) in an MX graph: the rows of step ``i`` are ``[alpha_i0 Cv,
    ..., alpha_i(nb-1) Cv, cs at the step's squeeze column, the slacks]`` (``alpha`` the
    blocks' sensitivity at :attr:`MpcQP.steps`), so column block ``b`` is ``E_b Cv`` with
    ``E_b`` the constant sparse matrix of the ``alpha_ib`` (``kron(alpha_:b, I)``, a block
    whose ``alpha`` is zero left out): each entry the one product ``alpha Cv`` of the SX
    data's, equal bitwise, with the SX data's constant zeros left out of the sparsity."""
    alpha = np.asarray(qp._sensitivity[qp.steps], float)
    nb, ns, nr = qp.n_blocks, qp.n_steps, qp.rows_per_step
    n = Cv.shape[1]
    nf = nr - 24 - (n if qp.v_max is not None else 0)

    def spread(a):  # (ns nr) x nr: a_i I in the rows of step i, the zeros left out
        return ca.sparsify(ca.kron(ca.DM(a), ca.DM.eye(nr)))

    cols = []
    for b in range(nb):
        a = alpha[:, b, :]
        if np.all(a == a[:, :1]):  # the same alpha for every output: the block at once
            cols.append(spread(a[:, 0]) @ Cv)
        else:
            cols += [spread(a[:, c]) @ Cv[:, c] for c in range(n)]
    cols += [spread(np.eye(ns)[:, i]) @ cs for i in range(ns)]
    sl = np.zeros((nr, 2))
    sl[:nf, 0] = -1.0
    sl[nf : nf + 24, 1] = -1.0
    cols.append(ca.sparsify(ca.DM(np.tile(sl, (ns, 1)))))
    return ca.horzcat(*cols)


def _rows_of_mu(qp: MpcQP, mu: ca.SX, sparse: bool = False) -> tuple[ca.SX, np.ndarray]:
    """The QP's force rows ``Wl`` (SX in the friction coefficient ``mu``) and their bounds:
    :attr:`MpcQP._rows` is affine in ``qp.mu`` (the pyramid's facets ``mu cos(pi/M)``), so
    ``Wl(mu) = Wl(mu0) + (mu - mu0) dWl`` exactly; checked at a third coefficient, and the
    bounds must not depend on it (ValueError otherwise: a rows change not affine in mu).
    ``sparse``: the entries zero at every ``mu`` (zero in both) not stored, the others the
    same operations (products with it skip exact zeros only)."""
    mu0 = float(qp.mu)
    (W0, u0), (W1, u1), (W2, u2) = (
        replace(qp, mu=mu0 * f)._rows if f != 1.0 else qp._rows for f in (1.0, 1.5, 2.0)
    )
    dW = (W1 - W0) / (0.5 * mu0)
    scale = 1.0 + np.abs(W0).max()
    if not (
        np.array_equal(u0, u1)
        and np.array_equal(u0, u2)
        and np.abs(W0 + mu0 * dW - W2).max() <= 1e-12 * scale
    ):
        raise ValueError(
            "MPC step: the QP's force rows are not affine in mu with mu-free bounds; "
            "build the step with parametric=False"
        )
    if sparse:
        sp = ca.sparsify(ca.DM(((W0 != 0) | (dW != 0)).astype(float))).sparsity()
        return ca.project(ca.DM(W0), sp) + (mu - mu0) * ca.project(ca.DM(dW), sp), u0
    return ca.DM(W0) + (mu - mu0) * ca.DM(dW), u0


def step_function(
    qp: MpcQP, tracker: Tracker, solver: str | None = None, parametric: bool = False
) -> ca.Function:
    """The whole control period (module docstring) as one MX Function, ``solver`` (default
    ``qp.solver``) the conic plugin inside; ``parametric``: the object's mass properties
    ``theta`` and the QP's friction coefficient ``mu`` the last inputs
    (:data:`PARAMETRIC_STEP_INPUTS`), named ``..._theta``."""
    solver = solver or qp.solver
    x = ca.MX.sym("x", NX)
    R = ca.MX.sym("R", 3 * NY, qp.N)
    xi = ca.MX.sym("xi", NY)
    w_prev = ca.MX.sym("w_prev", qp.n_var)
    lx_prev = ca.MX.sym("lam_x_prev", qp.n_var)
    la_prev = ca.MX.sym("lam_a_prev", qp.n_con)
    warm = ca.MX.sym("warm")
    s_ref = ca.MX.sym("s_ref")
    p = ca.MX.sym("p", N_PARAMS)
    theta = ca.MX.sym("theta", N_THETA)
    mu = ca.MX.sym("mu")
    ix, ia = qp.shift_indices
    extra = [theta, mu] if parametric else []
    g, A, lba, uba, vf0, y, y1 = qp_data_function(qp, tracker, parametric)(x, R, xi, s_ref, *extra)
    H = ca.DM(np.diag(qp._H))
    lbx = np.full(qp.n_var, -np.inf)
    lbx[-2:] = 0.0
    ubx = np.full(qp.n_var, np.inf)
    S = qp._conic(solver, qp.solver_options if solver == qp.solver else {})
    sol = S(
        h=H,
        g=g,
        a=A,
        lba=lba,
        uba=uba,
        lbx=ca.DM(lbx),
        ubx=ca.DM(ubx),
        x0=warm * w_prev[ix.tolist()],
        lam_x0=warm * lx_prev[ix.tolist()],
        lam_a0=warm * la_prev[ia.tolist()],
    )
    w, lam_x, lam_a = sol["x"], sol["lam_x"], sol["lam_a"]
    v = vf0 + w[:NY]
    law = parametric_law(tracker) if parametric else law_functions(tracker)[0]
    tau, lam, ok = law(x, y, y1, v, p, *extra[:1])
    kkt = kkt_residual(H, g, A, lba, uba, ca.DM(lbx), ca.DM(ubx), w, lam_x, lam_a)
    return ca.Function(
        step_name(qp, solver, parametric),
        [x, R, xi, s_ref, w_prev, lx_prev, la_prev, warm, p, *extra],
        [tau, lam, ok, v, w, lam_x, lam_a, kkt, vf0, y],
        list(PARAMETRIC_STEP_INPUTS if parametric else STEP_INPUTS),
        list(STEP_OUTPUTS),
    )


def step_name(qp: MpcQP, solver: str | None = None, parametric: bool = False) -> str:
    """The name of :func:`step_function`'s Function (and of its C function)."""
    return f"mpc_step_N{qp.N}_{solver or qp.solver}{'_theta' if parametric else ''}"


def compile_step(qp: MpcQP, tracker: Tracker, solver: str | None = None, parametric: bool = True):
    """The step's library (:func:`casroll.codegen.compile_functions`, cached by content),
    daqp linked statically from CasADi's folder. Returns the ``CompiledLibrary`` and the
    Function. ``parametric`` (default): the object's mass properties an input, so one
    library serves every object mass of the model (the key holds no mass).

    The cache key (:func:`step_key`) holds CasADi's version and the content of the
    headers and the static library the C uses, never CasADi's install path: another
    interpreter (a venv) with the same CasADi loads the same library. The compiler reads
    those files from a content-addressed copy in the per-user cache
    (:func:`solver_dependencies`).
    """
    from casroll.codegen import cached_library

    solver = solver or qp.solver
    F = step_function(qp, tracker, solver, parametric)
    deps = solver_dependencies(solver)
    lib = cached_library(
        f"mpc_step_{solver}",
        step_key(F, solver, deps),
        lambda: {"functions": [F]},
        flags=deps.flags,
        definition={"link": deps.link},  # the manifest's link inputs (the compiler adds them)
        cold_message=(
            f"compiling the MPC period of {F.name()} (first use of this MPC structure; "
            f"measured 20-80 s on a 2-core machine; cached)"
        ),
    )
    return lib, F


@dataclass(frozen=True)
class SolverDependencies:
    """What the step's C needs from CasADi's folder, as a content-addressed copy.

    ``digest``: SHA-256 of the files' names and bytes (daqp's headers and
    ``libdaqpstat.a``; nothing for qrqp); ``flags`` and ``link``: the compiler and linker
    arguments, pointing into ``<cache>/casadi_deps/<solver>-<casadi version>-<digest>``.
    """

    solver: str
    digest: str
    flags: str
    link: str


def _dependency_files(solver: str, cdir: Path) -> list[tuple[str, Path]]:
    """``(relative name, path)`` of the files the step's C uses from ``cdir``."""
    if solver == "daqp":
        lib = cdir / "libdaqpstat.a"
        if not lib.is_file():
            raise FileNotFoundError(f"daqp's static library {lib} is missing: use solver='qrqp'")
        heads = sorted((cdir / "include" / "daqp").glob("*.h"))
        if not heads:
            raise FileNotFoundError(
                f"daqp's headers are missing from {cdir / 'include' / 'daqp'}: use solver='qrqp'"
            )
        return [(f"include/daqp/{h.name}", h) for h in heads] + [("libdaqpstat.a", lib)]
    if solver == "qrqp":
        return []
    raise ValueError(f"the MPC step generates C with daqp or qrqp, not {solver!r}")


def solver_dependencies(solver: str, cdir: Path | None = None) -> SolverDependencies:
    """The step's files from CasADi's folder ``cdir`` (default: the imported CasADi's),
    copied once into the per-user cache under their content hash (:class:`SolverDependencies`)."""
    from casroll.codegen.manifest import sha256
    from casroll.codegen.paths import cache_root

    files = _dependency_files(solver, _casadi_dir() if cdir is None else Path(cdir))
    h = hashlib.sha256()
    for rel, path in files:
        h.update(rel.encode() + b"\0" + sha256(path.read_bytes()).encode() + b"\0")
    digest = h.hexdigest()
    if not files:
        return SolverDependencies(solver, digest, STEP_FLAGS, "")
    dest = cache_root() / "casadi_deps" / f"{solver}-{ca.__version__}-{digest[:16]}"
    if not (dest / "complete").is_file():
        dest.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=dest.parent, prefix=f".{dest.name}-"))
        try:
            for rel, path in files:
                (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(path, tmp / rel)
            (tmp / "complete").write_text(digest + "\n")
            try:
                os.rename(tmp, dest)
            except OSError:  # another process made it meanwhile
                if not (dest / "complete").is_file():
                    raise
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    link = str(dest / "libdaqpstat.a") if solver == "daqp" else ""
    return SolverDependencies(solver, digest, f"{STEP_FLAGS} -I{dest / 'include'}", link)


def step_key(F: ca.Function, solver: str, deps: SolverDependencies) -> dict:
    """The step library's cache key: the Function, the solver, CasADi's version and the
    content of the files it compiles against (no install path)."""
    from casroll.codegen.manifest import function_hashes

    return {
        "functions": function_hashes([F]),
        "solver": solver,
        "casadi_version": ca.__version__,
        "dependencies": deps.digest,
    }


def _link_flags(solver: str, cdir: Path) -> str:
    """Former helper: the static library to link, from ``cdir`` itself."""
    files = _dependency_files(solver, cdir)
    return str(files[-1][1]) if files else ""


@dataclass(eq=False)
class FastStep:
    """The compiled whole period through ``Function.buffer()``; the previous solution is
    kept in its own input buffers (no per-call allocation besides the outputs' views).

    ``compiled=False`` runs the same Function in CasADi's virtual machine (slower, for the
    tests and where no C compiler works). ``theta``: the object's mass properties the step
    uses (default: the tracker's model, :func:`casroll.sim.plants.theta_of`), ``mu`` the
    friction coefficient of the QP's pyramid (default ``qp.mu``); a call may pass others.
    """

    qp: MpcQP
    tracker: Tracker
    compiled: bool = True
    kkt_tol: float = KKT_TOL
    library: object = field(default=None, repr=False)
    theta: np.ndarray | None = None
    mu: float | None = None

    def __post_init__(self) -> None:
        theta = theta_of(self.tracker.system.obj_body) if self.theta is None else self.theta
        self.theta = _checked_theta(theta)
        self.mu = _checked_mu(self.qp.mu if self.mu is None else self.mu)

    @cached_property
    def function(self) -> ca.Function:
        if self.compiled:
            lib, _ = compile_step(self.qp, self.tracker)
            self.library = lib
            return lib.external(step_name(self.qp, parametric=True))
        return step_function(self.qp, self.tracker, parametric=True)

    @cached_property
    def _buf(self):
        F = self.function
        buf, trigger = F.buffer()
        ins = [np.zeros(F.nnz_in(i)) for i in range(F.n_in())]
        outs = [np.zeros(F.nnz_out(i)) for i in range(F.n_out())]
        for i, a in enumerate(ins):
            buf.set_arg(i, memoryview(a))
        for i, a in enumerate(outs):
            buf.set_res(i, memoryview(a))
        names = {n: a for n, a in zip(PARAMETRIC_STEP_INPUTS, ins, strict=True)}
        names.update({n: a for n, a in zip(STEP_OUTPUTS, outs, strict=True)})
        names["theta"][:] = self.theta
        names["mu"][:] = self.mu
        return buf, trigger, names

    def reset(self) -> None:
        _, _, b = self._buf
        b["warm"][0] = 0.0
        b["s_ref"][0] = 0.0

    def __call__(
        self, x, R, xi, p, s_ref: float | None = None, theta=None, mu: float | None = None
    ) -> dict:
        """One period: a dict of the outputs (views of the buffers: copy to keep) plus
        ``ok`` (the QP's KKT residual below ``kkt_tol``) and ``retried`` (a warm solve
        failed the check and was redone cold). ``s_ref`` (the squeeze of the regularising
        term) defaults to the last accepted solution's; ``theta`` (the object's mass
        properties, 7) and ``mu`` (the QP's friction coefficient) to the last given (at
        first :attr:`theta`, :attr:`mu`). On success the solution is the next call's warm
        start; otherwise the next call starts cold."""
        _, trigger, b = self._buf
        if theta is not None:
            b["theta"][:] = _checked_theta(theta)
        if mu is not None:
            b["mu"][0] = _checked_mu(mu)
        b["x"][:] = x
        b["R"][:] = np.ravel(R, order="F")
        b["xi"][:] = xi
        b["p"][:] = p
        if s_ref is not None:
            b["s_ref"][0] = s_ref
        trigger()
        ok = self._accept(b)
        retried = False
        if not ok and b["warm"][0] > 0:  # a warm start can mislead daqp: once more, cold
            b["warm"][0] = 0.0
            trigger()
            ok, retried = self._accept(b), True
        if ok:
            b["w_prev"][:] = b["w"]
            b["lam_x_prev"][:] = b["lam_x"]
            b["lam_a_prev"][:] = b["lam_a"]
            b["warm"][0] = 1.0
            b["s_ref"][0] = b["w"][NY * self.qp.n_blocks]
        else:
            b["warm"][0] = 0.0
        return {**b, "ok": ok, "retried": retried}

    def _accept(self, b) -> bool:
        kkt = float(b["kkt"][0])
        return math.isfinite(kkt) and kkt <= self.kkt_tol and bool(np.isfinite(b["w"]).all())


def _checked_theta(theta) -> np.ndarray:
    """``theta`` as 7 floats: a positive mass and a finite inertia, else ValueError."""
    th = np.asarray(theta, dtype=float).ravel()
    if th.shape != (N_THETA,) or not np.all(np.isfinite(th)) or not th[0] > 0:
        raise ValueError(
            f"MPC step: theta must be {N_THETA} finite numbers [m, Ixx, Iyy, Izz, Ixy, Ixz, "
            f"Iyz] with a positive mass m [kg], got {theta!r}"
        )
    return th


def _checked_mu(mu) -> float:
    """``mu`` as a positive finite float, else ValueError."""
    try:
        m = float(np.asarray(mu, dtype=float).ravel()[0]) if np.size(mu) == 1 else math.nan
    except (TypeError, ValueError):
        m = math.nan
    if not (math.isfinite(m) and m > 0):
        raise ValueError(f"MPC step: mu must be one positive finite number, got {mu!r}")
    return m
