"""The K-contact law in MuJoCo's loop: K effectors (free fingertips, plates, a fixed table)
on one object, compared with casroll's own closed loop of the same law.

The two-contact loop (:mod:`casroll.mujoco.loop`) generalised to a
:class:`~casroll.model.multi.MultiContactSystem` under a
:class:`~casroll.control.multi_law.MultiTracker`, with the same plant and the same sensing
convention:

* **The plant** (:func:`build_multi_model`, ``mujoco.MjSpec``): the object a free body
  (the plant's mass and inertia, :class:`~casroll.mujoco.scene.PlantModel`); each moving
  effector ``effector<k>`` a free body with its ``RigidEffector.body``, driven only by
  ``xfrc_applied``; a :class:`~casroll.model.multi.FixedSupport` a body welded to the
  world at the support's pose (no joint, no mass: MuJoCo never moves it). The geoms are the
  replay's (:func:`~casroll.crosscheck.scene.geom_for`); K explicit contact pairs (effector
  ``k`` -- object, every other collision off) with the settings of
  :func:`~casroll.mujoco.loop.loop_contact_settings` and each contact's own friction
  coefficient (the law's ``mu_k`` times ``PlantModel.friction_scale``).
* **Every control period** (1 kHz, zero-order hold): the state the law reads is casroll's
  state rebuilt from MuJoCo's bodies (:class:`MultiStateReader`: the poses and twists,
  the contact coordinates fitted through the charts, ``nu`` the least-squares solution of
  ``q' = S1 nu``) -- the true state, as the two-contact loop's default; the law
  ``tracker.law(x, yd, yd', yd'', params)``; its wrench on each free effector held for the
  period as a world force and torque at the centre of mass (``F``, ``W(Phi)^-T g - (R c)
  x F``); ``period / dt`` MuJoCo steps.
* **Measured at every MuJoCo step**, per contact (:class:`~casroll.mujoco.loop.ContactLog`
  with K columns): found, normal force, slip and spin speed, penetration; a contact MuJoCo
  stops reporting ends the run (``lost``).

:func:`multi_casroll_loop` is casroll's loop of the same task
(:class:`~casroll.sim.multi_sim.MultiSimulator`, RK4 of the continuous closed loop with a
quarter of the control period, kept on the control grid) and :func:`compare_multi` the
differences, judged against the two-contact loop's targets
(:class:`~casroll.mujoco.compare.LoopTargets`: object 0.5 mm, contact loci 1 mm, normal
force 2 % after the start-up, slip 0.1 mm, no contact lost). :func:`run_multi_task` runs a
task of :mod:`casroll.scenario.multi_tasks` both ways (``casroll mujoco three_finger``,
``casroll mujoco table``).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import casadi as ca
import numpy as np

from casroll.base.files import save_npz
from casroll.codegen.loader import DirectFunction
from casroll.control.multi_law import MultiTracker
from casroll.crosscheck.scene import ContactSettings, SceneError, geom_for
from casroll.model.multi import MultiContactSystem, lambda_vector
from casroll.model.rigid import RigidBody
from casroll.mujoco.compare import LoopTargets, _judge
from casroll.mujoco.loop import (
    ContactLog,
    LoopSettings,
    _rot,
    loop_contact_settings,
    lost_contact,
    require_mujoco,
    watch_step,
)
from casroll.mujoco.scene import (
    START_GAP,
    PlantModel,
    _add_geom,
    _inertial,
    _new_spec,
    _quat_mat,
    _quat_of,
    _rpy_matrix,
)
from casroll.mujoco.state import (
    _W,
    contact_fit_function,
    rpy_near,
    solve_contact_fit,
    twist_to_rpy_rates,
)
from casroll.sim.multi_sim import MultiSimResult, MultiSimulator

__all__ = [
    "MULTI_TASKS",
    "MultiContactLog",
    "MultiMujocoLoop",
    "MultiMujocoRun",
    "MultiStateReader",
    "MultiTaskRun",
    "build_multi_model",
    "compare_multi",
    "multi_casroll_loop",
    "plant_object",
    "run_multi_task",
]


def _body_name(k: int) -> str:
    """MuJoCo body and geom of contact ``k``'s effector (0-based ``k``)."""
    return f"effector{k + 1}"


