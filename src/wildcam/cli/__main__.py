"""``python -m wildcam.cli``."""

import sys

from . import main

if __name__ == "__main__":  # worker processes (spawn) import this module without running it
    sys.exit(main())
