"""One thread pool per process for the lattice planners' parallel parts (the build's node and edge
passes, the two halves of the bidirectional search), made on first use and again after a fork
(a forked child has no threads). Starting threads costs about 1.5 ms each, a tenth of a whole
5 deg plan, so they are kept, not made per call. The parallel parts never submit work from
inside the pool, so a fixed pool cannot deadlock.
"""

from __future__ import annotations

import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
from numba import njit
from numba.core import cgutils, types
from numba.extending import intrinsic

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


def row_pointer(context, builder, aryty, ary, idx):  # pragma: no cover - compiled (code generation)
    """In an intrinsic's code generation: the pointer to ``ary[idx]`` (row ``idx``'s first element when
    ``ary`` has more dimensions), no bounds check, no wraparound."""
    arr = context.make_array(aryty)(context, builder, ary)
    zero = context.get_constant(types.intp, 0)
    return cgutils.get_item_pointer(context, builder, aryty, arr, [idx] + [zero] * (aryty.ndim - 1),
                                    wraparound=False)


@intrinsic
def _load_acquire(typingctx, arr, idx):  # pragma: no cover - compiled
    """``arr[idx]`` of an int64 array, an atomic load with acquire order (never hoisted out of a loop)."""
    sig = types.int64(arr, types.intp)

    def codegen(context, builder, signature, args):
        ptr = row_pointer(context, builder, signature.args[0], args[0], args[1])
        return builder.load_atomic(ptr, "acquire", 8)

    return sig, codegen


@intrinsic
def _store_release(typingctx, arr, idx, val):  # pragma: no cover - compiled
    """``arr[idx] = val`` of an int64 array, an atomic store with release order: every write before it is
    seen by a thread that loads the value with acquire order."""
    sig = types.void(arr, types.intp, types.int64)

    def codegen(context, builder, signature, args):
        ptr = row_pointer(context, builder, signature.args[0], args[0], args[1])
        builder.store_atomic(args[2], ptr, "release", 8)
        return context.get_dummy_value()

    return sig, codegen


@njit(cache=True, nogil=True)
def _spin_until(ctl, i, target, spins):  # pragma: no cover - compiled
    """Whether ctl[i] reached ``target`` within ``spins`` loads (the GIL released meanwhile)."""
    for _ in range(spins):
        if _load_acquire(ctl, i) >= target:
            return True
    return False


@njit(cache=True, nogil=True)
def _publish(ctl, i, value):  # pragma: no cover - compiled
    _store_release(ctl, i, value)


SPINS = 1 << 16  # loads per compiled spin (about 0.1 ms), between which the waiting thread yields
SPIN_YIELD_S = 0.01  # after spinning this long, the waiting thread sleeps between spins (the partner is slow)


def _wait(ctl: np.ndarray, i: int, target: int) -> None:
    t0 = None
    while not _spin_until(ctl, i, target, SPINS):
        if t0 is None:
            t0 = time.perf_counter()
        time.sleep(0 if time.perf_counter() - t0 < SPIN_YIELD_S else 1e-4)


class Lockstep:
    """Two threads running phases in lockstep (:meth:`both`): the caller's and a partner from the pool,
    handed off by spinning on shared memory, not by the pool's queue.

    Why: a search from both ends meets at a barrier twice per round (several hundred rounds at 1 deg),
    and on this VM a thread blocked in the pool's queue or a future took 0.1 ms or more to wake (its
    virtual core halted); spinning, each waiting thread keeps its core. A spin is a compiled loop of
    atomic loads that releases the GIL; it yields between spins and, after ``SPIN_YIELD_S``, sleeps,
    so a slow partner costs little. Use it with two cores (the caller checks :func:`cores`), and always
    :meth:`close` it (a ``with`` block does).
    """

    def __init__(self, pool: ThreadPoolExecutor) -> None:
        self._ctl = np.zeros(16, dtype=np.int64)  # [0] phases issued, [8] phases done (apart: two cache lines)
        self._seq = 0
        self._task: Any = None
        self._error: BaseException | None = None
        self._fut = pool.submit(self._partner)

    def _partner(self) -> None:
        seq = 0
        while True:
            seq += 1
            _wait(self._ctl, 0, seq)
            task = self._task
            if task is None:
                return
            try:
                task()
            except BaseException as exc:  # re-raised by the caller's both()
                self._error = exc
            _publish(self._ctl, 8, seq)

    def both(self, here, there) -> None:
        """Run ``here()`` on this thread and ``there()`` on the partner at once; return when both are done
        (the partner's exception, if any, is raised here)."""
        self._task = there
        self._seq += 1
        _publish(self._ctl, 0, self._seq)
        try:
            here()
        finally:
            _wait(self._ctl, 8, self._seq)
            self._task = None
            exc, self._error = self._error, None  # taken here: raised below, or dropped for the caller's own
        if exc is not None:
            raise exc

    def close(self) -> None:
        """Let the partner return to the pool."""
        if self._fut is None:
            return
        self._task = None
        self._seq += 1
        _publish(self._ctl, 0, self._seq)
        self._fut.result()
        self._fut = None

    def __enter__(self) -> Lockstep:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
