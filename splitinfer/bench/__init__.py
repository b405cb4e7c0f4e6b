"""``splitinfer bench``: planners head to head on the real runtime, and the paper's evaluation.

One job per module:

- :mod:`~splitinfer.bench.scenarios`: LoadGen's scenarios (single-stream, server, offline) as
  seeded request schedules, generated apart from the system under test;
- :mod:`~splitinfer.bench.runner`: validates every planner, starts the swarm once, runs one
  session per planner (and repeat) on it, workers reset between sessions;
- :mod:`~splitinfer.bench.metrics`: one row per planner (latency ladder, prediction ratio, bytes,
  constraint respect, coverage, decision time), confidence intervals and the verdict;
- :mod:`~splitinfer.bench.report`: the table, the run folder (config, command, JSON lines, CSV);
- :mod:`~splitinfer.bench.figures`: the run's PNG figures;
- :mod:`~splitinfer.bench.suite`: ``--suite paper``, the paper's Figures 4-19 from this
  project's runs, with a generated REPORT.md; the figures live in :mod:`~splitinfer.bench.paper`,
  one module per figure group.
"""

#: LoadGen's scenarios, by the names ``--loadgen-scenario`` takes (here so the CLI's parser stays light)
SCENARIOS = ("single-stream", "server", "offline")
