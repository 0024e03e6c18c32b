"""The control layer: the feedback-linearizing law and what it needs.

* :mod:`~casroll.control.law` -- outputs, Lie derivatives, the lean law, :class:`Tracker`;
* :mod:`~casroll.control.squeeze` -- the internal-force distribution (squeeze and twist);
* :mod:`~casroll.control.references` -- reference trajectories (quintic, sampled);
* :mod:`~casroll.control.forces` -- force measures: normal force, cone and torsion margins;
* :mod:`~casroll.control.preflight` -- checks of a law's parameters and step before a run.
* :mod:`~casroll.control.baselines` -- standard arm controllers to compare against: gravity
  compensation and a computed-torque joint-space PD, for one arm or a system's two.
* :mod:`~casroll.control.global_law` -- a first law of the quaternion system
  (:class:`~casroll.control.global_law.GlobalTracker`: chart-free outputs, computed
  acceleration in ``nu``, squeeze by the normal forces' sum).
"""

from casroll.control.law import (
    N_PARAMS,
    NY,
    OUTPUT_I,
    OUTPUT_II,
    Gains,
    LeanLaw,
    Output,
    Tracker,
)
from casroll.control.references import Quintic, Sampled

__all__ = [
    "NY",
    "N_PARAMS",
    "OUTPUT_I",
    "OUTPUT_II",
    "Gains",
    "LeanLaw",
    "Output",
    "Quintic",
    "Sampled",
    "Tracker",
]
