"""Contact-force measures (casroll.control.forces) on hand-made forces.

``force_measures`` is the oracle of every "inside the friction cone" assertion of the suite,
so it is checked here on forces whose answer is known by construction: a pushing contact
(``Fz < 0`` in the object's frame, whose z axis is the object's outward normal), a contact
in tension (``Fz > 0``: the arm pulls, which a unilateral contact cannot do), one exactly on
the cone and one just outside it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from casroll.control.forces import force_measures


def _lam(c1, c2):
    """``lambda`` (8,) from per-contact ``(Fx, Fy, Fz, Mz)``."""
    return np.array([*c1, *c2], dtype=float)


def test_pushing_contact_inside_the_cone():
    # 10 N pushing (Fz = -10), 3-4-5 tangential force of 5 N, 0.02 N m about the normal.
    lam = _lam((3.0, -4.0, -10.0, 0.02), (0.0, 1.0, -2.0, -0.01))
    fm = force_measures(lam, mu=0.6, mu_torsion=0.004)
    assert_allclose(fm["normal"], [10.0, 2.0], rtol=0, atol=0)
    assert_allclose(fm["tangential"], [5.0, 1.0], rtol=0, atol=1e-15)
    assert_allclose(fm["cone_margin"], [0.6 * 10 - 5, 0.6 * 2 - 1], rtol=0, atol=1e-15)
    assert_allclose(fm["moment"], [0.02, 0.01], rtol=0, atol=0)
    assert_allclose(fm["torsion_margin"], [0.04 - 0.02, 0.008 - 0.01], rtol=0, atol=1e-15)
    assert np.all(fm["cone_margin"] > 0)


@pytest.mark.parametrize("ft", [0.0, 1e-3, 2.0])
def test_a_contact_in_tension_is_outside_every_cone(ft):
    """Fz > 0: the arm pulls on the object. Not a compressive contact, whatever mu."""
    lam = _lam((ft, 0.0, 5.0, 0.0), (0.0, 0.0, -5.0, 0.0))
    for mu in (0.1, 1.0, 10.0):
        fm = force_measures(lam, mu=mu, mu_torsion=0.01)
        assert fm["normal"][0] == -5.0
        assert fm["cone_margin"][0] < 0.0
        assert_allclose(fm["cone_margin"][0], -mu * 5.0 - ft, rtol=1e-15)
        assert fm["torsion_margin"][0] < 0.0
        assert fm["cone_margin"][1] > 0.0  # the other contact pushes, no tangential force


def test_a_contact_exactly_on_the_cone_and_just_outside():
    mu, fn = 0.5, 8.0
    for angle in np.linspace(-math.pi, math.pi, 7):
        on = mu * fn * np.array([math.cos(angle), math.sin(angle)])
        lam = _lam((*on, -fn, 0.0), (*(on * (1 + 1e-6)), -fn, 0.0))
        fm = force_measures(lam, mu=mu)
        assert_allclose(fm["tangential"], [mu * fn, mu * fn * (1 + 1e-6)], rtol=1e-14)
        assert abs(fm["cone_margin"][0]) < 1e-14
        assert_allclose(fm["cone_margin"][1], -mu * fn * 1e-6, rtol=1e-6)
        assert fm["cone_margin"][1] < 0.0


def test_shapes_and_batches():
    rng = np.random.default_rng(0)
    lam = rng.normal(size=(5, 3, 8))
    fm = force_measures(lam, mu=0.4)
    for key in ("normal", "tangential", "cone_margin", "moment"):
        assert fm[key].shape == (5, 3, 2)
    assert "torsion_margin" not in fm
    # Each sample is its own hand computation.
    L = lam.reshape(5, 3, 2, 4)
    assert_allclose(fm["cone_margin"], 0.4 * -L[..., 2] - np.hypot(L[..., 0], L[..., 1]))
    with pytest.raises(ValueError, match="8 entries per sample"):
        force_measures(np.zeros(7), mu=0.5)
