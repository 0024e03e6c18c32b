"""Initial guesses for the planner's NLP: default, from a plan, from a simulation.

All return the primal decision vector ``V`` of a :class:`~ocp.collocation.Transcription`
with ``nx`` states ``z = [q, U, nu]`` (``system.layout.x``) and ``nw = 8`` contact forces
per collocation point (layout in :mod:`ocp.collocation`).
"""

from __future__ import annotations

import numpy as np

from casroll.model.layout import LAMBDA
from casroll.sim.simulator import SimResult

from .collocation import Transcription
from .plan import Plan
from .problem import GraspPlanProblem

__all__ = ["default_guess", "from_plan", "from_simulation"]

#: Contact forces per collocation point.
NW = LAMBDA.size


def _pose_rate(pb: GraspPlanProblem, t: float, eps: float = 1e-6):
    """Object pose (6,) and its rate (6,) at ``t`` (central difference of the path)."""
    if pb.object_path is None:
        return np.concatenate([pb.X2_0, pb.Phi2_0]), np.zeros(6)
    if hasattr(pb.object_path, "derivatives"):
        pose, rate, _ = pb.object_path.derivatives(t)
        return np.asarray(pose, float), np.asarray(rate, float)
    lo, hi = max(t - eps, 0.0), t + eps
    rate = (np.asarray(pb.object_path(hi)) - np.asarray(pb.object_path(lo))) / (hi - lo)
    return np.asarray(pb.object_path(t), float), rate


def default_guess(pb: GraspPlanProblem, tr: Transcription) -> np.ndarray:
    """Consistent states moving with the object path with the contacts held where they
    start (``U`` constant, effectors carried along), and equal pure normal forces
    ``1.05 max(fn_min, W / (2 mu))`` (what a friction-only hold at the equator needs)."""
    L = pb.system.layout
    U = np.asarray(pb.U0)
    guess = None

    def states(times):
        nonlocal guess
        out = np.empty((L.nx, len(times)))
        for i, t in enumerate(times):
            pose, rate = _pose_rate(pb, float(t))
            nu = np.zeros(L.nnu)
            nu[L.nu["object_d"]] = rate
            X2, P2 = pose[L.pose["X2"]], pose[L.pose["Phi2"]]
            out[:, i] = pb.system.consistent_state(
                X2, P2, U[L.U["contact1"]], U[L.U["contact2"]], nu, guess
            )
            guess = (out[L.x["arm1"], i], out[L.x["arm2"], i])  # IK continuation
        return out

    X, Xc = states(tr.t_nodes(pb.T)), states(tr.t_colloc(pb.T))
    W = np.zeros((NW, tr.N * tr.d))
    W[LAMBDA.indices(("F1z", "F2z")), :] = -1.05 * max(pb.fn_min, pb.weight / (2 * pb.mu))
    return tr.pack(X, Xc, W)


def from_plan(pb: GraspPlanProblem, tr: Transcription, plan: Plan) -> np.ndarray:
    """Evaluate ``plan`` (any grid, scheme or degree) at this grid's nodes and points."""
    tn, tc = tr.t_nodes(pb.T), tr.t_colloc(pb.T)
    X = plan.state(np.clip(tn, 0, plan.T)).T
    Xc = plan.state(np.clip(tc, 0, plan.T)).T
    return tr.pack(X, Xc, plan.forces(np.clip(tc, 0, plan.T)).T)


def from_simulation(pb: GraspPlanProblem, tr: Transcription, sim: SimResult) -> np.ndarray:
    """Interpolate a simulated trajectory (states and contact forces) linearly in time;
    the first node is the problem's initial state."""
    t = np.asarray(sim.t, float)

    def interp(arr, times):
        return np.stack([np.interp(times, t, arr[:, i]) for i in range(arr.shape[1])])

    tn, tc = tr.t_nodes(pb.T), tr.t_colloc(pb.T)
    X, Xc = interp(sim.x, tn), interp(sim.x, tc)
    X[:, 0] = pb.initial_state
    return tr.pack(X, Xc, interp(sim.lam, tc))
