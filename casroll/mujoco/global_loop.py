"""The global (quaternion) system in MuJoCo's loop: the reorientations with MuJoCo as the plant.

The chart-free law of :class:`~casroll.control.global_law.GlobalTracker` drives MuJoCo's
free bodies (the ball and the two plates, :func:`~casroll.mujoco.scene.build_model`'s
scene, driven only by ``xfrc_applied``), reading the state of
:class:`~casroll.model.global_system.GlobalSystem` rebuilt from MuJoCo at every control
period (:class:`GlobalStateReader`):

* **attitudes** are MuJoCo's own quaternions (``qpos``, scalar first, the convention of
  :mod:`casroll.model.attitude`), each on the sign of the previous state's (a quaternion
  and its negative are one attitude; the sign keeps the state continuous). No angle
  appears anywhere in the loop, so no pose is singular;
* **speeds** ``xi = [v1, w1, v2, w2, v3, w3]`` are MuJoCo's free-joint velocities as they
  are (the frame origin's world velocity, the body-frame angular velocity), and ``nu``
  the least-squares solution of ``xi = S1 nu``;
* **contacts**: each contact's chart points by the Newton fit of the two surfaces facing
  each other (:func:`~casroll.mujoco.state.contact_fit_function`) on the charts in use,
  then the global simulator's switch rule and re-expression
  (:meth:`~casroll.sim.global_sim.GlobalSimulator.switch`: a contact whose chart's
  regularity fell below the atlas' ``switch_below`` moves to the most regular chart), so
  the state the law reads is on the chart the global simulator would use at that time.

Every control period (1 kHz, zero-order hold) the law's world wrench on each plate
(``tau = [F1, T1, F3, T3]``: a world force through the plate frame's origin and the world
torque about it) is applied at the plate's centre of mass as ``(F, T - (R c) x F)``, and
MuJoCo steps ``period / dt`` times (the law's reference is sampled once for the whole
control grid when it can be, :meth:`~ocp.global_plan.PlanReference.many`: a plan's
polynomial per call was three quarters of a period's CPU); every MuJoCo step is measured
as in the two-contact loop (:class:`~casroll.mujoco.loop.ContactLog`,
:func:`~casroll.mujoco.loop.log_contact_step`: found, normal force, slip and spin speed,
penetration, the tangential force). A contact MuJoCo stops reporting ends the run
(``lost``).

:func:`global_casroll_loop` is casroll's own loop of the same law
(:class:`~casroll.sim.global_sim.GlobalSimulator`, RK4 at a quarter of the control
period, the law sampled and held at the control rate) and :func:`compare_global` the
differences, judged against the two-contact loop's targets
(:class:`~casroll.mujoco.compare.LoopTargets`). :func:`run_reorient` tracks a stored
reorientation plan (:mod:`ocp.global_plan`) both ways (``casroll mujoco reorient``).
"""

from __future__ import annotations

import copy
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from casroll.base.files import save_npz
from casroll.codegen.loader import DirectFunction
from casroll.control.global_law import GlobalReference, GlobalTracker, rotation_vector
from casroll.model.attitude import quat_rotation
from casroll.model.layout import LAMBDA
from casroll.mujoco.compare import LoopTargets, _judge
from casroll.mujoco.loop import (
    ContactLog,
    LoopSettings,
    log_contact_step,
    loop_contact_settings,
    lost_contact,
    require_mujoco,
    watch_step,
)
from casroll.mujoco.scene import PlantDrive, build_model
from casroll.mujoco.state import contact_fit_function, solve_contact_fit
from casroll.sim.global_sim import SURFACES, GlobalRun, GlobalSimulator, Switch
from ocp.global_plan import PlanReference

__all__ = [
    "GlobalMujocoLoop",
    "GlobalMujocoRun",
    "GlobalStateReader",
    "ReorientMujocoRun",
    "compare_global",
    "global_casroll_loop",
    "run_reorient",
]

#: The three free bodies of the scene, in the order of the global state's poses.
_BODIES = ("effector1", "object", "effector2")


