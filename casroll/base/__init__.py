"""The base layer, below every other: the registry of defaults, file helpers, logging and
progress, optional dependencies. Nothing here knows about rolling contacts.

* :mod:`casroll.base.defaults` -- :data:`DEFAULTS`, the one registry of default values;
* :mod:`casroll.base.files` -- atomic writes, ``.npz``/JSON I/O, :class:`InputError`;
* :mod:`casroll.base.errors` -- :class:`ConfigError` (bad input in a configuration);
* :mod:`casroll.base.progress` -- logging set-up and timed steps;
* :mod:`casroll.base.extras` -- optional packages, or the ``pip install`` line that is missing.
"""

from casroll.base.defaults import DEFAULTS
from casroll.base.errors import ConfigError
from casroll.base.files import InputError, atomic_write, load_npz, save_npz, write_json

__all__ = [
    "DEFAULTS",
    "ConfigError",
    "InputError",
    "atomic_write",
    "load_npz",
    "save_npz",
    "write_json",
]
