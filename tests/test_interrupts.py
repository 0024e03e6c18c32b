"""A signal that a library swallowed still stops the run at once.

IPOPT (through CasADi) turns the KeyboardInterrupt/Terminated that the CLI's handler raises
inside its callback into its own RuntimeError ("NonIpopt_Exception_Thrown"). The
re-planner catches Exception to keep its last good plan, so before ``casroll.base.
interrupts`` a SIGTERM during a re-plan was logged as a failed re-plan and the MPC episode
ran on (two SIGTERMs did not stop ``casroll mpc``). Now the handlers note the signal, and
the re-planner's ``except`` and the episode's loop raise it again."""

from __future__ import annotations

import os
import signal
from types import SimpleNamespace

import pytest

from casroll.base import interrupts
from casroll.base.interrupts import Terminated
from casroll.cli import driver
from ocp.replan import Replanner, ReplanStats


def _source(error: BaseException):
    """A re-planner stand-in whose re-plan raises ``error`` (what IPOPT hands back)."""

    def replan(t, x):
        raise error

    return SimpleNamespace(_k=1, every=1, reference="last good", stats=ReplanStats(), replan=replan)


@pytest.fixture(autouse=True)
def _clean():
    interrupts.clear()
    yield
    interrupts.clear()


def test_a_failed_replan_without_a_signal_keeps_the_last_plan():
    src = _source(RuntimeError("Infeasible_Problem_Detected"))
    assert Replanner.update(src, 0.1, None) == ("last good", -1)
    assert src.stats.failed == 1


@pytest.mark.parametrize(
    "signum, raised", [(signal.SIGTERM, Terminated), (signal.SIGINT, KeyboardInterrupt)]
)
def test_a_signal_ipopt_swallowed_stops_the_replanner(signum, raised):
    interrupts.note(signum)
    src = _source(RuntimeError("NonIpopt_Exception_Thrown"))
    with pytest.raises(raised):
        Replanner.update(src, 0.1, None)
    assert src.stats.failed == 0  # not counted as a failed re-plan


def test_the_first_signal_counts_and_check_is_quiet_without_one():
    interrupts.check()  # nothing recorded: returns
    interrupts.note(signal.SIGINT)
    interrupts.note(signal.SIGTERM)
    assert interrupts.pending() == signal.SIGINT
    with pytest.raises(KeyboardInterrupt):
        interrupts.check()


def test_the_cli_handlers_note_the_signal_and_forget_it_after_the_run():
    with driver._signals():
        with pytest.raises(Terminated):
            os.kill(os.getpid(), signal.SIGTERM)  # the handler runs before the next line
            raise AssertionError("the handler did not raise")
        assert interrupts.pending() == signal.SIGTERM
    assert interrupts.pending() is None
