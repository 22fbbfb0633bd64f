"""``python -m quadmpc.sim.cli``: the ``quadmpc`` command."""

import sys

from quadmpc.sim.cli import main

sys.exit(main())
