"""A recorded motion -- a simulated run or an optimal plan -- read back from its ``.npz``.

The consumers of results (the MuJoCo cross-check, the 3-D viewer, the CSV/JSON export)
read a saved file, never a live simulator or planner. :func:`load_recording` reads either
kind into one :class:`Recording` on a time grid:

* a **run** (:meth:`casroll.sim.simulator.SimResult.save`): its own output grid;
* a **plan** (``ocp``'s ``Plan.save``): at its own points -- the start node and every
  collocation point, where the plan's states, arm forces and contact forces satisfy the
  model (to the NLP's tolerance). The start values of ``tau`` and ``lam`` come from the
  first interval's degree ``d - 1`` polynomial through its collocation points (as
  ``ocp.plan.Plan.forces``); :func:`plan_state` evaluates the state polynomials between
  the points (as ``Plan.state``; both written again here from the file's arrays so that
  the library does not import the planner, and tested against it).

:func:`check_model` says whether a recording was made with a given model, by the one
identity rule of :func:`casroll.model.identity.recorded_model_changes` (the rule
``casroll compare`` applies through ``Plan.check_model``): a file that records its model's
definition (plans, runs of ``casroll simulate``) was made with the model exactly when the
definitions agree; the differences are named. A file that records none is judged by its
numbers if it is a run -- its states must satisfy the model's contact constraints (gap,
normals, slip) to 1e-5 and its contact forces must follow from its states and arm inputs
by the model's dynamics (``TwoArmSystem.contact_forces``): a run of a 0.11 m ball checked
against the default 0.1 m model fails the first test (1 cm gap), a run with another mass
the second -- and refused if it is a plan (a plan satisfies the constraints only to its
collocation's accuracy, so its numbers cannot tell: a valid ``plan.N = 10`` plan is 3.4e-4
m off in gap at its collocation points, which refused it before).

Layout: ``t`` (K,) [s], ``x`` (K, 38) ``[q, U, nu]``, ``tau`` (K, 12) arm generalised
forces, ``lam`` (K, 8) contact forces of the arms on the object (``casroll.model.system``).
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from casroll.model.system import NLAM, NTAU, NX, TwoArmSystem
from casroll.scenario.config import ConfigError

__all__ = [
    "Recording",
    "RecordingError",
    "check_model",
    "effector_motion",
    "load_recording",
    "model_mismatch",
    "plan_state",
]

#: Largest contact-constraint residual (gap [m], normals, slip [m/s]) of a recording that
#: belongs to a model. Runs stay below 1e-9; plans satisfy the constraints to the NLP
#: tolerance at their points and to the polynomials' accuracy in between.
GAP_TOL = 1e-5
#: Largest difference between the recorded contact forces and those the model's dynamics
#: give for the recorded states and arm inputs, relative to the object's weight.
FORCE_TOL = 1e-3


class RecordingError(ConfigError):
    """A file that is not a usable run or plan, or one made with another model."""


@dataclass(frozen=True, eq=False)
class Recording:
    """A motion on a time grid (see the module docstring for the arrays).

    ``kind`` is ``"run"`` or ``"plan"``; ``meta`` the file's metadata; ``source`` its path;
    ``exact``: the samples from this index on are the file's own (a plan's start values of
    ``tau`` and ``lam`` are extrapolated from its first interval, so ``exact = 1``).
    """

    kind: str
    t: np.ndarray
    x: np.ndarray
    tau: np.ndarray
    lam: np.ndarray
    meta: dict = field(default_factory=dict)
    source: str = ""
    exact: int = 0

    @property
    def T(self) -> float:
        return float(self.t[-1] - self.t[0])

    @property
    def object_mass(self) -> float | None:
        """The object mass [kg] the file says it was made with, if it says so."""
        if self.kind == "plan":
            m = self.meta.get("problem", {}).get("object_mass")
        else:
            m = self.meta.get("plant_object_mass")
        return None if m is None else float(m)

    def head(self, T: float) -> Recording:
        """The first ``T`` seconds (at least two samples)."""
        n = max(2, int(np.searchsorted(self.t, self.t[0] + T + 1e-12, side="right")))
        return Recording(
            self.kind,
            self.t[:n],
            self.x[:n],
            self.tau[:n],
            self.lam[:n],
            self.meta,
            self.source,
            self.exact,
        )


def _bad(path, what: str) -> RecordingError:
    return RecordingError(f"{path}: {what}")


def _read(path: Path) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise _bad(path, "no such file (give a run .npz from 'casroll simulate' or a plan .npz)")
    if not zipfile.is_zipfile(path):
        raise _bad(path, "not an .npz file (a run from 'casroll simulate' or a plan)")
    try:
        with np.load(path, allow_pickle=False) as d:
            return {k: d[k] for k in d.files}
    except (OSError, ValueError, zipfile.BadZipFile) as err:
        raise _bad(path, f"not a readable .npz file ({err})") from None


def load_recording(path) -> Recording:
    """Read a run or a plan file into a :class:`Recording`.

    Raises
    ------
    RecordingError
        Not a casroll run or plan (names what is missing), wrong shapes, non-finite
        values, or times that do not increase.
    """
    path = Path(path)
    d = _read(path)
    try:
        meta = json.loads(str(d["meta"])) if "meta" in d else {}
    except json.JSONDecodeError:
        raise _bad(path, "its 'meta' entry is not JSON") from None
    if {"t_colloc", "X", "Xc", "tau", "lam"} <= d.keys():
        rec = _plan_recording(path, d, meta)
    elif {"t", "x", "tau", "lam"} <= d.keys():
        rec = Recording("run", d["t"], d["x"], d["tau"], d["lam"], meta, str(path))
    else:
        raise _bad(
            path,
            f"not a casroll run or plan (it holds {sorted(d)}; a run has t, x, tau, lam, "
            f"a plan t, t_colloc, X, Xc, tau, lam)",
        )
    _check_arrays(path, rec)
    return rec


def _sizes(meta: dict) -> tuple[int, int, int]:
    """The sizes of x, tau, lambda the file's layout records (its arms': a 7-joint arm
    makes x longer), else those of 6-coordinate arms."""
    try:
        lay = meta["layout"]
        return tuple(len(lay[k]["labels"]) for k in ("x", "tau", "lambda"))
    except (KeyError, TypeError):
        return NX, NTAU, NLAM


def _check_arrays(path, rec: Recording) -> None:
    K = rec.t.shape[0] if rec.t.ndim == 1 else -1
    nx, ntau, nlam = _sizes(rec.meta)
    for name, arr, n in (("x", rec.x, nx), ("tau", rec.tau, ntau), ("lam", rec.lam, nlam)):
        if arr.shape != (K, n):
            raise _bad(path, f"{name} has shape {arr.shape}, expected ({K}, {n}) for {K} times")
    if K < 2:
        raise _bad(path, "needs at least two samples in time")
    for name in ("t", "x", "tau", "lam"):
        arr = getattr(rec, name)
        bad = ~np.isfinite(arr)
        if bad.any():
            k = int(np.argwhere(bad)[0][0])
            raise _bad(path, f"{name} is not finite at sample {k} (t = {rec.t[k]:.4g} s)")
    if np.any(np.diff(rec.t) <= 0):
        raise _bad(path, "its times do not increase")


# ---------------------------------------------------------------------- plans
def _lagrange(nodes: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Lagrange basis through ``nodes`` (n,) at ``s`` (m,): (m, n)."""
    s = np.atleast_1d(np.asarray(s, float))
    out = np.ones((s.size, nodes.size))
    for j, sj in enumerate(nodes):
        for r, sr in enumerate(nodes):
            if r != j:
                out[:, j] *= (s - sr) / (sj - sr)
    return out


