"""The statistics of a run's values, below the simulation and the analysis that both use them.

* :mod:`.estimators`: quantiles, the Wilson interval, moment shape (numpy and ``scipy.special``);
* :mod:`.capability`: ppm, Ppu and the distribution-free interval of a percentile;
* :mod:`.indexes`: the statistics of the docking indexes from values in memory;
* :mod:`.block_summary`: the per-block summary a worker makes of the values it simulated, and
  the merge of those summaries;
* :mod:`.streaming`: the statistics of :mod:`.indexes` from the merged summaries and a second pass.

The simulation imports :mod:`.block_summary` (its workers summarise what they dock), the analysis
the rest; the package imports neither, only the vocabulary (:mod:`tolerance.quantities`). The
package imports no module of its own here, so that a worker loads only what it uses.
"""
