"""The command line: ``casroll demo | simulate | codegen | plan | compare | mpc | sweep | ...``.

* :mod:`~casroll.cli.driver` -- the driver: parser, results folders, exit statuses, signals;
* :mod:`~casroll.cli.commands` -- one command each, with its options and input checks;
* :mod:`~casroll.cli.jobs` -- the simulate and demo jobs (figures, animation, summary);
* :mod:`~casroll.cli.codegen` -- the codegen job and ``python -m casroll.codegen``.

The library never imports this package.
"""

from casroll.cli.driver import COMMANDS, Command, Context, exit_status, main

__all__ = ["COMMANDS", "Command", "Context", "exit_status", "main"]