def _check_bodies(system: MultiContactSystem) -> None:
    for k, spec in enumerate(system.contacts):
        if spec.fixed:
            continue
        if not hasattr(getattr(spec.body, "body", None), "inertia"):
            raise SceneError(
                f"cannot build the K-contact MuJoCo plant: the body of contact {k + 1} "
                f"({type(spec.body).__name__}) is not a free effector or a fixed support "
                f"(joint-space arms are the two-contact plant's only)"
            )


def plant_object(system: MultiContactSystem, plant: PlantModel) -> RigidBody:
    """The plant's object body (the model's, mass and inertia scaled by
    ``plant.object_mass_scale``)."""
    b = system.obj_body
    s = float(plant.object_mass_scale)
    return RigidBody(b.mass * s, np.asarray(b.inertia, float) * s, np.asarray(b.com, float))


def build_multi_model(
    system: MultiContactSystem,
    loci: dict[str, np.ndarray],
    settings: ContactSettings,
    mu,
    plant: PlantModel | None = None,
):
    """``(MjModel, geoms)``: the K-contact plant (module docstring).

    ``loci`` maps ``"effector<k>"`` and ``"object"`` to the chart points (n, 2) the
    contacts will cover (the geoms are sized for them); ``mu`` the K friction
    coefficients.

    Raises
    ------
    SceneError
        A contact's body that is neither a free effector nor a fixed support, or a surface
        MuJoCo cannot represent (named).
    """
    mj = require_mujoco()
    _check_bodies(system)
    plant = plant or PlantModel()
    mu = np.broadcast_to(np.asarray(mu, float), (system.K,))
    geoms = {"object": geom_for(system.obj, loci["object"], "the object")}
    for k, spec in enumerate(system.contacts):
        what = spec.body.name if spec.fixed else f"effector {k + 1}"
        geoms[_body_name(k)] = geom_for(spec.effector, loci[_body_name(k)], what)
    s = settings
    spec_ = _new_spec(mj, settings, system.gravity, f"casroll_mujoco_{system.name}")
    b = spec_.worldbody.add_body()
    b.name = "object"
    b.add_freejoint().name = "object"
    _inertial(mj, b, plant_object(system, plant))
    _add_geom(mj, spec_, b, "object", geoms["object"])
    for k, c in enumerate(system.contacts):
        name = _body_name(k)
        b = spec_.worldbody.add_body()
        b.name = name
        if c.fixed:  # welded to the world (no joint): MuJoCo never moves it
            b.pos = np.asarray(c.body.position, float)
            b.quat = _quat_of(mj, c.body.rotation)
        else:
            b.add_freejoint().name = name
            _inertial(mj, b, c.body.body)
        _add_geom(mj, spec_, b, name, geoms[name])
    tors = s.torsional * plant.friction_scale
    for k in range(system.K):
        p = spec_.add_pair()
        p.name = f"contact{k + 1}"
        p.geomname1 = _body_name(k)
        p.geomname2 = "object"
        p.condim = int(s.condim)
        m = float(mu[k]) * plant.friction_scale
        p.friction = [m, m, tors, 0.0, 0.0]
        p.solref = list(s.solref)
        p.solimp = list(s.solimp)
        # The start's contacts are placed by casroll's consistent state, whose rounding
        # leaves them up to ~1e-16 m apart, where MuJoCo (margin 0) reports none: a margin
        # equal to the gap reports contacts up to START_GAP apart without changing the
        # physics (a contact acts below margin - gap = 0), as for joint-space arms.
        p.margin = START_GAP
        p.gap = START_GAP
    return spec_.compile(), geoms


