"""The re-plan window without the effectors' poses (docs/MPC.md, "The reduced window").

With free effectors (:class:`casroll.model.effector.RigidEffector`, the paper's set-up) the
effectors' poses are holonomic: the object pose and the contact coordinates fix them (the
contact points coincide, the normals are opposed and ``psi`` is the angle between the
contact frames: :func:`casroll.model.states.consistent_state` solves the same relations
numerically). :class:`~ocp.solve.GraspPlanner` keeps them as 12 of its 38 states, with
their collocation defects. :class:`ReducedWindow` transcribes the same problem without
them: the state of a collocation point is ``[object pose, U, nu]`` (26), and wherever the
point function reads an effector pose -- the arms' inverse dynamics behind the torque
bounds -- it is :meth:`ReducedWindow.lift` of that state, in closed form (SX). At N = 20,
Radau 2 the window NLP has 1386 variables and 1200 rows instead of 1878 and 1680, and
IPOPT's KKT factorisation costs about half (``benchmarks/bench_mpc.py``). PUMA-like
:class:`~casroll.arms.joint.JointArm` s reduce the same way: their joint angles are the
closed-form inverse kinematics of the lifted effector pose (:func:`arm_coordinates_sym`;
the arm's chosen branch). URDF arms do not (numerical IK): ``reducible`` says which.

What it returns is the full window's layout: the variables of the reduced NLP where they
are, the effector poses from the lift at every node and collocation point (unwrapped in
time from the window's initial state), their bound multipliers and the multipliers of
their defect rows zero. The two NLPs have the same solution wherever no torque bound binds
(the effector poses then enter nothing else): to ~1e-10 on the paper's task, measured
against the full window from the same start (``tests/test_replan_reduced.py``). Where one
binds, the reduced window reads the exact poses and the full window its collocated ones,
and the two differ by that collocation error (a 19 N cap on arm 1's z force, poses
~4e-5 apart: 1.8e-3 N in the forces, 4.6e-5 in cost, relative; the full window's plan,
read with the exact poses, exceeds the cap by 1.6e-4 N, the reduced one keeps it). The full
NLP's effector defects at the lifted poses are the degree-2 collocation's truncation error
of an exact trajectory (rate residuals of 6e-6 rad/s on a benchmark window, up to 2e-3
rad/s on a small test window), so a reduced window's plan check
(:meth:`ReducedWindow.check`) is on the reduced NLP's rows -- every collocation defect
(the object pose and the contact coordinates; the velocities' rates are the
accelerations), the object's Newton-Euler rows, every cone, torque and contact bound --
and its variable bounds, named as the full window's rows are.
"""

from __future__ import annotations

import math
import re
import time
from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from casroll.arms.joint import JointArm
from casroll.base.defaults import DEFAULTS
from casroll.codegen.loader import DirectFunction
from casroll.model.contact import c2_R_c1
from casroll.model.effector import RigidEffector
from casroll.model.geometry import SINGULAR_TOL
from casroll.model.rigid import PITCH_LIMIT, rot_rpy, rpy_of

from . import checks
from .collocation import Transcription
from .compiled import evaluated_blocks
from .window_newton import WindowNewton

__all__ = [
    "CLOSED_FORM_ARMS",
    "MEASURED_MARGIN",
    "NEWTON_STATUS",
    "PIVOT_ORDERS",
    "REDUCED",
    "ReducedSolve",
    "ReducedWindow",
    "arm_coordinates_sym",
    "reducible",
    "require_reducible",
]

