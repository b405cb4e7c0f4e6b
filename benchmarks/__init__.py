"""The benchmarks: each module measures one thing and writes its own section of
``benchmarks/RESULTS.md``. Run one from the checkout's root as a module,
``python -m benchmarks.NAME --help``; ``python -m benchmarks.perf_suite`` runs the performance
set one after another. Not tests: their timings depend on the host and on what else runs on it."""