@dataclass(frozen=True, eq=False)
class MultiStateReader:
    """casroll's state of a K-contact system from the bodies' poses and twists (as
    :class:`~casroll.mujoco.state.StateReader` for two contacts): each free body's RPY
    angles on the branch nearest the previous state's, each contact's chart points where
    the surfaces face each other (Newton on ``n_obj . e_i = 0``, ``(p_eff - p_obj) . e_i =
    0``), ``psi`` from the two contact frames, ``nu`` the least-squares solution of
    ``q' = S1 nu``. A fixed support's pose is its own (constant)."""

    system: MultiContactSystem

    @cached_property
    def _fits(self) -> tuple[DirectFunction, ...]:
        sysm = self.system
        return tuple(
            DirectFunction(
                contact_fit_function(spec.effector, sysm.obj, f"{sysm.name}_contact_fit{k + 1}")
            )
            for k, spec in enumerate(sysm.contacts)
        )

    @cached_property
    def _S1(self) -> DirectFunction:
        return DirectFunction(self.system.S1)

    def fit(self, k: int, pa, Ra, X2, R2, guess, psi_prev: float) -> tuple[np.ndarray, float]:
        """``(uv (4), psi)`` of contact ``k`` (0-based) for the given body frames."""
        fit = solve_contact_fit(self._fits[k], k, pa, Ra, X2, R2, guess, psi_prev)
        return fit.uv, fit.psi

    def state(self, obj, effectors, prev: np.ndarray) -> np.ndarray:
        """The state from ``obj`` = ``(p, R, v, w)`` of the object (frame origin, rotation,
        origin velocity, world angular velocity) and ``effectors`` = one such tuple per
        contact (a fixed support's is ignored: its pose is the support's); ``prev`` is the
        previous state (angle branches, Newton start)."""
        sysm = self.system
        L = sysm.layout
        q, qd = np.zeros(L.nq), np.zeros(L.nq)
        qprev = prev[L.x["q"]]
        p2, R2, v2, w2 = obj
        phi2 = rpy_near(np.asarray(R2), qprev[L.q["Phi2"]])
        q[L.q["X2"]], q[L.q["Phi2"]] = p2, phi2
        qd[L.q["X2"]], qd[L.q["Phi2"]] = v2, twist_to_rpy_rates(phi2, np.asarray(w2))
        frames = []
        for k, (spec, body) in enumerate(zip(sysm.contacts, effectors, strict=True)):
            if spec.fixed:
                frames.append((np.asarray(spec.body.position, float), spec.body.rotation))
                continue
            p, R, v, w = body
            sl = L.q[f"arm{k + 1}"]
            phi = rpy_near(np.asarray(R), qprev[sl][3:6])
            q[sl] = np.concatenate([p, phi])
            qd[sl] = np.concatenate([v, twist_to_rpy_rates(phi, np.asarray(w))])
            frames.append((p, R))
        U = np.zeros(L.nU)
        Uprev = prev[L.x["U"]]
        for k, (pa, Ra) in enumerate(frames):
            sl = L.U[f"contact{k + 1}"]
            g = Uprev[sl]
            uv, psi = self.fit(k, pa, Ra, p2, R2, g[:4], float(g[4]))
            U[sl] = np.concatenate([uv, [psi]])
        S1 = self._S1.matrices(q, U)[0]
        nu = np.linalg.lstsq(S1, qd, rcond=None)[0]
        return np.concatenate([q, U, nu])


@dataclass
class MultiContactLog(ContactLog):
    """:class:`~casroll.mujoco.loop.ContactLog` with one column per contact (K)."""

    def summary(self) -> dict:
        K = self.found.shape[1]
        d = self.slip_distance
        return {
            "slip_distance_mm": [float(1e3 * d[-1, k]) if d.size else 0.0 for k in range(K)],
            "max_slip_speed_mm_s": [float(1e3 * np.max(self.slip_speed[:, k])) for k in range(K)],
            "min_normal_force_N": [float(np.min(self.normal_force[1:, k])) for k in range(K)],
            "steps_lost": [int(np.sum(~self.found[1:, k])) for k in range(K)],
        }


