"""``python3 -m casroll ...`` is the ``casroll`` console script."""

import sys

from casroll.cli.driver import main

sys.exit(main())
