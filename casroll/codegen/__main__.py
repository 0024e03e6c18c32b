"""``python -m casroll.codegen``: regenerate (and compile) the default model (a front end:
the job lives in :mod:`casroll.cli.codegen`)."""

import sys

from casroll.cli.codegen import main

sys.exit(main())
