"""A simulator of the global two-arm system: quaternion attitudes and chart switching.

:class:`GlobalSimulator` integrates :class:`~casroll.model.global_system.GlobalSystem`
with classical RK4 under a sampled-data wrench input (a law evaluated every control
period, its wrench held in between), and after every step

1. **projects** the three quaternions back to unit length (``R(Q)`` does not depend on
   the scale, so the projection changes no physical quantity; the drift it removes,
   ``max | |Q|^2 - 1 |`` before it, is recorded as ``unit_drift``: RK4's local error,
   ``O(dt^5)`` per step). A projection rather than a Baumgarte term because it is exact
   at every step and leaves the flow on ``|Q| = 1`` as it is; a planner that cannot
   project adds ``|Q|^2 = 1`` as a constraint at its nodes instead.
2. **switches charts** (:mod:`casroll.model.atlas`): each of the four contact points
   (effector 1, the object at contact 1, effector 2, the object at contact 2) moves to
   another chart of its surface's atlas when its chart's regularity falls below the
   atlas' ``switch_below``; ``U``, ``psi`` and an effector's chart rate in ``nu`` are
   re-expressed, the configuration and the speeds are untouched. The world contact
   point, normal and contact force before and after each switch are compared
   (``GlobalRun.switches``: their largest differences).
3. **checks** every state: the contact residuals of
   :attr:`~casroll.model.global_system.GlobalSystem.residuals` against the run checks'
   tolerances (:class:`~casroll.sim.checks.Tolerances`), the charts' regularity against
   :data:`~casroll.sim.checks.CHART_MIN`, a contact past a plane effector's plate edge
   (``Tolerances.plate_overhang``), finiteness; a failure raises
   :class:`~casroll.sim.checks.SimulationError` naming the time and the quantity.

Along the run it integrates (with the same RK4 stages) the work of the effector wrenches
and the external force and torque impulses, so that ``energy - work``, ``P - impulse``
and ``L - angular impulse`` are constant up to RK4's error: the energy and momentum
balances of ``GlobalRun``, checks with a closed form (with no wrench and no gravity,
energy and both momenta are conserved).
"""

from __future__ import annotations

import itertools
import json
import logging
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields
from functools import cached_property
from pathlib import Path

import casadi as ca
import numpy as np

from casroll.base.files import save_npz
from casroll.codegen.compiler import FAST_FLAGS
from casroll.codegen.errors import CodegenError
from casroll.codegen.functions import cse_function
from casroll.codegen.global_plant import global_plant, global_plant_function
from casroll.codegen.library import compile_functions
from casroll.codegen.loader import DirectFunction
from casroll.control.global_law import GlobalReference, GlobalReferences, GlobalTracker
from casroll.model.atlas import Atlas, atlas_for
from casroll.model.attitude import quat_from_matrix, quat_rotation, quat_rotations, rpy_from_quat
from casroll.model.global_system import GlobalSystem
from casroll.model.layout import Layout
from casroll.model.solids import builtin_kind
from casroll.model.system import TwoArmSystem
from casroll.sim.checks import CHART_MIN, SimulationError, Tolerances

__all__ = [
    "AUTO_COMPILE_STEPS",
    "CHUNK",
    "CHUNK_TAIL",
    "COMPILED",
    "PLANTS",
    "STEP_FLAGS",
    "SURFACES",
    "GlobalRun",
    "GlobalSimulator",
    "Switch",
    "TumbleReference",
    "squeeze_law",
    "tumble_motion",
]

log = logging.getLogger("casroll.sim")

#: The choices of :class:`GlobalSimulator`'s ``compiled``.
COMPILED = ("auto", "yes", "no")
#: The formulations of :meth:`GlobalSimulator.step_function`: ``"lean"`` (twist
#: coordinates, :mod:`casroll.codegen.global_plant`; what a run evaluates) and
#: ``"general"`` (the system's general dynamics, kept for comparison).
PLANTS = ("lean", "general")
#: ``compiled="auto"`` compiles a run's step and law when the run has at least this many
#: steps: a cold build of the step takes about 36 s wall per chart assignment (``-O2``,
#: 10.4k instructions, loaded 2-core machine; the general dynamics' step took 20-25 s of
#: compiler CPU) and saves about 0.1 ms CPU per step, the law's library about 80 us per
#: call, so a shorter run does not pay the build back. A run on a warm cache
#: is no cheaper to start than one on the virtual machine, so "yes" is the setting for
#: repeated short runs.
AUTO_COMPILE_STEPS = 2000
#: Steps per call of the compiled closed loop (:meth:`GlobalSimulator.chunk`): the
#: Python around a call (the reference for the chunk, the vectorised checks, the record)
#: costs about as much as 50 compiled steps, so 200 steps make it a fifth of the run; a
#: chunk interrupted by a chart switch recomputes the rest from the switch (a few per run).
CHUNK = 200
#: The run's last steps go as one chunk (computing ``CHUNK`` steps, keeping those
#: needed) when at least this many are left, else step by step.
CHUNK_TAIL = 20
#: Flags of the compiled step: the fast flags (``-O2``; the lean step is 10-11k SX
#: instructions, its call 2.2 us at ``-O2`` against 2.8 us at ``-O1``, ``-O3`` no faster;
#: the general dynamics' step, 42.6k, was compiled at ``-O1``).
STEP_FLAGS = FAST_FLAGS

#: The four contact points, in the order of a chart assignment ``(i1, i2, i3, i4)``:
#: ``(atlas key, U block)``.
SURFACES = (("effector1", "U1"), ("obj", "U2"), ("effector2", "U3"), ("obj", "U4"))
#: The angle of contact and the chart rate in ``nu`` that go with each contact point.
_PSI = ("psi1", "psi1", "psi2", "psi2")
_RATE = ("U1d", None, "U3d", None)
_NAMES = ("effector 1", "object at contact 1", "effector 2", "object at contact 2")
_RESIDUALS = ("gap", "normal", "psi", "slip", "spin")


@dataclass(frozen=True)
class Switch:
    """One chart switch: time [s], which contact point, charts ``i -> j``, where (the old
    and new ``(u, v)``), and the largest change across it of the world contact point [m],
    the object's contact normal, the contact force in the world [N] and of the state
    derivative's configuration and speed rows (``xdot`` of ``q`` and ``nu``)."""

    t: float
    surface: str
    i: int
    j: int
    uv_old: tuple[float, float]
    uv_new: tuple[float, float]
    jump_point: float
    jump_normal: float
    jump_force: float
    jump_rates: float


