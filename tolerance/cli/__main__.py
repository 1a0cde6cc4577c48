"""``python -m tolerance.cli`` is the ``tolerance`` command."""

import sys

from .app import main

if __name__ == "__main__":  # not when a spawned worker process imports this module again
    sys.exit(main())
