"""casroll: two-arm manipulation through 3-D rolling contacts, in CasADi.

The package's folders are its layers, each importing only those before it (the order is
``casroll._layers.LAYERS``, held by ``tests/test_layers.py``): ``base`` (defaults, files,
logging) -> ``model`` (surfaces, contact, rigid bodies, the system) -> ``arms`` (joint-space
arms, scenes) -> ``control`` (the law) -> ``codegen`` -> ``sim`` (simulator, checks, true
plants) -> ``estimator`` (the EKF from a robot's sensing) -> ``mpc`` -> ``scenario`` (a
system and task from a configuration) -> ``ocp`` (the planner) -> ``io`` (saved results) ->
``show`` (figures, viewer) -> ``crosscheck`` (MuJoCo replay) -> ``mujoco`` (MuJoCo as the
plant, the law in its loop) -> ``sweep`` -> ``cli``. The names below are the front door.
"""

from casroll import _moved

_moved.install()  # the module names from before the layers (casroll.simulate, ...)

from casroll.base.version import __version__  # noqa: E402
from casroll.model.contact import Contact  # noqa: E402
from casroll.model.geometry import Cylinder, Ellipsoid, Plane, Sphere, Surface, Torus  # noqa: E402
from casroll.model.rigid import RigidBody  # noqa: E402
from casroll.model.system import TwoArmSystem, paper_system  # noqa: E402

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
