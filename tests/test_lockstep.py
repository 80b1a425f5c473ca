"""The two-thread lockstep of the bidirectional search (planners.grid.threads.Lockstep): every phase runs on
both threads, the partner's writes are seen after the phase, its errors reach the caller, and it returns
its thread to the pool."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from planners.grid.threads import Lockstep, shared_pool


def test_every_phase_runs_on_both_threads_and_its_writes_are_seen():
    box = np.zeros(2, dtype=np.int64)
    where: set[int] = set()
    seen = []

    def here(r: int) -> None:
        box[0] = r
        where.add(threading.get_ident())

    def there(r: int) -> None:
        seen.append(int(box[1]))  # the partner's own write of the last phase, seen in this one
        box[1] = r
        where.add(threading.get_ident())

    with Lockstep(shared_pool()) as ls:
        for r in range(1, 2001):
            ls.both(lambda r=r: here(r), lambda r=r: there(r))
            assert box[0] == r and box[1] == r  # both phases finished before both() returned
    assert seen == list(range(2000))
    assert len(where) == 2 and threading.get_ident() in where


def test_the_partners_error_reaches_the_caller_and_the_lockstep_goes_on():
    calls = []
    with Lockstep(shared_pool()) as ls:
        with pytest.raises(ZeroDivisionError):
            ls.both(lambda: calls.append("here"), lambda: 1 / 0)
        assert calls == ["here"]  # the caller's phase ran to its end
        ls.both(lambda: calls.append("here"), lambda: calls.append("there"))
    assert sorted(calls[1:]) == ["here", "there"]


def test_the_callers_error_waits_for_the_partner():
    done = []
    with Lockstep(shared_pool()) as ls:
        with pytest.raises(KeyError):
            ls.both(lambda: {}["x"], lambda: done.append(1))
        assert done == [1]  # both() raised only once the partner's phase was over


def test_close_returns_the_thread_to_the_pool():
    pool = shared_pool()
    for _ in range(20):  # more lockstep objects than the pool has threads: each must let its thread go
        ls = Lockstep(pool)
        ls.both(lambda: None, lambda: None)
        ls.close()
        ls.close()  # twice is harmless
    assert pool.submit(lambda: 7).result(timeout=10) == 7


def test_errors_on_both_sides_raise_the_callers_and_leave_nothing_behind():
    with Lockstep(shared_pool()) as ls:
        with pytest.raises(KeyError):
            ls.both(lambda: {}["x"], lambda: 1 / 0)
        ls.both(lambda: None, lambda: None)  # the partner's error of the last phase is not raised here
