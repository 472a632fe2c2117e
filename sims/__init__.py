"""Reproduction of the paper's examples (``rtmhempc sim example1|example2``).

``sims.runner`` is the Monte Carlo engine (seeds, local processes or Dask),
``sims.loop`` one closed-loop run with failure bookkeeping,
``sims.example1`` / ``sims.example2`` the two examples (tasks, records,
aggregation, plots).
"""
__all__ = ["runner", "loop", "example1", "example2"]