@dataclass
class MultiMujocoRun:
    """A K-contact closed loop with MuJoCo as the plant, on the control grid: ``t`` (n),
    ``x`` (n, nx) the states rebuilt from MuJoCo (what the law read), ``tau`` (n, ntau)
    the law's inputs, ``lam`` (n, 4K) MuJoCo's contact forces in casroll's layout (force and
    normal moment of each effector on the object, the object's contact frame, first
    MuJoCo step of each period), ``cone_ok`` (n) the law's flag; ``contacts`` per MuJoCo
    step; ``lost`` None or ``{t, contact, message}``; ``meta`` the settings and times."""

    t: np.ndarray
    x: np.ndarray
    tau: np.ndarray
    lam: np.ndarray
    cone_ok: np.ndarray
    contacts: MultiContactLog
    lost: dict | None = None
    meta: dict = field(default_factory=dict)

    def save(self, folder: Path | str, name: str = "mujoco") -> list[Path]:
        """``<name>.npz`` (the control-grid arrays, ``meta`` as JSON) and
        ``<name>_contacts.npz`` (the per-step contact log)."""
        folder = Path(folder)
        arrays = {k: getattr(self, k) for k in ("t", "x", "tau", "lam", "cone_ok")}
        arrays["meta"] = np.array(json.dumps({**self.meta, "lost": self.lost}))
        log = self.contacts.arrays()
        log["meta"] = np.array(json.dumps({"units": ContactLog.UNITS, "lost": self.lost}))
        return [
            save_npz(folder / f"{name}.npz", arrays),
            save_npz(folder / f"{name}_contacts.npz", log),
        ]


