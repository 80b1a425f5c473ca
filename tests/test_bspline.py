"""B-spline curves and the thesis's fit (sec. 2.3) against the worked example, scipy and theory."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import BSpline, make_lsq_spline

from planners.bspline import BSplineCurve, basis_matrix, chord_length_parameters, open_uniform_knots


def test_thesis_worked_example():
    """Three control points, order 3 (2-41 .. 2-40 worked example): a quadratic Bezier."""
    P = np.array([[0.0, 0.0], [1.0, 2.0], [3.0, 1.0]])
    c = BSplineCurve(P, 3)
    np.testing.assert_array_equal(c.knots, [0, 0, 0, 1, 1, 1])
    assert c.domain == (0.0, 1.0)
    u = np.linspace(0.0, 1.0, 101)
    expect = (1 - u)[:, None] ** 2 * P[0] + (2 * u * (1 - u))[:, None] * P[1] + (u**2)[:, None] * P[2]
    np.testing.assert_allclose(c(u), expect, atol=1e-15)
    N = c.basis(u)
    np.testing.assert_allclose(N, np.stack([(1 - u) ** 2, 2 * u * (1 - u), u**2], axis=1), atol=1e-15)
    # second-order functions of the example: N_{1,2} = 1 - u, N_{2,2} = u (knots 0,0,0,1,1,1)
    N2 = basis_matrix(u, c.knots, 2)
    np.testing.assert_allclose(N2[:, 1], 1 - u, atol=1e-15)
    np.testing.assert_allclose(N2[:, 2], u, atol=1e-15)
    np.testing.assert_allclose(N2[:, [0, 3]], 0.0)
    # ends: P(0) = P0 and, with the right end closed, P(u_max) = P2
    np.testing.assert_array_equal(c(0.0), P[0])
    np.testing.assert_array_equal(c(1.0), P[2])


@pytest.mark.parametrize(("n_control", "order"), [(5, 3), (7, 4), (10, 4), (4, 4), (8, 2), (6, 1), (12, 5)])
def test_open_uniform_knots_eq_2_41(n_control, order):
    t = open_uniform_knots(n_control, order)
    n, k = n_control - 1, order
    assert len(t) == n + k + 1
    for i, ti in enumerate(t):
        expect = 0 if i < k else (i - k + 1 if i <= n else n - k + 2)
        assert ti == expect


@pytest.mark.parametrize(("n_control", "order"), [(5, 3), (7, 4), (10, 4), (4, 4), (8, 2), (6, 1), (12, 5)])
def test_partition_of_unity_and_nonnegative(n_control, order):
    c = BSplineCurve(np.zeros((n_control, 1)), order)
    u = np.concatenate([np.linspace(*c.domain, 997), np.unique(c.knots)])  # knots included
    N = c.basis(u)
    np.testing.assert_allclose(N.sum(axis=1), 1.0, atol=1e-14)
    assert np.all(N >= -1e-15)
    # local support: at most `order` non-zero functions at any u
    assert np.max(np.sum(N > 1e-15, axis=1)) <= order


@pytest.mark.parametrize(("n_control", "order"), [(5, 3), (7, 4), (10, 4), (4, 4), (8, 2), (12, 5)])
def test_basis_curve_and_derivatives_equal_scipy(n_control, order):
    rng = np.random.default_rng(n_control * 10 + order)
    P = rng.normal(size=(n_control, 3))
    c = BSplineCurve(P, order)
    u = np.concatenate([np.linspace(*c.domain, 1001), np.unique(c.knots)])
    ref = BSpline(c.knots, P, order - 1)
    np.testing.assert_allclose(c(u), ref(u), atol=1e-13)
    for d in range(1, order + 1):
        np.testing.assert_allclose(c.derivative(u, d), ref(u, nu=d), atol=1e-11)
    for i in range(n_control):
        e = np.zeros(n_control)
        e[i] = 1.0
        np.testing.assert_allclose(c.basis(u)[:, i], BSpline(c.knots, e, order - 1)(u), atol=1e-14)


def test_scalar_curve_shapes_and_domain_errors():
    c = BSplineCurve(np.arange(6.0), 4)
    assert np.shape(c(0.5)) == ()
    assert c(np.linspace(0, c.u_max, 4)).shape == (4,)
    assert BSplineCurve(np.ones((6, 2)), 4)(np.zeros((2, 3))).shape == (2, 3, 2)
    with pytest.raises(ValueError, match="outside its domain"):
        c(c.u_max + 0.1)
    with pytest.raises(ValueError, match="at least 4 control points"):
        BSplineCurve(np.ones((3, 2)), 4)


@pytest.mark.parametrize(("n_control", "order"), [(5, 3), (8, 4), (12, 4), (10, 5)])
def test_fit_equals_scipy_make_lsq_spline(n_control, order):
    rng = np.random.default_rng(order)
    x = np.sort(rng.uniform(0, 3, 40))
    pts = np.stack([x, np.sin(2 * x) + 0.05 * rng.normal(size=40), np.cos(x)], axis=1)
    c = BSplineCurve.fit(pts, n_control, order)
    u = c.fit_info.parameters
    np.testing.assert_allclose(u, chord_length_parameters(pts, c.u_max))
    assert u[0] == 0.0 and u[-1] == c.u_max
    ref = make_lsq_spline(u, pts, c.knots, k=order - 1)
    np.testing.assert_allclose(c.control_points, ref.c, atol=1e-10)
    np.testing.assert_allclose(c(u), ref(u), atol=1e-10)
    # the least-squares property: the normal equations (2-45) hold
    N = c.basis(u)
    np.testing.assert_allclose(N.T @ (N @ c.control_points - pts), 0.0, atol=1e-10)


def test_fit_with_fixed_ends_matches_heavily_weighted_scipy_fit():
    x = np.linspace(0, np.pi, 30)
    pts = np.stack([x, np.sin(x) + 0.1 * np.cos(5 * x)], axis=1)
    c = BSplineCurve.fit(pts, 7, 4, fix_ends=True)
    np.testing.assert_array_equal(c(0.0), pts[0])
    np.testing.assert_allclose(c(c.u_max), pts[-1], atol=1e-14)
    w = np.ones(len(pts))
    w[[0, -1]] = 1e7
    ref = make_lsq_spline(c.fit_info.parameters, pts, c.knots, k=3, w=w)
    np.testing.assert_allclose(c.control_points, ref.c, atol=1e-6)


def test_interpolation_when_n_equals_j():
    rng = np.random.default_rng(3)
    pts = np.cumsum(rng.normal(size=(9, 3)), axis=0)
    for order in (3, 4, 5):
        c = BSplineCurve.fit(pts, len(pts), order)
        assert c.fit_info.interpolating
        np.testing.assert_allclose(c(c.fit_info.parameters), pts, atol=1e-11)
        assert c.fit_info.max_residual < 1e-11


@pytest.mark.parametrize(("n", "k", "j"), [(5, 2, 10), (5, 5, 10), (5, 6, 10), (11, 4, 10), (3, 3, 3), (4, 1, 8)])
def test_fit_condition_2_42_is_enforced(n, k, j):
    pts = np.stack([np.linspace(0, 1, j), np.linspace(0, 1, j) ** 2], axis=1)
    with pytest.raises(ValueError, match=r"2 < order < control points <= waypoints"):
        BSplineCurve.fit(pts, n, k)


def test_fit_rejects_degenerate_points():
    with pytest.raises(ValueError, match="coincide"):
        BSplineCurve.fit(np.ones((10, 2)), 5, 4)


# ---------------------------------------------------------------- figures 2.8 and 2.9


def _vertical_error(curve: BSplineCurve, f) -> float:
    """max over the curve of |y(u) - f(x(u))|, the distance to y = f(x) measured vertically."""
    p = curve(np.linspace(*curve.domain, 20001))
    return float(np.max(np.abs(p[:, 1] - f(p[:, 0]))))


FUNCS = {"sin": np.sin, "cos": np.cos}


@pytest.mark.parametrize("name", ["sin", "cos"])
@pytest.mark.parametrize("order", [3, 4])
def test_figures_2_8_and_2_9_control_points_on_the_curve(name, order, capsys):
    """Figs 2.8/2.9 (sec. 2.3.1): m control points evenly spaced on y = f(x), 0 <= x <= pi, curves of
    order 3 and 4; fig 2.8 is sin with 5 control points, fig 2.9 cos with 10. We run both functions
    with both counts so that "more control points fit better" compares like with like.

    Bound: P(u) = sum_i N_i(u) (x_i, f(x_i)) is a convex combination (N_i >= 0, sum 1) of at most k
    consecutive control points, whose x_i span at most (k - 1) dx. With x = sum N_i x_i, Taylor gives
    y - f(x) = 1/2 sum N_i f''(xi_i) (x_i - x)^2, so |y - f(x)| <= 1/2 max|f''| Var_N(x_i) and, by
    Popoviciu's inequality Var <= (range)^2 / 4, |y - f(x)| <= max|f''| (k - 1)^2 dx^2 / 8 (max|f''| = 1).
    """
    f = FUNCS[name]
    errors = {}
    for m in (5, 10):
        x = np.linspace(0.0, np.pi, m)
        c = BSplineCurve(np.stack([x, f(x)], axis=1), order)
        err = _vertical_error(c, f)
        bound = (order - 1) ** 2 * (np.pi / (m - 1)) ** 2 / 8
        errors[m] = err
        with capsys.disabled():
            print(f"\n  fig 2.8/2.9 reading: y = {name} x, {m:2d} control points, order {order}: "
                  f"max error {err:.4f} (bound {bound:.4f})")
        assert err <= bound
    assert errors[10] < errors[5] / 2


@pytest.mark.parametrize("name", ["sin", "cos"])
@pytest.mark.parametrize("order", [3, 4])
def test_figures_2_8_and_2_9_least_squares_fit(name, order, capsys):
    """The same curves by the sec. 2.3.2 fit: n control points fitted to 201 samples of y = f(x).

    The fit chooses the control points that minimise the residuals, so it should do no worse than
    putting them on the curve (whose error is bounded above); it is measured to do 2.5-60 x better.
    """
    f = FUNCS[name]
    xs = np.linspace(0.0, np.pi, 201)
    samples = np.stack([xs, f(xs)], axis=1)
    errors = {}
    for m in (5, 10):
        fit = BSplineCurve.fit(samples, m, order)
        err = _vertical_error(fit, f)
        x = np.linspace(0.0, np.pi, m)
        on_curve = _vertical_error(BSplineCurve(np.stack([x, f(x)], axis=1), order), f)
        errors[m] = err
        with capsys.disabled():
            print(f"\n  least-squares fit: y = {name} x, {m:2d} control points, order {order}: "
                  f"max error {err:.5f} (control points on the curve: {on_curve:.4f})")
        assert err <= on_curve
    assert errors[10] < errors[5] / 5


# ---------------------------------------------------------------- smoothing a plan

# a valid path on the shelf scenario: a 10-degree joint-lattice shortest path (static cost) that
# folds the arm under and over the shelf, ending at the scenario's goal; it runs along joint limits
SHELF_PATH_DEG = [
    [-90, 0, 0], [-90, 0, 10], [-90, -10, 20], [-80, -20, 20], [-80, -30, 30], [-70, -40, 30], [-70, -50, 30],
    [-60, -60, 30], [-50, -70, 20], [-40, -80, 10], [-30, -90, 10], [-20, -100, 10], [-10, -110, 10],
    [0, -120, 10], [10, -130, 10], [20, -140, 0], [30, -140, 0], [40, -150, -10], [50, -150, -20],
    [60, -150, -30], [70, -150, -40], [80, -150, -50], [90, -150, -60], [90, -150, -70], [90, -150, -80],
    [90, -140, -90], [90, -130, -100], [90, -120, -100], [90, -110, -100], [90, -100, -100], [90, -90, -100],
    [90, -80, -90], [90, -70, -80], [90, -70, -70], [90, -70, -60], [90, -70, -50], [80, -70, -45],
]


@pytest.fixture(scope="module")
def shelf():
    from benchmarks.scenarios import load_scenario

    pb = load_scenario("shelf")
    w = np.deg2rad(SHELF_PATH_DEG)
    assert pb.path_valid(w)
    return pb, w


def _plan(pb, w):
    from planners.base import Plan, PlanStatus

    return Plan(PlanStatus.EXACT, "hand", w, cost=pb.path_static_cost(w))


@pytest.mark.parametrize(("n", "k", "status"), [(12, 4, "applied"), (20, 4, "applied"), (6, 4, "refit:12"),
                                                 (12, 3, "refit:24")])
def test_smooth_plan_keeps_validity_on_shelf(shelf, n, k, status):
    from planners.smoothing import smooth_plan, smoothed_curve

    pb, w = shelf
    plan = _plan(pb, w)
    sm = smooth_plan(pb, plan, control_points=n, order=k)
    assert sm.stats["smoothing"] == status
    assert pb.path_valid(sm.waypoints)
    np.testing.assert_allclose(sm.waypoints[0], pb.start, atol=1e-12)
    np.testing.assert_allclose(sm.waypoints[-1], pb.goal, atol=1e-12)
    np.testing.assert_array_equal(sm.stats["raw_waypoints"], w)
    assert sm.cost == plan.cost  # the planner's own figure is kept
    assert sm.stats["smoothed_cost"] == pytest.approx(pb.path_static_cost(sm.waypoints))
    curve = smoothed_curve(sm)
    assert curve.order == k
    assert curve.n_control == (int(status.split(":")[1]) if ":" in status else n)
    # every control point inside the joint box, hence the whole curve (convex hull property)
    assert np.all(curve.control_points >= pb.q_min) and np.all(curve.control_points <= pb.q_max)
    # the dense check really is dense: samples no further apart than the motion resolution
    step = np.max(np.abs(np.diff(sm.waypoints, axis=0)))
    assert step <= pb.motion_resolution_rad
    assert plan.waypoints is w  # the input plan is not modified
    assert "smoothing" not in plan.stats


def test_smooth_plan_keeps_raw_when_no_fit_is_valid(shelf):
    from planners.smoothing import smooth_plan

    pb, w = shelf
    sm = smooth_plan(pb, _plan(pb, w), control_points=6, order=4, max_refits=0)
    assert sm.stats["smoothing"] == "kept_raw"
    assert sm.stats["smoothing_attempts"] == [[6, False]]
    assert "invalid" in sm.stats["smoothing_reason"]
    np.testing.assert_array_equal(sm.waypoints, w)


def test_smooth_option_through_planner_plan(shelf):
    from planners.base import Budget, Plan, Planner, PlanStatus

    pb, w = shelf

    class Fixed(Planner):
        name = "fixed-path"

        def solve(self, problem, budget):
            return Plan(PlanStatus.EXACT, waypoints=w, cost=problem.path_static_cost(w))

    raw = Fixed().plan(pb, Budget(time_limit_s=1))
    assert "smoothing" not in raw.stats
    sm = Fixed(smooth={"control_points": 12, "order": 4}).plan(pb, Budget(time_limit_s=1))
    assert sm.stats["smoothing"] == "applied"
    assert pb.path_valid(sm.waypoints)
    json_ready = sm.to_json()  # stats stay serialisable
    assert '"smoothing": "applied"' in json_ready


def test_smooth_plan_short_paths_and_bad_settings(shelf):
    from planners.base import PlannerOptionError
    from planners.smoothing import smooth_plan

    pb = shelf[0].replace(obstacles=())
    line = np.stack([pb.start, pb.goal])  # two waypoints: fitted to the resampled segment
    assert pb.path_valid(line)
    sm = smooth_plan(pb, _plan(pb, line), control_points=12, order=4)
    assert sm.stats["smoothing"] == "applied"
    # a fit of collinear points is the segment itself
    d = (pb.goal - pb.start) / np.linalg.norm(pb.goal - pb.start)
    rel = sm.waypoints - pb.start
    np.testing.assert_allclose(rel - np.outer(rel @ d, d), 0.0, atol=1e-10)
    with pytest.raises(PlannerOptionError, match="2 < order < control_points"):
        smooth_plan(pb, _plan(pb, line), control_points=4, order=4)
    with pytest.raises(PlannerOptionError, match="unknown smooth setting"):
        smooth_plan(pb, _plan(pb, line), control_points=8, order=4, knots="uniform")


def test_smooth_plan_with_unevenly_spaced_waypoints():
    """Waypoints clustered at the ends leave knot spans without data (rank-deficient fit): the
    smoother then fits the evenly resampled polyline instead."""
    from benchmarks.scenarios import load_scenario
    from planners.smoothing import smooth_plan

    pb = load_scenario("thesis-lift")
    r = np.concatenate([np.linspace(0, 0.02, 10), np.linspace(0.98, 1, 10)])
    w = pb.start + r[:, None] * (pb.goal - pb.start)
    assert pb.path_valid(w)
    sm = smooth_plan(pb, _plan(pb, w), control_points=12, order=4)
    assert sm.stats["smoothing"] == "applied"
    assert pb.path_valid(sm.waypoints)
