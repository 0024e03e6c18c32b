"""A planner for K contacts: the least internal force along the motion, every cone.

Trapezoidal collocation over a :class:`~casroll.model.multi.MultiContactSystem` with the
contact forces as algebraic variables: at ``N + 1`` nodes the state ``x_k = [q, U,
nu]``, the accelerations ``u_k = nu'`` and the forces ``lambda_k`` (4K); the defects
``x_{k+1} - x_k - h/2 (f_k + f_{k+1}) = 0`` of ``f = [S1 nu, S2 nu, u]`` (the rolling
kinematics exactly as the system's); and at every node

* the object's Newton-Euler with the K contact forces, ``A_obj^T lambda = -a_obj(x, u)``
  (the object rows of the constrained dynamics: the effectors' inputs that realise the
  motion then follow, ``tau_k = E_k^-1 (a + A^T lambda)_k``, as in the K-contact law);
* every contact inside its circular design cone, ``|Ft| <= mu_d fn`` (written as
  ``mu_d^2 fn^2 - |Ft|^2 >= 0`` with ``fn >= fn_min``), ``mu_d = cone_margin mu_k``;
* no normal moment (``Mz = 0``: point contacts, as the law's distribution).

The cost is the law's internal force, ``int |lambda|^2 dt`` (trapezoidal rule), plus
``smooth int |u|^2 dt``. The start is the given state, the end the object's goal pose
with every velocity zero; the object's path and the contact points in between are free.
IPOPT solves it (exact Hessian), started from a guess (e.g. a run of the K-contact law,
:func:`guess_from_run`). Given the motion, the forces at each node are then the
pointwise least-norm distribution with the exact cone (the internal forces change no
motion): what the tests check against :class:`~casroll.control.multi_force.InternalForceQP`.

The result (:class:`MultiPlan`) carries the nodes' states, accelerations and forces, and
:meth:`MultiPlan.reference` gives a tracker's reference through the plan's outputs
(cubic Hermite splines of ``y`` and ``y'`` at the nodes), so that
:class:`~casroll.control.multi_law.MultiTracker` can track the plan.
"""

from __future__ import annotations

import contextlib
import io
import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from casroll.control.multi_law import MultiTracker
from casroll.model.multi import MultiContactSystem, lambda_vector
from casroll.sim.multi_sim import MultiSimResult

__all__ = ["MultiPlan", "MultiPlanError", "guess_from_run", "plan_multi"]


class MultiPlanError(RuntimeError):
    """The K-contact planner did not find a plan (IPOPT's status in the message)."""


@dataclass(frozen=True)
class MultiPlan:
    """A K-contact plan on ``N + 1`` nodes: ``t`` (N + 1), ``x`` (N + 1, nx), ``u`` (N +
    1, nnu) the accelerations ``nu'``, ``lam`` (N + 1, 4K) the contact forces, ``cost``
    the internal-force cost [N^2 s], ``stats`` IPOPT's."""

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    lam: np.ndarray
    cost: float
    stats: dict = field(default_factory=dict)

    def outputs(self, tracker: MultiTracker) -> tuple[np.ndarray, np.ndarray]:
        """``(y, ydot)`` of ``tracker``'s output at the nodes."""
        ys, yds = [], []
        for x in self.x:
            y, yd = tracker.output_fn(x)
            ys.append(np.array(y, float).ravel())
            yds.append(np.array(yd, float).ravel())
        return np.array(ys), np.array(yds)

    def reference(self, tracker: MultiTracker) -> ca.Function:
        """``t -> (yd, yd_dot, yd_ddot)``: piecewise cubic Hermite of the plan's outputs
        and their rates at the nodes (``C^1``; ``yd_ddot`` piecewise linear), held at the
        last node for ``t`` past it."""
        y, yd = self.outputs(tracker)
        t = ca.SX.sym("t")
        tk = self.t
        ny = y.shape[1]
        out = [ca.DM(y[-1]), ca.DM.zeros(ny), ca.DM.zeros(ny)]
        for k in range(len(tk) - 2, -1, -1):
            h = tk[k + 1] - tk[k]
            s = (t - tk[k]) / h
            p0, p1, m0, m1 = (ca.DM(v) for v in (y[k], y[k + 1], h * yd[k], h * yd[k + 1]))
            h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
            h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
            pos = h00 * p0 + h10 * m0 + h01 * p1 + h11 * m1
            vel = ca.jacobian(pos, t)
            acc = ca.jacobian(vel, t)
            inside = t < tk[k + 1]
            out = [ca.if_else(inside, a, b) for a, b in zip((pos, vel, acc), out, strict=True)]
        return ca.Function("multi_plan_reference", [t], out, ["t"], ["yd", "yd_dot", "yd_ddot"])