@dataclass(eq=False)
class MultiMujocoLoop:
    """The law of a :class:`~casroll.control.multi_law.MultiTracker` in MuJoCo's loop
    (module docstring); ``settings`` as the two-contact loop's
    (:class:`~casroll.mujoco.loop.LoopSettings`: the control rate, the contact settings,
    the plant's error, ``lost_after``)."""

    tracker: MultiTracker
    settings: LoopSettings = field(default_factory=LoopSettings)

    def __post_init__(self) -> None:
        if not isinstance(self.tracker, MultiTracker):
            raise TypeError(
                f"MultiMujocoLoop: tracker must be a MultiTracker, got "
                f"{type(self.tracker).__name__}"
            )

    def run(self, x0, reference: ca.Function, T: float, params=None, loci=None) -> MultiMujocoRun:
        """Run ``T`` seconds (a whole number of control periods) from the consistent state
        ``x0`` tracking ``reference`` (``t -> (yd, yd_dot, yd_ddot)``). ``loci``
        (optional): chart points the geoms must cover, ``{"object", "effector<k>"}`` ->
        (n, 2); default the initial contact points (the geoms extend 5 cm beyond them)."""
        mj = require_mujoco()
        tr = self.tracker
        sysm = tr.system
        L = sysm.layout
        X = L.x
        K = sysm.K
        p = np.asarray(tr.params() if params is None else params, float).ravel()
        pv = tr.params_vector
        if p.shape != (pv.size,):
            raise ValueError(
                f"MultiMujocoLoop.run: params must have {pv.size} entries (MultiTracker.params), "
                f"got {p.shape}"
            )
        mu = p[pv["mu"]]
        x0 = np.asarray(x0, float)
        sysm.check_state(x0, tol=1e-7)
        cs = self.settings.contact or loop_contact_settings(float(mu.min()))
        nsub = self.settings.substeps(cs.dt)
        period = nsub * cs.dt
        N = int(round(T / period))
        if N < 1 or abs(N * period - T) > 1e-9:
            raise ValueError(f"T = {T!r} s must be a positive whole number of control periods")
        if loci is None:
            loci = {"object": np.vstack([x0[X[f"contact{k + 1}.U_obj"]] for k in range(K)])}
            loci.update({_body_name(k): x0[X[f"contact{k + 1}.U_eff"]][None] for k in range(K)})
        model, geoms = build_multi_model(sysm, loci, cs, mu, self.settings.plant)
        data = mj.MjData(model)
        moving = [k for k, c in enumerate(sysm.contacts) if not c.fixed]
        jadr = {
            n: (int(model.joint(n).qposadr[0]), int(model.joint(n).dofadr[0]))
            for n in ["object"] + [_body_name(k) for k in moving]
        }
        bid = {n: model.body(n).id for n in jadr}
        coms = {k: np.asarray(sysm.contacts[k].body.body.com, float) for k in moving}
        gid = {model.geom(_body_name(k)).id: k for k in range(K)}
        obj_geom = model.geom("object").id
        self._set_state(mj, data, x0, jadr)
        mj.mj_forward(model, data)
        reader = MultiStateReader(sysm)
        law = tr.law
        ts = period * np.arange(N + 1)
        n = N + 1
        xs = np.full((n, L.nx), np.nan)
        taus = np.full((n, L.ntau), np.nan)
        lams = np.full((n, L.nlam), np.nan)
        oks = np.zeros(n)
        S = N * nsub
        log_ = {
            k: np.zeros((S, K), bool if k == "found" else float)
            for k in ("found", "normal_force", "slip_speed", "spin_speed", "penetration")
        }
        f6 = np.zeros(6)
        bad = [mj.mjtWarning.mjWARN_BADQACC, mj.mjtWarning.mjWARN_BADQPOS]
        bad.append(mj.mjtWarning.mjWARN_BADQVEL)
        hold = float(self.settings.lost_after) - 0.5 * cs.dt
        away: list[int | None] = [None] * K
        x_prev, lost, last, s = x0, None, n - 1, 0
        tic, cpu0 = time.perf_counter(), time.process_time()

        def body(name):
            qa, va = jadr[name]
            R = _quat_mat(data.qpos[qa + 3 : qa + 7])
            v, w = data.qvel[va : va + 3].copy(), R @ data.qvel[va + 3 : va + 6]
            return data.qpos[qa : qa + 3].copy(), R, v, w

        for i in range(n):
            try:
                effs = [
                    None if c.fixed else body(_body_name(k)) for k, c in enumerate(sysm.contacts)
                ]
                x = reader.state(body("object"), effs, x_prev)
            except ValueError as err:
                lost = {"t": float(ts[i]), "contact": None, "message": f"t = {ts[i]:.4g} s: {err}"}
                last = i - 1
                break
            xs[i] = x_prev = x
            yd, yd1, yd2 = reference(ts[i])
            tau, _, ok = law(x, yd, yd1, yd2, p)
            tau = np.array(tau, float).ravel()
            taus[i], oks[i] = tau, float(ok)
            if i == N:
                lams[i] = self._lam(mj, model, data, x, gid, obj_geom, f6)
                break
            for k in moving:  # the wrench held for the period (zero-order hold)
                blk = f"arm{k + 1}"
                F, g = tau[L.tau[f"{blk}_force"]], tau[L.tau[f"{blk}_torque"]]
                b = bid[_body_name(k)]
                Rb = data.xmat[b].reshape(3, 3)
                phi = x[L.q[blk]][3:6]
                data.xfrc_applied[b, :3] = F
                data.xfrc_applied[b, 3:] = np.linalg.solve(_W(phi).T, g) - np.cross(Rb @ coms[k], F)
            for j in range(nsub):
                mj.mj_step(model, data)
                if j == 0:
                    lams[i] = self._lam(mj, model, data, x, gid, obj_geom, f6)
                self._log_step(mj, model, data, s, log_, gid, obj_geom, f6, cs)
                s += 1
                c = watch_step(data, bad, s, cs.dt, log_["found"][s - 1], away, hold)
                if c is not None and lost is None:
                    lost = lost_contact(c, away[c] * cs.dt)
            if lost is not None:
                last = i
                break
        wall, cpu = time.perf_counter() - tic, time.process_time() - cpu0
        keep = slice(0, last + 1)
        contacts = MultiContactLog(t=cs.dt * np.arange(s), **{k: v[:s] for k, v in log_.items()})
        meta = {
            "system": sysm.name,
            "plant": "mujoco",
            "mujoco_version": mj.__version__,
            "control_rate": self.settings.control_rate,
            "dt": cs.dt,
            "T": float(ts[keep][-1]) if last >= 0 else 0.0,
            "wall_time_s": wall,
            "cpu_time_s": cpu,
            "params": p.tolist(),
            "friction": (mu * self.settings.plant.friction_scale).tolist(),
            "plant_object_mass": plant_object(sysm, self.settings.plant).mass,
            "model_object_mass": sysm.obj_body.mass,
            "geoms": {k: g.note for k, g in geoms.items()},
            "contacts": contacts.summary(),
        }
        return MultiMujocoRun(
            ts[keep], xs[keep], taus[keep], lams[keep], oks[keep], contacts, lost, meta
        )

    def _set_state(self, mj, data, x: np.ndarray, jadr: dict) -> None:
        """``qpos``, ``qvel`` of the free bodies from casroll's state (``q' = S1 nu``)."""
        sysm = self.tracker.system
        L = sysm.layout
        q, U, nu = x[L.x["q"]], x[L.x["U"]], x[L.x["nu"]]
        qd = np.array(sysm.S1(q, U), float) @ nu
        blocks = {"object": (L.q["X2"], L.q["Phi2"])}
        for k, c in enumerate(sysm.contacts):
            if not c.fixed:
                sl = L.q[f"arm{k + 1}"]
                blocks[_body_name(k)] = (
                    slice(sl.start, sl.start + 3),
                    slice(sl.start + 3, sl.start + 6),  # index-ok: a free effector's RPY
                )
        for name, (ps, rs) in blocks.items():
            qa, va = jadr[name]
            phi = q[rs]
            R = _rpy_matrix(phi)
            data.qpos[qa : qa + 3] = q[ps]
            data.qpos[qa + 3 : qa + 7] = _quat_of(mj, R)
            data.qvel[va : va + 3] = qd[ps]
            data.qvel[va + 3 : va + 6] = R.T @ (_W(phi) @ qd[rs])

    @staticmethod
    def _pair(c, gid, obj_geom):
        g1, g2 = int(c.geom1), int(c.geom2)
        if g2 == obj_geom and g1 in gid:
            return gid[g1], 1.0
        if g1 == obj_geom and g2 in gid:
            return gid[g2], -1.0
        return None, 0.0

    def _log_step(self, mj, model, data, s, log_, gid, obj_geom, f6, cs) -> None:
        for i in range(data.ncon):
            c = data.contact[i]
            k, _ = self._pair(c, gid, obj_geom)
            if k is None:
                continue
            mj.mj_contactForce(model, data, i, f6)
            log_["found"][s, k] = True
            log_["normal_force"][s, k] += f6[0]
            log_["penetration"][s, k] = max(log_["penetration"][s, k], -float(c.dist))
            a = int(c.efc_address)
            if a >= 0:
                v = data.efc_vel[a : a + 4]
                log_["slip_speed"][s, k] = max(log_["slip_speed"][s, k], math.hypot(v[1], v[2]))
                if cs.condim >= 4:
                    log_["spin_speed"][s, k] = max(log_["spin_speed"][s, k], abs(v[3]))

    def _lam(self, mj, model, data, x, gid, obj_geom, f6) -> np.ndarray:
        """MuJoCo's contact forces in casroll's ``lambda`` layout (object contact frames of
        ``x``)."""
        sysm = self.tracker.system
        L = sysm.layout
        lv = lambda_vector(sysm.K)
        lam = np.zeros(L.nlam)
        R2 = _rot(x[L.x["Phi2"]])
        for i in range(data.ncon):
            c = data.contact[i]
            k, sign = self._pair(c, gid, obj_geom)
            if k is None:
                continue
            mj.mj_contactForce(model, data, i, f6)
            frame = c.frame.reshape(3, 3)
            fw = sign * (frame.T @ f6[:3])
            mz = sign * f6[3] * frame[0]
            uo = x[L.x[f"contact{k + 1}.U_obj"]]
            C = R2 @ np.array(sysm.obj.frame(uo[0], uo[1]))
            blk = lv[f"contact{k + 1}"]
            lam[blk] += np.r_[C.T @ fw, C[:, 2] @ mz]
        return lam


