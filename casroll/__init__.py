"""casroll: two-arm manipulation through 3-D rolling contacts, in CasADi."""

from casroll.contact import Contact
from casroll.geometry import Cylinder, Ellipsoid, Plane, Sphere, Surface, Torus

__version__ = "0.1.0"

__all__ = [
    "Contact",
    "Cylinder",
    "Ellipsoid",
    "Plane",
    "Sphere",
    "Surface",
    "Torus",
    "__version__",
]
