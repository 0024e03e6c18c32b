"""The controller's Function set: what is generated for a :class:`~casroll.control.law.Tracker`.

For a tracker (``model = "<system>_out<output>"``, e.g. ``paper_outI``),
:func:`controller_functions` collects these named ``casadi.Function``, by source group:

=========================  =====================================================================
``<model>_law``            ``(x[38], yd, yd_dot, yd_ddot [10 each], params[22])
                           -> (tau[12], lambda[8], cone_ok)``: the tracker's control law
``<model>_closed_loop``    same inputs ``-> xdot[38]``
``<model>_rk4_step``       ``(x, r0, r1, r2 [30 each], params) -> x_next``: one RK4 step of
                           ``dt`` (``r = [yd; yd'; yd'']`` at ``t, t + dt/2, t + dt``), the
                           formula of :meth:`~casroll.sim.simulator.Simulator.rk4_step`
``<model>_rollout``        ``(x0, R0, R1, R2 [30 x N each], params[22]) -> X[38 x N]``: ``N``
                           closed-loop RK4 steps (a ``mapaccum``), a whole simulation in C
``<system>_f``, ``_g``,    the system's drift, input matrix and contact forces
``_contact_forces``
=========================  =====================================================================

(groups ``control``: law, closed loop, RK4 step, rollout; ``dynamics``: f, g; ``forces``:
contact forces.) The law is that of ``Tracker(..., lean=True)``: the same law as the
reference formulation to round-off with 7.9k instead of 39k SX instructions (see
``casroll.control.law``). Its *least-bad squeeze* fallback (a 40-step golden-section search,
3.2k instructions, needed only when no squeeze fits both friction cones) is a
``Function.conditional`` in the generated code: evaluated only when ``cone_ok = 0``. The
compiled law is bitwise the SX Function ``Tracker(..., lean=True).law`` (same operations
in the same order).
"""

from __future__ import annotations

import casadi as ca

from casroll.base.defaults import DEFAULTS
from casroll.codegen.plant import TWIST_RATES, twist_state_rates, twist_terms
from casroll.codegen.rollouts import rk4_step_function, rollout_function
from casroll.control.law import OUTPUT_I, Tracker
from casroll.control.squeeze import least_bad_squeeze
from casroll.model.symbolic import reduced_solve, spd_solve
from casroll.model.system import TwoArmSystem, paper_system

__all__ = [
    "DEFAULT_DT",
    "DEFAULT_STEPS",
    "GROUPS",
    "NAMES_IN",
    "controller_functions",
    "cse_copy",
    "cse_function",
    "default_tracker",
    "forward_dynamics",
    "law_functions",
    "lean_tracker",
    "model_definition",
    "model_name",
]

#: The source groups of the controller, in order.
GROUPS = ("control", "dynamics", "forces")
#: The committed model: 3 s at 1 kHz (the simulation defaults of casroll.base.defaults).
DEFAULT_DT = DEFAULTS["simulate"]["dt"]
#: Steps of the committed model's rollout (``T / dt``).
DEFAULT_STEPS = round(DEFAULTS["simulate"]["T"] / DEFAULT_DT)
#: Input names of the law and the closed loop.
NAMES_IN = ["x", "yd", "yd_dot", "yd_ddot", "params"]
_NAMES_IN = NAMES_IN


def model_name(tracker: Tracker) -> str:
    """``"<system>_out<output>"``: the prefix of the controller's Functions and files."""
    return f"{tracker.system.name}_out{tracker.output.name}"


def default_tracker() -> Tracker:
    """The committed model: the paper's set-up (:func:`paper_system`), output I, lean law."""
    return Tracker(paper_system(), OUTPUT_I, lean=True)


def lean_tracker(tracker: Tracker) -> Tracker:
    """``tracker`` if it uses the lean formulation, else the same tracker with it."""
    if tracker.lean:
        return tracker
    return Tracker(tracker.system, tracker.output, tracker.cond_warn, tracker.cond_max, lean=True)