@dataclass(frozen=True)
class GlobalRun:
    """The result of :meth:`GlobalSimulator.run` (``K`` steps, ``K + 1`` states).

    Attributes
    ----------
    t : (K+1,) [s]; x : (K+1, 41) states (unit quaternions); tau : (K, 12) held wrenches
    charts : (K+1, 4) the chart of each contact point (:data:`SURFACES` order)
    switches : tuple of :class:`Switch`
    residuals : dict name -> (K+1,) largest per-contact norm of each contact residual
    unit_drift : (K,) ``max | |Q|^2 - 1 |`` after each step, before the projection
    energy : (K+1,) kinetic + potential [J]; work : (K+1,) work of the wrenches [J]
    momentum, impulse : (K+1, 3) linear momentum and the external force's impulse
    angular, angular_impulse : (K+1, 3) angular momentum about the world origin and the
        external torque's impulse
    lam : (K, 8) contact forces at the start of each step (object's contact frames)
    layout : the global system's :class:`~casroll.model.layout.Layout`
    """

    t: np.ndarray
    x: np.ndarray
    tau: np.ndarray
    charts: np.ndarray
    switches: tuple[Switch, ...]
    residuals: dict
    unit_drift: np.ndarray
    energy: np.ndarray
    work: np.ndarray
    momentum: np.ndarray
    impulse: np.ndarray
    angular: np.ndarray
    angular_impulse: np.ndarray
    lam: np.ndarray
    layout: Layout

    def object_rpy(self) -> np.ndarray:
        """(K+1, 3) the object's roll-pitch-yaw angles, for reading (not unique at pitch
        +-pi/2, where one pair is given)."""
        Q = self.x[:, self.layout.x["Q2"]]
        return np.array([rpy_from_quat(q) for q in Q])

    def save(self, path) -> Path:
        """Write the run to an ``.npz`` file (atomically): every array above, the residuals
        as ``residual_<name>``, the switches as ``switches`` (rows ``[t, contact point
        (SURFACES index), i, j, jumps (4)]``) and the layout's names as JSON in ``layout``
        (read back with :func:`casroll.base.files.load_npz`)."""
        rows = [
            [s.t, _NAMES.index(s.surface), s.i, s.j]
            + [s.jump_point, s.jump_normal, s.jump_force, s.jump_rates]
            for s in self.switches
        ]
        sw = np.array(rows, float).reshape(-1, 8)
        arrays = {
            f.name: getattr(self, f.name)
            for f in fields(self)
            if isinstance(getattr(self, f.name), np.ndarray)
        }
        arrays.update({f"residual_{k}": v for k, v in self.residuals.items()})
        arrays["switches"] = sw
        arrays["layout"] = np.array(json.dumps(self.layout.describe()))
        return save_npz(path, arrays)

    def balances(self) -> dict[str, float]:
        """The largest drift of ``energy - work`` [J], ``P - impulse`` [kg m/s] and
        ``L - angular impulse`` [kg m^2/s] from their initial values."""
        e = self.energy - self.work
        p = self.momentum - self.impulse
        a = self.angular - self.angular_impulse
        return {
            "energy": float(np.abs(e - e[0]).max()),
            "momentum": float(np.abs(p - p[0]).max()),
            "angular_momentum": float(np.abs(a - a[0]).max()),
        }


Law = Callable[[float, np.ndarray, GlobalSystem], np.ndarray]


def squeeze_law(force: float) -> Law:
    """A law that presses the effectors together along the line between the contact
    points with ``force`` [N] (zero net force and torque on the three bodies: the two
    forces are opposite and on one line), recomputed at every control sample."""
    if not (isinstance(force, (int, float)) and math.isfinite(force) and force >= 0):
        raise ValueError(f"squeeze_law: force must be a finite number >= 0 [N], got {force!r}")

    def law(t: float, x: np.ndarray, gsys: GlobalSystem) -> np.ndarray:
        L, LX = gsys.layout, gsys.state_layout
        p1, _, p2, _ = (np.array(a, float) for a in gsys.contact_world(x))
        p1, p2 = p1.ravel(), p2.ravel()
        d = p2 - p1
        n = float(np.linalg.norm(d))
        if n < 1e-12:
            raise SimulationError(f"squeeze_law: both contacts at one point at t = {t:.4g} s")
        F1 = force * d / n
        tau = np.zeros(L.ntau)
        for k, b, p, F in ((1, 1, p1, F1), (2, 3, p2, -F1)):
            X = x[LX[f"X{b}"]]
            tau[L.tau[f"arm{k}_force"]] = F
            tau[L.tau[f"arm{k}_torque"]] = np.cross(p - X, F)
        return tau

    return law


