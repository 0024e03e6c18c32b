"""casroll's law in MuJoCo's loop: MuJoCo is the plant, the law runs at the control rate.

Every control period ``1 / control_rate`` (1 kHz by default):

1. the state the law reads: casroll's state reconstructed from MuJoCo's bodies
   (:class:`~casroll.mujoco.state.StateReader`: poses and twists of the three bodies, the
   contact coordinates fitted from the poses through the charts), or an estimator's
   (``state_source``, stage 2 of issue 24);
2. the law ``tracker.law(x, yd, yd', yd'', params)`` at the reference of that time;
3. its wrenches held for the period (zero-order hold) as ``xfrc_applied`` on the two free
   effector bodies: ``tau[arm k]`` is the force on the frame origin [N] and the generalised
   torque conjugate to the RPY rates [N m]; MuJoCo applies a world force and torque at the
   centre of mass, so the torque is ``W(Phi)^-T g - (R c) x F``;
4. MuJoCo steps ``period / dt`` times (``dt`` of the contact settings, 0.1 ms by default).

Measured at *every* MuJoCo step, per contact (:class:`ContactLog`): whether MuJoCo has the
contact, its normal force (``mj_contactForce``, summed over the pair's contacts), the
tangential slip speed of the material points (MuJoCo's own contact Jacobian,
``efc_vel`` rows 1-2), their relative spin (row 3), the penetration; the slip distance is
their time integral. A contact MuJoCo does not report at a step after the start is
*lost*: the run stops there and says when and which (:attr:`MujocoRun.lost`).
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import ClassVar

import numpy as np

from casroll.base.extras import require
from casroll.base.files import atomic_write, save_npz
from casroll.codegen.loader import DirectFunction
from casroll.control.law import Tracker
from casroll.crosscheck.scene import ContactSettings
from casroll.mujoco.scene import PlantDrive, PlantModel, build_model, plant_body
from casroll.mujoco.state import StateReader
from casroll.sim.result import SimResult

__all__ = [
    "ContactLog",
    "ContactLostError",
    "LoopSettings",
    "MujocoLoop",
    "MujocoLoopError",
    "MujocoRun",
    "PlantView",
    "contact_pair",
    "log_contact_step",
    "loop_contact_settings",
    "require_mujoco",
]

log = logging.getLogger(__name__)


class MujocoLoopError(RuntimeError):
    """MuJoCo's state became unstable or non-finite, or the contacts could not be read."""


class ContactLostError(ValueError):
    """A state source's sensor lost contact ``contact`` (1 or 2): raised by a state source
    (a tactile pad that reports no contact); the loop stops there and records it as a lost
    contact (:attr:`MujocoRun.lost`), keeping the periods before."""

    def __init__(self, contact: int, message: str) -> None:
        super().__init__(message)
        self.contact = int(contact)


def require_mujoco():
    """mujoco, or :class:`~casroll.base.extras.MissingExtraError` naming casroll[mujoco]."""
    return require("mujoco", "mujoco", "the MuJoCo loop")


def loop_contact_settings(mu: float) -> ContactSettings:
    """The MuJoCo plant's default contact settings with Coulomb friction ``mu`` (the
    replay's: elliptic cone, condim 4, impratio 100, solref 5e-4 s, dt 0.1 ms; see
    ``docs/mujoco_loop.md``)."""
    return ContactSettings(friction=float(mu))


@dataclass(frozen=True)
class LoopSettings:
    """control_rate [Hz] (the period must be a whole number of MuJoCo steps);
    contact : MuJoCo's settings (None: :func:`loop_contact_settings` with the law's mu);
    plant : how MuJoCo's plant differs from the model (:class:`PlantModel`);
    lost_after [s] : a contact MuJoCo does not report is lost once it has been missing
    this long (0: at the first MuJoCo step without it; shorter dropouts are counted in
    the :class:`ContactLog`, ``steps_lost``)."""

    control_rate: float = 1000.0
    contact: ContactSettings | None = None
    plant: PlantModel = field(default_factory=PlantModel)
    lost_after: float = 0.0

    def __post_init__(self) -> None:
        r = self.control_rate
        if not (isinstance(r, (int, float)) and math.isfinite(r) and r > 0):
            raise ValueError(f"LoopSettings: control_rate must be a rate > 0 [Hz], got {r!r}")
        a = self.lost_after
        if not (isinstance(a, (int, float)) and math.isfinite(a) and a >= 0):
            raise ValueError(f"LoopSettings: lost_after must be >= 0 [s], got {a!r}")

    def substeps(self, dt: float) -> int:
        n = (1.0 / self.control_rate) / dt
        if round(n) < 1 or abs(n - round(n)) > 1e-9 * max(n, 1.0):
            raise ValueError(
                f"the control period 1/{self.control_rate:g} Hz must be a whole number of "
                f"MuJoCo steps dt = {dt:g} s"
            )
        return int(round(n))


