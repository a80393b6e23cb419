"""``python -m seqmarl``: the command line (see :mod:`seqmarl.cli`)."""

import sys

from seqmarl.cli import main

sys.exit(main())
