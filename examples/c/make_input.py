"""Write centering.txt, the input of the C examples: the paper's centering task.

Run from anywhere: ``python3 examples/c/make_input.py [OUT]`` (default: next to this
script). The file holds the initial state, the default law parameters, the step ``dt`` of
the generated code and the task's quintic reference (see ``casroll.codegen.example_input``).
"""

from __future__ import annotations

import sys
from pathlib import Path

from casroll.codegen import DEFAULT_DT, default_tracker, example_input
from casroll.scenario.tasks import centering_task


def main(out: Path) -> None:
    tracker = default_tracker()
    task = centering_task(tracker.system)
    text = example_input(task.x0, tracker.params(), task.reference, DEFAULT_DT, "centering task")
    out.write_text(text)


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).with_name("centering.txt"))
