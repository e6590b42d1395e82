"""Timing regression checks and the benchmark history; see docs/timing.md.

- :mod:`cosim.timing.budgets`: the budget file (``tests/timing_budgets.toml``), checks, failure messages;
- :mod:`cosim.timing.instructions`: deterministic instruction counts with callgrind;
- :mod:`cosim.timing.wall`: wall-time ratios against :mod:`cosim.timing.calibration`, interleaved;
- :mod:`cosim.timing.realtime`: a short realtime run and its overrun / solve-time figures;
- :mod:`cosim.timing.suite`: measure and judge a whole budget file;
- :mod:`cosim.timing.update_budgets`: re-measure the baselines (``python -m cosim.timing.update_budgets``);
- :mod:`cosim.timing.compare`, :mod:`cosim.timing.history`, :mod:`cosim.timing.commands`: ``cosim bench
  compare``, ``benchmarks/history.jsonl`` and the ``bench`` command group.

Nothing heavy is imported here.
"""