class GlobalSimulator:
    """RK4 with projection and chart switching for the global system (module doc).

    Parameters
    ----------
    system : TwoArmSystem
        An RPY system with free effectors; its surfaces, bodies and gravity are used.
    atlases : mapping, optional
        ``{"effector1": Atlas, "obj": Atlas, "effector2": Atlas}``; each atlas' chart 0
        must be the system's surface. Missing keys: :func:`~casroll.model.atlas.atlas_for`.
    dt : float
        RK4 step [s].
    tolerances : Tolerances, optional
        The run checks' tolerances (default: ``DEFAULTS['checks']``).
    compiled : ``"auto"``, ``"yes"`` or ``"no"``
        ``"yes"``: evaluate each step as generated C (:meth:`step_function`: the RK4
        step, the projection, the contact forces, the residuals, the charts' regularity,
        the energy and the momenta of the new state in one call), compiled once per chart
        assignment through :func:`casroll.codegen.compile_functions` and cached by
        content; and compile the law of a :class:`~casroll.control.global_law.GlobalTracker`
        run with it (every chart assignment of the atlases in one library), unless the
        tracker asks for ``"vm"`` or ``"python"``; a failing compiler raises.
        ``"auto"`` (the default): the same for a run of at least
        :data:`AUTO_COMPILE_STEPS` steps, with a fallback to the SX virtual machine (and a
        warning) when there is no working C compiler; a shorter run on the virtual
        machine, the tracker's law too (its SX Function: the same numbers to round-off).
        ``"no"``: the virtual machine.
    """

    def __init__(
        self,
        system: TwoArmSystem,
        atlases: Mapping[str, Atlas] | None = None,
        dt: float = 1e-3,
        tolerances: Tolerances | None = None,
        compiled: str = "auto",
    ) -> None:
        if compiled not in COMPILED:
            raise ValueError(
                f"GlobalSimulator: compiled must be one of {COMPILED}, got {compiled!r}"
            )
        self.compiled = compiled
        if not isinstance(system, TwoArmSystem):
            raise TypeError(f"GlobalSimulator: system must be a TwoArmSystem, got {system!r}")
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"GlobalSimulator: dt must be a positive number [s], got {dt!r}")
        self.system = system
        self.dt = float(dt)
        self.tolerances = tolerances if tolerances is not None else Tolerances()
        given = dict(atlases or {})
        unknown = sorted(set(given) - {"effector1", "obj", "effector2"})
        if unknown:
            raise ValueError(
                f"GlobalSimulator: unknown atlas keys {unknown}; use effector1, obj, effector2"
            )
        surf = {"effector1": system.effector1, "obj": system.obj, "effector2": system.effector2}
        self.atlases: dict[str, Atlas] = {}
        for key, s in surf.items():
            a = given.get(key) or atlas_for(s)
            if a.charts[0] is not s:
                p0 = np.array(a.charts[0].point(0.7, 0.3), float).ravel()
                p1 = np.array(s.point(0.7, 0.3), float).ravel()
                if a.charts[0].name != s.name or np.abs(p0 - p1).max() > 1e-12:
                    raise ValueError(
                        f"GlobalSimulator: the {key} atlas' chart 0 must be the system's "
                        f"{key} surface ({s!r}), got {a.charts[0]!r}"
                    )
            self.atlases[key] = a
        self._systems: dict[tuple[int, ...], GlobalSystem] = {}
        self._steps: dict[tuple, ca.Function] = {}
        self._fast: dict[tuple[int, ...], object] = {}
        self._observers: dict[tuple[int, ...], tuple] = {}
        self._plates: dict[str, list] = {}
        self._chunks: dict[tuple, object] = {}
        #: Compiled libraries built or loaded by this simulator (name -> CompiledLibrary).
        self.libraries: dict[str, object] = {}
        self.system_for()  # refuses arms that are not free effectors, at once

    # ------------------------------------------------------------------ systems
    def system_for(self, charts: tuple[int, int, int, int] = (0, 0, 0, 0)) -> GlobalSystem:
        """The global system with the charts ``charts`` (:data:`SURFACES` order), cached."""
        charts = tuple(int(c) for c in charts)
        if charts not in self._systems:
            a = self.atlases
            e1 = a["effector1"].charts[charts[0]]
            o1 = a["obj"].charts[charts[1]]
            e2 = a["effector2"].charts[charts[2]]
            o2 = a["obj"].charts[charts[3]]
            name = f"{self.system.name}_quat_" + "".join(str(c) for c in charts)
            self._systems[charts] = GlobalSystem.of(self.system, (o1, o2), (e1, e2), name)
        return self._systems[charts]

    @cached_property
    def layout(self) -> Layout:
        return self.system_for().layout

    def _step(self, charts: tuple[int, ...], plant: str = "lean") -> ca.Function:
        """``(x, tau, h) -> (x_next, integrals (7), lambda (8))``: one RK4 step, the RK4
        integrals of ``[power, force (3), torque (3)]`` and the contact forces at ``(x,
        tau)``; ``plant``: :data:`PLANTS`."""
        key = (charts, plant)
        if key not in self._steps:
            g = self.system_for(charts)
            L, X = g.layout, g.state_layout
            x, tau, h = ca.SX.sym("x", L.nx), ca.SX.sym("tau", L.ntau), ca.SX.sym("h")
            if plant == "lean":
                P = global_plant_function(g)

                def rate(z):
                    xd, lam, xi = P(z, tau)
                    return xd, ca.vertcat(*g.external_of(z[X["q"]], tau, xi)), lam

            else:

                def rate(z):
                    p, F, T = g.external(z, tau)
                    return g.xdot(z, tau), ca.vertcat(p, F, T), g.contact_forces(z, tau)[0]

            k1, j1, lam = rate(x)
            k2, j2, _ = rate(x + 0.5 * h * k1)
            k3, j3, _ = rate(x + 0.5 * h * k2)
            k4, j4, _ = rate(x + h * k3)
            xn = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            ints = h / 6 * (j1 + 2 * j2 + 2 * j3 + j4)
            self._steps[key] = ca.Function(
                f"{g.name}_rk4_{plant}",
                [x, tau, h],
                [xn, ints, lam],
                ["x", "tau", "h"],
                ["x_next", "ints", "lambda"],
            )
        return self._steps[key]

    def assignments(self) -> list[tuple[int, int, int, int]]:
        """Every chart assignment the atlases allow (:data:`SURFACES` order)."""
        n = [len(self.atlases[key].charts) for key, _ in SURFACES]
        return [tuple(c) for c in itertools.product(*(range(k) for k in n))]

    def step_function(self, charts: tuple[int, ...], plant: str = "lean") -> ca.Function:
        """One step and everything its checks read, as one SX Function (what the compiled
        run evaluates): ``(x, tau, h) -> (x_next, ints (7), lambda (8), drift, residuals
        (5), chart (4), energy, P (3), L (3))``: the classical RK4 step with its
        integrals, the contact forces at ``(x, tau)``, ``max | |Q|^2 - 1 |`` of the step's
        end before the projection, and of the projected ``x_next``: the largest per-contact
        norm of each contact residual (``gap, normal, psi, slip, spin``), the regularity of
        the four charts in use, the energy and the momenta (as
        :meth:`GlobalSystem.energy` and :meth:`GlobalSystem.momenta`).

        ``plant`` (:data:`PLANTS`): ``"lean"`` (the default, what a run evaluates) the
        state's rate, the contact forces and the speeds of the residuals, energy and
        momenta from :func:`casroll.codegen.global_plant.global_plant` (twist coordinates,
        the surfaces' closed forms); ``"general"`` the same from the system's general
        kinematics and dynamics (:attr:`GlobalSystem.xdot`, ``contact_forces``,
        ``S1 nu``), the previous formulation, kept for comparison. The two agree to
        round-off."""
        if plant not in PLANTS:
            raise ValueError(f"step_function: plant must be one of {PLANTS}, got {plant!r}")
        g = self.system_for(charts)
        L, X = g.layout, g.state_layout
        x, tau, h = ca.SX.sym("x", L.nx), ca.SX.sym("tau", L.ntau), ca.SX.sym("h")
        xn, ints, lam = self._step(charts, plant)(x, tau, h)
        quats = [xn[X[f"Q{b}"]] for b in (1, 2, 3)]
        n2 = [ca.dot(Q, Q) for Q in quats]
        drift = ca.fmax(ca.fmax(ca.fabs(n2[0] - 1), ca.fabs(n2[1] - 1)), ca.fabs(n2[2] - 1))
        xp = ca.SX(xn)
        for b, Q, m in zip((1, 2, 3), quats, n2, strict=True):
            xp[X[f"Q{b}"]] = Q / ca.sqrt(m)
        name = "global_step" if plant == "lean" else f"global_step_{plant}"
        return ca.Function(
            _content_name(name, charts),
            [x, tau, h],
            [xp, ints, lam, drift, *self._state_outputs(g, xp, plant)],
            ["x", "tau", "h"],
            ["x_next", "ints", "lambda", "drift", "residuals", "chart", "energy", "P", "L"],
        )

    @staticmethod
    def _state_outputs(g: GlobalSystem, x, plant: str = "lean") -> list:
        """``[residuals (5), chart (4), energy, P (3), L (3)]`` of the SX state ``x``: the
        largest per-contact norm of each contact residual, the charts' regularity, the
        energy and the momenta, with the speeds ``S1 nu`` from ``plant``."""
        L, X = g.layout, g.state_layout
        q, U = x[X["q"]], x[X["U"]]
        if plant == "lean":
            xi = global_plant_function(g)(x, ca.DM.zeros(L.ntau))[2]
        else:
            xi = g.S1(q, U) @ x[X["nu"]]
        worst = []
        for r in g.residuals_of(q, U, xi)[: len(_RESIDUALS)]:
            m_ = r.numel() // 2
            worst.append(ca.fmax(ca.norm_2(r[:m_]), ca.norm_2(r[m_:])))
        kin, pot = g.energy_of(q, xi)
        P, Lm = g.momenta_of(q, xi)
        return [ca.vertcat(*worst), g.singularity_measures(x)[0], kin + pot, P, Lm]

    def _observer(self, charts: tuple[int, ...]) -> ca.Function:
        """``x -> (residuals (5), chart (4), energy, P (3), L (3))`` (:meth:`_state_outputs`)
        and ``(x, tau) -> (p1, C1, p2, C2, xdot, lambda)`` (``contact_world`` and the lean
        plant), on the virtual machine, for the states around a chart switch (cached per
        assignment)."""
        charts = tuple(int(c) for c in charts)
        if charts not in self._observers:
            g = self.system_for(charts)
            s = g.sym
            F = ca.Function(
                f"{g.name}_observe", [s.x], self._state_outputs(g, s.x),
                ["x"], ["residuals", "chart", "energy", "P", "L"],
            )  # fmt: skip
            P = global_plant(g)
            cw = g.contact_world(s.x)
            J = ca.Function(
                f"{g.name}_observe_switch", [s.x, s.tau], [*cw, P.xdot, P.lam],
                ["x", "tau"], ["p1", "C1", "p2", "C2", "xdot", "lambda"],
            )  # fmt: skip
            self._observers[charts] = (F, J)
        return self._observers[charts]

    def _use_compiler(self, steps: int | None = None) -> bool:
        if self.compiled == "auto" and steps is not None:
            return steps >= AUTO_COMPILE_STEPS
        return self.compiled != "no"

    def _compile(self, functions, name: str, flags: str):
        """``compile_functions`` under the simulator's ``compiled`` setting: the library,
        or None for the virtual machine (``"auto"`` without a working compiler)."""
        try:
            lib = compile_functions(functions, name, flags=flags)
        except CodegenError as err:
            if self.compiled == "yes":
                raise
            log.warning("GlobalSimulator: %s; using the SX virtual machine", err)
            return None
        self.libraries[name] = lib
        return lib

    def fast_step(self, charts: tuple[int, ...], steps: int | None = None):
        """The :meth:`step_function` of ``charts`` on preallocated buffers
        (:class:`~casroll.codegen.loader.DirectFunction`): compiled (cached) or the VM
        (``compiled``; ``steps``: the run's length, for ``"auto"``). A compiled step, once
        loaded, serves every later run."""
        charts = tuple(int(c) for c in charts)
        fast = self._fast.get(charts)
        if fast is None or (not fast[1] and self._use_compiler(steps)):
            F = self.step_function(charts) if fast is None else fast[0].function
            lib = None
            if self._use_compiler(steps):  # shared subexpressions: 10.4k instead of 13.0k
                args = F.sx_in()  # instructions for the paper's set-up, the same values
                Fc = cse_function(F.name(), args, F.call(args), F.name_in(), F.name_out())
                lib = self._compile([Fc], F.name(), STEP_FLAGS)
            self._fast[charts] = (
                (lib.fast(F.name()), True) if lib is not None else (DirectFunction(F), False)
            )
        return self._fast[charts][0]

    def compile_law(self, tracker: GlobalTracker, steps: int | None = None) -> bool:
        """Compile ``tracker``'s law for every chart assignment (one library,
        :func:`casroll.codegen.compile_functions`, cached by content) and bind it; False
        (the tracker stays on the virtual machine) when ``compiled`` is ``"no"``, or
        ``"auto"`` with no compiler or a run of fewer than :data:`AUTO_COMPILE_STEPS`
        ``steps``."""
        systems = [self.system_for(c) for c in self.assignments()]
        if all(tracker.bound(g) for g in systems):
            return True
        if not self._use_compiler(steps):
            return False
        # named by the chart assignment, not the system, so that systems of the same
        # physics share one cached library (the cache is keyed by content)
        fns = []
        for c, g in zip(self.assignments(), systems, strict=True):
            F = tracker.law_function(g)
            args = F.sx_in()
            fns.append(ca.Function(_content_name(f"global_law_{tracker.squeeze}", c), args,
                                   F.call(args), F.name_in(), F.name_out()))  # fmt: skip
        lib = self._compile(fns, f"global_law_{tracker.squeeze}", FAST_FLAGS)
        if lib is None:
            return False
        tracker.bind({g.name: _buffer_call(lib.fast(F.name())) for g, F in zip(systems, fns,
                     strict=True)}, str(lib.library))  # fmt: skip
        return True

    def chunk(self, charts: tuple[int, ...], tracker: GlobalTracker | None, steps: int):
        """``CHUNK`` steps of the closed loop in one call, over the compiled step and the
        tracker's compiled law (``None``: no wrench), on preallocated buffers
        (:class:`~casroll.codegen.loader.DirectFunction`). Inputs: ``x``, then with a
        tracker ``yd``, ``yd_dot``, ``yd_ddot`` (one column per step), ``params`` and ``h``
        (repeated per step); outputs those of :meth:`step_function` (one column per step),
        then the wrench and ``cone_ok``. None when the step or the law is not compiled (the
        loop then goes step by step).

        For a run of at least :data:`AUTO_COMPILE_STEPS` ``steps``: the law and the step as
        one SX Function under ``mapaccum``, generated and compiled as one library (the loop
        in C; cached by content, named by the squeeze and the chart assignment), so a step
        costs the two Functions' arithmetic alone; a shorter run (or no compiler): an MX
        Function of the two compiled Functions under ``mapaccum`` (no further code to
        generate or compile; CasADi's MX machine between them, about 3 us per step). The
        same operations either way."""
        charts = tuple(int(c) for c in charts)
        fused = steps is not None and steps >= AUTO_COMPILE_STEPS
        key = (charts, None if tracker is None else id(tracker), fused)
        if key in self._chunks:
            return self._chunks[key]
        self._chunks[key] = None
        fast = self.fast_step(charts, steps)
        g = self.system_for(charts)
        ev = None if tracker is None else tracker.evaluator(g)
        if not self._fast[charts][1] or (tracker is not None and ev is None):
            return None
        if fused:
            C = self._compiled_chunk(charts, tracker)
            if C is not None:
                self._chunks[key] = C
                return C
        L = g.layout
        x, h = ca.MX.sym("x", L.nx), ca.MX.sym("h")
        ins = [x]
        if tracker is None:
            tau, ok = ca.MX.zeros(L.ntau), ca.MX(1.0)
        else:
            law = ev.direct.function
            refs = [ca.MX.sym(law.name_in(i), law.size1_in(i)) for i in (1, 2, 3, 4)]
            tau, _, ok = law(x, *refs)
            ins += refs
        outs = fast.function(x, tau, h)
        F = ca.Function("global_closed_loop", [*ins, h], [*outs, tau, ok])
        self._chunks[key] = DirectFunction(F.mapaccum("global_chunk", CHUNK))
        return self._chunks[key]

    def _compiled_chunk(self, charts: tuple[int, ...], tracker: GlobalTracker | None):
        """:meth:`chunk` as one compiled library: the law (:meth:`GlobalTracker.law_function`)
        and the step (:meth:`step_function`) expanded into one SX Function, its common
        subexpressions shared, under ``mapaccum`` of ``CHUNK`` steps; None without a
        compiler (``"auto"``)."""
        g = self.system_for(charts)
        L = g.layout
        x, h = ca.SX.sym("x", L.nx), ca.SX.sym("h")
        ins = [x]
        if tracker is None:
            tau, ok, label = ca.SX.zeros(L.ntau), ca.SX(1.0), "free"
        else:
            law = tracker.law_function(g)
            refs = [ca.SX.sym(law.name_in(i), law.size1_in(i)) for i in (1, 2, 3, 4)]
            tau, _, ok = law(x, *refs)
            ins += refs
            label = tracker.squeeze
        outs = self.step_function(charts)(x, tau, h)
        name = _content_name(f"global_loop_{label}_n{CHUNK}", charts)
        F = cse_function(f"{name}_step", [*ins, h], [*outs, tau, ok])
        acc = F.mapaccum(name, CHUNK)
        lib = self._compile([acc], name, STEP_FLAGS)
        return None if lib is None else lib.fast(name)

    # ------------------------------------------------------------------ switching
    def switch(
        self, x: np.ndarray, charts: tuple[int, ...], t: float = 0.0, tau=None
    ) -> tuple[np.ndarray, tuple[int, ...], list[Switch]]:
        """Move every contact point whose chart is near a singular point to a better chart
        (:meth:`Atlas.choose`, :meth:`Atlas.switch`); returns the new state, charts and
        the switches made (with the jumps across each, ``tau`` held: zero if None)."""
        L, LX = self.layout, self.system_for().state_layout
        x = np.array(x, float)
        tau = np.zeros(L.ntau) if tau is None else np.asarray(tau, float)
        charts = tuple(charts)
        events, after = [], None
        for s, ((key, blk), psi_b, rate_b, label) in enumerate(
            zip(SURFACES, _PSI, _RATE, _NAMES, strict=True)
        ):
            atlas = self.atlases[key]
            u, v = x[LX[blk]]
            i = charts[s]
            j = atlas.choose(i, u, v)
            if j == i:
                continue
            # the state after the previous switch of this step is this one's before
            before = after if events else self._observe(x, charts, tau)
            psi = float(x[LX[psi_b]][0])
            rate = None if rate_b is None else x[LX[rate_b]]
            uj, vj, psij, ratej = atlas.switch(i, j, u, v, psi, rate)
            x[LX[blk]] = (uj, vj)
            x[LX[psi_b]] = math.remainder(psij, 2 * math.pi)
            if rate_b is not None:
                x[LX[rate_b]] = ratej
            charts = tuple(j if k == s else c for k, c in enumerate(charts))
            after = self._observe(x, charts, tau)
            events.append(
                Switch(
                    float(t),
                    label,
                    i,
                    j,
                    (float(u), float(v)),
                    (float(uj), float(vj)),
                    *(float(np.abs(a - b).max()) for a, b in zip(before, after, strict=True)),
                )
            )
        return x, charts, events

    def _observe(self, x, charts, tau) -> tuple[np.ndarray, ...]:
        """World contact points, object normals, world contact forces and the physical
        rows of ``xdot`` (configuration and speeds) at ``x``: what a switch must keep."""
        g = self.system_for(charts)
        L, LX = g.layout, g.state_layout
        p1, C1, p2, C2, xd, lam = (np.array(a, float) for a in self._observer(charts)[1](x, tau))
        xd, lam = xd.ravel(), lam.ravel()
        F = []
        for k, C in ((1, C1), (2, C2)):
            f = lam[L.lam[f"contact{k}"]]
            F.append(C @ f[:3])  # index-ok: a contact's (Fx, Fy, Fz, Mz)
            F.append(f[3:] * C[:, 2])  # index-ok: the normal moment as a world vector
        rates = np.concatenate([xd[LX["q"]], xd[LX["nu"]]])
        # an effector's chart rate changes with its chart: compare its tangent velocity
        for blk in ("U1d", "U3d"):
            rates[L.nq + L.nu[blk].start : L.nq + L.nu[blk].stop] = 0.0
        return (
            np.concatenate([p1.ravel(), p2.ravel()]),
            np.concatenate([C1[:, 2], C2[:, 2]]),
            np.concatenate(F),
            rates,
        )

    # ------------------------------------------------------------------ run
    def run(
        self,
        x0,
        t_end: float,
        law: Law | None = None,
        control_period: float | None = None,
        charts: tuple[int, int, int, int] = (0, 0, 0, 0),
    ) -> GlobalRun:
        """Integrate from the state ``x0`` (in the charts ``charts``) for ``t_end`` seconds.

        ``law(t, x, system) -> tau`` (12) is evaluated every ``control_period`` (default
        ``dt``; a multiple of it) and held; ``None``: no wrench. Raises
        :class:`~casroll.sim.checks.SimulationError` at the first state that fails a check.
        """
        if not (isinstance(t_end, (int, float)) and math.isfinite(t_end) and t_end > 0):
            raise ValueError(
                f"GlobalSimulator.run: t_end must be a positive time [s], got {t_end!r}"
            )
        period = self.dt if control_period is None else float(control_period)
        hold = round(period / self.dt)
        if hold < 1 or abs(hold * self.dt - period) > 1e-9 * period:
            raise ValueError(
                f"GlobalSimulator.run: control_period {period:g} s must be a multiple of dt "
                f"{self.dt:g} s"
            )
        L, LX = self.layout, self.system_for().state_layout
        x = LX.check(x0, "x0")
        charts = tuple(int(c) for c in charts)
        g0 = self.system_for(charts)
        res0 = g0.consistency(x)
        bad = {k: v for k, v in res0.items() if k != "unit" and v > 1e-8}
        if bad:
            raise ValueError(
                f"GlobalSimulator.run: x0 is not a consistent state ({bad}); build it with "
                f"GlobalSystem.consistent_state or GlobalSystem.from_rpy"
            )
        x = g0.normalize(x)
        try:
            self._check_plates(x, g0, 0.0)
        except SimulationError as err:
            raise ValueError(f"GlobalSimulator.run: x0: {err}") from None
        n = int(round(t_end / self.dt))
        wants_c = isinstance(law, GlobalTracker) and law.evaluation in ("auto", "compiled")
        if wants_c and not self.compile_law(law, n) and law.evaluation == "compiled":
            raise ValueError(
                "GlobalSimulator.run: the tracker asks for evaluation='compiled' but the "
                f"simulator does not compile it (compiled={self.compiled!r}, a run of {n} "
                f"steps, or no C compiler: see the warning); use compiled='yes' or the "
                f"tracker's evaluation='auto'"
            )
        xs, taus, chs, lams, drift = [x], [], [charts], [], []
        events: list[Switch] = []
        ints = [np.zeros(7)]
        tau = np.zeros(L.ntau)
        x, charts, ev = self.switch(x, charts, 0.0, tau)
        xs[0], chs[0] = x, charts
        events += ev
        obs = [self._observe_state(x, charts)[0]]
        tol = self.tolerances
        limits = np.array([getattr(tol, name) for name in _RESIDUALS])
        switch_below = np.array(
            [self.atlases[key].switch_below if len(self.atlases[key].charts) > 1 else -np.inf
             for key, _ in SURFACES]
        )  # fmt: skip
        step = None
        chunked = hold == 1 and (law is None or (isinstance(law, GlobalTracker)
                                                 and law.path == "compiled"))  # fmt: skip
        pre = None  # a vectorised reference (many): sampled for the whole run at once
        if chunked and law is not None and getattr(law.reference, "many", None) is not None:
            pre = law.reference_chunk(np.arange(n) * self.dt)
        k = 0
        while k < n:
            if chunked and n - k >= min(CHUNK, CHUNK_TAIL):
                C = self.chunk(charts, law, n)
                if C is not None:
                    k, x, charts, done = self._run_chunk(
                        C, law, k, min(CHUNK, n - k), x, charts, limits, switch_below,
                        (xs, taus, chs, lams, drift, obs, ints, events), pre,
                    )  # fmt: skip
                    step = None if done else step
                    continue
            t = k * self.dt
            k += 1
            if step is None:
                g, step = self.system_for(charts), self.fast_step(charts, n)
                b_in, b_out, call = step.in_np, step.out_np, step.call
            if (k - 1) % hold == 0:
                tau = np.zeros(L.ntau) if law is None else np.asarray(law(t, x, g), float)
                if tau.shape != (L.ntau,) or not np.all(np.isfinite(tau)):
                    raise SimulationError(
                        f"the law gave {tau!r} at t = {t:.4g} s; it must return {L.ntau} "
                        f"finite numbers (tau: {', '.join(L.tau.names)})"
                    )
            b_in[0][:], b_in[1][:], b_in[2][0] = x, tau, self.dt
            call()
            xn, dI, lam, dr, res, reg, en, P, Lm = (a.copy() for a in b_out)
            lams.append(lam)
            if not np.all(np.isfinite(xn)):
                raise SimulationError(f"the state is not finite at t = {t + self.dt:.4g} s")
            drift.append(float(dr[0]))
            x = xn
            if not np.all(reg >= switch_below):  # a chart near its singular points (or NaN)
                x, charts, ev = self.switch(x, charts, t + self.dt, tau)
                if ev:
                    events += ev
                    step = None
                    obs.append(self._check(x, charts, t + self.dt))
                else:
                    self._fast_check(x, g, t + self.dt, res, reg, limits)
                    obs.append((res, float(en[0]), P, Lm))
            else:
                self._fast_check(x, g, t + self.dt, res, reg, limits)
                obs.append((res, float(en[0]), P, Lm))
            xs.append(x)
            chs.append(charts)
            taus.append(tau)
            ints.append(_last(ints) + dI)
        return self._result(_rows(xs, L.nx), _rows(taus, L.ntau), np.array(chs), events,
                            _rows(ints, 7), lams, np.array(drift), obs)  # fmt: skip

    def _run_chunk(self, C, law, k, need, x, charts, limits, switch_below, rec, pre=None):
        """One call of the compiled closed loop from step ``k`` for the next ``need <=
        CHUNK`` steps (the run's last chunk computes ``CHUNK`` steps and keeps ``need``,
        the reference held at its last time for the rest): the steps up to the first that
        needs a chart switch (or fails a check) are taken in bulk with vectorised checks;
        that step is taken as in the step-by-step loop (switch, or the check's error).
        ``pre``: the reference inputs of the whole run (rows per step), if sampled at once.
        Returns ``(k, x, charts, switched)``."""
        xs, taus, chs, lams, drift, obs, ints, events = rec
        g = self.system_for(charts)
        L, dt, K = g.layout, self.dt, CHUNK
        b_in, b_out = C.in_np, C.out_np
        b_in[0][:] = x
        if law is not None:
            if pre is not None:
                rows = np.minimum(np.arange(k, k + K), k + need - 1)  # held past the end
                yd, yd1, yd2 = (a[rows] for a in pre)
            else:
                ts = np.arange(k, k + K) * dt
                ts[need:] = ts[need - 1]  # past the run's end: computed, not kept
                yd, yd1, yd2 = law.reference_chunk(ts)
            b_in[1][:], b_in[2][:], b_in[3][:] = yd.ravel(), yd1.ravel(), yd2.ravel()
            b_in[4][:] = np.tile(law.params, K)
        b_in[-1][:] = dt
        C.call()
        X, I, LAM, DR, RES, REG, EN, P, LM, TAU, OK = (
            a.reshape(K, -1).copy() for a in b_out
        )  # copies: the next call overwrites the buffers
        X, I, LAM, DR, RES, REG, EN, P, LM, TAU, OK = (
            a[:need] for a in (X, I, LAM, DR, RES, REG, EN, P, LM, TAU, OK)
        )
        good = (
            np.isfinite(X).all(axis=1)
            & np.isfinite(TAU).all(axis=1)
            & (switch_below <= REG).all(axis=1)
            & (REG >= CHART_MIN).all(axis=1)
            & (limits >= RES).all(axis=1)
            & self._plates_ok(X, g)
        )
        m = need if good.all() else int(np.argmin(good))  # steps taken in bulk
        if m:
            xs.append(X[:m])  # blocks of rows: stacked once at the end
            taus.append(TAU[:m])
            chs.extend([charts] * m)
            lams.append(LAM[:m])
            drift.extend(DR[:m, 0].tolist())
            obs.append((RES[:m], EN[:m, 0], P[:m], LM[:m]))
            ints.append(_last(ints) + np.cumsum(I[:m], axis=0))
            if law is not None and law.squeeze == "cone":
                law.cone_failures.extend(float((k + i) * dt) for i in range(m) if not OK[i, 0])
        if m == need:
            return k + need, X[need - 1].copy(), charts, False
        # step m: as the step-by-step loop takes it
        t, xn, tau = (k + m) * dt, X[m].copy(), TAU[m].copy()
        if law is not None and law.squeeze == "cone" and not OK[m, 0]:
            law.cone_failures.append(float(t))
        if not np.all(np.isfinite(tau)):
            raise SimulationError(
                f"the law gave {tau!r} at t = {t:.4g} s; it must return {L.ntau} finite numbers"
            )
        if not np.all(np.isfinite(xn)):
            raise SimulationError(f"the state is not finite at t = {t + dt:.4g} s")
        lams.append(LAM[m])
        drift.append(float(DR[m, 0]))
        x, charts2, ev = self.switch(xn, charts, t + dt, tau)
        if ev:
            events += ev
            obs.append(self._check(x, charts2, t + dt))
        else:
            self._fast_check(x, g, t + dt, RES[m], REG[m], limits)
            obs.append((RES[m], float(EN[m, 0]), P[m], LM[m]))
        xs.append(x)
        chs.append(charts2)
        taus.append(tau)
        ints.append(_last(ints) + I[m])
        return k + m + 1, x, charts2, True

    def _plates_ok(self, X, g: GlobalSystem) -> np.ndarray:
        """Per row of states ``X``: every contact within its plate's edge (as
        :meth:`_check_plates`, which gives the error)."""
        Xl, over = g.state_layout, self.tolerances.plate_overhang
        ok = np.ones(X.shape[0], bool)
        for _, blk, ((a, b), (c, d)) in self._plate_domains(g):
            u, v = X[:, Xl[blk]].T
            ok &= np.max([a - u, u - b, c - v, v - d], axis=0) <= over
        return ok

    def _observe_state(self, x, charts) -> tuple:
        """``((residuals (5), energy, P, L), chart (4))`` of a state on the virtual machine
        (:meth:`_observer`: the run's first state and the states after a chart switch)."""
        res, reg, en, p, a = (np.array(v, float).ravel() for v in self._observer(charts)[0](x))
        return (res, float(en[0]), p, a), reg

    def _fast_check(self, x, g: GlobalSystem, t: float, res, reg, limits) -> None:
        """:meth:`_check` on the compiled step's outputs (same messages)."""
        if not reg.min() >= CHART_MIN:
            s = int(np.nanargmin(np.where(np.isfinite(reg), reg, -np.inf)))
            raise SimulationError(
                f"{_NAMES[s]}: its chart's regularity {reg[s]:.3g} < {CHART_MIN:g} at t = "
                f"{t:.4g} s (a singular chart point the atlas did not avoid: give its "
                f"surface an atlas that covers it)"
            )
        if not np.all(res <= limits):
            i = int(np.argmax(np.where(res <= limits, -np.inf, res / limits)))
            name = _RESIDUALS[i]
            raise SimulationError(
                f"contact residual {name} = {res[i]:.3g} > {limits[i]:g} at t = "
                f"{t:.4g} s (integration drift: a smaller dt)"
            )
        self._check_plates(x, g, t)

    def _check(self, x, charts, t) -> tuple:
        """The checks of a state on the virtual machine (:meth:`_observe_state`, then
        :meth:`_fast_check`); returns its observation ``(residuals, energy, P, L)``."""
        obs, reg = self._observe_state(x, charts)
        limits = np.array([getattr(self.tolerances, name) for name in _RESIDUALS])
        self._fast_check(x, self.system_for(charts), t, obs[0], reg, limits)
        return obs

    def _plate_domains(self, g: GlobalSystem) -> list:
        """``[(k, U block, domain)]`` of the plane effectors with a plate edge (cached:
        ``builtin_kind`` builds a surface)."""
        if g.name not in self._plates:
            self._plates[g.name] = [
                (k, blk, eff.domain)
                for k, (eff, blk) in enumerate(((g.effector1, "U1"), (g.effector2, "U3")))
                if eff.domain is not None and builtin_kind(eff) == "plane"
            ]
        return self._plates[g.name]

    def _check_plates(self, x, g: GlobalSystem, t: float) -> None:
        """A contact past a plane effector's plate edge (its chart's domain) by more than
        ``tolerances.plate_overhang`` is a lost grasp: :class:`SimulationError`."""
        X, over = g.state_layout, self.tolerances.plate_overhang
        for k, blk, domain in self._plate_domains(g):
            (a, b), (c, d) = domain
            u, v = x[X[blk]]
            out = max(a - u, u - b, c - v, v - d)
            if out > over:
                raise SimulationError(
                    f"effector {k + 1}: the contact ({u:.4g}, {v:.4g}) m is {out:.3g} m past "
                    f"its plate's edge at t = {t:.4g} s (plate {domain}; a lost grasp)"
                )

    def _result(self, X, taus, chs, events, ints, lams, drift, obs) -> GlobalRun:
        K = X.shape[0]
        R = _rows([o[0] for o in obs], len(_RESIDUALS))
        res = {n: R[:, i] for i, n in enumerate(_RESIDUALS)}
        energy = np.hstack([o[1] for o in obs]).astype(float)
        P = _rows([o[2] for o in obs], 3)
        Lm = _rows([o[3] for o in obs], 3)
        lams = _rows(lams, 8) if len(lams) else np.zeros((0, 8))
        return GlobalRun(
            t=np.arange(K) * self.dt,
            x=X,
            tau=taus.reshape(-1, self.layout.ntau),
            charts=chs,
            switches=tuple(events),
            residuals=res,
            unit_drift=drift,
            energy=energy,
            work=ints[:, 0],
            momentum=P,
            impulse=ints[:, 1:4],
            angular=Lm,
            angular_impulse=ints[:, 4:7],
            lam=lams.reshape(-1, 8),
            layout=self.layout,
        )


