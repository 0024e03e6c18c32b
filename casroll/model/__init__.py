"""The model layer: surfaces, contact kinematics, rigid bodies and the constrained system.

* :mod:`~casroll.model.geometry` -- surfaces and their charts (metric, curvature, torsion);
* :mod:`~casroll.model.user_chart` -- a chart written as text, parsed safely; its solid's
  mass properties;
* :mod:`~casroll.model.contact` -- Montana's rolling kinematics of one contact;
* :mod:`~casroll.model.rigid` -- rotations, ``W(Phi)``, :class:`RigidBody` (Lagrangian M, V, G);
* :mod:`~casroll.model.solids` -- mass properties of the solids the built-in surfaces bound;
* :mod:`~casroll.model.symbolic` -- closed-form Gram matrices and SPD solves in SX;
* :mod:`~casroll.model.layout` -- the named blocks of every system vector (:class:`Layout`);
* :mod:`~casroll.model.effector` -- the arm interface (:class:`Arm`) and the free effector;
* :mod:`~casroll.model.states` -- consistent states, residuals, state checks;
* :mod:`~casroll.model.system` -- :class:`TwoArmSystem` (A, S1, S2, f, g, forces);
* :mod:`~casroll.model.identity` -- a model's definition and its hash;
* :mod:`~casroll.model.attitude` -- quaternions and rigid bodies in twist coordinates;
* :mod:`~casroll.model.atlas` -- several charts of one surface and switching a contact;
* :mod:`~casroll.model.global_system` -- the system with quaternion attitudes
  (:class:`~casroll.model.global_system.GlobalSystem`).
"""

from casroll.model.contact import Contact
from casroll.model.effector import Arm, ArmLimitError, RigidEffector
from casroll.model.geometry import Cylinder, Ellipsoid, Plane, Sphere, Surface, Torus
from casroll.model.layout import Layout
from casroll.model.rigid import RigidBody
from casroll.model.system import TwoArmSystem, paper_system

__all__ = [
    "Arm",
    "ArmLimitError",
    "Contact",
    "Cylinder",
    "Ellipsoid",
    "Layout",
    "Plane",
    "RigidBody",
    "RigidEffector",
    "Sphere",
    "Surface",
    "Torus",
    "TwoArmSystem",
    "paper_system",
]
