"""``python -m skyrelay``: the ``skyrelay`` console script (see ``skyrelay.cli``)."""

import sys

from skyrelay.cli import main

sys.exit(main())
