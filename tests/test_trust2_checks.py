"""The run checks fire exactly above each residual's tolerance, at either contact.

Every state of every run passes :class:`casroll.sim.checks.RunChecks`; a check that looks
at contact 1 only, or compares a residual with another residual's tolerance, would let a
drifting run through unnoticed. Here the states carry a *known* residual: a consistent
state (``system.consistent_state``) perturbed along one direction whose effect is
computed independently, with the closed-form geometry of a plate against a ball:

* gap: effector k's frame shifted by ``delta`` (its contact point moves by ``delta``;
  orientation, normal and psi unchanged) -- gap residual ``delta``;
* normal: effector k turned by ``theta`` about its contact frame's e1 axis, through its
  contact point (the point and e1 stay) -- normal residual ``|R n - n| = 2 sin(theta/2)``;
* psi: the state's psi_k changed by ``phi`` -- psi residual ``2 |sin(phi/2)|``;
* slip: the gap above with every body turning rigidly with the object at ``omega``
  (``Phi2 = 0``: ``omega = Phi2'``; no rolling) -- the two material points move apart at
  ``|omega x gap|``.

Each is set to ``(1 - 1e-4)`` and ``(1 + 1e-4)`` times its own tolerance at one contact:
the first state passes, the second stops the run naming that residual, that contact and
the planted value. The spin residual is identically zero on the model's states (the
effector's twist is built from rolling without spin), so its rows -- and every other
row -- are also planted directly into the check rows the simulator's evaluation returns.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from casroll import paper_system
from casroll.control.law import Tracker
from casroll.scenario.tasks import centering_task
from casroll.sim.checks import RESIDUALS, RunChecks, SimulationError, Tolerances
from casroll.sim.simulator import Simulator

BELOW, ABOVE = 1 - 1e-4, 1 + 1e-4
#: Per contact k = 1, 2: the effector's pose block, its (u, v) and psi in the state.
ARM = {1: slice(0, 6), 2: slice(12, 18)}
UV = {1: slice(18, 20), 2: slice(23, 25)}
PSI = {1: 22, 2: 27}
PHI2D = slice(31, 34)


@pytest.fixture(scope="module")
def setting():
    system = paper_system()
    task = centering_task(system)
    tr = Tracker(system, task.output)
    x0 = np.array(task.x0, float)
    assert max(system.consistency(x0).values()) < 1e-15
    assert np.all(x0[system.layout.x["Phi2"]] == 0)  # the object level: omega = Phi2'
    return system, tr, x0


# ---------------------------------------------------------------- closed-form geometry
def _rpy(r, p, y):
    cr, sr, cp, sp, cy, sy = (f(a) for a in (r, p, y) for f in (math.cos, math.sin))
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return Rz @ Ry @ Rx


def _rpy_of(R):
    return np.array(
        [math.atan2(R[2, 1], R[2, 2]), -math.asin(R[2, 0]), math.atan2(R[1, 0], R[0, 0])]
    )


def _axis_angle(axis, angle):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def _effector(x, k):
    """Effector k's origin, rotation and contact point (a plate: (u, v, 0) in its frame)."""
    pa, Ra = x[ARM[k]][:3], _rpy(*x[ARM[k]][3:])
    u, v = x[UV[k]]
    return pa, Ra, pa + Ra @ np.array([u, v, 0.0])


def planted(x0, kind: str, k: int, size: float):
    """``(x, residual)``: ``x0`` with residual ``kind`` of contact ``k`` set to ``size``."""
    x = x0.copy()
    pa, Ra, pc = _effector(x, k)
    if kind == "gap":
        d = np.array([1.0, 2.0, -2.0]) / 3.0
        x[ARM[k].start : ARM[k].start + 3] = pa + size * d
        return x, size
    if kind == "normal":
        theta = 2 * math.asin(size / 2)
        Rn = _axis_angle(Ra[:, 0], theta) @ Ra  # about e1 of the contact frame
        pl = Ra.T @ (pc - pa)
        x[ARM[k]] = np.concatenate([pc - Rn @ pl, _rpy_of(Rn)])
        return x, 2 * math.sin(theta / 2)
    if kind == "psi":
        x[PSI[k]] += 2 * math.asin(size / 2)
        return x, size
    if kind == "slip":
        delta = 1e-3
        n = Ra[:, 2]  # the plate normal: the gap along it, omega across it
        w = np.cross(n, Ra[:, 0])
        w = size / delta * w / np.linalg.norm(w)
        x[ARM[k].start : ARM[k].start + 3] = pa + delta * n
        x[PHI2D] = w
        return x, float(np.linalg.norm(np.cross(w, delta * n)))
    raise ValueError(kind)


def _rows(rc, x):
    return np.ravel(np.array(rc.function(x)))


def _loose(kind):
    """Tolerances where only ``kind`` can fail (the slip state also has a 1 mm gap)."""
    return Tolerances() if kind != "slip" else Tolerances(gap=1e-2)


# ---------------------------------------------------------------- the planted states
def test_planted_states_carry_exactly_their_residual(setting):
    """The perturbations give the closed-form residual at their contact and nothing
    else (the other rows of both contacts below 1e-13 of the planted size)."""
    system, tr, x0 = setting
    rc = RunChecks(system, tr)
    for kind in ("gap", "normal", "psi", "slip"):
        for k in (1, 2):
            size = 3e-5
            x, want = planted(x0, kind, k, size)
            r = _rows(rc, x)[:10].reshape(5, 2)
            i = RESIDUALS.index(kind)
            assert r[i, k - 1] == pytest.approx(want, rel=1e-9), (kind, k)
            others = r.copy()
            others[i, k - 1] = 0.0
            if kind == "slip":  # its gap of 1 mm is planted too
                others[0, k - 1] = 0.0
            assert np.abs(others).max() < 1e-13, (kind, k, others)