@dataclass
class ContactLog:
    """Per MuJoCo step (S of them) and contact (axis 1: contact 1, 2).

    t (S,) [s] (the step's start); found (S, 2) bool; normal_force (S, 2) [N];
    slip_speed (S, 2) [m/s] tangential speed of the material points; spin_speed (S, 2)
    [rad/s]; penetration (S, 2) [m]; slip_distance (S, 2) [m] (time integral of the speed).
    """

    t: np.ndarray
    found: np.ndarray
    normal_force: np.ndarray
    slip_speed: np.ndarray
    spin_speed: np.ndarray
    penetration: np.ndarray

    UNITS: ClassVar[dict[str, str]] = {
        "t": "s",
        "found": "bool",
        "normal_force": "N",
        "slip_speed": "m/s",
        "spin_speed": "rad/s",
        "penetration": "m",
        "slip_distance": "m",
    }

    @property
    def dt(self) -> float:
        return float(self.t[1] - self.t[0]) if self.t.size > 1 else 0.0

    @property
    def slip_distance(self) -> np.ndarray:
        return np.cumsum(self.slip_speed, axis=0) * self.dt

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: np.asarray(getattr(self, k)) for k in self.UNITS}

    def summary(self) -> dict:
        """Max slip speed and total slip distance per contact [mm/s, mm], min normal force
        [N] after the start-up, and the steps each contact was missing."""
        d = self.slip_distance
        return {
            "slip_distance_mm": [float(1e3 * d[-1, k]) if d.size else 0.0 for k in range(2)],
            "max_slip_speed_mm_s": [float(1e3 * np.max(self.slip_speed[:, k])) for k in range(2)],
            "min_normal_force_N": [float(np.min(self.normal_force[1:, k])) for k in range(2)],
            "steps_lost": [int(np.sum(~self.found[1:, k])) for k in range(2)],
        }


@dataclass
class MujocoRun:
    """A closed loop with MuJoCo as the plant.

    ``result``: a :class:`~casroll.sim.result.SimResult` on the control grid -- ``x`` the
    state reconstructed from MuJoCo (the *true* state), ``tau`` the law's wrenches,
    ``lam`` MuJoCo's contact forces in casroll's layout (force and normal moment of each
    effector on the object in the object's contact frame, first step of each period),
    ``cone_ok`` the law's flag, ``residuals`` those of the reconstructed states (``gap``:
    MuJoCo's penetration, ``slip``). ``x_law``: the states the law read (= ``x`` with the
    true state). ``contacts``: per MuJoCo step (:class:`ContactLog`). ``lost``: None or
    ``{t, contact, message}``. ``forces``: per MuJoCo step S, from the same read-out of
    MuJoCo's contact forces as ``contacts``: ``time`` (S,) [s] MuJoCo's clock after the
    step, ``tangential`` (S, 2, 3) [N] each pair's tangential force (world, summed over
    the pair's contacts), ``torsion`` (S, 2) [N m] its normal moment (signed, summed).
    """

    result: SimResult
    contacts: ContactLog
    x_law: np.ndarray
    lost: dict | None = None
    forces: dict = field(default_factory=dict)

    def summary(self) -> dict:
        out = {"contacts": self.contacts.summary(), "lost": self.lost}
        out.update({k: self.result.meta.get(k) for k in ("T", "wall_time_s", "real_time_factor")})
        return out

    def save(self, folder: Path | str, name: str = "mujoco") -> list[Path]:
        """``<name>.npz`` (a run every reader of runs loads) and ``<name>_contacts.npz``
        (the per-step contact log; ``meta`` names the units)."""
        folder = Path(folder)
        paths = [self.result.save(folder / f"{name}.npz")]
        arrays = self.contacts.arrays()
        arrays["x_law"] = self.x_law
        arrays["meta"] = np.array(json.dumps({"units": ContactLog.UNITS, "lost": self.lost}))
        paths.append(save_npz(folder / f"{name}_contacts.npz", arrays))
        return paths


