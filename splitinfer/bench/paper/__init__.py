"""The paper suite's figures (``splitinfer bench --suite paper``), one module per figure group.

- :mod:`~splitinfer.bench.paper.common`: the :class:`Figure` every figure function returns,
  the suite's context, and the CSV / PNG / scenario helpers they share;
- :mod:`~splitinfer.bench.paper.runtime_figs`: Figs 9, 10 and 16 on one real LeNet swarm;
- :mod:`~splitinfer.bench.paper.cost_figs`: Figs 11-13 from planner runs on the cost model;
- :mod:`~splitinfer.bench.paper.training_figs`: Figs 4-8 and 17-19 from short training runs;
- :mod:`~splitinfer.bench.paper.qos_figs`: Figs 14 and 15, hot-cell coverage and the QoS reward;
- :mod:`~splitinfer.bench.paper.report_md`: the generated REPORT.md.

:mod:`splitinfer.bench.suite` runs them in order and writes the report.
"""