def multi_casroll_loop(
    tracker: MultiTracker,
    x0,
    reference: ca.Function,
    T: float,
    control_rate: float = 1000.0,
    params=None,
    substeps: int = 4,
) -> MultiSimResult:
    """casroll's own closed loop of the same task on the MuJoCo loop's grid:
    :class:`~casroll.sim.multi_sim.MultiSimulator` (RK4 of the continuous closed loop, the
    law at every stage) with ``substeps`` steps per control period, every period kept."""
    dt = 1.0 / (control_rate * substeps)
    return MultiSimulator(tracker, reference).run(x0, T, dt, params, every=substeps)


def _points(system: MultiContactSystem, x: np.ndarray) -> np.ndarray:
    """(n, K, 2, 3): each contact's effector point and object point in their bodies'
    frames [m]."""
    X = system.layout.x
    out = np.zeros((x.shape[0], system.K, 2, 3))
    for k, spec in enumerate(system.contacts):
        for j, (srf, b) in enumerate(((spec.effector, "U_eff"), (system.obj, "U_obj"))):
            uv = x[:, X[f"contact{k + 1}.{b}"]]
            out[:, k, j] = np.array(srf.point.map(x.shape[0])(uv[:, 0], uv[:, 1])).T
    return out


def compare_multi(
    system: MultiContactSystem,
    run: MultiMujocoRun,
    ref: MultiSimResult,
    skip: float = 0.01,
    targets: LoopTargets | None = None,
) -> dict:
    """Differences of the MuJoCo loop from casroll's on the control grid, and the checks
    against ``targets`` (default :class:`~casroll.mujoco.compare.LoopTargets`, the
    two-contact loop's for free effectors): object position [mm] and angle [mrad], every
    contact locus (the effector's and the object's point of each contact in its body's
    frame) [mm], the normal forces' relative difference after ``skip`` [s] (MuJoCo starts
    at zero penetration, so at zero force), MuJoCo's slip distance, no contact lost."""
    targets = targets or LoopTargets()
    L = system.layout
    X = L.x
    n = min(run.t.size, ref.t.size)
    if n == 0 or not np.allclose(run.t[:n], ref.t[:n], atol=1e-9):
        raise ValueError("the two loops are not on the same time grid")
    xm, xc = run.x[:n], ref.x[:n]
    dpos = np.linalg.norm(xm[:, X["X2"]] - xc[:, X["X2"]], axis=1)
    ang = np.array(
        [
            np.arccos(np.clip((np.trace(_rot(a[X["Phi2"]]).T @ _rot(b[X["Phi2"]])) - 1) / 2, -1, 1))
            for a, b in zip(xc, xm, strict=True)
        ]
    )
    loci = np.linalg.norm(_points(system, xm) - _points(system, xc), axis=3)  # (n, K, 2)
    lv = lambda_vector(system.K)
    fcols = [lv.index(f"F{k + 1}z") for k in range(system.K)]
    fn_m, fn_c = -run.lam[:n][:, fcols], -ref.lam_plant[:n][:, fcols]
    late = run.t[:n] >= skip
    rel = np.abs(fn_m - fn_c)[late] / np.maximum(np.abs(fn_c[late]), 1e-9)
    cs = run.contacts.summary()
    K = system.K
    out = {
        "T": float(run.t[n - 1]),
        "object_position_mm": float(1e3 * dpos.max()),
        "object_angle_mrad": float(1e3 * ang.max()),
        "loci_mm": [[float(1e3 * loci[:, k, j].max()) for j in range(2)] for k in range(K)],
        "normal_force_rel": [float(rel[:, k].max()) if rel.size else None for k in range(K)],
        "normal_force_N": [
            float(np.abs(fn_m - fn_c)[late][:, k].max()) if rel.size else None for k in range(K)
        ],
        "slip_distance_mm": cs["slip_distance_mm"],
        "max_slip_speed_mm_s": cs["max_slip_speed_mm_s"],
        "contact_lost": run.lost,
        "skip_s": skip,
    }
    return _judge(out, float(loci.max() * 1e3), targets, run.lost)