@dataclass(frozen=True, eq=False)
class GlobalStateReader:
    """The global system's state from the three bodies' poses and twists (module doc), on
    the charts of ``sim``'s atlases, switched by ``sim``'s rule."""

    sim: GlobalSimulator
    _fits: dict = field(default_factory=dict, repr=False)
    _S1s: dict = field(default_factory=dict, repr=False)

    def _fit(self, k: int, ce: int, co: int) -> DirectFunction:
        key = (k, ce, co)
        if key not in self._fits:
            eff = self.sim.atlases[f"effector{k + 1}"].charts[ce]
            obj = self.sim.atlases["obj"].charts[co]
            name = f"{self.sim.system.name}_global_fit{k + 1}_{ce}{co}"
            self._fits[key] = DirectFunction(contact_fit_function(eff, obj, name))
        return self._fits[key]

    def _S1(self, charts: tuple[int, ...]) -> DirectFunction:
        if charts not in self._S1s:
            self._S1s[charts] = DirectFunction(self.sim.system_for(charts).S1)
        return self._S1s[charts]

    def state(self, bodies, prev: np.ndarray, charts: tuple[int, ...]) -> np.ndarray:
        """The state in the charts ``charts`` from ``bodies`` = three ``(p, Q, v, w_b)``
        (effector 1, the object, effector 2: frame origin [m], quaternion ``(w, x, y, z)``,
        origin velocity in the world [m/s], angular velocity in body axes [rad/s]);
        ``prev`` the previous state (quaternion signs, Newton's start). ``ValueError``
        when a contact cannot be fitted (the bodies separated)."""
        g = self.sim.system_for(charts)
        L, X, Sp = g.layout, g.state_layout, g.speeds
        q, xi = np.zeros(L.nq), np.zeros(Sp.size)
        R = []
        for b, (p, Q, v, w) in zip((1, 2, 3), bodies, strict=True):
            Q = np.asarray(Q, float)
            if float(Q @ prev[X[f"Q{b}"]]) < 0:
                Q = -Q
            q[L.q[f"X{b}"]], q[L.q[f"Q{b}"]] = p, Q
            xi[Sp[f"v{b}"]], xi[Sp[f"w{b}"]] = v, w
            R.append(np.asarray(quat_rotation(Q), float))
        U = np.zeros(L.nU)
        Uprev = prev[X["U"]]
        X2 = q[L.q["X2"]]
        for k, b in ((0, 1), (1, 3)):
            sl = L.U[f"contact{k + 1}"]
            guess = Uprev[sl]
            fn = self._fit(k, charts[2 * k], charts[2 * k + 1])
            fit = solve_contact_fit(
                fn, k, q[L.q[f"X{b}"]], R[b - 1], X2, R[1], guess[:4], float(guess[4])
            )
            U[sl] = np.concatenate([fit.uv, [fit.psi]])
        S1 = self._S1(charts).matrices(q, U)[0]
        nu = np.linalg.lstsq(S1, xi, rcond=None)[0]
        return np.concatenate([q, U, nu])

    def read(
        self, bodies, prev: np.ndarray, charts: tuple[int, ...], t: float = 0.0, tau=None
    ) -> tuple[np.ndarray, tuple[int, ...], list[Switch]]:
        """:meth:`state` in ``charts``, then the global simulator's chart switches
        (:meth:`~casroll.sim.global_sim.GlobalSimulator.switch`): ``(x, charts, switches)``."""
        x = self.state(bodies, prev, charts)
        return self.sim.switch(x, charts, t, tau)


class _OnGrid:
    """A reference sampled once at the control times ``ts`` (its ``many(ts)`` when it has
    one, e.g. :meth:`~ocp.global_plan.PlanReference.many`: the plan's polynomial evaluated
    for all the times at once, the same numbers as a call per time) and served at those
    times; any other time, or a reference without ``many``, is the reference's own call."""

    def __init__(self, reference, ts: np.ndarray) -> None:
        self.reference, self.ts = reference, np.asarray(ts, float)
        many = getattr(reference, "many", None)
        self.rows = None if many is None else many(self.ts)
        self.period = float(self.ts[1] - self.ts[0]) if self.ts.size > 1 else 1.0

    def __call__(self, t: float) -> GlobalReference:
        i = int(round(t / self.period))
        r = self.rows
        if r is None or not (0 <= i < self.ts.size and abs(self.ts[i] - t) <= 1e-12):
            return self.reference(t)
        return GlobalReference(r.X2[i], r.R2[i], r.U1[i], r.U3[i], r.nu[i], r.nud[i])


