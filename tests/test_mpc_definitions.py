"""The MPC's force rows, the scenario's push and its measurement noise against their
definitions: the friction pyramid lies between the cone's inscribed and circumscribed
circles, the torsion rows are |Mz| <= mu_t fn, the normal row fn >= fn_min (closed forms
on sampled forces); the push's impulse is force x duration; the contact noise has the
stated standard deviation in metres along the surfaces (finite differences of the
surfaces' points)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from casroll import paper_system
from casroll.control.law import Gains
from casroll.mpc import MeasurementNoise, MpcQP, Push
from casroll.mpc.plant import noisy
from casroll.scenario.tasks import grasp_adaptation_task

MU, MU_T, FN_MIN, M = 0.5, 0.05, 1.0, 8


@pytest.fixture(scope="module")
def rows():
    g = Gains()
    qp = MpcQP(10, 0.01, g.kp, g.kd, 0.0, mu=MU, fn_min=FN_MIN, mu_torsion=MU_T, facets=M)
    return qp._rows


def _lam(j, fn, ft, mz):
    """Forces of contact j (the other holds fn = 5 N, no tangential force or moment)."""
    lam = np.zeros(8)
    lam[4 * (1 - j) + 2] = -5.0
    o = 4 * j
    lam[o : o + 2], lam[o + 2], lam[o + 3] = ft, -fn, mz
    return lam


def _ok(rows, lam):
    W, ub = rows
    return bool(np.all(W @ lam <= ub + 1e-12))


def test_force_rows_are_the_cones(rows):
    rng = np.random.default_rng(0)
    for j in (0, 1):
        for _ in range(200):
            fn = rng.uniform(FN_MIN * 1.01, 20.0)
            a = rng.uniform(0, 2 * math.pi)
            d = np.array([math.cos(a), math.sin(a)])
            mz = rng.uniform(-1, 1) * 0.99 * MU_T * fn
            inner = MU * fn * math.cos(math.pi / M)  # the pyramid's inscribed circle
            assert _ok(rows, _lam(j, fn, 0.999 * inner * d, mz))
            assert not _ok(rows, _lam(j, fn, 1.001 * MU * fn * d, mz))  # outside the cone
            # between the circles: inside the pyramid iff within the facet of direction a
            f = math.pi / M * (2 * np.floor(a * M / (2 * math.pi)) + 1)  # facet normal
            r = MU * fn * math.cos(math.pi / M) / math.cos(a - f)
            assert _ok(rows, _lam(j, fn, 0.999 * r * d, mz))
            assert not _ok(rows, _lam(j, fn, 1.001 * r * d, mz))
            # torsion and the normal force
            assert not _ok(rows, _lam(j, fn, 0 * d, 1.001 * MU_T * fn * np.sign(mz + 1e-30)))
            assert not _ok(rows, _lam(j, 0.99 * FN_MIN, 0 * d, 0.0))


def test_push_impulse_is_force_times_duration():
    F = np.array([5.0, -2.0, 1.0])
    p = Push(tuple(F), start=1.0, duration=0.05)
    dt = 1e-4
    t = np.arange(0.0, 2.0, dt)
    W = np.array([p.wrench(tk) for tk in t])
    assert np.allclose(W.sum(0)[:3] * dt, F * 0.05, rtol=1e-9)
    assert np.all(W[:, 3:] == 0)
    assert np.all(W[(t < 1.0) | (t >= 1.05 + 1e-9)] == 0)


def test_contact_noise_has_its_stated_size_in_metres():
    system = paper_system()
    x = np.array(grasp_adaptation_task(system).x0)
    L = system.layout.x
    sigma, n = 1e-3, 4000
    rng = np.random.default_rng(1)
    noise = MeasurementNoise(contact=sigma)
    D = np.array([noisy(system, x, noise, rng) - x for _ in range(n)])
    charts = (
        (system.effector1, "U1"),
        (system.obj, "U2"),
        (system.effector2, "U3"),
        (system.obj, "U4"),
    )
    h = 1e-6
    for srf, name in charts:
        u, v = x[L[name]]
        p0 = np.ravel(np.array(srf.point(u, v)))
        for i, (du, dv) in enumerate(((h, 0.0), (0.0, h))):
            speed = np.linalg.norm(np.ravel(np.array(srf.point(u + du, v + dv))) - p0) / h
            metres = D[:, L[name]][:, i] * speed  # the chart step as a distance on the surface
            assert np.std(metres) == pytest.approx(sigma, rel=0.06), (name, i)