def _quat(mj, R: np.ndarray) -> np.ndarray:
    q = np.empty(4)
    mj.mju_mat2Quat(q, np.ascontiguousarray(R, float).ravel())
    return q


def _mat(mj, quat: np.ndarray) -> np.ndarray:
    """The rotation of a unit quaternion ``(w, x, y, z)`` (``mj`` unused; numpy)."""
    w, x, y, z = np.asarray(quat, float) / np.linalg.norm(quat)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _W_T_inv(phi: np.ndarray, g: np.ndarray) -> np.ndarray:
    """World torque ``W(Phi)^-T g`` from an RPY generalised torque ``g``."""
    th, ps = phi[1], phi[2]
    ct, st, cp, sp = math.cos(th), math.sin(th), math.cos(ps), math.sin(ps)
    W = np.array([[ct * cp, -sp, 0.0], [ct * sp, cp, 0.0], [-st, 0.0, 1.0]])
    return np.linalg.solve(W.T, g)


@dataclass(eq=False)
class MujocoLoop:
    """The law of ``tracker`` in MuJoCo's loop (module docstring).

    ``loci`` (optional): chart points the geoms must cover, ``{"effector1", "object",
    "effector2"}`` -> (K, 2); default the initial contact points (the geoms extend 5 cm
    beyond them and a plate at least 0.2 m).
    """

    tracker: Tracker
    settings: LoopSettings = field(default_factory=LoopSettings)

    def _contact(self, params) -> ContactSettings:
        if self.settings.contact is not None:
            return self.settings.contact
        mu = float(params[self.tracker.layout.params.index("mu")])
        return loop_contact_settings(mu)

    def run(
        self,
        x0,
        reference,
        T: float,
        params=None,
        loci: dict | None = None,
        state_source: Callable | None = None,
        controller: Callable | None = None,
        object_wrench: Callable | None = None,
    ) -> MujocoRun:
        """Run ``T`` seconds from ``x0`` (a consistent casroll state) tracking
        ``reference``.

        ``state_source(k, t, plant)`` (optional) returns the state the law reads at control
        step ``k``; ``plant`` is a :class:`PlantView` (the MuJoCo model and data and the
        true reconstructed state). Default: the true reconstructed state. A state source
        that raises :class:`ContactLostError` stops the run there (recorded in ``lost``).

        ``controller(k, t, x)`` (optional) returns ``(tau, cone_ok)`` for the state the law
        reads, instead of the tracker's law at ``reference`` (then only recorded as
        ``y_ref``); it is called for the periods only, the last sample repeats the held
        command. ``object_wrench(t)`` (optional): a world force and torque (6) [N, N m] on
        the object's centre of mass, held over the period that starts at ``t`` (a push).
        """
        mj = require_mujoco()
        tr = self.tracker
        sysm = tr.system
        L = sysm.layout
        p = np.asarray(tr.params() if params is None else params, float)
        x0 = np.asarray(x0, float)
        sysm.check_state(x0, tol=1e-7)
        cs = self._contact(p)
        nsub = self.settings.substeps(cs.dt)
        period = nsub * cs.dt
        N = int(round(T / period))
        if N < 1 or abs(N * period - T) > 1e-9:
            raise ValueError(f"T = {T!r} s must be a positive whole number of control periods")
        X = L.x
        if loci is None:
            loci = {
                "effector1": np.vstack([x0[X["U1"]]]),
                "object": np.vstack([x0[X["U2"]], x0[X["U4"]]]),
                "effector2": np.vstack([x0[X["U3"]]]),
            }
        model, _, geoms = build_model(sysm, loci, cs, self.settings.plant)
        data = mj.MjData(model)
        names = ("effector1", "object", "effector2")
        # free effectors or joint-space arms: how the bodies are read and driven
        drive = PlantDrive(model, sysm)
        qadr, vadr, bid = drive.qadr, drive.vadr, drive.bid
        drive.set_state(mj, data, x0)  # casroll's x0 (q' = S1 nu)
        mj.mj_forward(model, data)
        gid = {model.geom(f"effector{k}").id: k - 1 for k in (1, 2)}
        obj_geom = model.geom("object").id

        reader = StateReader(sysm)
        law = DirectFunction(tr.law)
        ny = L.ny
        ts = period * np.arange(N + 1)
        R = reference.sample(ts)
        K = N + 1
        xs = np.full((K, L.nx), np.nan)
        xlaw = np.full((K, L.nx), np.nan)
        taus = np.full((K, L.ntau), np.nan)
        lams = np.full((K, L.nlam), np.nan)
        oks = np.zeros(K)
        S = N * nsub
        log_ = {
            "found": np.zeros((S, 2), bool),
            "normal_force": np.zeros((S, 2)),
            "slip_speed": np.zeros((S, 2)),
            "spin_speed": np.zeros((S, 2)),
            "penetration": np.zeros((S, 2)),
        }
        fx = {"time": np.zeros(S), "tangential": np.zeros((S, 2, 3)), "torsion": np.zeros((S, 2))}
        f6 = np.zeros(6)
        bad = [mj.mjtWarning.mjWARN_BADQACC, mj.mjtWarning.mjWARN_BADQPOS]
        bad.append(mj.mjtWarning.mjWARN_BADQVEL)
        x_prev = x0
        lost = None
        last = K - 1
        view = PlantView(model, data, names, qadr, vadr, x0, np.zeros(L.ntau), gid, obj_geom)
        view.drive = drive
        on_step = getattr(state_source, "on_step", None)
        lost_after = float(self.settings.lost_after)
        hold, away = lost_after - 0.5 * cs.dt, [None, None]
        tic = time.perf_counter()
        cpu0 = time.process_time()
        s = 0

        def read_state(prev):
            poses, twists, joints = drive.read(mj, data)
            return reader.state(poses, twists, prev, joints)

        for k in range(K):
            try:
                x, _ = read_state(x_prev)
            except ValueError as err:
                lost = {"t": float(ts[k]), "contact": None, "message": f"t = {ts[k]:.4g} s: {err}"}
                last = k - 1
                break
            xs[k] = x
            x_prev = x
            view.x_true = x
            try:
                xl = x if state_source is None else np.asarray(state_source(k, ts[k], view), float)
            except ContactLostError as err:
                if k == 0:
                    raise MujocoLoopError(f"at the start (t = 0): {err}") from None
                msg = f"contact {err.contact} lost at t = {ts[k]:.4g} s ({err})"
                lost = {"t": float(ts[k]), "contact": err.contact, "message": msg}
                last = k - 1
                break
            xlaw[k] = xl
            if controller is None:
                law.in_np[0][:] = xl
                law.in_np[1][:] = R[:ny, k]
                law.in_np[2][:] = R[ny : 2 * ny, k]
                law.in_np[3][:] = R[2 * ny :, k]
                law.in_np[4][:] = p
                law.call()
                tau, ok = law.out_np[0].copy(), law.out_np[2][0]
            elif k < N:
                tau, ok = controller(k, float(ts[k]), xl)
                tau = np.asarray(tau, float)
            else:
                tau, ok = taus[k - 1], oks[k - 1]
            taus[k], oks[k] = tau, ok
            view.tau = tau
            if k == N:
                lams[k] = self._lam_from_contacts(mj, model, data, x, gid, obj_geom, f6)
                break
            drive.apply(data, tau, x)  # held for the period (zero-order hold)
            if object_wrench is not None:
                data.xfrc_applied[bid[1]] = np.asarray(object_wrench(float(ts[k])), float)
            for j in range(nsub):
                mj.mj_step(model, data)
                if on_step is not None:
                    on_step(view)
                if j == 0:
                    lams[k] = self._lam_from_contacts(mj, model, data, x, gid, obj_geom, f6)
                self._log_step(mj, model, data, s, log_, gid, obj_geom, f6, cs, fx)
                s += 1
                c = watch_step(data, bad, s, cs.dt, log_["found"][s - 1], away, hold)
                if c is not None and lost is None:
                    since = f" for {1e3 * lost_after:g} ms" if lost_after > 0 else ""
                    lost = lost_contact(c, away[c] * cs.dt, since)
            if lost is not None:
                last = k
                break
        wall = time.perf_counter() - tic
        cpu = time.process_time() - cpu0
        if lost is not None:
            log.warning("%s", lost["message"])
        keep = slice(0, last + 1)
        s_keep = slice(0, s)
        xs, xlaw, taus, lams, oks, ts = (
            xs[keep],
            xlaw[keep],
            taus[keep],
            lams[keep],
            oks[keep],
            ts[keep],
        )
        Rk = R[:, keep]
        out = tr.output_fn.map(xs.shape[0])(xs.T)
        Y, Yd = (np.array(a).T for a in out)
        res = sysm.residuals.map(xs.shape[0])(xs.T)
        residuals = {n: np.array(r).T for n, r in zip(sysm.residuals.name_out(), res, strict=True)}
        pb = plant_body(sysm, self.settings.plant)
        meta = {
            "output": tr.output.name,
            "labels": list(L.y.labels),
            "layout": L.describe(),
            "method": "mujoco",
            "dt": cs.dt,
            "control_rate": self.settings.control_rate,
            "T": float(ts[-1]),
            "wall_time_s": wall,
            "cpu_time_s": cpu,
            "real_time_factor": float(ts[-1]) / wall if wall > 0 else None,
            "params": p.tolist(),
            "system": sysm.name,
            "plant": "mujoco",
            "mujoco_version": mj.__version__,
            "plant_object_mass": pb.mass,
            "model_object_mass": sysm.obj_body.mass,
            "friction": cs.friction * self.settings.plant.friction_scale,
            "contact_settings": {
                "dt": cs.dt,
                "time_constant": cs.time_constant,
                "damping_ratio": cs.damping_ratio,
                "impratio": cs.impratio,
                "solimp": list(cs.solimp),
                "cone": cs.cone,
                "condim": cs.condim,
                "torsional": cs.torsional * self.settings.plant.friction_scale,
            },
            "geoms": {k: g.note for k, g in geoms.items()},
            "lost": lost,
            "state": "estimated" if state_source is not None else "true (from MuJoCo)",
        }
        result = SimResult(
            t=ts,
            x=xs,
            y=Y,
            ydot=Yd,
            y_ref=Rk[:ny].T,
            ydot_ref=Rk[ny : 2 * ny].T,
            yddot_ref=Rk[2 * ny :].T,
            tau=taus,
            lam=lams,
            cone_ok=oks,
            residuals=residuals,
            meta=meta,
        )
        contacts = ContactLog(t=cs.dt * np.arange(s), **{k: v[s_keep] for k, v in log_.items()})
        result.meta["contacts"] = contacts.summary()
        return MujocoRun(result, contacts, xlaw, lost, {k: v[s_keep] for k, v in fx.items()})

    # ------------------------------------------------------------------ measuring
    @staticmethod
    def _pair(c, gid, obj_geom):
        return contact_pair(c, gid, obj_geom)

    def _log_step(self, mj, model, data, s, log_, gid, obj_geom, f6, cs, fx) -> None:
        log_contact_step(mj, model, data, s, log_, gid, obj_geom, f6, cs, fx)

    @cached_property
    def _obj_frame(self) -> DirectFunction:
        # the object's frame Function on preallocated buffers (the same numbers)
        return DirectFunction(self.tracker.system.obj.frame)

    def _lam_from_contacts(self, mj, model, data, x, gid, obj_geom, f6) -> np.ndarray:
        """MuJoCo's contact forces in the layout of casroll's ``lambda`` (object contact
        frames of ``x``)."""
        sysm = self.tracker.system
        L = sysm.layout
        lam = np.zeros(L.nlam)
        q, U = x[L.x["q"]], x[L.x["U"]]
        R2 = _rot(q[L.q["Phi2"]])
        for i in range(data.ncon):
            c = data.contact[i]
            k, sign = self._pair(c, gid, obj_geom)
            if k is None:
                continue
            mj.mj_contactForce(model, data, i, f6)
            frame = c.frame.reshape(3, 3)
            fw = sign * (frame.T @ f6[:3])
            mz = sign * f6[3] * frame[0]
            uo = U[L.U["U2" if k == 0 else "U4"]]
            C = R2 @ self._obj_frame.matrices(uo[0], uo[1])[0]
            lam[4 * k : 4 * k + 3] += C.T @ fw
            lam[4 * k + 3] += float(C[:, 2] @ mz)
        return lam