def _bodies(data, drive: PlantDrive) -> list[tuple]:
    """``(p, Q, v, w_b)`` of the three free bodies from MuJoCo's ``qpos`` / ``qvel``."""
    out = []
    for qa, va in zip(drive.qadr, drive.vadr, strict=True):
        out.append(
            (
                data.qpos[qa : qa + 3].copy(),
                data.qpos[qa + 3 : qa + 7].copy(),
                data.qvel[va : va + 3].copy(),
                data.qvel[va + 3 : va + 6].copy(),
            )
        )
    return out


@dataclass
class GlobalMujocoRun:
    """The global law with MuJoCo as the plant, on the control grid (n samples): ``t``
    (n), ``x`` (n, 41) the states rebuilt from MuJoCo (what the law read), ``tau`` (n, 12)
    the law's wrenches, ``lam`` (n, 8) MuJoCo's contact forces in casroll's layout (the
    object's contact frames of ``x``, the first MuJoCo step of each period; the last row
    at the last state), ``charts`` (n, 4) the chart of each contact point
    (:data:`~casroll.sim.global_sim.SURFACES` order), ``switches`` the chart switches;
    ``contacts`` per MuJoCo step (:class:`~casroll.mujoco.loop.ContactLog`), ``forces``
    per MuJoCo step (``time``, ``tangential`` (S, 2, 3) world [N], ``torsion`` (S, 2)
    [N m]), ``mu`` MuJoCo's Coulomb coefficient; ``lost`` None or ``{t, contact,
    message}``; ``meta`` the settings and times."""

    t: np.ndarray
    x: np.ndarray
    tau: np.ndarray
    lam: np.ndarray
    charts: np.ndarray
    switches: tuple[Switch, ...]
    contacts: ContactLog
    forces: dict
    mu: float
    lost: dict | None = None
    meta: dict = field(default_factory=dict)

    @property
    def cone_margin(self) -> np.ndarray:
        """``mu fn - |Ft|`` (S, 2) [N] per MuJoCo step and contact (MuJoCo's forces)."""
        ft = np.linalg.norm(self.forces["tangential"], axis=2)
        return self.mu * self.contacts.normal_force - ft

    def save(self, folder: Path | str, name: str = "reorient_mujoco") -> list[Path]:
        """``<name>.npz`` (the control-grid arrays, the switches as rows ``[t, contact
        point, i, j]``, ``meta`` as JSON) and ``<name>_contacts.npz`` (per MuJoCo step)."""
        folder = Path(folder)
        arrays = {k: getattr(self, k) for k in ("t", "x", "tau", "lam", "charts")}
        arrays["switches"] = np.array(
            [[s.t, [n for _, n in SURFACES].index(_U_OF[s.surface]), s.i, s.j]
             for s in self.switches], float
        ).reshape(-1, 4)  # fmt: skip
        arrays["meta"] = np.array(json.dumps({**self.meta, "lost": self.lost}))
        log = self.contacts.arrays()
        log["tangential"] = self.forces["tangential"]
        log["torsion"] = self.forces["torsion"]
        log["cone_margin"] = self.cone_margin
        log["meta"] = np.array(
            json.dumps({"units": {**ContactLog.UNITS, "tangential": "N", "torsion": "N m",
                                  "cone_margin": "N"}, "mu": self.mu, "lost": self.lost})
        )  # fmt: skip
        return [
            save_npz(folder / f"{name}.npz", arrays),
            save_npz(folder / f"{name}_contacts.npz", log),
        ]


#: A switch's contact point (its label) -> its U block.
_U_OF = {
    "effector 1": "U1",
    "object at contact 1": "U2",
    "effector 2": "U3",
    "object at contact 2": "U4",
}


