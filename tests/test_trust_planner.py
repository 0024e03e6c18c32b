"""Issue 10, class 12: the planner's inputs are checked before IPOPT is called.

Before: ``fn_min = inf`` failed inside CasADi ("Ill-posed problem detected"), ``max_iter
< 0`` or ``tol = 0`` made IPOPT print its option documentation to stdout, ``max_iter =
0`` "failed" with Maximum_Iterations_Exceeded, ``mu = inf`` ran into NaN warnings, and
an initial state outside the planner's own U bounds "solved successfully".
"""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from cli_run import cli_env, wait_for_line

from casroll import paper_system
from casroll.ocp import GraspPlanner, GraspPlanProblem, Weights, static_hold_problem
from casroll.ocp.problem import grasp_adaptation_problem
from casroll.scenario.tasks import EQUATOR_U


@pytest.fixture(scope="module")
def system():
    return paper_system()


@pytest.fixture(scope="module")
def problem(system):
    return static_hold_problem(system, T=0.5, N=4)


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"fn_min": math.inf}, "fn_min [N] must be a finite number >= 0, got inf"),
        ({"fn_min": math.nan}, "fn_min [N] must be a finite number >= 0"),
        ({"mu": math.inf}, "mu must be a finite number > 0, got inf"),
        ({"mu": 0.0}, "mu must be a finite number > 0"),
        ({"mu_torsion": math.nan}, "mu_torsion (or None) must be a finite number > 0"),
        ({"T": math.inf}, "horizon T must be a finite number > 0"),
        ({"U_lower": (math.nan,) * 10}, "U_lower has NaN entries"),
    ],
)
def test_bad_problem_values_are_rejected_with_their_name(system, kw, message):
    with pytest.raises(ValueError) as err:
        GraspPlanProblem(system, **{"T": 1.0, **kw})
    assert message in str(err.value)


def test_bad_weights_are_rejected():
    with pytest.raises(ValueError, match=r"Weights\.force must be a finite number >= 0"):
        Weights(force=math.nan)
    with pytest.raises(ValueError, match=r"Weights\.length \[m\] must be a finite number > 0"):
        Weights(length=math.inf)


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"max_iter": 0}, "max_iter must be an integer >= 1, got 0"),
        ({"max_iter": -1}, "max_iter must be an integer >= 1, got -1"),
        ({"max_iter": 2.5}, "max_iter must be an integer >= 1"),
        ({"tol": 0.0}, "tol must be a finite number > 0, got 0.0"),
        ({"tol": math.nan}, "tol must be a finite number > 0"),
        ({"log_every": 0}, "log_every must be an integer >= 1"),
        ({"warm_mu_init": -1.0}, "warm_mu_init must be a finite number > 0"),
        ({"parallelization": "gpu"}, "parallelization must be one of serial"),
        ({"ipopt_options": {"max_iter": -3}}, "IPOPT option max_iter must be an integer >= 1"),
        ({"ipopt_options": {"max_cpu_time": 0}}, "IPOPT option max_cpu_time must be a finite"),
    ],
)
def test_bad_planner_settings_fail_before_ipopt_prints_anything(problem, capfd, kw, message):
    with pytest.raises(ValueError) as err:
        GraspPlanner(problem, quiet=True, **kw).setup()
    assert message in str(err.value)
    out = capfd.readouterr().out
    assert out == "", out  # IPOPT's option documentation used to land here


def test_unknown_or_invalid_ipopt_options_are_one_line_errors(problem, capfd):
    with pytest.raises(ValueError, match=r"unknown IPOPT option 'max_itr'"):
        GraspPlanner(problem, quiet=True, ipopt_options={"max_itr": 3}).setup()
    with pytest.raises(ValueError, match=r'invalid IPOPT option: Setting: "sideways" is not'):
        GraspPlanner(problem, quiet=True, ipopt_options={"mu_strategy": "sideways"}).setup()
    assert capfd.readouterr().out == ""


