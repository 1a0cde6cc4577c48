"""The compiled docking kernel: the first-order model of the NumPy engine, four rotors at a time on
SIMD lanes, every output bit-identical whatever the loader, the threads or the chunks (methods §6.5).

* :mod:`.engine`: :func:`simulate_dockings_numba`, the NumPy engine's compiled twin, and which
  loader runs the kernel;
* :mod:`.args`: the kernel's arguments as four named tuples (per rotor, shared, work, outputs)
  and its statuses;
* :mod:`.chunks`: rotor chunks over Python threads, and the thread count;
* :mod:`.stages` (numba): the stages of a group of four rotors, on :mod:`.lanes` and
  :mod:`.primitives`;
* :mod:`.jit` (numba): the entry points on numba's JIT and its cache;
* :mod:`.aot`: the same machine code saved as an object and loaded without numba;
* :mod:`.sources`, :mod:`.fma_probe`: the sources' digest (the cache key), NumPy's use of FMA.

Importing this package imports no numba.
"""

from .args import KernelArgs, kernel_args
from .engine import last_loader, simulate_dockings_numba

__all__ = ["simulate_dockings_numba", "kernel_args", "KernelArgs", "last_loader"]