@dataclass(eq=False)
class GlobalMujocoLoop:
    """The law of a :class:`~casroll.control.global_law.GlobalTracker` in MuJoCo's loop
    (module doc). ``sim``: the global simulator whose atlases, systems and switch rule the
    state reader uses (and which compiles the tracker's law: :meth:`run` asks it to);
    ``settings`` as the two-contact loop's (:class:`~casroll.mujoco.loop.LoopSettings`)."""

    sim: GlobalSimulator
    tracker: GlobalTracker
    settings: LoopSettings = field(default_factory=LoopSettings)

    def __post_init__(self) -> None:
        if not isinstance(self.tracker, GlobalTracker):
            raise TypeError(
                f"GlobalMujocoLoop: tracker must be a GlobalTracker, got "
                f"{type(self.tracker).__name__}"
            )

    def run(
        self,
        x0,
        T: float,
        mu: float,
        charts: tuple[int, int, int, int] = (0, 0, 0, 0),
        loci: dict | None = None,
    ) -> GlobalMujocoRun:
        """Run ``T`` seconds (a whole number of control periods) from the consistent global
        state ``x0`` in the charts ``charts``; ``mu`` MuJoCo's Coulomb coefficient (times
        ``settings.plant.friction_scale``). ``loci``: chart points the geoms must cover
        (``{"effector1", "object", "effector2"}`` -> (K, 2), the object's in its chart 0);
        default the initial contact points."""
        mj = require_mujoco()
        sim, tr = self.sim, self.tracker
        charts = tuple(int(c) for c in charts)
        g0 = sim.system_for(charts)
        L, X = g0.layout, g0.state_layout
        x0 = X.check(x0, "x0")
        bad = {k: v for k, v in g0.consistency(x0).items() if k != "unit" and v > 1e-8}
        if bad:
            raise ValueError(f"GlobalMujocoLoop.run: x0 is not a consistent state ({bad})")
        x0 = g0.normalize(x0)
        if not (isinstance(mu, (int, float)) and math.isfinite(mu) and mu > 0):
            raise ValueError(f"GlobalMujocoLoop.run: mu must be a positive number, got {mu!r}")
        cs = self.settings.contact or loop_contact_settings(float(mu))
        nsub = self.settings.substeps(cs.dt)
        period = nsub * cs.dt
        N = int(round(T / period))
        if N < 1 or abs(N * period - T) > 1e-9:
            raise ValueError(f"T = {T!r} s must be a positive whole number of control periods")
        if loci is None:
            loci = {
                "effector1": x0[X["U1"]][None],
                "object": np.vstack([self._chart0(x0[X[b]], c) for b, c in
                                     (("U2", charts[1]), ("U4", charts[3]))]),
                "effector2": x0[X["U3"]][None],
            }  # fmt: skip
        model, _, geoms = build_model(sim.system, loci, cs, self.settings.plant)
        data = mj.MjData(model)
        drive = PlantDrive(model, sim.system)
        bid = drive.bid
        coms = [np.asarray(b.com, float) for b in (g0.effector1_body, g0.effector2_body)]
        self._set_state(data, drive, x0, charts)
        mj.mj_forward(model, data)
        gid = {model.geom(f"effector{k}").id: k - 1 for k in (1, 2)}
        obj_geom = model.geom("object").id
        reader = GlobalStateReader(sim)
        steps = N * max(1, int(round(period / sim.dt)))  # the simulator's steps of this run
        sim.compile_law(tr, steps)  # the law in C for a long run (the simulator's rule)
        ts = period * np.arange(N + 1)
        tr = copy.copy(tr)  # the same law (bound evaluators, cone_failures): the reference
        tr.reference = _OnGrid(tr.reference, ts)  # sampled once on the control grid
        n = N + 1
        xs = np.full((n, L.nx), np.nan)
        taus = np.full((n, L.ntau), np.nan)
        lams = np.full((n, L.nlam), np.nan)
        chs = np.zeros((n, 4), int)
        S = N * nsub
        log_ = {
            k: np.zeros((S, 2), bool if k == "found" else float)
            for k in ("found", "normal_force", "slip_speed", "spin_speed", "penetration")
        }
        fx = {"time": np.zeros(S), "tangential": np.zeros((S, 2, 3)), "torsion": np.zeros((S, 2))}
        f6 = np.zeros(6)
        bad_w = [mj.mjtWarning.mjWARN_BADQACC, mj.mjtWarning.mjWARN_BADQPOS]
        bad_w.append(mj.mjtWarning.mjWARN_BADQVEL)
        hold = float(self.settings.lost_after) - 0.5 * cs.dt
        away: list[int | None] = [None, None]
        events: list[Switch] = []
        x_prev, tau, lost, last, s = x0, np.zeros(L.ntau), None, n - 1, 0
        tic, cpu0 = time.perf_counter(), time.process_time()
        for i in range(n):
            try:
                x, charts, ev = reader.read(_bodies(data, drive), x_prev, charts, ts[i], tau)
            except ValueError as err:
                lost = {"t": float(ts[i]), "contact": None, "message": f"t = {ts[i]:.4g} s: {err}"}
                last = i - 1
                break
            events += ev
            g = sim.system_for(charts)
            xs[i], chs[i], x_prev = x, charts, x
            tau = np.asarray(tr(float(ts[i]), x, g), float)
            taus[i] = tau
            if i == N:
                lams[i] = self._lam(mj, model, data, x, g, gid, obj_geom, f6)
                break
            for k, b in ((0, 1), (1, 3)):  # the wrench held for the period (zero-order hold)
                F = tau[L.tau[f"arm{k + 1}_force"]]
                Tq = tau[L.tau[f"arm{k + 1}_torque"]]
                Rb = np.asarray(quat_rotation(x[X[f"Q{b}"]]), float)
                data.xfrc_applied[bid[2 * k], :3] = F
                data.xfrc_applied[bid[2 * k], 3:] = Tq - np.cross(Rb @ coms[k], F)
            for j in range(nsub):
                mj.mj_step(model, data)
                if j == 0:
                    lams[i] = self._lam(mj, model, data, x, g, gid, obj_geom, f6)
                log_contact_step(mj, model, data, s, log_, gid, obj_geom, f6, cs, fx)
                s += 1
                c = watch_step(data, bad_w, s, cs.dt, log_["found"][s - 1], away, hold)
                if c is not None and lost is None:
                    lost = lost_contact(c, away[c] * cs.dt)
            if lost is not None:
                last = i
                break
        wall, cpu = time.perf_counter() - tic, time.process_time() - cpu0
        keep = slice(0, last + 1)
        contacts = ContactLog(t=cs.dt * np.arange(s), **{k: v[:s] for k, v in log_.items()})
        meta = {
            "system": sim.system.name,
            "plant": "mujoco",
            "mujoco_version": mj.__version__,
            "control_rate": self.settings.control_rate,
            "dt": cs.dt,
            "T": float(ts[keep][-1]) if last >= 0 else 0.0,
            "wall_time_s": wall,
            "cpu_time_s": cpu,
            "law": tr.path,
            "params": tr.params.tolist(),
            "friction": float(mu) * self.settings.plant.friction_scale,
            "geoms": {k: gm.note for k, gm in geoms.items()},
            "contacts": contacts.summary(),
            "state": "true (from MuJoCo)",
        }
        return GlobalMujocoRun(
            ts[keep], xs[keep], taus[keep], lams[keep], chs[keep], tuple(events), contacts,
            {k: v[:s] for k, v in fx.items()}, float(mu) * self.settings.plant.friction_scale,
            lost, meta,
        )  # fmt: skip

    def _chart0(self, uv, chart: int) -> np.ndarray:
        """An object chart point in the object's chart 0 (the geom sizing's chart)."""
        atlas = self.sim.atlases["obj"]
        if chart == 0:
            return np.asarray(uv, float)
        return np.array(atlas.locate(0, atlas.point(chart, float(uv[0]), float(uv[1]))))

    def _set_state(self, data, drive: PlantDrive, x: np.ndarray, charts) -> None:
        """``qpos``, ``qvel`` of the three free bodies from the global state (the
        quaternions as they are, ``xi = S1 nu``)."""
        g = self.sim.system_for(charts)
        X, Sp = g.state_layout, g.speeds
        xi = np.array(g.S1(x[X["q"]], x[X["U"]]), float) @ x[X["nu"]]
        for b, qa, va in zip((1, 2, 3), drive.qadr, drive.vadr, strict=True):
            data.qpos[qa : qa + 3] = x[X[f"X{b}"]]
            data.qpos[qa + 3 : qa + 7] = x[X[f"Q{b}"]]
            data.qvel[va : va + 3] = xi[Sp[f"v{b}"]]
            data.qvel[va + 3 : va + 6] = xi[Sp[f"w{b}"]]

    @staticmethod
    def _lam(mj, model, data, x, g, gid, obj_geom, f6) -> np.ndarray:
        """MuJoCo's contact forces in casroll's ``lambda`` layout (the object's contact
        frames of ``x`` in its charts)."""
        from casroll.mujoco.loop import contact_pair

        _, C1, _, C2 = (np.array(a, float) for a in g.contact_world(x))
        lam = np.zeros(LAMBDA.size)
        for i in range(data.ncon):
            c = data.contact[i]
            k, sign = contact_pair(c, gid, obj_geom)
            if k is None:
                continue
            mj.mj_contactForce(model, data, i, f6)
            frame = c.frame.reshape(3, 3)
            fw = sign * (frame.T @ f6[:3])
            mz = sign * f6[3] * frame[0]
            C = C1 if k == 0 else C2
            blk = LAMBDA[f"contact{k + 1}"]
            lam[blk] += np.r_[C.T @ fw, C[:, 2] @ mz]
        return lam


