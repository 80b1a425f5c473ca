"""The compiled fast marching kernel against its oracle, scikit-fmm (``skfmm.travel_time``), value for value.

The kernel runs scikit-fmm's scheme, so the oracle is the strongest one there is: the same
floats, bit for bit, on random grids (1-3 axes, masks, rough and smooth speeds, both orders,
narrow bands), and on the planner's own grids of the shipped scenarios. The early stop
(``watch``) is checked against the unbounded run: what it froze is final.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import skfmm

from benchmarks.scenarios import load_scenario
from planners.base import PlanStatus, get_planner
from planners.grid import fast_marching as fm
from planners.grid import fmm_kernel as fk

D2R = math.pi / 180


def _oracle(phi, speed, valid, h, order, narrow=0.0):
    """skfmm's travel time with invalid nodes masked, inf where it leaves a node unreached; or the exception."""
    try:
        t = skfmm.travel_time(np.ma.MaskedArray(phi, mask=~valid), speed, dx=h, order=order, narrow=narrow)
    except (RuntimeError, ValueError) as exc:
        return exc
    t = np.ma.filled(t, np.inf) if np.ma.isMaskedArray(t) else np.asarray(t, dtype=float)
    return np.where(valid, t, np.inf)


def _random_case(rng, trial):
    n = int(rng.integers(1, 5))
    shape = tuple(int(m) for m in rng.integers(3, {3: 22, 4: 9}.get(n, 40), size=n))
    h = float(rng.uniform(0.01, 1.0))
    axes = [np.arange(m) * h for m in shape]
    Q = np.meshgrid(*axes, indexing="ij")
    centre = rng.uniform(0, 1, size=n) * np.array([m * h for m in shape])
    phi = np.sqrt(sum((q - c) ** 2 for q, c in zip(Q, centre, strict=True))) - h * rng.uniform(1.0, 3.0)
    if trial % 2:  # rough: independent speeds per node (order 1's negative discriminants happen here)
        speed = rng.uniform(0.2, 3.0, size=shape)
    else:
        speed = 1.0 + 0.5 * np.sin(sum(Q) * rng.uniform(0.5, 3.0))
    valid = rng.random(shape) > rng.uniform(0.0, 0.3)
    return phi, speed, valid, h


def test_the_kernel_equals_scikit_fmm_bit_for_bit_on_random_grids():
    rng = np.random.default_rng(20261216)
    compared = errors = 0
    dims = set()
    for trial in range(120):
        phi, speed, valid, h = _random_case(rng, trial)
        dims.add(phi.ndim)
        for order in (1, 2):
            ref = _oracle(phi, speed, valid, h, order)
            t, status, _ = fk.travel_time(phi, speed, valid, h, order)
            if isinstance(ref, Exception):
                errors += 1
                assert status != fk.OK  # scikit-fmm failed (no zero contour here): so does the kernel
                if "zero contour" in str(ref):
                    assert status == fk.NO_SOURCE
                continue
            assert status == fk.OK
            assert np.array_equal(np.isfinite(t), np.isfinite(ref))
            assert np.array_equal(t[np.isfinite(t)], ref[np.isfinite(ref)])  # the same floats
            compared += 1
    assert compared >= 150 and errors < 60
    assert dims == {1, 2, 3, 4}  # the march's two update paths: up to 3-D inlined, 4-D a call


def test_the_point_source_march_equals_scikit_fmm_on_1_to_4_axes():
    """point_source_march builds phi, speed and the padding itself, row by row: scikit-fmm on phi and speed
    built here with numpy (the planner's recipe: phi = ||q - source|| - r0, speed = 1 / max(rate, floor))."""
    rng = np.random.default_rng(20261217)
    for n, m in ((1, 40), (2, 23), (3, 11), (4, 7)):
        shape = tuple(int(x) for x in rng.integers(m - 3, m + 1, size=n))
        h = float(rng.uniform(0.05, 0.5))
        q_lo = rng.uniform(-1.0, 1.0, size=n)
        source = q_lo + (np.asarray(shape) - 1) * h * rng.uniform(0.2, 0.8, size=n)
        r0, floor = 1.5 * h, 1e-3
        valid = rng.random(shape) > (0.0 if n == 1 else 0.15)  # (a masked node cuts a line in two)
        rate = rng.uniform(0.0, 2.0, size=shape)
        axes = [q_lo[a] + np.arange(shape[a]) * h - source[a] for a in range(n)]
        d2 = np.zeros(shape)
        for a in range(n):
            sh = [1] * n
            sh[a] = shape[a]
            d2 += (axes[a] ** 2).reshape(sh)
        phi = np.sqrt(d2) - r0
        speed = 1.0 / np.maximum(rate, floor)
        for order in (1, 2):
            ref = _oracle(phi, speed, valid, h, order)
            t, status, _ = fk.point_source_march(valid.reshape(-1), rate.reshape(-1), shape, q_lo, h, source,
                                                 r0, floor, order)
            if isinstance(ref, Exception):
                assert status != fk.OK
                continue
            assert status == fk.OK
            assert t.shape == shape
            assert np.isfinite(t).sum() > valid.sum() // 2
            assert np.array_equal(np.isfinite(t), np.isfinite(ref))
            assert np.array_equal(t[np.isfinite(t)], ref[np.isfinite(ref)])  # the same floats


