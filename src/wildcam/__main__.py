"""``python -m wildcam``: the command line."""

import sys

from .cli import main

sys.exit(main())