# ---------------------------------------------------------------------- a demonstration
def _rot(axis: int, a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


@dataclass(frozen=True)
class TumbleReference:
    """An exact rolling motion of a ball between two parallel plates that both pitches
    the ball through +-pi/2 and rolls each contact over a pole of the sphere chart twice.

    The contacts lie on the world y axis through the ball's centre ``centre``. In a frame
    turning about that axis at ``pitch_rate`` [rad/s] the ball turns about the world x
    axis by ``phi(t) = -amplitude sin(pi t / period)`` relative to the plates, which
    translate along the turning z axis by ``+-radius phi``; every constraint (touching,
    opposite normals, no slip, no spin) holds exactly along it. The ball starts with the
    contacts at polar angle ``u0`` from the chart's poles (``amplitude = 2 u0`` crosses
    each pole at ``period / 6`` and ``5 period / 6``). Poses are world ``(X, R)``.
    """

    centre: tuple[float, float, float]
    radius: float
    pitch_rate: float
    amplitude: float
    period: float
    R2_0: tuple
    X1_0: tuple
    R1_0: tuple
    X3_0: tuple
    R3_0: tuple
    U1_0: tuple = (0.0, 0.0)
    U3_0: tuple = (0.0, 0.0)

    def phi(self, t: float) -> tuple[float, float]:
        """``(phi, phi')`` [rad, rad/s] of the relative rolling at ``t``."""
        w = math.pi / self.period
        return -self.amplitude * math.sin(w * t), -self.amplitude * w * math.cos(w * t)

    def poses(self, t: float) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """``{"effector1": (X, R), "object": ..., "effector2": ...}`` at ``t``."""
        c = np.array(self.centre)
        ph, _ = self.phi(t)
        Rr = _rot(1, self.pitch_rate * t)
        ez = np.array([0.0, 0.0, 1.0])
        out = {"object": (c, Rr @ _rot(0, ph) @ np.array(self.R2_0))}
        for key, X0, R0, sgn in (
            ("effector1", self.X1_0, self.R1_0, 1.0),
            ("effector2", self.X3_0, self.R3_0, -1.0),
        ):
            out[key] = (
                c + Rr @ (np.array(X0) - c + sgn * self.radius * ph * ez),
                Rr @ np.array(R0),
            )
        return out

    def twists(self, t: float) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """``{key: (v, w)}``: world velocity of each frame origin and world angular velocity."""
        c = np.array(self.centre)
        _, phd = self.phi(t)
        Rr = _rot(1, self.pitch_rate * t)
        wy = np.array([0.0, self.pitch_rate, 0.0])
        ez, ex = np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])
        P = self.poses(t)
        out = {"object": (np.zeros(3), wy + Rr @ (phd * ex))}
        for key, sgn in (("effector1", 1.0), ("effector2", -1.0)):
            X = P[key][0]
            out[key] = (np.cross(wy, X - c) + Rr @ (sgn * self.radius * phd * ez), wy)
        return out

    def _nu(self, t: float) -> np.ndarray:
        """The reference's ``nu`` (10): ``[X2', w2 (body), U1', U3']``."""
        _, phd = self.phi(t)
        ez = np.array([0.0, 0.0, 1.0])
        R2 = self.poses(t)["object"][1]
        w = self.twists(t)["object"][1]
        d1 = (np.array(self.R1_0).T @ ez)[:2]  # index-ok: a plate point's (x, y)
        d3 = (np.array(self.R3_0).T @ ez)[:2]  # index-ok: a plate point's (x, y)
        return np.concatenate([np.zeros(3), R2.T @ w, -self.radius * phd * d1,
                               self.radius * phd * d3])  # fmt: skip

    def many(self, ts) -> GlobalReferences:
        """:meth:`outputs` at the times ``ts`` (K,), each field stacked along a first axis
        (``X2`` (K, 3), ``R2`` (K, 3, 3), ..., ``Q2`` (K, 4)): what a chunk of the closed
        loop samples (:meth:`GlobalTracker.reference_chunk`), vectorised and in closed form:
        the attitude ``Q2 = q_y(pitch_rate t) q_x(phi) Q2_0`` (the turn about the world y
        axis, the rolling about x, the start), its body rates ``R2_0^T (phi', pitch_rate
        cos phi, -pitch_rate sin phi)`` (the turn about y commutes with nothing but leaves
        the y axis fixed); the accelerations by the central difference of :meth:`outputs`.
        The same numbers as :meth:`poses` and :meth:`twists` to round-off (tested)."""
        ts = np.asarray(ts, float).ravel()
        K, h = ts.size, 1e-5
        w = math.pi / self.period
        t3 = np.concatenate([ts, ts + h, ts - h])
        ph3 = -self.amplitude * np.sin(w * t3)
        phd3 = -self.amplitude * w * np.cos(w * t3)
        pr = self.pitch_rate
        wb = np.stack([phd3, pr * np.cos(ph3), -pr * np.sin(ph3)], 1) @ np.array(self.R2_0)
        ez = np.array([0.0, 0.0, 1.0])
        d1 = (np.array(self.R1_0).T @ ez)[:2]  # index-ok: a plate point's (x, y)
        d3 = (np.array(self.R3_0).T @ ez)[:2]  # index-ok: a plate point's (x, y)
        nu3 = np.concatenate(
            [np.zeros((3 * K, 3)), wb, -self.radius * phd3[:, None] * d1,
             self.radius * phd3[:, None] * d3], axis=1,
        )  # fmt: skip
        ph = ph3[:K]
        a, b = 0.5 * pr * ts, 0.5 * ph
        z = np.zeros(K)
        qy = np.stack([np.cos(a), z, np.sin(a), z], 1)
        qx = np.stack([np.cos(b), np.sin(b), z, z], 1)
        Q2 = _qmul(_qmul(qy, qx), quat_from_matrix(np.array(self.R2_0))[None, :])
        return GlobalReferences(
            X2=np.tile(np.array(self.centre), (K, 1)),
            R2=quat_rotations(Q2),
            U1=np.array(self.U1_0) - self.radius * ph[:, None] * d1,
            U3=np.array(self.U3_0) + self.radius * ph[:, None] * d3,
            nu=nu3[:K],
            nud=(nu3[K : 2 * K] - nu3[2 * K :]) / (2 * h),
            Q2=Q2,
        )

    def __call__(self, t: float) -> GlobalReference:
        """:meth:`outputs` (a reference for :class:`GlobalTracker`, with :meth:`many`)."""
        return self.outputs(t)

    def outputs(self, t: float) -> GlobalReference:
        """The chart-free outputs of :class:`~casroll.control.global_law.GlobalTracker` along
        the reference at ``t`` (:meth:`many` at one time; accelerations by a central
        difference of the rates)."""
        r = self.many([float(t)])
        return GlobalReference(*(getattr(r, f.name)[0] for f in fields(GlobalReference)))