def global_casroll_loop(
    sim: GlobalSimulator,
    tracker: GlobalTracker,
    x0,
    T: float,
    control_rate: float = 1000.0,
    charts: tuple[int, int, int, int] = (0, 0, 0, 0),
) -> GlobalRun:
    """casroll's own loop of the same law: ``sim.run`` (RK4 steps of ``sim.dt``, the law
    sampled every control period and held) for ``T`` seconds from ``x0`` in ``charts``."""
    return sim.run(x0, T, tracker, control_period=1.0 / control_rate, charts=charts)


def _points(sim: GlobalSimulator, x: np.ndarray, charts: np.ndarray) -> np.ndarray:
    """(n, 4, 3): the four contact points (:data:`~casroll.sim.global_sim.SURFACES`
    order) in their bodies' frames, each through the chart it is on [m]."""
    X = sim.system_for().state_layout
    out = np.zeros((x.shape[0], 4, 3))
    for j, (key, blk) in enumerate(SURFACES):
        atlas = sim.atlases[key]
        uv = x[:, X[blk]]
        for c in np.unique(charts[:, j]):
            rows = np.flatnonzero(charts[:, j] == c)
            f = atlas.charts[int(c)].point.map(rows.size)
            out[rows, j] = np.array(f(uv[rows, 0], uv[rows, 1])).T
    return out


