"""casroll: two-arm manipulation through 3-D rolling contacts, in CasADi."""

from casroll.contact import Contact
from casroll.geometry import Cylinder, Ellipsoid, Plane, Sphere, Surface, Torus
from casroll.rigid import RigidBody
from casroll.system import TwoArmSystem, paper_system

__version__ = "0.1.0"

__all__ = [
    "Contact",
    "Cylinder",
    "Ellipsoid",
    "Plane",
    "RigidBody",
    "Sphere",
    "Surface",
    "Torus",
    "TwoArmSystem",
    "__version__",
    "paper_system",
]