def tumble_motion(
    sim: GlobalSimulator,
    pitch_rate: float = 1.2,
    period: float = 2.0,
    u0: float = 0.6,
    squeeze: float = 20.0,
    gains: tuple[float, float, float, float] = (2000.0, 120.0, 20.0, 0.6),
) -> tuple[np.ndarray, Law, TumbleReference]:
    """The demonstration the RPY system cannot run (:class:`TumbleReference`) for the
    paper's ball between two plates: ``(x0, law, reference)``.

    ``x0`` is the reference's state at ``t = 0`` (speeds by least squares on ``xi = S1
    nu``, exact as the reference rolls); ``law`` a PD on each effector's pose and twist
    towards the reference (``gains = (kp [N/m], kd [N s/m], kr [N m/rad], kw [N m s/rad])``,
    the attitude error the rotation vector of ``R_ref R^T``), plus ``squeeze`` [N] along the
    line between the contacts (:func:`squeeze_law`).
    """
    g = sim.system_for()
    L, LX = g.layout, g.state_layout
    r = float(g.obj1.params.get("radius", 0.0))
    if g.obj1.name != "sphere" or r <= 0:
        raise ValueError("tumble_motion: the object must be the built-in sphere")
    c = np.array([0.0, 0.0, 0.5])
    R2_0 = _rot(0, -(math.pi / 2 - u0))
    Q2 = quat_from_matrix(R2_0)
    Uc1 = [0.0, 0.0, u0, math.pi / 2, math.pi / 2]
    Uc2 = [0.0, 0.0, math.pi - u0, -math.pi / 2, -math.pi / 2]
    x = g.consistent_state(c, Q2, Uc1, Uc2)
    # start each plate's contact 0.06 m along the direction the contact will move
    ez = np.array([0.0, 0.0, 1.0])
    for k, b, sgn in ((1, 1, 1.0), (2, 3, -1.0)):
        R = np.array(quat_rotation(x[LX[f"Q{b}"]]))
        d = R.T @ ez
        Uc = Uc1 if k == 1 else Uc2
        Uc[0], Uc[1] = -sgn * r * u0 * d[0], -sgn * r * u0 * d[1]  # index-ok: plate (x, y)
    x = g.consistent_state(c, Q2, Uc1, Uc2)
    pose = {b: (x[LX[f"X{b}"]], np.array(quat_rotation(x[LX[f"Q{b}"]]))) for b in (1, 3)}
    ref = TumbleReference(
        tuple(c), r, float(pitch_rate), 2.0 * u0, float(period), _tup(R2_0),
        tuple(pose[1][0]), _tup(pose[1][1]), tuple(pose[3][0]), _tup(pose[3][1]),
        tuple(Uc1[:2]), tuple(Uc2[:2]),  # index-ok: a contact's plate point
    )  # fmt: skip
    tw = ref.twists(0.0)
    Sp = g.speeds
    xi = np.zeros(18)
    for key, b in (("effector1", 1), ("object", 2), ("effector2", 3)):
        v, w = tw[key]
        R = np.array(quat_rotation(x[LX[f"Q{b}"]]))
        xi[Sp[f"v{b}"]], xi[Sp[f"w{b}"]] = v, R.T @ w
    S1 = np.array(g.S1(x[LX["q"]], x[LX["U"]]), float)
    nu, *_ = np.linalg.lstsq(S1, xi, rcond=None)
    x[LX["nu"]] = nu
    press = squeeze_law(squeeze)
    kp, kd, kr, kw = gains

    def law(t: float, x: np.ndarray, gsys: GlobalSystem) -> np.ndarray:
        tau = press(t, x, gsys)
        P, T = ref.poses(t), ref.twists(t)
        Sx = np.array(gsys.S1(x[LX["q"]], x[LX["U"]]), float) @ x[LX["nu"]]
        for k, b, key in ((1, 1, "effector1"), (2, 3, "effector2")):
            X, Rk = x[LX[f"X{b}"]], np.array(quat_rotation(x[LX[f"Q{b}"]]))
            v, w = Sx[Sp[f"v{b}"]], Rk @ Sx[Sp[f"w{b}"]]
            Xr, Rr = P[key]
            vr, wr = T[key]
            E = Rr @ Rk.T
            qe = quat_from_matrix(E, sign_of=[1.0, 0.0, 0.0, 0.0])
            rotvec = 2.0 * math.atan2(np.linalg.norm(qe[1:]), qe[0]) * _unit(qe[1:])
            tau[L.tau[f"arm{k}_force"]] += kp * (Xr - X) + kd * (vr - v)
            tau[L.tau[f"arm{k}_torque"]] += kr * rotvec + kw * (wr - w)
        return tau

    return x, law, ref


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products of the rows of ``a`` and ``b`` (K, 4) (or (1, 4))."""
    aw, av, bw, bv = a[:, :1], a[:, 1:], b[:, :1], b[:, 1:]  # index-ok: quaternion parts
    w = aw * bw - np.sum(av * bv, axis=1, keepdims=True)
    return np.concatenate([w, aw * bv + bw * av + np.cross(av, bv)], axis=1)


def _rows(parts: list, n: int) -> np.ndarray:
    """Rows (``n``,) and blocks of rows (``m x n``) stacked into one ``(K, n)`` array."""
    if not parts:
        return np.zeros((0, n))
    return np.vstack([np.asarray(p, float).reshape(-1, n) for p in parts])


def _last(rows: list) -> np.ndarray:
    """The last row of a list of rows and blocks of rows."""
    r = rows[-1]
    return r if r.ndim == 1 else r[-1]


def _content_name(prefix: str, charts) -> str:
    """A Function's name from what it computes (``prefix`` and the chart assignment), not
    from the system's name: the compile cache is keyed by content, so systems of the
    same physics share one library."""
    return f"{prefix}_" + "".join(str(int(c)) for c in charts)


def _buffer_call(D: DirectFunction) -> Callable:
    """``(x, yd, yd_dot, yd_ddot, params) -> (tau, lambda, cone_ok)`` on the buffers of
    ``D`` (vectors of the right sizes; copies out); ``.direct`` is ``D``."""
    bi, bo, call = D.in_np, D.out_np, D.call

    def ev(x, yd, yd1, yd2, p, _keep=D):  # D owns the buffers: keep it alive
        bi[0][:], bi[1][:], bi[2][:], bi[3][:], bi[4][:] = x, yd, yd1, yd2, p
        call()
        return bo[0].copy(), bo[1].copy(), float(bo[2][0])

    ev.direct = D  # the buffers, for a caller that wants no copies
    return ev


def _tup(R: np.ndarray) -> tuple:
    return tuple(map(tuple, np.asarray(R, float).tolist()))


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-300 else np.zeros(3)
