"""A robot's sensing in the MuJoCo loop, and the estimator as the law's state source.

Sensors (all from MuJoCo, nothing of the object's state):

* the free effectors' poses and twists (a robot's joint encoders and kinematics), exact;
  a joint-space arm's joint angles and rates (its encoders), exact;
* a tactile pad on each effector: MuJoCo's contact point (the mean of the pair's contact
  points) in the effector's frame, with Gaussian noise of ``noise`` [m] per axis, turned
  into the effector chart's coordinates (Newton on the chart, symbolic Jacobian), and
  delivered ``latency`` seconds late (sampled at every MuJoCo step, a ring buffer).

:class:`EstimatorSource` runs a :class:`~casroll.estimator.ekf.RollingEKF` every control
period (predict with the law's held wrench, update with the sensors) and gives the law its
estimate.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from casroll.codegen.loader import DirectFunction
from casroll.estimator.ekf import RollingEKF
from casroll.model.system import TwoArmSystem
from casroll.mujoco.loop import ContactLostError, PlantView, _mat
from casroll.mujoco.state import rpy_near, twist_to_rpy_rates

__all__ = ["EstimatorSource", "SensorSettings", "TactilePads"]


@dataclass(frozen=True)
class SensorSettings:
    """noise : tactile noise, standard deviation per axis [m]; latency : tactile delay [s];
    seed : of the noise; hold [s] : a pad that reports no contact repeats its last reading
    for up to this long (a dropout of MuJoCo's soft contact shorter than the loop's
    ``LoopSettings.lost_after``), then reports the contact lost (0: at once)."""

    noise: float = 5e-4
    latency: float = 1e-3
    seed: int = 0
    hold: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.noise) and self.noise >= 0):
            raise ValueError(f"SensorSettings: noise must be >= 0 [m], got {self.noise!r}")
        if not (math.isfinite(self.latency) and self.latency >= 0):
            raise ValueError(f"SensorSettings: latency must be >= 0 [s], got {self.latency!r}")
        if not (
            isinstance(self.hold, (int, float)) and math.isfinite(self.hold) and self.hold >= 0
        ):
            raise ValueError(f"SensorSettings: hold must be >= 0 [s], got {self.hold!r}")
        if isinstance(self.seed, bool) or not (
            isinstance(self.seed, (int, np.integer)) and self.seed >= 0
        ):
            raise ValueError(f"SensorSettings: seed must be an integer >= 0, got {self.seed!r}")


def _chart_inverse(surface, name: str) -> ca.Function:
    """``(uv, p) -> (res, J)``: ``(point(uv) - p) . (xu, xv)`` and its Jacobian in ``uv``."""
    uv, p = ca.SX.sym("uv", 2), ca.SX.sym("p", 3)
    s = surface.symbolic(uv[0], uv[1])
    d = s["p"] - p
    res = ca.vertcat(ca.dot(d, s["xu"]), ca.dot(d, s["xv"]))
    return ca.Function(name, [uv, p], [res, ca.densify(ca.jacobian(res, uv))])


@dataclass(eq=False)
class TactilePads:
    """The two pads (module docstring). :meth:`sample` after every MuJoCo step;
    :meth:`read` the reading ``latency`` old, in chart coordinates (U1, U3)."""

    system: TwoArmSystem
    dt: float
    settings: SensorSettings = field(default_factory=SensorSettings)

    def __post_init__(self) -> None:
        if not (isinstance(self.dt, (int, float)) and math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"TactilePads: dt must be MuJoCo's step > 0 [s], got {self.dt!r}")
        self.delay = int(round(self.settings.latency / self.dt))
        # the newest sample is one MuJoCo step old (contacts are those at a step's start)
        self.buffer: deque = deque(maxlen=max(self.delay, 1))
        self.rng = np.random.default_rng(self.settings.seed)
        effs = (self.system.effector1, self.system.effector2)
        self.inverse = [_chart_inverse(e, f"tactile_chart{k + 1}") for k, e in enumerate(effs)]
        # buffer() calls of the Newton's Function (no DM conversion per iteration)
        self._direct = [DirectFunction(f) for f in self.inverse]
        self.uv = None
        self._last: list = [None, None]  # each pad's last reading and the steps since
        self._missing = [0, 0]

    def sample(self, view: PlantView) -> None:
        d = view.data
        pts = [[], []]
        for i in range(d.ncon):
            c = d.contact[i]
            g1, g2 = int(c.geom1), int(c.geom2)
            k = view.pair_of_geom.get(g1 if g2 == view.object_geom else g2)
            if k is not None and view.object_geom in (g1, g2):
                pts[k].append(np.array(c.pos))
        reading = []
        for k, name in enumerate(("effector1", "effector2")):
            if not pts[k]:
                self._missing[k] += 1
                held = self._missing[k] * self.dt <= self.settings.hold + 0.5 * self.dt
                reading.append(self._last[k] if held else None)
                continue
            self._missing[k] = 0
            b = view.model.body(name).id
            R = d.xmat[b].reshape(3, 3)
            local = R.T @ (np.mean(pts[k], axis=0) - d.xpos[b])
            local = local + self.rng.normal(scale=self.settings.noise, size=3)
            self._last[k] = local
            reading.append(local)
        self.buffer.append(reading)

    def read(self, guess: np.ndarray) -> np.ndarray:
        """(4,) ``[U1, U3]`` of the delayed reading (a missing contact:
        :class:`~casroll.mujoco.loop.ContactLostError`, which the loop records as a lost
        contact)."""
        reading = self.buffer[0]
        out = np.zeros(4)
        for k in range(2):
            if reading[k] is None:
                raise ContactLostError(k + 1, f"tactile pad {k + 1} reports no contact")
            uv = np.array(guess[2 * k : 2 * k + 2], float)
            fn = self._direct[k]
            fn.in_np[1][:] = reading[k]
            for _ in range(20):
                fn.in_np[0][:] = uv
                fn.call()
                r, J = fn.out_np[0], fn.out_np[1].reshape(2, 2).T  # J dense, column-major
                step = np.linalg.solve(J, r)
                uv = uv - step
                if np.max(np.abs(step)) < 1e-14:
                    break
            out[2 * k : 2 * k + 2] = uv
        return out


@dataclass(eq=False)
class EstimatorSource:
    """The law's state from the EKF and the sensors (module docstring).

    ``x0``: the filter's initial estimate (the true initial state by default: a robot
    that has grasped the object knows where it put it, up to ``P0``); ``P0``: its
    covariance (diagonal, default 1e-12 for every entry). ``keep_covariance``: keep the
    filter's covariance after every update in :attr:`covariances` (the consistency check's
    input, ``tests/test_estimator_compiled.py``); :attr:`nis` holds the normalised
    innovations squared.
    """

    ekf: RollingEKF
    pads: TactilePads
    x0: np.ndarray
    P0: np.ndarray | None = None
    nis: list = field(default_factory=list)
    keep_covariance: bool = False
    covariances: list = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.P0 is None:
            self.P0 = np.full(self.x0.size, 1e-12)

    def on_step(self, view: PlantView) -> None:
        self.pads.sample(view)

    def measurement(self, view: PlantView) -> np.ndarray:
        sysm = self.ekf.system
        L = sysm.layout
        d = view.data
        xh = self.ekf.x
        poses, rates = [], []
        for k, (blk, name) in enumerate((("arm1", "effector1"), ("arm2", "effector2"))):
            if view.drive is not None:  # joint angles and rates, or a free effector's pose
                c, r = view.drive.arm_measurement(d, k, xh[L.q[blk]])
                poses += [*c]
                rates += [*r]
                continue
            j = view.names.index(name)
            qa, va = view.qadr[j], view.vadr[j]
            R = _mat(None, d.qpos[qa + 3 : qa + 7])
            phi = rpy_near(R, xh[L.q[blk]][3:6])
            poses += [*d.qpos[qa : qa + 3], *phi]
            w = R @ d.qvel[va + 3 : va + 6]
            rates += [*d.qvel[va : va + 3], *twist_to_rpy_rates(phi, w)]
        guess = np.r_[xh[L.x["U1"]], xh[L.x["U3"]]]
        tact = self.pads.read(guess)
        return np.r_[poses, rates, tact, np.zeros(16)]

    def __call__(self, k: int, t: float, view: PlantView) -> np.ndarray:
        if k == 0:
            self.ekf.start(self.x0, self.P0)
            if not self.pads.buffer:  # the pads' first reading: the contacts at t = 0
                import mujoco as mj

                mj.mj_forward(view.model, view.data)
                self.pads.sample(view)
        else:
            self.ekf.predict(view.tau)
        self.nis.append(self.ekf.update(self.measurement(view)))
        if self.keep_covariance:
            self.covariances.append(self.ekf.P.copy())
        return self.ekf.x.copy()