def contact_pair(c, gid, obj_geom) -> tuple[int | None, float]:
    """``(k, sign)`` of a MuJoCo contact ``c``: the 0-based index of the effector geom
    (``gid``: geom id -> index) touching the object geom ``obj_geom``, and the sign that
    turns MuJoCo's contact force into the effector's force on the object; ``(None, 0)`` for
    any other pair."""
    g1, g2 = int(c.geom1), int(c.geom2)
    if g2 == obj_geom and g1 in gid:
        return gid[g1], 1.0
    if g1 == obj_geom and g2 in gid:
        return gid[g2], -1.0
    return None, 0.0


def watch_step(data, bad, s: int, dt: float, found, away: list, hold: float) -> int | None:
    """After MuJoCo's step ``s - 1`` (``dt`` [s]): raise :class:`MujocoLoopError` if a
    warning of ``bad`` was raised or the state is not finite; keep ``away[c]``, the step
    since which contact ``c`` is missing (None while ``found[c]``); return the first
    contact missing for ``hold`` seconds or more, else None. The step check of the
    two-contact, K-contact and global loops."""
    if any(data.warning[w].number > 0 for w in bad) or not np.all(np.isfinite(data.qpos)):
        raise MujocoLoopError(
            f"MuJoCo's state became unstable at t = {(s - 1) * dt:.4g} s "
            f"(bad accelerations or non-finite state)"
        )
    for c in range(len(away)):
        if found[c]:
            away[c] = None
        elif away[c] is None:
            away[c] = s - 1
    missing = [c for c in range(len(away)) if away[c] is not None and (s - away[c]) * dt >= hold]
    return missing[0] if missing else None