def test_the_kernel_equals_scikit_fmm_with_a_narrow_band():
    rng = np.random.default_rng(7)
    done = 0
    for trial in range(40):
        phi, speed, valid, h = _random_case(rng, trial)
        full = _oracle(phi, speed, valid, h, 2)
        if isinstance(full, Exception) or not np.isfinite(full).any():
            continue
        band = float(np.quantile(full[np.isfinite(full)], 0.4))
        ref = _oracle(phi, speed, valid, h, 2, narrow=band)
        t, status, _ = fk.travel_time(phi, speed, valid, h, 2, narrow=band)
        assert status == fk.OK
        assert np.array_equal(np.isfinite(t), np.isfinite(ref))
        assert np.array_equal(t[np.isfinite(t)], ref[np.isfinite(ref)])
        assert np.isfinite(t).sum() < np.isfinite(full).sum()
        done += 1
    assert done >= 20


def test_the_early_stop_freezes_the_watched_nodes_and_changes_no_frozen_value():
    rng = np.random.default_rng(3)
    checked = 0
    for trial in range(30):
        phi, speed, valid, h = _random_case(rng, 2 * trial)  # smooth speeds
        full, status, _ = fk.travel_time(phi, speed, valid, h, 2)
        if status != fk.OK:
            continue
        checked += 1
        reached = np.flatnonzero(np.isfinite(full))
        watch = rng.choice(reached, size=min(5, len(reached)), replace=False)
        t, status, st = fk.travel_time(phi, speed, valid, h, 2, watch=watch)
        assert status == fk.OK and st[2] == len(np.unique(watch))
        fin = np.isfinite(t)
        assert np.all(fin.reshape(-1)[watch])  # every watched node is frozen ...
        assert np.array_equal(t[fin], full[fin])  # ... and every frozen value is the unbounded run's
        # it stopped at the tie group of the watched node frozen last, no later: the same nodes as the run
        # watching that node alone (the frozen values need not stay below the watched ones': order 2 is not
        # monotone, and a 4-D case here froze a node of 1.148 before a watched one of 0.936)
        alone = [fk.travel_time(phi, speed, valid, h, 2, watch=np.array([w]))[0] for w in watch]
        last = int(np.argmax([np.isfinite(a).sum() for a in alone]))
        assert np.array_equal(fin, np.isfinite(alone[last]))
    assert checked >= 10
    # a watch of masked nodes only never stops the march
    phi, speed, valid, h = _random_case(np.random.default_rng(1), 0)
    valid.reshape(-1)[:3] = False
    t, status, st = fk.travel_time(phi, speed, valid, h, 2, watch=np.arange(3))
    full, _, fst = fk.travel_time(phi, speed, valid, h, 2)
    assert status == fk.OK and st[0] == fst[0] and np.array_equal(np.isfinite(t), np.isfinite(full))


@pytest.mark.parametrize("scenario", ["two-link", "thesis-lift", "shelf"])
def test_the_planners_grid_gives_scikit_fmms_values_with_either_engine(scenario):
    p = load_scenario(scenario)
    h = 6 * D2R
    a = fm.value_function(p, h, 2, engine="compiled")
    b = fm.value_function(p, h, 2, engine="scikit-fmm")
    assert a.order == b.order
    assert np.array_equal(a.u, b.u)  # inf where masked or unreached, the same floats elsewhere
    nodes = (a.valid.reshape(-1), a.rate)
    for order in (1, 2):
        c = fm.value_function(p, h, order, engine="compiled", nodes=nodes)
        d = fm.value_function(p, h, order, engine="scikit-fmm", nodes=nodes)
        assert np.array_equal(c.u, d.u)
    stop = fm.value_function(p, h, 2, engine="compiled", stop_at_start=True, nodes=nodes)
    fin = np.isfinite(stop.u)
    assert np.array_equal(stop.u[fin], a.u[fin])
    assert stop.value(p.start) == a.value(p.start)
    assert stop.stats["narrow_band"] >= stop.value(p.start)


@pytest.mark.parametrize(("scenario", "res"), [("two-link", 3), ("heavy-lift", 5), ("shelf", 5)])
def test_the_early_stop_freezes_part_of_the_grid_and_needs_no_rerun(scenario, res):
    p = load_scenario(scenario)
    plan = get_planner("fast_marching", resolution_deg=res).plan(p)
    full = get_planner("fast_marching", resolution_deg=res, narrow_band=False).plan(p)
    assert plan.status is PlanStatus.EXACT and "narrow_band_rerun" not in plan.stats
    assert plan.stats["frozen_nodes"] < 0.95 * full.stats["frozen_nodes"]
    assert plan.stats["u_start"] == full.stats["u_start"] and np.array_equal(plan.waypoints, full.waypoints)


def test_the_planner_gives_the_same_path_with_either_engine():
    p = load_scenario("heavy-lift")
    a = get_planner("fast_marching", resolution_deg=5).plan(p)
    b = get_planner("fast_marching", resolution_deg=5, engine="scikit-fmm").plan(p)
    assert a.status is PlanStatus.EXACT and b.status is PlanStatus.EXACT
    assert a.stats["u_start"] == b.stats["u_start"]
    assert np.array_equal(a.waypoints, b.waypoints) and a.cost == b.cost
    assert a.stats["engine"] == "compiled" and b.stats["engine"] == "scikit-fmm"


def test_the_kernel_reports_a_grid_without_a_source():
    phi = np.ones((5, 5))
    t, status, _ = fk.travel_time(phi, np.ones_like(phi), np.ones(phi.shape, bool), 0.1)
    assert status == fk.NO_SOURCE and np.all(np.isinf(t))
    assert isinstance(_oracle(phi, np.ones_like(phi), np.ones(phi.shape, bool), 0.1, 2), ValueError)
