"""The bounds, parameters and default guess of :class:`~ocp.solve.GraspPlanner`'s NLP.

:class:`NlpBounds` is a base class of :class:`~ocp.solve.GraspPlanner`: constraint bounds
(``_g_bounds``), variable bounds (``_x_bounds``: the initial state, the goal, the object
path, ``fn >= fn_min``, the contact coordinates' bounds; see :mod:`ocp.solve`), the NLP
parameters (:meth:`NlpBounds.parameters`) and the default primal guess
(:meth:`NlpBounds.initial_guess`), each built once per planner and reused by every solve
and re-plan. It reads the planner's ``problem``, ``transcription``, ``layout`` and
``_path_rows``.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from casroll.model.layout import LAMBDA

from . import guess
from .terms import single_time_rows, term_bounds

__all__ = ["NlpBounds"]


class NlpBounds:
    """Bounds, parameters and guess of the planner's NLP (module docstring)."""

    @cached_property
    def _g_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        tr = self.transcription
        rows = self._path_rows
        lo_p, hi_p = np.zeros(len(rows)), np.zeros(len(rows))
        hi_p[["cone" in name for name in rows]] = np.inf
        lo_u, hi_u = term_bounds(self.problem)  # the user's constraints: the last rows
        if lo_u.size:
            lo_p[-lo_u.size :], hi_p[-hi_u.size :] = lo_u, hi_u
        tm = np.ones(self.layout.ntau)  # g_end = tau / tau_max
        n_eq = tr.nres * tr.d + (0 if tr.shared else tr.nx)  # defects and continuity
        lo_i = np.concatenate([np.zeros(n_eq), np.tile(lo_p, tr.d), -tm])
        hi_i = np.concatenate([np.zeros(n_eq), np.tile(hi_p, tr.d), tm])
        _, lo_s, hi_s = single_time_rows(self.problem, tr)  # rows at one time, last
        return (
            np.concatenate([np.tile(lo_i, tr.N), lo_s]),
            np.concatenate([np.tile(hi_i, tr.N), hi_s]),
        )

    def _x_bounds(self, initial_state=None) -> tuple[np.ndarray, np.ndarray]:
        """``(lbx, ubx)``; ``initial_state`` (38,) replaces the problem's (fixed) one."""
        lo, hi = self._x_bounds_base
        if initial_state is None:
            return lo, hi
        lo, hi = lo.copy(), hi.copy()
        nx = self.layout.nx
        lo[:nx] = hi[:nx] = initial_state  # X[:, 0] leads the decision vector
        return lo, hi

    @cached_property
    def _x_bounds_base(self) -> tuple[np.ndarray, np.ndarray]:
        pb, tr, Lx = self.problem, self.transcription, self.layout.x
        N, K = tr.N, tr.N * tr.d
        lo_z, hi_z = np.full(Lx.size, -np.inf), np.full(Lx.size, np.inf)
        uL, uH = pb.U_bounds()
        lo_z[Lx["U"]], hi_z[Lx["U"]] = uL, uH
        LX, HX = np.tile(lo_z[:, None], (1, N + 1)), np.tile(hi_z[:, None], (1, N + 1))
        LXc, HXc = np.tile(lo_z[:, None], (1, K)), np.tile(hi_z[:, None], (1, K))
        x0 = pb.initial_state
        LX[:, 0] = HX[:, 0] = x0
        if pb.final_rest:
            # With an object path the object's rates follow from it (a path that ends at
            # rest stops the object): fixing them too would duplicate those equations.
            nu = Lx["nu"]
            rest = slice(Lx["object_d"].stop, nu.stop) if pb.object_path is not None else nu
            LX[rest, N] = HX[rest, N] = 0.0
        if pb.object_path is None and pb.goal_pose is not None:
            LX[Lx["object"], N] = HX[Lx["object"], N] = pb.goal_pose
        if pb.object_path is not None:
            # The path fixes the object pose (module docstring). Radau: at every point (the
            # nodes are the last points, or follow them by continuity); Legendre: at the
            # first d - 1 points and at the interval ends.
            at_end = abs(tr.collocation.points[-1] - 1.0) < 1e-14
            fixed = np.ones(K, dtype=bool)
            if not at_end:
                fixed[tr.d - 1 :: tr.d] = False
                ends = pb.path_samples(tr.t_nodes(pb.T)[1:])
                LX[Lx["object"], 1:] = HX[Lx["object"], 1:] = ends
            pose = pb.path_samples(tr.t_colloc(pb.T)[fixed])
            LXc[Lx["object"], fixed] = HXc[Lx["object"], fixed] = pose
        if pb.goal_contacts is not None:
            idx = Lx.indices(("u2", "v2", "u4", "v4"))
            LX[idx, N] = HX[idx, N] = pb.goal_contacts
        LW, HW = np.full((LAMBDA.size, K), -np.inf), np.full((LAMBDA.size, K), np.inf)
        HW[LAMBDA.indices(("F1z", "F2z")), :] = -pb.fn_min  # fn = -Fz >= fn_min
        return tr.pack(LX, LXc, LW, merge="max"), tr.pack(HX, HXc, HW, merge="min")

    def parameters(self) -> np.ndarray:
        """The NLP parameter vector ``P`` (see the module docstring)."""
        return self._parameters.copy()

    @cached_property
    def _parameters(self) -> np.ndarray:
        pb, w = self.problem, self.problem.weights
        head = [pb.mu, w.force, w.moment, w.turn]
        return np.concatenate([head, w.accel_for(self.layout.nnu), self.model.theta])

    # ------------------------------------------------------------------ guesses
    def initial_guess(self) -> np.ndarray:
        """Default primal guess (:func:`ocp.guess.default_guess`)."""
        return self._default_guess.copy()

    @cached_property
    def _default_guess(self) -> np.ndarray:
        # 0.3-0.7 s (162 consistent states from the charts, in Python): built once.
        return guess.default_guess(self.problem, self.transcription)