def _plan_recording(path, d: dict, meta: dict) -> Recording:
    t_nodes, t_col = np.asarray(d["t"], float), np.asarray(d["t_colloc"], float)
    N = t_nodes.size - 1
    if N < 1 or t_col.size % N:
        raise _bad(path, f"{t_col.size} collocation times do not fit {N} intervals")
    deg = t_col.size // N
    X, Xc = np.asarray(d["X"], float), np.asarray(d["Xc"], float)
    if X.shape != (N + 1, NX) or Xc.shape != (N * deg, NX):
        raise _bad(path, f"plan states have shapes {X.shape}, {Xc.shape}")
    tau, lam = np.asarray(d["tau"], float), np.asarray(d["lam"], float)
    if tau.shape != (N * deg, NTAU) or lam.shape != (N * deg, NLAM):
        raise _bad(path, f"plan forces have shapes {tau.shape}, {lam.shape}")
    # The start node, then every collocation point; tau and lam at the start from the
    # first interval's polynomial through its collocation points.
    s0 = (t_col[:deg] - t_nodes[0]) / (t_nodes[1] - t_nodes[0])
    b0 = _lagrange(s0, np.zeros(1))
    t = np.concatenate([[t_nodes[0]], t_col])
    x = np.vstack([X[0], Xc])
    tau0, lam0 = b0 @ tau[:deg], b0 @ lam[:deg]
    return Recording(
        "plan", t, x, np.vstack([tau0, tau]), np.vstack([lam0, lam]), meta, str(path), exact=1
    )


