"""``python -m wildcam.cli``."""

import sys

from . import main

sys.exit(main())
