"""Analyses on the simulation: the accuracy study, adaptive runs, sensitivity, validation, diff,
allocation (their statistics are :mod:`tolerance.statistics`).

Results are frozen dataclasses with ``summary()``, ``to_frame()`` and ``to_dict()``;
progress is a callback. Nothing here writes files or prints.
"""