def plan_state(path, t) -> np.ndarray:
    """The plan's state polynomials (``Plan.state``) at times ``t``: (len(t), 38).

    The degree-``d`` polynomial of each interval through its start node and its ``d``
    collocation points; an interval owns ``(t_k, t_k+1]``.
    """
    d = _read(Path(path))
    t_nodes, t_col = np.asarray(d["t"], float), np.asarray(d["t_colloc"], float)
    N = t_nodes.size - 1
    deg = t_col.size // N
    t = np.atleast_1d(np.asarray(t, float))
    k = np.clip(np.searchsorted(t_nodes, t, side="left") - 1, 0, N - 1)
    out = np.empty((t.size, NX))
    for i in np.unique(k):
        sel = k == i
        h = t_nodes[i + 1] - t_nodes[i]
        sc = (t_col[i * deg : (i + 1) * deg] - t_nodes[i]) / h
        nodes = np.vstack([d["X"][i], d["Xc"][i * deg : (i + 1) * deg]])
        out[sel] = _lagrange(np.concatenate([[0.0], sc]), (t[sel] - t_nodes[i]) / h) @ nodes
    return out


# ---------------------------------------------------------------------- the model
def model_mismatch(rec: Recording, system: TwoArmSystem) -> str | None:
    """Why ``rec`` was not made with ``system`` (None if it was; see module docstring).

    A file that records its model's definition (a plan: ``meta["problem"]["model"]``, a
    run of ``casroll simulate``: ``meta["model"]``) is judged by it alone
    (:func:`casroll.model.identity.recorded_model_changes`); the differences are named.
    """
    from casroll.model.identity import recorded_model_changes

    recorded = (rec.meta.get("problem") or {}).get("model") or rec.meta.get("model")
    changes = recorded_model_changes(recorded, system, ("file", "here"))
    if changes is not None:
        if not changes:
            return None
        return "; ".join(changes[:3]) + ("; ..." if len(changes) > 3 else "")
    if rec.kind == "plan":
        return (
            "the plan records no model (it was made before plans recorded theirs), and a "
            "plan's states cannot tell (they meet the contacts only to the collocation's "
            "accuracy); plan again"
        )
    K = rec.t.size
    res = system.residuals.map(K)(rec.x.T)
    names = system.residuals.name_out()
    worst = {n: float(np.abs(np.array(r)).max()) for n, r in zip(names, res, strict=True)}
    what = {"gap": "m contact gap", "normal": "misaligned normals", "slip": "m/s slip"}
    for name, label in what.items():
        if worst[name] > GAP_TOL:
            return f"its states break this model's contacts ({worst[name]:.3g} {label})"
    lam = np.array(system.contact_forces.map(K)(rec.x.T, rec.tau.T)[0]).T
    weight = system.obj_body.mass * float(np.linalg.norm(system.gravity)) or 1.0
    err = float(np.abs(lam - rec.lam)[rec.exact :].max())
    if err > FORCE_TOL * weight:
        return (
            f"its contact forces do not follow from its states and arm forces under this "
            f"model's masses (off by up to {err:.3g} N)"
        )
    return None


def check_model(rec: Recording, system: TwoArmSystem) -> None:
    """Raise :class:`RecordingError` (one line) unless ``rec`` was made with ``system``."""
    why = model_mismatch(rec, system)
    if why is not None:
        raise RecordingError(
            f"{rec.source or 'the recording'} was made with another model: {why}. Pass the "
            f"configuration it was made with (--config FILE / --set model.KEY=VALUE)"
        )


def effector_motion(system: TwoArmSystem, rec: Recording) -> dict[str, np.ndarray]:
    """Generalised coordinates and their first two rates along the recording.

    Returns ``q, qd, qdd`` (K, 18) each (``q = [X1, Phi1, X2, Phi2, X3, Phi3]``): ``qd``
    from ``S1(q, U) nu`` and ``qdd`` from the model's dynamics under the recorded arm forces
    (``TwoArmSystem.contact_forces``).
    """
    K = rec.t.size
    X = system.layout.x
    q, U, nu = rec.x[:, X["q"]], rec.x[:, X["U"]], rec.x[:, X["nu"]]
    S1 = np.array(system.S1.map(K)(q.T, U.T)).reshape(q.shape[1], K, -1).transpose(1, 0, 2)
    qd = np.einsum("kij,kj->ki", S1, nu)
    qdd = np.array(system.contact_forces.map(K)(rec.x.T, rec.tau.T)[1]).T
    return {"q": q, "qd": qd, "qdd": qdd}
