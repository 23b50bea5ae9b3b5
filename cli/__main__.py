"""``python -m maniwav_cli``: the same as the ``maniwav`` console script."""

import sys

from maniwav_cli.app import main

sys.exit(main())
