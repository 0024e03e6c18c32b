"""Test-session settings: compiled code goes to a test cache, not the user's.

The simulator compiles its Functions into the per-user cache on first use. The suite
(and the CLI subprocesses it starts) uses ``<tmp>/casroll-test-cache-<uid>`` instead,
kept between sessions so that repeated local runs stay warm; a clean CI machine builds
each model once. An explicit ``CASROLL_CACHE`` is respected.
"""

from __future__ import annotations

import os
import signal
import tempfile
import warnings
from pathlib import Path

import pytest

os.environ.setdefault(
    "CASROLL_CACHE", str(Path(tempfile.gettempdir()) / f"casroll-test-cache-{os.getuid()}")
)


#: The slowest test files, heaviest first (ranked by their slowest tests in the last full
#: CI run, 478 s on 2 workers: the global planner's plans and the API reference's Sphinx
#: build lead).
#: ``.ci/run`` gives each worker whole files (``--dist loadfile``) in collection order
#: (``--no-loadscope-reorder``), so these start first and no long file is left to run
#: alone at the end; a module's fixtures are built once, on one worker. Every other file
#: follows in its usual order.
SLOW_FIRST = (
    "test_global_plan.py",
    "test_api_docs.py",
    "test_examples_front_door.py",
    "test_trust2_sweep.py",
    "test_est_step.py",
    "test_mpc_family.py",
    "test_sweep_run.py",
    "test_model_error.py",
    "test_mpc_replan.py",
    "test_ocp.py",
    "test_mpc.py",
    "test_crosscheck.py",
    "test_trust_cli.py",
    "test_mujoco_family.py",
    "test_cli.py",
    "test_trust_imports.py",
    "test_global_law.py",
    "test_replan_reduced.py",
    "test_c_build.py",
    "test_mpc_arms_run.py",
    "test_trust2_plate.py",
    "test_trust_long.py",
    "test_arms_window.py",
)


def pytest_collection_modifyitems(config, items) -> None:
    """The files of :data:`SLOW_FIRST` first, in its order (a stable sort: the tests of
    a file and all other files keep their order)."""
    rank = {name: i for i, name in enumerate(SLOW_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


@pytest.fixture(autouse=True)
def _signal_handlers_kept(request):
    """A test that leaves SIGINT or SIGTERM handled otherwise than it found them is named in
    a warning, and the handler it found is put back: a later test in the same worker (and
    the subprocesses it starts, which inherit an ignored signal) must not run with Ctrl-C
    ignored."""
    found = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    yield
    for s, handler in found.items():
        now = signal.getsignal(s)
        if now is not handler:
            warnings.warn(f"{request.node.nodeid} left {s.name} as {now!r}; restored", stacklevel=1)
            signal.signal(s, handler if handler is not None else signal.SIG_DFL)
