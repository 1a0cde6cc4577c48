"""The Monte Carlo docking simulation (methods §6).

Random blocks (:mod:`.random`), target poses and motion errors (:mod:`.draws`), the
NumPy and numba docking engines behind one capability check (:mod:`.engines`), the
chunked driver (:mod:`.monte_carlo`), how a run executes (:mod:`.execution`: engine, threads,
worker processes or a Dask cluster, chunk size, memory limit, progress), and rows of given
errors docked the same way (:mod:`.design_rows`, for sensitivity designs and allocation models).
"""
