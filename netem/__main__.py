"""``python -m netem``: see ``netem.cli``."""

import sys

from netem.cli import main

sys.exit(main())
