"""``python -m ground_station.netem``: see ``ground_station.netem.cli``."""

import sys

from ground_station.netem.cli import main

sys.exit(main())