def guess_from_run(run: MultiSimResult, t_nodes, system: MultiContactSystem) -> tuple:
    """``(x (N + 1, nx), u (N + 1, nnu), lam (N + 1, 4K))`` at ``t_nodes`` from a K-contact
    law's run of ``system``: the nearest kept states, ``nu'`` by differences of the kept
    ``nu`` and the law's forces."""
    idx = [int(np.argmin(np.abs(run.t - t))) for t in np.asarray(t_nodes, float)]
    nu = run.x[:, system.layout.x["nu"]]
    nud = np.gradient(nu, run.t, axis=0)
    return run.x[idx], nud[idx], run.lam[idx]


def plan_multi(
    system: MultiContactSystem,
    x0,
    X2_goal,
    Phi2_goal,
    duration: float,
    N: int = 20,
    guess: tuple | None = None,
    fn_min: float = 0.5,
    cone_margin: float = 0.9,
    smooth: float = 1e-4,
    max_iter: int = 300,
    tol: float = 1e-8,
    print_level: int = 0,
) -> MultiPlan:
    """Plan the K-contact motion from ``x0`` to the object pose ``(X2_goal, Phi2_goal)``
    in ``duration`` [s] on ``N`` intervals (module docstring).

    Raises
    ------
    ValueError
        An inconsistent ``x0`` (:meth:`MultiContactSystem.check_state`), a bad argument.
    MultiPlanError
        IPOPT did not converge (its status named).
    """
    L = system.layout
    x0 = np.asarray(x0, float).ravel()
    system.check_state(x0)
    if isinstance(N, bool) or not isinstance(N, int) or N < 2:
        raise ValueError(f"plan_multi: N must be an integer >= 2, got {N!r}")
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"plan_multi: duration must be a finite number > 0 [s], got {duration!r}")
    if not (math.isfinite(fn_min) and fn_min >= 0 and 0 < cone_margin <= 1):
        raise ValueError(
            f"plan_multi: need fn_min >= 0 and 0 < cone_margin <= 1, got {fn_min!r}, "
            f"{cone_margin!r}"
        )
    K, h = system.K, duration / N
    nx = L.nx
    lam_v = lambda_vector(K)
    mu_d = [cone_margin * m for m in system.mu]
    # one node: the kinematics and nu' = u, the object's Newton-Euler with the forces
    # lam (algebraic), the cone rows
    s_, kin = system.sym, system.kinematics
    x, u, lam = s_.x, ca.SX.sym("u", L.nnu), ca.SX.sym("lam", 4 * K)
    xdot = ca.vertcat(kin.qdot, kin.Udot, u)
    qdd = ca.jtimes(kin.qdot, x, xdot)
    obj = L.q["object"]
    _, P2 = system.object_pose(s_.q)
    _, P2d = system.object_pose(kin.qdot)
    X2dd, P2dd = system.object_pose(qdd)
    a_obj = system.obj_body.newton_euler(P2, P2d, X2dd, P2dd, system.gravity)
    ne = kin.A[:, obj].T @ lam + a_obj  # A_obj^T lam = -a_obj
    g = []
    for k in range(K):
        ft, fn = lam[lam_v[f"Ft{k + 1}"]], -lam[lam_v.index(f"F{k + 1}z")]
        g += [mu_d[k] ** 2 * fn**2 - ca.sumsqr(ft), fn - fn_min, lam[lam_v.index(f"M{k + 1}z")]]
    node = ca.Function("multi_plan_node", [x, u, lam], [xdot, ne, ca.vertcat(*g)])
    nodes = node.map(N + 1)
    X = ca.MX.sym("X", nx, N + 1)
    T = ca.MX.sym("U", L.nnu, N + 1)
    LAM = ca.MX.sym("LAM", 4 * K, N + 1)
    XD, NE, G = nodes(X, T, LAM)
    wq = np.full(N + 1, h)
    wq[[0, N]] = 0.5 * h  # the trapezoidal rule
    cost = ca.sum2(ca.sum1(LAM**2) * ca.DM(wq).T)
    if smooth > 0:
        cost = cost + smooth * ca.sum2(ca.sum1(T**2) * ca.DM(wq).T)
    obj_rows = [L.x.index(n) for n in ("x2", "y2", "z2", "roll2", "pitch2", "yaw2")]
    nu_rows = list(range(L.x["nu"].start, L.x["nu"].stop))
    cons, lbg, ubg = [], [], []

    def add(e, lo, hi):
        e = ca.vec(e)
        cons.append(e)
        lbg.append(np.broadcast_to(lo, e.shape[0]).astype(float))
        ubg.append(np.broadcast_to(hi, e.shape[0]).astype(float))

    add(X[:, 0] - x0, 0.0, 0.0)  # index-ok: node 0 (columns are nodes)
    defect = X[:, 1:] - X[:, :N] - 0.5 * h * (XD[:, 1:] + XD[:, :N])  # index-ok: nodes
    add(defect, 0.0, 0.0)  # the trapezoidal rule
    goal = np.r_[np.asarray(X2_goal, float).ravel(), np.asarray(Phi2_goal, float).ravel()]
    add(X[obj_rows, N] - goal, 0.0, 0.0)
    add(X[nu_rows, N], 0.0, 0.0)
    lo = np.tile(np.r_[0.0, 0.0, 0.0], K)
    hi = np.tile(np.r_[np.inf, np.inf, 0.0], K)
    add(G, np.tile(lo, N + 1), np.tile(hi, N + 1))
    add(NE, 0.0, 0.0)
    V = ca.vertcat(ca.vec(X), ca.vec(T), ca.vec(LAM))
    lbx = np.full(V.shape[0], -np.inf)
    ubx = np.full(V.shape[0], np.inf)
    nlp = {"x": V, "f": cost, "g": ca.vertcat(*cons)}
    opts = {
        "ipopt": {
            "max_iter": max_iter,
            "tol": tol,
            "print_level": print_level,
            "mu_strategy": "adaptive",
        },
        "print_time": False,
    }
    with contextlib.redirect_stdout(io.StringIO()):
        solver = ca.nlpsol("multi_plan", "ipopt", nlp, opts)
    nnu = L.nnu
    if guess is None:
        guess = (
            np.repeat(x0[None, :], N + 1, axis=0),
            np.zeros((N + 1, nnu)),
            np.zeros((N + 1, 4 * K)),
        )
    Xg, Ug, Lg = (np.asarray(v, float) for v in guess)
    if Xg.shape != (N + 1, nx) or Ug.shape != (N + 1, nnu) or Lg.shape != (N + 1, 4 * K):
        raise ValueError(
            f"plan_multi: guess must be x ({N + 1}, {nx}), u ({N + 1}, {nnu}) and lam "
            f"({N + 1}, {4 * K}), got {Xg.shape}, {Ug.shape} and {Lg.shape}"
        )
    v0 = np.r_[Xg.ravel(), Ug.ravel(), Lg.ravel()]
    c0, w0 = time.process_time(), time.perf_counter()
    with contextlib.nullcontext() if print_level else contextlib.redirect_stdout(io.StringIO()):
        sol = solver(x0=v0, lbx=lbx, ubx=ubx, lbg=np.concatenate(lbg), ubg=np.concatenate(ubg))
    st = solver.stats()
    status = st.get("return_status", "?")
    if not st.get("success", False):
        raise MultiPlanError(
            f"plan_multi: IPOPT did not find a plan ({status}, {st.get('iter_count')} "
            "iterations); give a guess (guess_from_run), more intervals or a longer duration"
        )
    v = np.array(sol["x"], float).ravel()
    Xs = v[: nx * (N + 1)].reshape(nx, N + 1, order="F").T
    n1 = nx * (N + 1)
    Us = v[n1 : n1 + nnu * (N + 1)].reshape(N + 1, nnu)
    lam_s = v[n1 + nnu * (N + 1) :].reshape(N + 1, 4 * K)
    return MultiPlan(
        t=np.linspace(0.0, duration, N + 1),
        x=Xs,
        u=Us,
        lam=lam_s,
        cost=float(np.sum(lam_s**2, axis=1) @ wq),
        stats={
            "status": status,
            "iterations": int(st.get("iter_count", -1)),
            "cpu_s": time.process_time() - c0,
            "wall_s": time.perf_counter() - w0,
        },
    )
