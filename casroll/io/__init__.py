"""Saved results: the CLI's results folders, runs and plans read back, and export.

* :mod:`~casroll.io.folders` -- results folders (unique, claimed, INCOMPLETE until done);
* :mod:`~casroll.io.recording` -- a saved run or plan read back and checked against a model;
* :mod:`~casroll.io.export` -- a recording as CSV / JSON with named, unit-tagged columns.
"""

from casroll.io.folders import ResultsFolder
from casroll.io.recording import Recording, RecordingError, load_recording

__all__ = ["Recording", "RecordingError", "ResultsFolder", "load_recording"]