def _angle(Qa: np.ndarray, Qb: np.ndarray) -> np.ndarray:
    """Rotation angle [rad] between the attitudes of two rows of quaternions."""
    na, nb = np.linalg.norm(Qa, axis=1), np.linalg.norm(Qb, axis=1)
    d = np.abs(np.sum(Qa * Qb, axis=1)) / (na * nb)
    return 2.0 * np.arccos(np.clip(d, -1.0, 1.0))


def compare_global(
    sim: GlobalSimulator,
    run: GlobalMujocoRun,
    ref: GlobalRun,
    skip: float = 0.01,
    targets: LoopTargets | None = None,
) -> dict:
    """Differences of the MuJoCo loop from casroll's global loop on the control grid and
    the checks against ``targets`` (default :class:`~casroll.mujoco.compare.LoopTargets`,
    the two-contact loop's for free effectors): the object's position [mm] and attitude
    [mrad] (the angle between the two quaternions' rotations), each of the four contact
    loci (the point in its body's frame, through the chart each run has it on) [mm], the
    normal forces' relative difference after ``skip`` [s] (MuJoCo starts at zero
    penetration, so at zero force), MuJoCo's slip distance, no contact lost."""
    targets = targets or LoopTargets()
    X = sim.system_for().state_layout
    every = int(round(run.t[1] / sim.dt)) if run.t.size > 1 else 1
    n = min(run.t.size, (ref.t.size - 1) // every + 1)
    if n == 0 or not np.allclose(run.t[:n], ref.t[: every * (n - 1) + 1 : every], atol=1e-9):
        raise ValueError("the two loops are not on the same time grid")
    xm = run.x[:n]
    xc = ref.x[: every * (n - 1) + 1 : every]
    cc = ref.charts[: every * (n - 1) + 1 : every]
    dpos = np.linalg.norm(xm[:, X["X2"]] - xc[:, X["X2"]], axis=1)
    ang = _angle(xm[:, X["Q2"]], xc[:, X["Q2"]])
    loci = np.linalg.norm(_points(sim, xm, run.charts[:n]) - _points(sim, xc, cc), axis=2)
    # forces: ref.lam[k] is at the start of step k, so the control samples before the last
    m = min(n, (ref.lam.shape[0] - 1) // every + 1)
    cols = list(LAMBDA.indices(("F1z", "F2z")))
    fn_m = -run.lam[:m][:, cols]
    fn_c = -ref.lam[: every * (m - 1) + 1 : every][:, cols]
    late = run.t[:m] >= skip
    rel = np.abs(fn_m - fn_c)[late] / np.maximum(np.abs(fn_c[late]), 1e-9)
    cs = run.contacts.summary()
    out = {
        "T": float(run.t[n - 1]),
        "object_position_mm": float(1e3 * dpos.max()),
        "object_angle_mrad": float(1e3 * ang.max()),
        "loci_mm": [float(1e3 * loci[:, j].max()) for j in range(4)],
        "normal_force_rel": [float(rel[:, k].max()) if rel.size else None for k in range(2)],
        "normal_force_N": [
            float(np.abs(fn_m - fn_c)[late][:, k].max()) if rel.size else None for k in range(2)
        ],
        "slip_distance_mm": cs["slip_distance_mm"],
        "max_slip_speed_mm_s": cs["max_slip_speed_mm_s"],
        "contact_lost": run.lost,
        "skip_s": skip,
    }
    return _judge(out, max(out["loci_mm"]), targets, run.lost)


def _ref_cone_margin(ref: GlobalRun, mu: float) -> float:
    lam = ref.lam
    fn = -lam[:, LAMBDA.indices(("F1z", "F2z"))]
    ft = np.hypot(lam[:, LAMBDA.indices(("F1x", "F2x"))], lam[:, LAMBDA.indices(("F1y", "F2y"))])
    return float((mu * fn - ft).min())


@dataclass
class ReorientMujocoRun:
    """A reorientation plan tracked with MuJoCo as the plant (``run``) and in casroll's
    global simulator (``ref``), ``comparison`` (:func:`compare_global`) and ``summary``
    (JSON-ready: the comparison, the task's numbers on both plants, times)."""

    run: GlobalMujocoRun
    ref: GlobalRun
    comparison: dict
    summary: dict

    @property
    def lost(self) -> dict | None:
        return self.run.lost

    def save(self, folder: Path | str) -> list[Path]:
        """``reorient_mujoco.npz``, ``reorient_mujoco_contacts.npz`` (MuJoCo's loop) and
        ``reorient_global.npz`` (casroll's, :meth:`~casroll.sim.global_sim.GlobalRun.save`)."""
        folder = Path(folder)
        paths = self.run.save(folder, "reorient_mujoco")
        paths.append(self.ref.save(folder / "reorient_global.npz"))
        return paths


def run_reorient(
    plan,
    system,
    settings: LoopSettings | None = None,
    settle: float = 0.5,
    kp: float = 150.0,
    kd: float = 20.0,
    fn_min: float | None = None,
    cone_margin: float = 0.9,
    T: float | None = None,
    compiled: str = "auto",
    substeps: int = 4,
    skip: float = 0.01,
) -> ReorientMujocoRun:
    """Track a reorientation ``plan`` (a :class:`~ocp.plan.Plan` of the global system,
    ``meta["global"]``, from :class:`~ocp.global_plan.GlobalPlanner`) for ``system`` (the
    RPY system it was planned for: the paper's ball between two plates) with the law of
    :func:`ocp.global_plan.track_plan` (:class:`~casroll.control.global_law.GlobalTracker`,
    ``kp``, ``kd``, the ``"cone"`` squeeze designed for ``cone_margin`` times the plan's
    ``mu``, ``fn_min`` default the plan's) in MuJoCo's loop and in casroll's global
    simulator (RK4 at ``1 / (control_rate substeps)``), from the plan's start in the plan's
    chart, for ``T`` seconds (default the plan's ``T`` plus ``settle``, rounded up to a
    whole number of control periods); compared by :func:`compare_global`. The summary has,
    for either plant, the final attitude error against the plan's goal [mrad], the plates'
    contact points from their targets (the plan's end) [mm], the least friction-cone
    margin ``mu fn - |Ft|`` [N] and the normal forces' range [N] (MuJoCo's: per MuJoCo
    step after the start-up ``skip``)."""
    settings = settings or LoopSettings()
    meta = plan.meta
    pb = meta["problem"]
    mu = float(pb["mu"])
    fn_min = float(pb["fn_min"]) if fn_min is None else float(fn_min)
    chart = int(meta.get("chart", 0))
    charts = (0, chart, 0, chart)
    period = 1.0 / settings.control_rate
    sim = GlobalSimulator(system, dt=period / int(substeps), compiled=compiled)
    X = sim.system_for().state_layout
    if T is None:
        T = math.ceil((float(plan.T) + float(settle)) / period - 1e-9) * period
    ref_fn = PlanReference(plan, X)

    def tracker() -> GlobalTracker:
        return GlobalTracker(ref_fn, kp=kp, kd=kd, squeeze="cone", fn_min=fn_min,
                             mu=cone_margin * mu)  # fmt: skip

    x0 = np.asarray(plan.X[0], float)
    U = np.vstack([plan.X[:, X["U1"]], plan.Xc[:, X["U1"]]])
    U3 = np.vstack([plan.X[:, X["U3"]], plan.Xc[:, X["U3"]]])
    loop = GlobalMujocoLoop(sim, tracker(), settings)
    loci = {
        "effector1": U,
        "object": np.vstack([loop._chart0(x0[X[b]], chart) for b in ("U2", "U4")]),
        "effector2": U3,
    }
    tr_ref = tracker()
    tic, cpu0 = time.perf_counter(), time.process_time()
    ref = global_casroll_loop(sim, tr_ref, x0, T, settings.control_rate, charts)
    ref_wall, ref_cpu = time.perf_counter() - tic, time.process_time() - cpu0
    run = loop.run(x0, T, mu, charts, loci)
    cmp = compare_global(sim, run, ref, skip)
    R_goal = np.asarray(pb["rotation"], float) @ np.asarray(quat_rotation(x0[X["Q2"]]), float)
    U1T, U3T = plan.X[-1][X["U1"]], plan.X[-1][X["U3"]]

    def task_numbers(xT) -> dict:
        err = rotation_vector(np.asarray(quat_rotation(xT[X["Q2"]]), float).T @ R_goal)
        return {
            "attitude_error_mrad": float(1e3 * np.linalg.norm(err)),
            "contact_error_mm": [
                float(1e3 * np.linalg.norm(xT[X["U1"]] - U1T)),
                float(1e3 * np.linalg.norm(xT[X["U3"]] - U3T)),
            ],
            "object_position_error_mm": float(1e3 * np.linalg.norm(xT[X["X2"]] - x0[X["X2"]])),
        }

    late = run.contacts.t >= skip
    m = run.cone_margin[late] if late.any() else run.cone_margin
    mj_task = task_numbers(run.x[-1])
    mj_task["least_cone_margin_N"] = float(m.min()) if m.size else None
    fn = run.contacts.normal_force[late] if late.any() else run.contacts.normal_force
    mj_task["normal_force_N"] = [float(fn.min()), float(fn.max())] if fn.size else None
    mj_task["chart_switches"] = [[s.t, s.surface, s.i, s.j] for s in run.switches]
    g_task = task_numbers(ref.x[-1])
    g_task["least_cone_margin_N"] = _ref_cone_margin(ref, mu)
    fn_g = -ref.lam[:, LAMBDA.indices(("F1z", "F2z"))]
    g_task["normal_force_N"] = [float(fn_g.min()), float(fn_g.max())]
    g_task["chart_switches"] = [[s.t, s.surface, s.i, s.j] for s in ref.switches]
    wall = run.meta["wall_time_s"]
    summary = {
        "T": run.meta["T"],
        "plan": {
            "T": float(plan.T),
            "N": int(plan.N),
            "rolls": int(pb.get("rolls", 0)),
            "chart": chart,
            "rotation": pb["rotation"],
            "mu": mu,
        },
        "state": "true (from MuJoCo)",
        "law": run.meta["law"],
        "mujoco": mj_task,
        "global": g_task,
        "mujoco_vs_global": cmp,
        "contacts": {**run.contacts.summary(), "lost": run.lost},
        "ok": bool(
            cmp["ok"]
            and mj_task["attitude_error_mrad"] < 1.0
            and max(mj_task["contact_error_mm"]) < 1.0
            and (mj_task["least_cone_margin_N"] or -1.0) > 0
        ),
        "wall_time_s": wall,
        "cpu_time_s": run.meta["cpu_time_s"],
        "real_time_factor": run.meta["T"] / wall if wall > 0 else None,
        # casroll's global simulator on the same plan (its law's build included if cold)
        "global_wall_time_s": ref_wall,
        "global_cpu_time_s": ref_cpu,
    }
    return ReorientMujocoRun(run, ref, cmp, summary)
