"""``python -m blindloc.cli``: the command line, as the ``blindloc`` script runs it."""

import sys

from blindloc.cli import main

sys.exit(main())
