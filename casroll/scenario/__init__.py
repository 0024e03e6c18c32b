"""The scenario layer: a system, a task and law parameters from a configuration.

Below the planner, the MPC's scenario, the sweeps and the CLI, which all build what they run
from a validated configuration (a TOML file or a dict of the same shape):

* :mod:`~casroll.scenario.config` -- reading and validating TOML (``load_config``, the one
  validator the sweep spec uses too) and ``build_system``;
* :mod:`~casroll.scenario.tasks` -- the paper's two tasks, and ``make_task`` / ``law_params`` /
  ``simulator_options`` from a configuration.
"""

from casroll.scenario.config import ConfigError, build_system, load_config
from casroll.scenario.tasks import (
    Task,
    centering_task,
    grasp_adaptation_task,
    law_params,
    make_task,
    simulator_options,
)

__all__ = [
    "ConfigError",
    "Task",
    "build_system",
    "centering_task",
    "grasp_adaptation_task",
    "law_params",
    "load_config",
    "make_task",
    "simulator_options",
]
