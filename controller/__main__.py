"""``python -m hobsync.controller``: the ``hobsync`` command line."""

import sys

from hobsync.controller.cli import main

sys.exit(main())
