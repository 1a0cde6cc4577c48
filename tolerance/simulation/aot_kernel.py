"""The former name of :mod:`tolerance.simulation.kernel.aot`, the same module object (the command
line sets ``aot_kernel.ANNOUNCE``); import :mod:`.kernel.aot` instead."""

import sys

from .kernel import aot

sys.modules[__name__] = aot
