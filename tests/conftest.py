"""Before xdist's workers start, the controller fills numba's cache once (:mod:`prewarm`).

Only in the controller of a run with workers (``-n 0`` and the workers themselves compile lazily as
before); ``LIFTBENCH_TEST_PREWARM=0`` turns it off.
"""

from __future__ import annotations

import os

_REPORT: list[str] = []


def pytest_configure(config) -> None:
    if hasattr(config, "workerinput") or os.environ.get("LIFTBENCH_TEST_PREWARM", "1") == "0":
        return
    workers = getattr(config.option, "numprocesses", None)
    if not workers or getattr(config.option, "collectonly", False):
        return
    from prewarm import prewarm  # tests/ is on sys.path: pytest put it there to import this conftest

    seconds, problems = prewarm()
    _REPORT.append(f"numba caches prewarmed in {seconds:.1f} s before the workers started")
    _REPORT.extend(f"prewarm: {p}" for p in problems)


def pytest_report_header(config) -> list[str]:
    return list(_REPORT)