#: ``Replanner(reduced=...)``: the reduced window when the arms allow it, always (an error
#: if they do not), never.
REDUCED = ("auto", "on", "off")
#: MUMPS' orderings IPOPT accepts (``mumps_pivot_order``; 1 is a user permutation).
PIVOT_ORDERS = (0, 2, 3, 4, 5, 6, 7)
#: The lifted initial effector poses must match the window's initial state to this [m, rad].
LIFT_TOL = 1e-6
#: The ``return_status`` of a warm solve that :attr:`ReducedWindow.newton` ended (every row
#: within its stop's tolerance; the plan check decides the hand-over).
NEWTON_STATUS = "Newton_Stopped_At_Check"
#: Contact residuals (gap [m], normals, psi) of every lifted state at most this: the lift
#: is checked against ``TwoArmSystem.residuals`` (another formulation) on every expand.
CONTACT_TOL = 1e-9
#: :meth:`ReducedWindow.lift_measured` hands a state over only when each of
#: ``consistent_state``'s checks (chart regularity, pitch away from +-pi/2) holds with this
#: margin (a factor on their thresholds); closer to a threshold the caller takes
#: ``consistent_state`` itself, with its checks and messages.
MEASURED_MARGIN = 10.0


#: Arms whose coordinates follow from the effector pose in closed form (SX): the free
#: effector (the pose itself) and the PUMA-like :class:`~casroll.arms.joint.JointArm` (its
#: closed-form inverse kinematics on the arm's chosen branch). URDF arms' IK is numerical.
CLOSED_FORM_ARMS = (RigidEffector, JointArm)


def reducible(system) -> bool:
    """Whether :class:`ReducedWindow` applies: both arms in :data:`CLOSED_FORM_ARMS`."""
    return all(isinstance(arm, CLOSED_FORM_ARMS) for arm in system.arms)


def require_reducible(system) -> None:
    """ValueError naming the arms' kinds unless :func:`reducible` (``system``)."""
    if not reducible(system):
        kinds = ", ".join(type(a).__name__ for a in system.arms)
        raise ValueError(
            f"the reduced re-plan window needs arms whose coordinates follow from the "
            f"contacts in closed form (RigidEffector, JointArm); these arms are {kinds}"
        )


def arm_coordinates_sym(arm, p, R) -> ca.SX:
    """The coordinates (SX) of ``arm`` placing its effector frame at ``(p, R)``: the pose
    ``[p, rpy(R)]`` of a free effector, the closed-form IK of a ``JointArm`` (its branch)."""
    pose = (p, rpy_of(R))
    if isinstance(arm, JointArm):
        return arm.ik(*pose)
    if isinstance(arm, RigidEffector):
        return ca.vertcat(*pose)
    raise ValueError(f"{type(arm).__name__}: no closed-form inverse kinematics")


@dataclass(frozen=True)
class ReducedSolve:
    """One solve of a :class:`ReducedWindow`: ``sol`` in the full window's layout (``x``,
    ``lam_x``, ``lam_g``, ``f``), IPOPT's ``stats`` and the time of the IPOPT call alone
    [s]."""

    sol: dict
    stats: dict
    solve_s: float


