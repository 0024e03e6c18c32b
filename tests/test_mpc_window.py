"""MpcController's reference window over the horizon (``MpcController._window``): sampled
for a block of periods in one call, read per period; checked against the reference's own
``sample`` at each period's times, and against how often it samples."""

from __future__ import annotations

import math

import numpy as np
import pytest

from casroll.control.references import Sampled
from casroll.mpc.control import WINDOW_BLOCK, MpcController

DT, H, N = 1e-3, 0.01, 10


class Counting:
    """A reference that counts its ``sample`` calls (a smooth trajectory, 30 rows)."""

    def __init__(self, shift: float = 0.0) -> None:
        t = np.linspace(0.0, 1.2, 1201)
        rows = np.arange(1, 11)[:, None]
        y = np.sin(rows * (t + shift)) + rows * t**2
        yd = rows * np.cos(rows * (t + shift)) + 2 * rows * t
        ydd = -(rows**2) * np.sin(rows * (t + shift)) + 2 * rows
        self.ref = Sampled(t, y, yd, ydd)
        self.calls = 0

    def sample(self, t):
        self.calls += 1
        return self.ref.sample(t)


@pytest.fixture
def ctrl():
    c = object.__new__(MpcController)  # only the window's state: no model needed
    c._windows = None
    c._horizon = H * np.arange(N)
    return c


def _rel(a, b) -> float:
    return float(np.abs(a - b).max() / (1 + np.abs(b).max()))


def test_windows_on_the_grid_equal_the_reference_and_are_sampled_in_blocks(ctrl):
    ref = Counting()
    periods = 200
    for k in range(periods):
        t = k * DT
        R = ctrl._window(ref, t, DT)
        assert R.shape == (30, N)
        assert _rel(R, ref.ref.sample(t + ctrl._horizon)) <= 1e-12
        assert np.shares_memory(np.ravel(R, order="F"), R)  # column-major: no copy for the C
    assert ref.calls == math.ceil(periods / WINDOW_BLOCK)


def test_a_new_reference_or_an_event_or_an_off_grid_time_samples_afresh(ctrl):
    a, b = Counting(), Counting(shift=0.3)
    ctrl._window(a, 0.0, DT)
    R = ctrl._window(b, DT, DT)  # a re-planned reference: its own values
    assert _rel(R, b.ref.sample(DT + ctrl._horizon)) <= 1e-12 and b.calls == 1
    ctrl._window(b, 2 * DT, DT, event=1)  # the same object, re-planned in place
    assert b.calls == 2
    t = 2.5 * DT  # off the grid: this period alone, exactly the reference's values
    R = ctrl._window(b, t, DT)
    assert b.calls == 3 and np.array_equal(R, b.ref.sample(t + ctrl._horizon))
    R = ctrl._window(b, 3 * DT, DT)  # back on the grid: from the block
    assert b.calls == 3 and _rel(R, b.ref.sample(3 * DT + ctrl._horizon)) <= 1e-12
    ctrl._window(b, 3 * DT, 2 * DT)  # another period length: a new block
    assert b.calls == 4
