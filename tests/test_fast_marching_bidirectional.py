"""``fast_marching`` from both ends at once (``search_direction``): the fronts' bounds, the meeting, the path."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_optimum import constant_rate_problem, walled_problem

from benchmarks.scenarios import load_scenario
from planners.base import PlannerOptionError, PlanStatus, get_planner
from planners.grid import fast_marching as fm

D2R = math.pi / 180


@pytest.mark.parametrize("res", [4.0, 2.0, 1.0])
def test_the_meeting_value_and_the_path_of_a_constant_rate_problem(res):
    """c constant: each field is c x the distance to its source, to within its source's error (one cell's
    cost, as the one-sided test bounds u(start)), so their least sum is within 2 c h of c |goal - start|."""
    p = constant_rate_problem()
    c = p.length_weight
    opt = c * np.linalg.norm(p.goal - p.start)
    h = res * D2R
    plan = get_planner("fast_marching", resolution_deg=res, search_direction="bidirectional").plan(p)
    assert plan.status is PlanStatus.EXACT and plan.stats["search_direction"] == "bidirectional"
    assert p.path_valid(plan.waypoints)
    assert np.array_equal(plan.waypoints[0], p.start) and np.array_equal(plan.waypoints[-1], p.goal)
    J = p.path_static_cost_exact(plan.waypoints)
    assert opt * (1 - 1e-12) <= J <= opt + c * h
    assert abs(plan.stats["u_meet"] - opt) <= 2 * c * h


def test_the_meeting_equals_the_least_sum_of_the_unbounded_fields():
    """The fronts stop at their bounds, and below a bound fast marching's values are the unbounded run's;
    so the meeting is the least u_goal + u_start of the two whole-grid fields over the nodes whose values
    keep the slack below the bounds (computed here from the whole fields, not from the banded ones)."""
    p = load_scenario("heavy-lift")
    h = 5 * D2R
    meet = fm.march_both(p, h)
    q_lo, shape = fm.grid_of(p, h)
    b_start, b_goal = meet.bands
    assert b_start + b_goal >= meet.values[0]
    full_g = fm.value_function(p, h)
    full_s = fm.value_function(p, h, source=np.asarray(p.start, float))
    for banded, full, b in ((meet.to_goal, full_g, b_goal), (meet.to_start, full_s, b_start)):
        fin = np.isfinite(banded.u)
        assert 0 < fin.sum() < np.isfinite(full.u).sum()  # each front stopped early ...
        assert np.array_equal(banded.u[fin], full.u[fin]) and np.all(banded.u[fin] <= b)  # ... exactly
    rate = fm.evaluate_nodes(p, shape, q_lo, h)[1].reshape(shape)
    c_mid = fm.meeting_bands(p, h).c_mid
    slack = fm.MEET_SLACK_CELLS * math.sqrt(p.n) * h * np.maximum(rate, c_mid)
    total = np.where((full_g.u + slack <= b_goal) & (full_s.u + slack <= b_start), full_g.u + full_s.u, np.inf)
    assert meet.values[0] == total.min()
    assert np.all(np.diff(meet.values) >= 0)
    k = np.unravel_index(np.argmin(total), shape)
    assert np.allclose(meet.nodes[0], q_lo + np.array(k) * h, atol=1e-12)


@pytest.mark.parametrize("scenario", ["heavy-lift", "shelf"])
def test_bidirectional_agrees_with_the_forward_march(scenario):
    p = load_scenario(scenario)
    fwd = get_planner("fast_marching", resolution_deg=4, search_direction="forward").plan(p)
    bid = get_planner("fast_marching", resolution_deg=4, search_direction="bidirectional").plan(p)
    assert fwd.status is PlanStatus.EXACT and bid.status is PlanStatus.EXACT
    assert bid.stats["search_direction"] == "bidirectional" and "bidirectional_fallback" not in bid.stats
    assert p.path_valid(bid.waypoints)
    assert np.array_equal(bid.waypoints[0], p.start) and np.array_equal(bid.waypoints[-1], p.goal)
    J_f, J_b = p.path_static_cost_exact(fwd.waypoints), p.path_static_cost_exact(bid.waypoints)
    assert bid.cost == J_b and abs(J_b - J_f) <= 0.005 * J_f
    assert abs(bid.stats["u_meet"] - fwd.stats["u_start"]) <= 0.01 * fwd.stats["u_start"]
    if scenario == "heavy-lift":  # each front froze less than the one-sided march (what the two cores share);
        # not a law: on shelf at 4 deg the split from the 20 deg grid leaves the goal's front 190 k nodes, the
        # one-sided march 157 k
        assert max(bid.stats["frozen_nodes_goal"], bid.stats["frozen_nodes_start"]) < 0.7 * fwd.stats["frozen_nodes"]


def test_when_the_fronts_cannot_meet_there_are_no_bands_and_the_planner_marches_forward():
    p = walled_problem(10, 30)
    assert fm.meeting_bands(p, 2 * D2R) is None and fm.march_both(p, 2 * D2R) is None
    # a problem of its own validity is not marched from both ends (forward, which says why it failed)
    assert not fm.use_bidirectional(p, fm.FastMarchingOptions(search_direction="bidirectional"))
    plan = get_planner("fast_marching", resolution_deg=3, search_direction="bidirectional").plan(p)
    assert plan.status is PlanStatus.FAILED and "not connected" in plan.message
    assert plan.stats["search_direction"] == "forward"


def test_auto_marches_from_both_ends_on_large_grids_only():
    big, small = load_scenario("heavy-lift"), load_scenario("two-link")
    auto = fm.FastMarchingOptions(resolution_deg=2.0)
    assert fm.use_bidirectional(big, auto) == (fm.cores() >= 2)
    assert not fm.use_bidirectional(small, auto)
    assert not fm.use_bidirectional(big, fm.FastMarchingOptions(resolution_deg=2.0, engine="scikit-fmm"))
    assert not fm.use_bidirectional(big, fm.FastMarchingOptions(resolution_deg=2.0, narrow_band=False))
    assert not fm.use_bidirectional(big, fm.FastMarchingOptions(resolution_deg=2.0, search_direction="forward"))
    with pytest.raises(PlannerOptionError):
        get_planner("fast_marching", search_direction="both")


def test_the_runners_workers_get_one_thread_and_so_the_one_sided_march(monkeypatch):
    from benchmarks.pool import THREAD_ENV
    from dynamics._kernels import THREADS_ENV

    assert THREAD_ENV[THREADS_ENV] == "1"
    big = load_scenario("heavy-lift")
    monkeypatch.setenv(THREADS_ENV, "1")
    assert fm.cores() == 1 and not fm.use_bidirectional(big, fm.FastMarchingOptions(resolution_deg=2.0))
    monkeypatch.setenv(THREADS_ENV, "3")
    assert fm.cores() == 3 and fm.use_bidirectional(big, fm.FastMarchingOptions(resolution_deg=2.0))
    monkeypatch.setenv(THREADS_ENV, "two")
    with pytest.raises(ValueError, match=THREADS_ENV):
        fm.cores()


def test_the_source_check_agrees_with_the_march_kernel():
    """``has_source`` decides from a box around the point what the compiled march finds on the whole grid."""
    from planners.grid import fmm_kernel as fk

    rng = np.random.default_rng(3)
    seen = {True: 0, False: 0}
    for t in range(300):
        n = int(rng.integers(1, 4))
        shape = tuple(int(m) for m in rng.integers(4, 9, size=n))
        h = 0.1
        q_lo = np.zeros(n)
        valid = rng.random(shape) < rng.choice([0.15, 0.5, 0.9])
        point = rng.uniform(-0.1, (np.array(shape) - 1) * h + 0.1)
        rate = np.ones(valid.size)
        _, status, _ = fk.point_source_march(valid.reshape(-1), rate, shape, q_lo, h, point,
                                             fm.source_radius(h, n), 1e-6, 1)
        got = fm.has_source(valid, q_lo, h, point)
        assert got == (status != fk.NO_SOURCE), (t, shape, point)
        seen[got] += 1
    assert min(seen.values()) > 20  # both outcomes exercised
