"""Test-session settings: compiled code goes to a test cache, not the user's.

The simulator compiles its Functions into the per-user cache on first use. The suite
(and the CLI subprocesses it starts) uses ``<tmp>/casroll-test-cache-<uid>`` instead,
kept between sessions so that repeated local runs stay warm; a clean CI machine builds
each model once. An explicit ``CASROLL_CACHE`` is respected.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

os.environ.setdefault(
    "CASROLL_CACHE", str(Path(tempfile.gettempdir()) / f"casroll-test-cache-{os.getuid()}")
)
