"""``liftbench perf``: speed and memory against references measured in the same run, printed as ratios.

One module per section (``grid``, ``dynamics``, ``collocation``, ``rrt``, ``toppra``, ``suite``), each
with a ``perf_<section>(quick) -> list[dict]`` function and a formatter; ``targets`` judges the
issue's targets on the rows of a run; ``command`` is the ``liftbench perf`` command itself.
"""