def test_an_initial_state_outside_the_planners_bounds_is_an_error(system):
    """Error, not warning: the start is an equality at t = 0 and the bounds hold at every
    other point, so the "solution" jumps inside the bounds within the first interval."""
    with pytest.raises(ValueError, match=r"u2 = 1\.5708 is outside the planner's bounds"):
        static_hold_problem(system, N=4, alpha_max=-0.1)
    U0 = list(EQUATOR_U)
    U0[2] = 0.01  # below the 0.05 rad the planner keeps off the sphere chart's pole
    with pytest.raises(ValueError, match=r"u2 = 0\.01 .*kept 0\.05 rad off the sphere"):
        GraspPlanProblem(system, T=1.0, U0=tuple(U0))
    with pytest.raises(ValueError, match=r"u1 = 0 is outside the planner's bounds \[0\.02, inf\]"):
        grasp_adaptation_problem(
            system, N=4, effector_half_width=None, U_lower=(0.02, *[-np.inf] * 9)
        )
    # on the bound itself is fine
    static_hold_problem(system, N=4, alpha_max=0.0)


#: The planner's subprocess of the Ctrl-C test: at IPOPT's first iteration its log handler
#: says so and then holds the solve inside the iteration callback until SIGINT arrives (or
#: ``HOLD_S`` pass), so the plan cannot finish before the signal, however loaded the machine
#: (before, the test sent SIGINT when the line appeared and raced the rest of the solve).
_CTRL_C_PLANNER = """
import logging, signal, sys, time
# as a terminal starts it: Ctrl-C raises (a process started with SIGINT ignored, e.g. from a
# background job of a non-interactive shell, keeps it ignored, and the planner respects that)
signal.signal(signal.SIGINT, signal.default_int_handler)
from casroll.scenario.config import load_config
from casroll.ocp import GraspPlanner, PlanError
from casroll.ocp.jobs import planning_model
from casroll.ocp.problem import grasp_adaptation_problem

class HoldAtFirstIteration(logging.Handler):
    def emit(self, record):
        text = record.getMessage()
        print(text, file=sys.stderr, flush=True)
        if text.startswith("IPOPT iter   1"):
            print("HOLDING inside the iteration callback", file=sys.stderr, flush=True)
            deadline = time.monotonic() + HOLD_S
            while time.monotonic() < deadline:  # SIGINT raises KeyboardInterrupt in here
                time.sleep(0.01)
            print("no SIGINT came", file=sys.stderr, flush=True)

logging.basicConfig(level=logging.INFO, handlers=[HoldAtFirstIteration()])
planner = GraspPlanner(grasp_adaptation_problem(planning_model(load_config())), log_every=1)
planner.setup()
try:
    planner.solve()
except KeyboardInterrupt as err:
    print("KeyboardInterrupt:", err, flush=True)
except PlanError as err:
    print("PlanError:", err, flush=True)
else:
    print("solved", flush=True)
"""


@pytest.mark.slow
def test_ctrl_c_inside_ipopt_raises_keyboard_interrupt(tmp_path):
    """CasADi catches the KeyboardInterrupt inside IPOPT and returns
    NonIpopt_Exception_Thrown; before, that surfaced as a PlanError ("planning failed").

    Deterministic: the solve waits inside IPOPT's iteration callback (where Python runs the
    SIGINT handler) until the signal comes. The 5 s pause before the signal stands for a
    loaded machine: the former test, which let the solve run on after the line, printed
    "solved" whenever the rest of the plan took less than that (2.9-3.9 s here, measured
    from iteration 1 to the end of the solve), and failed with the same pause."""
    code = f"HOLD_S = 240.0\n{_CTRL_C_PLANNER}"
    proc = subprocess.Popen(
        [sys.executable, "-c", code],
        env=cli_env(tmp_path),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    wait_for_line(proc, "HOLDING inside the iteration callback")  # IPOPT is running
    time.sleep(5.0)  # a loaded machine: the signal comes late
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=300)
    assert "no SIGINT came" not in err, err
    assert "KeyboardInterrupt: planning 'grasp_adaptation' interrupted" in out, out + err
