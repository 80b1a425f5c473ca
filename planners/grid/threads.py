"""One thread pool per process for the lattice planners' parallel parts (the build's node and edge
passes, the two halves of the bidirectional search), made on first use and again after a fork
(a forked child has no threads). Starting threads costs about 1.5 ms each, a tenth of a whole
5 deg plan, so they are kept, not made per call. The parallel parts never submit work from
inside the pool, so a fixed pool cannot deadlock.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor

from dynamics._kernels import usable_cores

_pool: ThreadPoolExecutor | None = None
_pool_pid = -1
_lock = threading.Lock()


def cores() -> int:
    """The threads the lattice planners' parallel parts may use (:func:`dynamics._kernels.usable_cores`:
    ``LIFTBENCH_THREADS``, 1 in the runner's workers, else the cores this process may run on)."""
    return usable_cores()


def shared_pool() -> ThreadPoolExecutor:
    """This process's pool: one worker per core (at least two)."""
    global _pool, _pool_pid
    with _lock:
        if _pool is None or _pool_pid != os.getpid():
            _pool = ThreadPoolExecutor(max(2, cores()), thread_name_prefix="liftbench-grid")
            _pool_pid = os.getpid()
        return _pool