#: The tasks :func:`run_multi_task` knows (:mod:`casroll.scenario.multi_tasks`).
MULTI_TASKS = ("three_finger", "table")


@dataclass
class MultiTaskRun:
    """A K-contact task in MuJoCo's loop and in casroll's: ``run``, ``ref`` (casroll's
    :class:`~casroll.sim.multi_sim.MultiSimResult`), ``comparison``
    (:func:`compare_multi`) and ``summary`` (JSON-ready: the comparison, MuJoCo's
    contacts, times)."""

    name: str
    run: MultiMujocoRun
    ref: MultiSimResult
    comparison: dict
    summary: dict

    @property
    def lost(self) -> dict | None:
        return self.run.lost

    def save(self, folder: Path | str) -> list[Path]:
        """``<name>.npz``, ``<name>_contacts.npz`` (MuJoCo's loop) and
        ``<name>_casroll.npz`` (casroll's: ``t``, ``x``, ``tau``, ``lam`` the plant's
        forces, ``cone_ok``) in ``folder``."""
        folder = Path(folder)
        paths = self.run.save(folder, self.name)
        r = self.ref
        arrays = {"t": r.t, "x": r.x, "tau": r.tau, "lam": r.lam_plant, "cone_ok": r.cone_ok}
        arrays["meta"] = np.array(json.dumps(r.meta))
        paths.append(save_npz(folder / f"{self.name}_casroll.npz", arrays))
        return paths


