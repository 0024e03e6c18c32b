"""The simulation layer: closed-loop runs, their checks and results, and the true plants.

* :mod:`~casroll.sim.simulator` -- :class:`Simulator` (compiled chunked rollouts, sampled data);
* :mod:`~casroll.sim.checks` -- the per-state checks of every run, :class:`SimulationError`;
* :mod:`~casroll.sim.result` -- :class:`SimResult`;
* :mod:`~casroll.sim.plants` -- :class:`~casroll.sim.plants.ParametricPlant`, the true plant
  with the object's mass properties and a push as inputs (shared by the MPC's plant and the
  sweeps);
* :mod:`~casroll.sim.global_sim` -- :class:`~casroll.sim.global_sim.GlobalSimulator`, RK4 of the
  quaternion system with chart switching (no law of its own yet).
"""

from casroll.sim.checks import SimulationError, Tolerances
from casroll.sim.result import SimResult
from casroll.sim.simulator import Simulator

__all__ = ["SimResult", "SimulationError", "Simulator", "Tolerances"]
