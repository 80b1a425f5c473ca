"""Benchmarks: scenarios and families, suites, the runner, the evaluator, tables and statistics, the
``liftbench`` CLI; rooms ``benchmarks/perf/`` (speed against references) and ``benchmarks/report/``
(summaries, plots, animation, thesis reproduction, OMPL log, Planner Arena)."""
