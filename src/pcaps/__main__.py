"""``python -m pcaps``: the command line (:mod:`pcaps.cli`)."""

import sys

from pcaps.cli import main

sys.exit(main())
