"""Fill numba's on-disk cache before pytest-xdist starts its workers (see ``conftest.py``).

From a fresh checkout every xdist worker compiled the kernels its test files reach, each worker the
same kernels again: about 185 s of a 332 s suite on the 2-core VM was compilation. Here the
controller compiles them once, in ``len(STAGES[i])`` processes side by side per stage, and the workers
load them from the cache. The stages are ordered so that a stage reuses what the stages before it
compiled (the lattice planners' plans run the search kernel, the lattice helpers and the motion
check); within a stage the processes compile disjoint kernels (cold, one process each, on the
2-core VM: search kernel 35 s + halves 6 s; lattice helpers 11 s + motion 17 s + descent 5 s; then
the lattice planners' remaining variants 32 s; marching 14 s + repair 9 s + OMPL 9 s).

Run as ``python tests/prewarm.py STAGE INDEX``: the warm-ups of that process, nothing else.
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: per stage, per process, the ``module:function`` warm-ups it calls in order
STAGES: tuple[tuple[tuple[str, ...], ...], ...] = (
    (("planners.grid.search_kernel:warmup", "planners.grid.bidirectional:warmup"),
     ("planners.grid.lattice:warmup_helpers", "planners.problem.motion:warmup",
      "planners.grid.fmm_descent:warmup")),
    (("planners.grid.grid_planners:warmup",),
     ("planners.grid.fmm_kernel:warmup", "planners.grid.path_repair:warmup",
      "planners.sampling.ompl_planners:warmup")),
)


def run_stage_part(stage: int, index: int) -> None:
    """Call the warm-ups of process ``index`` of ``stage`` (in this process)."""
    for target in STAGES[stage][index]:
        module, function = target.split(":")
        getattr(importlib.import_module(module), function)()


def prewarm(timeout_s: float = 600.0) -> tuple[float, list[str]]:
    """Run every stage, its processes side by side; returns (seconds, problems).

    A process that fails or times out is reported, not raised: the workers then compile what it did
    not, as they would without this, and the test of that warm-up reports the error itself.
    """
    t0 = time.perf_counter()
    problems: list[str] = []
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, (str(ROOT), os.environ.get("PYTHONPATH")))))
    for s, parts in enumerate(STAGES):
        procs = [subprocess.Popen([sys.executable, str(Path(__file__).resolve()), str(s), str(i)], cwd=ROOT,
                                  env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
                 for i in range(len(parts))]
        for i, p in enumerate(procs):
            try:
                _, err = p.communicate(timeout=max(1.0, timeout_s - (time.perf_counter() - t0)))
            except subprocess.TimeoutExpired:
                p.kill()
                p.communicate()
                problems.append(f"stage {s} process {i} ({', '.join(parts[i])}): timed out")
                continue
            if p.returncode != 0:
                last = err.strip().splitlines()[-1] if err.strip() else "no message"
                problems.append(f"stage {s} process {i} ({', '.join(parts[i])}): exit {p.returncode}: {last}")
    return time.perf_counter() - t0, problems


if __name__ == "__main__":
    run_stage_part(int(sys.argv[1]), int(sys.argv[2]))