def lost_contact(c: int, t: float, since: str = "") -> dict:
    """The record of contact ``c`` (0-based) lost at ``t`` [s] (``since``: how long it had
    been missing, for the message)."""
    return {
        "t": float(t),
        "contact": c + 1,
        "message": f"contact {c + 1} lost at t = {t:.4g} s (MuJoCo reports no "
        f"contact between effector {c + 1} and the object{since})",
    }


def log_contact_step(mj, model, data, s, log_, gid, obj_geom, f6, cs, fx) -> None:
    """Record MuJoCo step ``s`` of every effector-object contact in ``log_`` (the arrays of
    a :class:`ContactLog`: found, normal force, slip and spin speed, penetration) and
    ``fx`` (``time``, each pair's world ``tangential`` force and ``torsion``), summed over
    each pair's contacts (``f6`` a scratch buffer of 6, ``cs`` the contact settings)."""
    fx["time"][s] = data.time
    for i in range(data.ncon):
        c = data.contact[i]
        k, _ = contact_pair(c, gid, obj_geom)
        if k is None:
            continue
        mj.mj_contactForce(model, data, i, f6)
        log_["found"][s, k] = True
        log_["normal_force"][s, k] += f6[0]
        frame = c.frame.reshape(3, 3)
        fx["tangential"][s, k] += f6[1] * frame[1] + f6[2] * frame[2]
        fx["torsion"][s, k] += f6[3]
        log_["penetration"][s, k] = max(log_["penetration"][s, k], -float(c.dist))
        a = int(c.efc_address)
        if a >= 0:
            v = data.efc_vel[a : a + 4]
            log_["slip_speed"][s, k] = max(log_["slip_speed"][s, k], math.hypot(v[1], v[2]))
            if cs.condim >= 4:
                log_["spin_speed"][s, k] = max(log_["spin_speed"][s, k], abs(v[3]))