def run_multi_task(
    name: str,
    T: float | None = None,
    settings: LoopSettings | None = None,
    skip: float = 0.01,
) -> MultiTaskRun:
    """The task ``name`` (:data:`MULTI_TASKS`:
    :func:`~casroll.scenario.multi_tasks.three_finger_task`,
    :func:`~casroll.scenario.multi_tasks.table_task` with their defaults) in MuJoCo's loop
    and in casroll's for ``T`` seconds (default the task's ``t_final``), the geoms sized for
    the contact points casroll's run covers; compared by :func:`compare_multi`
    (``skip``: the start-up [s] the normal forces skip)."""
    from casroll.scenario.multi_tasks import table_task, three_finger_task

    if name not in MULTI_TASKS:
        raise ValueError(f"unknown K-contact task {name!r}: one of {', '.join(MULTI_TASKS)}")
    task = three_finger_task() if name == "three_finger" else table_task()
    settings = settings or LoopSettings()
    T = task.t_final if T is None else float(T)
    ref = multi_casroll_loop(
        task.tracker, task.x0, task.reference, T, settings.control_rate, task.params
    )
    X = task.system.layout.x
    K = task.system.K
    loci = {"object": np.vstack([ref.x[:, X[f"contact{k + 1}.U_obj"]] for k in range(K)])}
    loci.update({_body_name(k): ref.x[:, X[f"contact{k + 1}.U_eff"]] for k in range(K)})
    loop = MultiMujocoLoop(task.tracker, settings)
    run = loop.run(task.x0, task.reference, T, task.params, loci)
    cmp = compare_multi(task.system, run, ref, skip)
    wall = run.meta["wall_time_s"]
    xT = run.x[-1]
    final = {"position_mm": float(1e3 * np.linalg.norm(xT[X["X2"]] - task.X2_goal))}
    if task.Phi2_goal is not None:
        Rg, RT = _rot(task.Phi2_goal), _rot(xT[X["Phi2"]])
        c = np.clip((np.trace(Rg.T @ RT) - 1) / 2, -1, 1)
        final["orientation_mrad"] = float(1e3 * np.arccos(c))
    summary = {
        "task": name,
        "T": run.meta["T"],
        "K": K,
        "state": "true (from MuJoCo)",
        "versus_casroll": cmp,
        "contacts": {**run.contacts.summary(), "lost": run.lost},
        "cone_ok_min": float(np.min(run.cone_ok)) if run.cone_ok.size else None,
        # MuJoCo's object at the end against the task's goal (the goal is reached only
        # once the reference has: T >= the task's motion)
        "final_pose_error": final,
        "wall_time_s": wall,
        "cpu_time_s": run.meta["cpu_time_s"],
        "real_time_factor": run.meta["T"] / wall if wall > 0 else None,
    }
    return MultiTaskRun(name, run, ref, cmp, summary)