@dataclass(eq=False)
class ReducedWindow:
    """The window NLP of ``planner`` (a :class:`~ocp.solve.GraspPlanner` of the window
    problem) without the effectors' poses (module docstring). The planner keeps the
    problem's bounds, parameters, IPOPT options and row names; this class only
    transcribes, solves and translates."""

    #: (annotated by its documented name: ``ocp.solve`` imports this module lazily, for
    #: the planner's default formulation, so this one does not import it)
    planner: casroll.ocp.solve.GraspPlanner  # noqa: F821
    #: The window NLP's name (``Plan.meta['window_nlp']``).
    label = "reduced (ocp.reduced)"
    #: MUMPS' ordering (IPOPT ``mumps_pivot_order``) unless the planner's
    #: ``ipopt_options`` set one: ``[mpc] replan_reduced_pivot_order``.
    pivot_order: int = DEFAULTS["mpc"]["replan_reduced_pivot_order"]
    #: IPOPT's iteration callback of the warm solver (e.g. the re-planner's stop at the
    #: first iterate that passes the plan check); set before the solver is built.
    warm_callback: ca.Callback | None = None
    #: Warm solves by Newton steps on a fixed KKT pattern
    #: (:class:`~ocp.window_newton.WindowNewton`), IPOPT's warm solve from the same start as
    #: the fallback when its iterate does not pass its stop; None: IPOPT alone
    #: (:meth:`use_newton` sets it).
    newton: WindowNewton | None = None
    #: IPOPT's iteration callback of the cold solver (the planner's progress log,
    #: :class:`~ocp.diagnostics.IterationLog`); set before the solver is built.
    cold_callback: ca.Callback | None = None
    #: Compiler flags of every file of this NLP's library (None: per role,
    #: :data:`ocp.compiled.ROLE_FLAGS`); the planner's own reduced NLP sets
    #: :data:`ocp.solve.REDUCED_PLAN_FLAGS`.
    compile_flags: str | None = None

    def __post_init__(self) -> None:
        if self.pivot_order not in PIVOT_ORDERS:
            raise ValueError(
                f"reduced window: pivot_order must be one of {PIVOT_ORDERS} (MUMPS ICNTL(7): "
                f"0 AMD, 2 AMF, 3 SCOTCH, 4 PORD, 5 METIS, 6 QAMD, 7 automatic), got "
                f"{self.pivot_order!r}"
            )
        system = self.planner.problem.system
        try:
            require_reducible(system)
        except ValueError as err:
            raise ValueError(f"{err}: use reduced='auto' or 'off'") from None
        Lx = system.layout.x
        nx = Lx.size
        self.arm_states = np.concatenate([np.arange(nx)[Lx["arm1"]], np.arange(nx)[Lx["arm2"]]])
        self.keep = np.setdiff1d(np.arange(nx), self.arm_states)
        # the effectors' roll-pitch-yaw rows, by their unit (unwrapped in time by expand)
        self._angles = np.array([j for j in self.arm_states if Lx.units[j] == "rad"])

    # ------------------------------------------------------------------ model
    @cached_property
    def lift(self) -> ca.Function:
        """``z (26) -> x (38)``: the reduced state with both effectors' poses from the
        contact geometry (as :func:`casroll.model.states.consistent_state`, in SX)."""
        system = self.planner.problem.system
        Lx = system.layout.x
        zr = ca.SX.sym("z", self.keep.size)
        parts = [None] * Lx.size
        for i, k in enumerate(self.keep):
            parts[int(k)] = zr[i]
        x = ca.vertcat(*[parts[i] if parts[i] is not None else 0 for i in range(Lx.size)])
        X2, R2 = x[Lx["X2"]], rot_rpy(x[Lx["Phi2"]])
        # contact k: the effector's chart point, the object's, the angle between the frames
        blocks = (("U1", "U2", "psi1"), ("U3", "U4", "psi2"))
        for k, (eff, (b_eff, b_obj, b_psi)) in enumerate(
            zip((system.effector1, system.effector2), blocks, strict=True)
        ):
            ue, uo, psi = x[Lx[b_eff]], x[Lx[b_obj]], x[Lx[b_psi]]
            so = system.obj.symbolic(uo[0], uo[1], closed_form=True)
            se = eff.symbolic(ue[0], ue[1], closed_form=True)
            Ra = R2 @ so["frame"] @ c2_R_c1(psi) @ se["frame"].T
            pa = X2 + R2 @ so["p"] - Ra @ se["p"]
            theta = arm_coordinates_sym(system.arms[k], pa, Ra)
            for i, j in enumerate(np.arange(Lx.size)[Lx[f"arm{k + 1}"]]):
                parts[int(j)] = theta[i]
        out = ca.vertcat(*parts)
        return ca.Function(f"{system.name}_lift", [zr], [out], ["z"], ["x"])

    @cached_property
    def _measured(self) -> DirectFunction | None:
        """``x (38) -> (lift(x[keep]), the four chart points' regularity data (15 each,
        :meth:`~casroll.model.geometry.Surface.check_regular`'s), |cos pitch| of the object
        and of both effectors)`` on numpy buffers; None unless both arms are free effectors
        (a JointArm's IK has limits of its own: ``consistent_state`` checks them)."""
        system = self.planner.problem.system
        if not all(isinstance(a, RigidEffector) for a in system.arms):
            return None
        Lx = system.layout.x
        x = ca.SX.sym("x", Lx.size)
        full = self.lift(x[self.keep.tolist()])
        charts = (
            (system.effector1, "U1"),
            (system.obj, "U2"),
            (system.effector2, "U3"),
            (system.obj, "U4"),
        )
        reg = [srf._check_fn(x[Lx[b]][0], x[Lx[b]][1]) for srf, b in charts]
        pitch = [ca.fabs(ca.cos(x[Lx["Phi2"]][1]))]
        pitch += [system.arms[k].singularity_measures(full[Lx[f"arm{k + 1}"]])[0] for k in (0, 1)]
        fn = ca.Function(
            f"{system.name}_lift_measured",
            [x],
            [ca.densify(full), ca.densify(ca.horzcat(*reg)), ca.densify(ca.vertcat(*pitch))],
            ["x"],
            ["x_lifted", "charts", "cos_pitch"],
        )
        return DirectFunction(fn)

    def lift_measured(self, x) -> np.ndarray | None:
        """The consistent state of a measured ``x`` (38, finite) by the lift: the object
        pose, the contact coordinates and the velocities as measured, the effector poses
        from the contact geometry -- :meth:`TwoArmSystem.consistent_state
        <casroll.model.system.TwoArmSystem.consistent_state>`'s state to round-off, in
        one call on numpy buffers -- or None where that function's checks (a regular chart
        at each contact point, no pitch at +-pi/2) do not hold with
        :data:`MEASURED_MARGIN` to spare, or the arms are not free effectors: the caller
        then takes ``consistent_state`` (its checks, its messages)."""
        f = self._measured
        if f is None:
            return None
        f.in_np[0][:] = x
        f.call()
        full, c, cp = f.out_np
        c = c.reshape(-1, 15)  # per chart point: p, x_u, x_v, vec(H), T (Surface._check_fn)
        if not (np.all(np.isfinite(full)) and np.all(np.isfinite(c))):
            return None
        xu, xv = c[:, 3:6], c[:, 6:9]
        nu, nv = np.linalg.norm(xu, axis=1), np.linalg.norm(xv, axis=1)
        area = np.linalg.norm(np.cross(xu, xv), axis=1)
        tol = MEASURED_MARGIN * SINGULAR_TOL
        scale = np.maximum(np.maximum(nu, nv), 1e-300)
        if not (
            np.all(nu > tol * scale)
            and np.all(nv > tol * scale)
            and np.all(area > tol * nu * nv)
            and np.all(cp > MEASURED_MARGIN * PITCH_LIMIT)
        ):
            return None
        return full.copy()

    @cached_property
    def point(self) -> ca.Function:
        """The planner's point function on the reduced state: ``(z, zp, lam, t, r, p) ->
        (res, L, g, tau)`` with ``z, zp`` (26) and the defects of the object and the
        contact coordinates only (the effectors' rows dropped)."""
        P = self.planner.point
        zr = ca.SX.sym("z", self.keep.size)
        zpr = ca.SX.sym("zp", self.keep.size)
        lam, t, r, p = (P.sx_in(i) for i in (2, 3, 4, 5))
        nx = P.size1_in(0)
        zp = ca.SX.zeros(nx, 1)
        zp[self.keep.tolist()] = zpr
        res, L, g, tau = P(self.lift(zr), zp, lam, t, r, p)
        Lx = self.planner.layout.x
        qU = np.arange(Lx["q"].start, Lx["U"].stop)  # the rows of res (planner.point)
        rows = [i for i, k in enumerate(qU) if k not in set(self.arm_states.tolist())]
        return ca.Function(
            f"{P.name()}_reduced",
            [zr, zpr, lam, t, r, p],
            [res[rows], L, g, tau],
            ["z", "zp", "lam", "t", "r", "p"],
            ["res", "L", "g", "tau"],
        )

    #: the window transcription's ``split_end_jacobian`` (the rows at the interval end
    #: differentiated apart); off here
    split_end_jacobian = False

    @cached_property
    def transcription(self) -> Transcription:
        full = self.planner.transcription
        return Transcription(
            self.point,
            full.N,
            full.collocation,
            full.parallelization,
            no_curvature_end=full.no_curvature_end,
            share_nodes=full.share_nodes,
            split_end_jacobian=self.split_end_jacobian,
        )

    # ------------------------------------------------------------------ index maps
    @cached_property
    def var_index(self) -> np.ndarray:
        """``V_reduced = V_full[var_index]``."""
        full, red = self.planner.transcription, self.transcription
        X, Xc, W = full.unpack(np.arange(full.n_var, dtype=float))
        return np.rint(red.pack(X[self.keep], Xc[self.keep], W)).astype(int)

    @cached_property
    def row_index(self) -> np.ndarray:
        """``g_reduced = g_full[row_index]``: every row but the effectors' defects."""
        full, red = self.planner.transcription, self.transcription
        nI, d, nres = full.n_g_interval, full.d, full.nres
        drop = set(self.arm_states.tolist())
        rows = []
        for k in range(full.N):
            base = k * nI
            for r in range(d):
                rows += [base + r * nres + i for i in range(nres) if i not in drop]
            rows += list(range(base + nres * d, base + nI))
        rows = np.asarray(rows, dtype=int)
        if rows.size != red.n_con:  # the two transcriptions' row layouts disagree
            raise RuntimeError(
                f"reduced window: {rows.size} rows mapped, the reduced NLP has {red.n_con}"
            )
        return rows

    def g_bounds(self, lbg, ubg) -> tuple[np.ndarray, np.ndarray]:
        """This NLP's row bounds from the full window's ``(lbg, ubg)``."""
        ig = self.row_index
        return np.asarray(lbg)[ig], np.asarray(ubg)[ig]

    # ------------------------------------------------------------------ NLP
    @cached_property
    def _built(self) -> tuple[dict, str]:
        pl = self.planner
        name = re.sub(r"\W", "_", f"{pl.problem.system.name}_plan_reduced")
        functions, mode, built = evaluated_blocks(
            self.transcription.blocks, name, pl.evaluation, pl.quiet, self.compile_flags
        )
        # The planner's read-out (the plan's torques, the reference) follows this NLP's
        # mode: its own full blocks need not be built (nor compiled) for it.
        pl.__dict__.setdefault("_evaluation_used", mode)
        pl.__dict__.setdefault("_compiled", built)  # the library (GraspPlanner.blocks')
        return self.transcription.nlp(pl.problem.T, pl.n_p, functions), mode

    @property
    def evaluation_used(self) -> str:
        return self._built[1]

    def _solver(self, warm: bool) -> tuple[ca.Function, float]:
        tic = time.perf_counter()
        nlp = self._built[0]
        cb = self.warm_callback if warm else self.cold_callback
        opts = self.planner._options(warm, cb, nlp["derivatives"])
        if "mumps_pivot_order" not in self.planner.ipopt_options:  # the user's wins
            opts["ipopt"]["mumps_pivot_order"] = self.pivot_order
        name = f"{self.planner.problem.name}_reduced_{'warm' if warm else 'cold'}"
        return checks.nlpsol(name, nlp["nlp"], opts), time.perf_counter() - tic

    @cached_property
    def solver(self) -> tuple[ca.Function, float]:
        """``(nlpsol, setup time [s])`` for cold starts."""
        return self._solver(False)

    @cached_property
    def warm_solver(self) -> tuple[ca.Function, float]:
        """Same NLP with the planner's warm-start settings."""
        return self._solver(True)

    @cached_property
    def _g(self) -> ca.Function:
        nlp = self._built[0]["nlp"]
        return ca.Function("window_g_reduced", [nlp["x"], nlp["p"]], [nlp["g"]])

    @cached_property
    def _g_direct(self) -> DirectFunction:
        """:attr:`_g` on numpy buffers (the plan check's rows)."""
        return DirectFunction(self._g)

    @cached_property
    def _check_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The plan check's row bounds: the planner's rows of this NLP (constant)."""
        return tuple(b[self.row_index] for b in self.planner._g_bounds)

    def use_newton(self, mu: float, tol: float, max_iter: int) -> WindowNewton:
        """Warm solves by :class:`~ocp.window_newton.WindowNewton` on this NLP's derivatives
        (barrier parameter ``mu``, the stop's row tolerance ``tol``, ``max_iter`` steps),
        IPOPT's warm solve as the fallback; returns it (:attr:`newton`)."""
        self.newton = WindowNewton(self._built[0]["derivatives"], mu, tol, max_iter, self._g)
        return self.newton

    def setup(self, lbx=None, ubx=None) -> float:
        """Build (or load) the compiled blocks and both solvers now [s]; with the full
        window's variable bounds ``lbx``, ``ubx`` (which variables are fixed) also the
        Newton steps' KKT pattern and its symbolic factorisation (:attr:`newton`)."""
        tic = time.perf_counter()
        self.solver, self.warm_solver, self._g, self._lift_points, self._g_direct  # noqa: B018
        self._measured  # noqa: B018
        if self.newton is not None:
            self.newton.setup()
            if lbx is not None:
                iv = self.var_index
                self.newton.prepare(np.asarray(lbx)[iv] == np.asarray(ubx)[iv])
        return time.perf_counter() - tic

    # ------------------------------------------------------------------ solve
    def solve(self, args: dict, warm: bool) -> ReducedSolve:
        """Solve the window from the full window's solver arguments ``args`` (bounds,
        parameters, initial point and, warm, multipliers)."""
        iv, ig = self.var_index, self.row_index
        red = {"p": args["p"], "lbx": args["lbx"][iv], "ubx": args["ubx"][iv]}
        red["lbg"], red["ubg"] = args["lbg"][ig], args["ubg"][ig]
        red["x0"] = args["x0"][iv]
        if warm:
            red["lam_x0"], red["lam_g0"] = args["lam_x0"][iv], args["lam_g0"][ig]
        S = (self.warm_solver if warm else self.solver)[0]
        tic = time.perf_counter()
        sol, stats = None, None
        if warm and self.newton is not None:
            res = self.newton.solve(**red)
            if res.passed:
                sol = {"x": res.x, "lam_x": res.lam_x, "lam_g": res.lam_g, "f": res.f}
                stats = {"return_status": NEWTON_STATUS, "iter_count": res.iterations}
            else:
                fallback = f"Newton steps: {res.reason}; IPOPT from the same start"
        if sol is None:
            sol = S(**red)
            stats = S.stats()
            if warm and self.newton is not None:
                stats = {**stats, "newton_fallback": fallback}
        solve_s = time.perf_counter() - tic
        V = np.array(sol["x"]).ravel()
        x_init = args["lbx"][: self.lift.size1_out(0)]  # node 0 (fixed): V starts with X_0
        full = {
            "x": self.expand(V, x_init),
            "lam_x": self._scatter(np.array(sol["lam_x"]).ravel(), iv, args["lbx"].size),
            "lam_g": self._scatter(np.array(sol["lam_g"]).ravel(), ig, args["lbg"].size),
            "f": sol["f"],
        }
        return ReducedSolve(full, stats, solve_s)

    @staticmethod
    def _scatter(values, index, n) -> np.ndarray:
        out = np.zeros(n)
        out[index] = values
        return out

    @cached_property
    def lift_map(self) -> ca.Function:
        """:attr:`lift` mapped over every node and collocation point of the window."""
        tr = self.transcription
        return self.lift.map(tr.n_nodes + tr.N * tr.d)

    @cached_property
    def _contact_residuals(self) -> ca.Function:
        """``TwoArmSystem.residuals`` (gap, normal, psi) over the points of :attr:`lift_map`."""
        R = self.planner.problem.system.residuals
        x = ca.SX.sym("x", R.size1_in(0))
        gap, normal, psi = R(x)[:3]
        tr = self.transcription
        F = ca.Function("contact", [x], [ca.vertcat(gap, normal, psi)])
        return F.map(tr.n_nodes + tr.N * tr.d)

    @cached_property
    def _lift_points(self) -> DirectFunction:
        """:attr:`lift_map` and :attr:`_contact_residuals` of its output in one Function,
        on numpy buffers: ``Zr (26, points) -> (Z (38, points), residuals)``."""
        tr = self.transcription
        n = tr.n_nodes + tr.N * tr.d
        zr = ca.SX.sym("z", self.keep.size, n)
        Z = self.lift_map(zr)
        F = ca.Function(
            "lift_points", [zr], [ca.densify(Z), ca.densify(self._contact_residuals(Z))]
        )
        return DirectFunction(F)

    @cached_property
    def _time_order(self) -> np.ndarray:
        """The points of :attr:`lift_map` (the nodes -- only ``X_0`` when shared -- then
        the collocation points) in time order."""
        red = self.transcription
        return np.argsort(np.concatenate([red.t_nodes(1.0)[: red.n_nodes], red.t_colloc(1.0)]))

    def expand(self, V, x_init) -> np.ndarray:
        """The full window's decision vector of a reduced one ``V``: the effector poses
        lifted at every node and collocation point, their angles unwrapped in time from
        the window's initial state ``x_init`` (38). RuntimeError if the lifted initial
        poses do not match ``x_init`` (an inconsistent initial state)."""
        red, full = self.transcription, self.planner.transcription
        X, Xc, W = red.unpack(V)
        n0 = red.n_nodes
        f = self._lift_points
        npts = n0 + Xc.shape[1]
        zin = f.in_np[0].reshape(npts, -1)  # column-major (26, points)
        zin[:n0] = X[:, :n0].T
        zin[n0:] = Xc.T
        f.call()
        Z = f.out_np[0].reshape(npts, -1).T.copy()
        x_init = np.asarray(x_init, float)
        ang = self._angles
        diff = Z[self.arm_states, 0] - x_init[self.arm_states]
        is_angle = np.isin(self.arm_states, ang)
        diff[is_angle] = (diff[is_angle] + math.pi) % (2 * math.pi) - math.pi
        if not np.all(np.abs(diff) <= LIFT_TOL):
            i = int(np.argmax(np.abs(diff)))
            raise RuntimeError(
                f"reduced window: the effector pose lifted from the initial state differs "
                f"from the state's own by {abs(diff[i]):.3g} in entry "
                f"{int(self.arm_states[i])}: the initial state is not consistent"
            )
        worst = float(np.abs(f.out_np[1]).max())
        if not worst <= CONTACT_TOL:
            raise RuntimeError(
                f"reduced window: a lifted state misses its contacts by {worst:.3g} "
                f"(TwoArmSystem.residuals; > {CONTACT_TOL:g}): the lift is wrong here"
            )
        order = self._time_order
        seq = np.vstack([x_init[ang], Z[ang][:, order].T])
        Z[np.ix_(ang, order)] = np.unwrap(seq, axis=0)[1:].T
        return full.pack(Z[:, :n0], Z[:, n0:], W)  # shared nodes: the collocation values

    def check(self, V, lbx, ubx, p, feas_tol: float) -> tuple[str, float] | None:
        """The plan check of a reduced solution ``V`` (with its bounds and parameters
        ``p``): None if every row of the reduced NLP and every variable bound holds to
        ``feas_tol``, else the worst ``(name, violation)`` (rows named as the full window's,
        :meth:`~ocp.solve.GraspPlanner.constraint_name`; variables by their full-window
        index)."""
        pl = self.planner
        V = np.asarray(V, float)
        if not np.all(np.isfinite(V)):
            return ("a finite solution", math.inf)
        f = self._g_direct
        f.in_np[0][:] = V
        f.in_np[1][:] = p
        f.call()
        g = f.out_np[0]
        lbg, ubg = self._check_bounds
        return pl.worst_violation(
            g, lbg, ubg, V, lbx, ubx, feas_tol, rows=self.row_index, variables=self.var_index
        )