@pytest.mark.parametrize("k", [1, 2])
@pytest.mark.parametrize("kind", ["gap", "normal", "psi", "slip"])
def test_check_fires_exactly_above_its_tolerance(setting, kind, k):
    """Just below the tolerance the state passes (and its peak is recorded); just above
    it stops the run: that residual, that contact, the planted value, the tolerance."""
    system, tr, x0 = setting
    tol = _loose(kind)
    limit = getattr(tol, kind)
    rc = RunChecks(system, tr, tol)
    rc.reset()
    x, below = planted(x0, kind, k, BELOW * limit)
    rc.check(x[:, None], [0.25])
    assert rc.max_seen[kind] == pytest.approx(below, rel=1e-9)
    x, above = planted(x0, kind, k, ABOVE * limit)
    with pytest.raises(SimulationError) as err:
        rc.check(x[:, None], [0.25])
    msg = str(err.value)
    m = re.search(r"at t = 0\.25 s: (\w+) \(.*?\) at contact (\d) is ([0-9.e+-]+)", msg)
    assert m, msg
    assert (m[1], int(m[2])) == (kind, k), msg
    assert float(m[3]) == pytest.approx(above, rel=2e-3)
    assert f"> {limit:g}" in msg and f"(checks.{kind})" in msg


def test_contact_2_alone_in_a_chunk_names_its_state(setting):
    """A chunk of four states where only contact 2 drifts (gap 0.5, 0.99, 1.01, 2 x the
    tolerance): the run stops at the third state's time, at contact 2, on the compiled
    simulator's check Functions as on the virtual machine's."""
    system, tr, x0 = setting
    sizes = np.array([0.5, 0.99, 1.01, 2.0]) * Tolerances().gap
    X = np.stack([planted(x0, "gap", 2, s)[0] for s in sizes], axis=1)
    t = np.array([0.1, 0.2, 0.3, 0.4])
    for rc in (RunChecks(system, tr), Simulator(tr, dt=1e-3).checks):
        rc.reset()
        at_third = r"at t = 0\.3 s: gap .* at contact 2 is 1\.01e-06"
        with pytest.raises(SimulationError, match=at_third):
            rc.check(X, t)
        rc.reset()
        rc.check(X[:, :2], t[:2])  # index-ok: X (nx, K): the first two times
        assert rc.max_seen["gap"] == pytest.approx(sizes[1], rel=1e-9)


# ---------------------------------------------------------------- every row, planted
@pytest.fixture(scope="module")
def vm_simulator(setting):
    _, tr, _ = setting
    return Simulator(tr, dt=1e-3, compiled=False)


def _planted_rows(sim, row: int, value: float):
    """The simulator's evaluation with check row ``row`` replaced by ``value``."""

    def evaluate(role, K):
        f = sim.mapped(role, K)
        if role != "state_checks":
            return f

        def rows(X):
            C = np.array(f(X)[0]).reshape(-1, K).copy()
            C[row] = value
            return [C]

        return rows

    return evaluate


@pytest.mark.parametrize("k", [1, 2])
@pytest.mark.parametrize("kind", RESIDUALS)
def test_every_residual_row_against_its_own_tolerance(setting, vm_simulator, kind, k):
    """Row ``2 i + k - 1`` (residual i at contact k) planted at ``(1 -+ 1e-4)`` times its
    own tolerance -- spin included, which no model state can carry -- passes below and
    fails above, named; the other residuals' tolerances (1e-6 vs 1e-4) do not decide."""
    system, tr, x0 = setting
    tol = Tolerances()
    limit = getattr(tol, kind)
    row = 2 * RESIDUALS.index(kind) + k - 1
    if kind == "normal":  # above NORMAL_FLIP a normal residual is a flipped chart
        assert limit < 1e-3
    ok = RunChecks(system, tr, tol, evaluate=_planted_rows(vm_simulator, row, BELOW * limit))
    ok.reset()
    ok.check(x0[:, None], [0.0])
    assert ok.max_seen[kind] == BELOW * limit
    bad = RunChecks(system, tr, tol, evaluate=_planted_rows(vm_simulator, row, ABOVE * limit))
    bad.reset()
    with pytest.raises(SimulationError, match=rf"{kind} \(.*\) at contact {k} is "):
        bad.check(x0[:, None], [0.0])


def test_a_loosened_normal_tolerance_is_not_called_a_flipped_chart(setting):
    """With ``checks.normal`` loosened to 1e-2, a normal residual of 2e-3 is within it: a
    state whose gap fails there is reported as the gap, not as normals that "stopped being
    opposed" (that diagnosis fired at 1e-3 whatever the tolerance); past the tolerance the
    flip is still named."""
    system, tr, x0 = setting
    x, _ = planted(x0, "normal", 2, 2e-3)
    pa = x[ARM[2]][:3].copy()
    # and a gap of 2e-6 at contact 2
    x[ARM[2].start : ARM[2].start + 3] = pa + 2e-6 * np.array([0.0, 0.0, 1.0])
    rc = RunChecks(system, tr, Tolerances(normal=1e-2))
    rc.reset()
    with pytest.raises(SimulationError, match=r"gap \(.*\) at contact 2 is 2e-06 m > 1e-06"):
        rc.check(x[:, None], [0.5])
    x, _ = planted(x0, "normal", 2, 2e-2)
    with pytest.raises(SimulationError, match="contact normals stopped being opposed"):
        rc.check(x[:, None], [0.5])