@dataclass(eq=False)
class PlantView:
    """What a state source may read: MuJoCo's ``model`` and ``data`` (an estimator reads
    only its sensors from them), the bodies' names and joint addresses, ``x_true`` (the
    true reconstructed state, for error reports only), ``tau`` (the law's wrench held over
    the last period), the contact pairs' geoms (``pair_of_geom``: effector geom id ->
    contact index, ``object_geom``).

    A state source may have ``on_step(view)``: it is called after every MuJoCo step (a
    sensor sampling faster than the control rate)."""

    model: object
    data: object
    names: tuple
    qadr: list
    vadr: list
    x_true: np.ndarray
    tau: np.ndarray
    pair_of_geom: dict
    object_geom: int
    #: How the bodies are read and driven (:class:`~casroll.mujoco.scene.PlantDrive`:
    #: an arm's encoders, :meth:`~casroll.mujoco.scene.PlantDrive.arm_measurement`).
    drive: object = None


def _rot(phi) -> np.ndarray:
    r, p, y = (float(v) for v in phi)
    cr, sr, cp, sp, cy, sy = (
        math.cos(r),
        math.sin(r),
        math.cos(p),
        math.sin(p),
        math.cos(y),
        math.sin(y),
    )
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def write_json(path: Path, obj) -> Path:
    text = json.dumps(obj, indent=2, sort_keys=True, allow_nan=False)
    atomic_write(path, lambda tmp: Path(tmp).write_text(text + "\n"))
    return path