def cse_function(name: str, ins, outs, names_in=None, names_out=None) -> ca.Function:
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
    core = cse_function(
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


def law_functions(tracker: Tracker) -> tuple[ca.Function, ca.Function]:
    """``(<model>_law, <model>_closed_loop)``: the lean law and closed loop as MX Functions.

    Each calls a common-subexpression-eliminated SX core and, only when ``cone_ok == 0``,
    the least-bad squeeze (a ``Function.conditional``); values bitwise those of the SX
    ``tracker.law`` and ``tracker.closed_loop`` of the lean formulation.
    """
    tr = lean_tracker(tracker)
    m, L = model_name(tr), tr.lean_terms
    mx, (tau, lam), ok = _squeeze_affine(tr, "law", [(L.tau_a, L.t_s), (L.lam_a, L.e_s)])
    law = ca.Function(f"{m}_law", mx, [tau, lam, ok], _NAMES_IN, ["tau", "lambda", "cone_ok"])
    mx, (qd, Ud, nud), _ = _squeeze_affine(
        tr, "closed_loop", [(L.qdot, None), (L.Udot, None), (L.n_a, L.n_s)]
    )
    cl = ca.Function(f"{m}_closed_loop", mx, [ca.vertcat(qd, Ud, nud)], _NAMES_IN, ["xdot"])
    return law, cl


def forward_dynamics(system: TwoArmSystem, twist_rates: str = "analytic") -> ca.Function:
    """``(x, tau) -> xdot``: the system's motion under given torques, lean (``<system>_fd``).

    The same dynamics as :attr:`TwoArmSystem.xdot` (equal to round-off; the tests hold it
    to 1e-12) evaluated as the lean law's closed loop does: ``nu' = (S1^T M S1)^-1 S1^T
    (E tau - a0)`` with ``a0 = M S1' nu + V + G`` by Newton-Euler (the inverse dynamics at
    ``nu' = 0``) and a nnu x nnu Cholesky factor, instead of an LU solve of ``Meff`` with the
    Lagrangian terms. With free effectors the whole state rate in twist coordinates
    (:func:`casroll.codegen.plant.twist_state_rates`: closed-form twist rates and
    geometry, a block solve; the same quantities, fewer operations); ``twist_rates="ad"``
    (:data:`casroll.codegen.plant.TWIST_RATES`) is the previous formulation
    (:func:`~casroll.codegen.plant.twist_terms` with AD twist rates and a 10 x 10
    Cholesky), for comparison. The plant of sampled-data control and of model-error runs.
    """
    if twist_rates not in TWIST_RATES:
        raise ValueError(
            f"forward_dynamics: twist_rates must be one of {TWIST_RATES}, got {twist_rates!r}"
        )
    s = system.sym
    x, tau = s.x, s.tau
    kin = system.kinematics
    qdot, Udot = kin.qdot, kin.Udot
    if twist_rates == "ad":  # the previous formulation: Meff and rhs in nu, 10x10 Cholesky
        terms = twist_terms(system, twist_rates)
        nud = None if terms is None else spd_solve(*terms)
    else:  # free effectors: solved in twist coordinates, closed-form kinematics
        rates = twist_state_rates(system)
        nud = None
        if rates is not None:
            qdot, Udot, nud = rates
    if nud is None:
        M, E, S1 = system.dynamics.M, system.dynamics.E, kin.S1
        qdd_free = ca.jtimes(qdot, x, ca.vertcat(qdot, Udot, ca.SX.zeros(system.layout.nnu)))
        a0, _ = Tracker(system)._inverse_dynamics(qdot, qdd_free)  # M S1' nu + V + G
        nud = reduced_solve(S1, M, E @ tau - a0)
    return cse_function(
        f"{system.name}_fd", [x, tau], [ca.vertcat(qdot, Udot, nud)], ["x", "tau"], ["xdot"]
    )


def cse_copy(F: ca.Function) -> ca.Function:
    """An SX Function ``F`` after common-subexpression elimination (same name and values)."""
    ins = F.sx_in()
    return cse_function(F.name(), ins, F.call(ins), F.name_in(), F.name_out())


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
    tr = lean_tracker(tracker)
    m = model_name(tr)
    law, cl = law_functions(tr)
    # One RK4 step: the formula of Simulator.rk4_step, calling the closed loop (MX).
    step = rk4_step_function(cl, dt, f"{m}_rk4_step", sym=ca.MX)
    rollout = rollout_function(step, n_steps, f"{m}_rollout", acc_name=f"{m}_rk4_steps")
    s = tr.system
    return {
        "control": [law, cl, step, rollout],
        "dynamics": [cse_copy(s.f), cse_copy(s.g)],
        "forces": [cse_copy(s.contact_forces)],
    }


def model_definition(tracker: Tracker, dt: float, n_steps: int) -> dict:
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
