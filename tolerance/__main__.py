"""``python -m tolerance`` is the ``tolerance`` command."""

import sys

from .cli import main

sys.exit(main())
