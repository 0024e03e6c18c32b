"""``python -m casroll.codegen``: regenerate (and compile) the default model (a front end:
the job lives in :mod:`casroll.jobs_codegen`)."""

import sys

from casroll.jobs_codegen import main

sys.exit(main())
