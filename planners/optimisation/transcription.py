"""The collocation NLP: variables, constraints and objective of both modes, built once per shape.

Dynamic mode. States (q, qd) with the joint accelerations qdd as the control, and tau =
RNEA(q, qd, qdd) an explicit expression built by :func:`dynamics.symbolic.inverse_dynamics_expr`
from the one RNEA of :mod:`dynamics.arm`. The alternative, tau as the control with forward
dynamics qdd = M(q)^-1 (tau - h), needs a symbolic n x n inverse (or an implicit M qdd = tau - h
constraint, i.e. qdd as variables anyway) whose expressions grow quickly with n, while the RNEA
is O(n) and its derivatives stay sparse; the objective and the torque limits are then direct
functions of the variables. Schemes: ``hermite_simpson`` (separated form, midpoint variables,
Simpson quadrature; Kelly 2017, sec. 4) or ``trapezoidal`` (Kelly 2017, sec. 3). Constraints at
every collocation point: joint bounds, |tau_j| <= tau_max_j, |qd_j| <= qd_max_j, |qdd_j| <=
qdd_max_j (each limit the problem has), static torque limits and obstacles at the check columns;
joint, speed and acceleration bounds also on the output trajectory between the knots (the quintic
Hermite interpolant of the knots' q, qd, qdd), by its Bernstein coefficients on every interval:
linear in the variables, and by the convex hull property a bound on them holds on the whole
polynomial, so no margin is needed for it (the 3, 7 and 7 samples per interval used before needed
a 0.3 % reserve; measured on the four scenarios at N = 25, 50, 100, cold and from dijkstra: the
hull rows are 1.4-12x faster, 38 % fewer rows at N = 50, cost 0.1-0.4 % less, one more exact answer
and one more feasible cold start on shelf, no answer lost).

Static mode. N+1 points from start to goal, equally spaced in joint space, minimising the
trapezoid sum of the static rate c(q) = ||W tau_g(q)||^2 + length_weight under the validity
constraints at the points and at ``segment_checks`` points inside every segment.

Built once. Everything numeric about a problem is a parameter of the NLP or a bound, never a
constant of its graph: the arm (lengths, masses, payload, gravity), T, tau_max, the torque weights,
the objective's scale, the obstacles' geometry (parameters); start, goal, joint bounds, speed and
acceleration limits, the margins and back-offs, clearances (bounds). The graph depends only on
the :class:`ShapeKey` (mode, n, N, scheme, check points, obstacle kinds in order, which limits
exist), so :mod:`planners.optimisation.solver` builds one Ipopt solver per key and process and
re-solves it with new numbers. Every constraint carries a function of the call's numbers
(:class:`CallData`) giving its bounds; a :class:`Layout` evaluates them per call.

Reference: M. Kelly, "An introduction to trajectory optimization: how to do your own direct
collocation", SIAM Review 59(4), 2017.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import TYPE_CHECKING, Any

import numpy as np

from dynamics.symbolic import forward_kinematics_expr, inverse_dynamics_expr, static_torques_expr
from planners.base import PlannerOptionError
from planners.optimisation.guesses import arc_length, resample, timed_guess
from planners.optimisation.hermite import bernstein_inner, knots, quintic_at
from planners.optimisation.separation import (
    add_obstacle_constraints,
    declare_separating,
    obstacle_parameters,
    separating_x0,
)

if TYPE_CHECKING:
    from planners.optimisation.options import CollocationOptions
    from planners.problem import Problem

from planners.optimisation.nlp import Backoff, Builder, CallData, Layout, ShapeKey


def _symbolic_arm(n: int, ap: Any) -> SimpleNamespace:
    """An arm whose parameters are the CasADi column ap = [lengths (n), masses (n), payload, gravity]."""
    return SimpleNamespace(n=n, lengths=[ap[i] for i in range(n)], masses=[ap[n + i] for i in range(n)],
                           payload=ap[2 * n], gravity=ap[2 * n + 1])


def arm_parameters(problem: Problem) -> np.ndarray:
    arm = problem.arm
    return np.concatenate([arm.lengths, arm.masses, [arm.payload, arm.gravity]])


def _functions(n: int) -> dict[str, Any]:
    """CasADi Functions of one configuration and the arm parameters, from the foundation's symbolic forms."""
    import casadi as ca

    q, qd, qdd, ap = ca.SX.sym("q", n), ca.SX.sym("qd", n), ca.SX.sym("qdd", n), ca.SX.sym("arm", 2 * n + 2)
    arm = _symbolic_arm(n, ap)
    pts = forward_kinematics_expr(arm, q)
    P = ca.vertcat(ca.horzcat(*[ca.SX(p[0]) if isinstance(p[0], float) else p[0] for p in pts]),
                   ca.horzcat(*[ca.SX(p[1]) if isinstance(p[1], float) else p[1] for p in pts]))
    return {
        "rnea": ca.Function("rnea", [q, qd, qdd, ap], [inverse_dynamics_expr(arm, q, qd, qdd)]),
        "static": ca.Function("tau_g", [q, ap], [static_torques_expr(arm, q)]),
        "fk": ca.Function("fk", [q, ap], [ca.vec(P.T)]),  # [x_0..x_n, y_0..y_n]
    }


def static_torque_function(n: int) -> Any:
    """The symbolic static torques as a ``casadi.Function(q, arm parameters)`` (for the verification)."""
    return _functions(n)["static"]


def _check_fractions(key: ShapeKey) -> tuple[float, ...]:
    chk = [j / (key.segment_checks + 1) for j in range(1, key.segment_checks + 1)]
    return tuple(fr for fr in chk if not (key.hs and abs(fr - 0.5) < 1e-12))


def _torque_bounds(d: CallData, free_ends: bool) -> tuple[np.ndarray, np.ndarray]:
    """|tau_j| <= tau_lim_j at every column; none at the two end columns if free_ends (the start and
    goal are given, and a margin there could make the problem infeasible)."""
    lim = np.tile(d.tau_lim.reshape(-1, 1), (1, d.K))
    if free_ends:
        lim[:, [0, -1]] = 1.0
    return -lim, lim


def inner_pieces(hs: bool) -> int:
    """Pieces per interval of the Bernstein rows (see :func:`planners.optimisation.hermite.bernstein_inner`).

    Hermite-Simpson: 1. Measured on the four scenarios at N = 25, 50, 100 (dynamic, cold and from dijkstra):
    2 pieces cost 0.01-0.4 % less at N = 25 and the same within 0.05 % from N = 50, at 1.4-5x the time.
    Trapezoidal: 2. Its knots' accelerations make the interpolant's acceleration hull 2 qdd1 - qdd0, 2 qdd0 -
    qdd1 between knot values qdd0, qdd1, which keeps a one-piece hull up to 3x wider than the curve: two-link
    at N = 20 cost 827.3 with one piece, 799.0 with two (and three), 801.8 with the samples used before."""
    return 1 if hs else 2


def _inner_q_bounds(d: CallData, pieces: int) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of the inner Bernstein coefficients of q, (n, m N) with m = 5 pieces - 1, in the order of
    ``bernstein_inner``'s matrices side by side. The first coefficient of the first interval is the start
    (q0 + h qd0 / (5 pieces) with qd0 = 0) and the last of the last interval the goal: their bounds admit
    them, so the guard or a back-off of a bound the start or goal sits on (thesis-lift starts at joint 1's
    lower bound) stays feasible."""
    N = d.opt.N
    m = 5 * pieces - 1
    lo, hi = np.tile(d.q_lo.reshape(-1, 1), (1, m * N)), np.tile(d.q_hi.reshape(-1, 1), (1, m * N))
    p = d.problem
    for col, q in ((0, p.start), (m * N - 1, p.goal)):
        lo[:, col] = np.minimum(lo[:, col], q)
        hi[:, col] = np.maximum(hi[:, col], q)
    return lo, hi


def build_layout(key: ShapeKey) -> Layout:
    """The NLP graph of a shape (no numbers of any problem in it)."""
    return _layout_dynamic(key) if key.mode == "dynamic" else _layout_static(key)


def _layout_dynamic(key: ShapeKey) -> Layout:
    import casadi as ca

    n, N, hs = key.n, key.N, key.hs
    K = 2 * N + 1 if hs else N + 1
    fns = _functions(n)
    fracs = _check_fractions(key)
    nchk = (K - 2) + N * len(fracs)

    b = Builder()

    def q_bounds(d: CallData) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = np.tile(d.q_lo.reshape(-1, 1), (1, d.K)), np.tile(d.q_hi.reshape(-1, 1), (1, d.K))
        lo[:, 0] = hi[:, 0] = d.problem.start
        lo[:, -1] = hi[:, -1] = d.problem.goal
        return lo, hi

    def v_bounds(d: CallData) -> tuple[np.ndarray, np.ndarray]:
        hi = np.tile(d.vmax.reshape(-1, 1), (1, d.K))
        hi[:, [0, -1]] = 0.0
        return -hi, hi

    b.var("q", n, K, q_bounds)
    b.var("qd", n, K, v_bounds)
    b.var("qdd", n, K, lambda d: (-d.amax, d.amax))
    sep_specs = declare_separating(b, key.obstacles, n, nchk, key.elastic)
    b.make_x()
    Q, QD, QDD = b.get("q"), b.get("qd"), b.get("qdd")
    ap = b.param("arm", 2 * n + 2)
    T = b.param("T", 1)
    tau_max = b.param("tau_max", n)
    W = b.param("torque_weight", n)
    h = T / N
    times_knots = (lambda d: d.times[2::2]) if hs else (lambda d: d.times[1:])

    # collocation defects
    zero = lambda d: (0.0, 0.0)  # noqa: E731
    if hs:
        ik, ic, ik1 = slice(0, K - 2, 2), slice(1, K - 1, 2), slice(2, K, 2)
        for X, F, nm in ((Q, QD, "q"), (QD, QDD, "qd")):
            b.con(X[:, ic] - (X[:, ik] + X[:, ik1]) / 2 - h / 8 * (F[:, ik] - F[:, ik1]), zero)
            b.con(X[:, ik1] - X[:, ik] - h / 6 * (F[:, ik] + 4 * F[:, ic] + F[:, ik1]), zero,
                  name=f"collocation defect ({nm})", unit="rad" if nm == "q" else "rad/s", row_label="joint",
                  col_times=times_knots)
        wq = np.zeros(K)
        wq[0:K - 2:2] += 1 / 6
        wq[1:K - 1:2] += 4 / 6
        wq[2:K:2] += 1 / 6
    else:
        for X, F, nm in ((Q, QD, "q"), (QD, QDD, "qd")):
            b.con(X[:, 1:] - X[:, :-1] - h / 2 * (F[:, 1:] + F[:, :-1]), zero,
                  name=f"collocation defect ({nm})", unit="rad" if nm == "q" else "rad/s", row_label="joint",
                  col_times=times_knots)
        wq = np.ones(K)
        wq[[0, -1]] = 0.5

    # joint, speed and acceleration bounds between the knots, on the output trajectory: its Bernstein
    # coefficients on every interval (4, 3, 2 per joint and piece), which bound the polynomial everywhere
    kv = [knots(X, hs) for X in (Q, QD, QDD)]
    pieces = inner_pieces(hs)
    inner = [
        (0, key.q_bounded, lambda d: _inner_q_bounds(d, pieces), "joint bound (between knots)", "rad"),
        (1, key.qd_limited, lambda d: (-d.vmax, d.vmax), "speed limit (between knots)", "rad/s"),
        (2, key.qdd_limited, lambda d: (-d.amax, d.amax), "acceleration limit (between knots)", "rad/s^2"),
    ]
    for deriv, present, bounds, nm, unit in inner:
        if present:
            b.con(ca.horzcat(*bernstein_inner(*kv, h, deriv, pieces)), bounds, name=nm, unit=unit, row_label="joint")
    TAU = fns["rnea"].map(K)(Q, QD, QDD, ap)
    b.con(TAU / ca.repmat(tau_max, 1, K), lambda d: _torque_bounds(d, True), name="torque limit",
          scale=lambda d: d.problem.tau_max, unit="N·m", row_label="joint", col_times=lambda d: d.times)
    Qchk = ca.horzcat(Q[:, 1:-1], *[quintic_at(*kv, fr, h) for fr in fracs])
    b.con(fns["static"].map(nchk)(Qchk, ap) / ca.repmat(tau_max, 1, nchk),
          lambda d: (-d.tau_lim, d.tau_lim), name="static torque limit", scale=lambda d: d.problem.tau_max,
          unit="N·m", row_label="joint", col_times=lambda d: d.chk_times)
    penalty = add_obstacle_constraints(b, fns["fk"].map(nchk)(Qchk, ap), key.obstacles, n, sep_specs, key.elastic,
                                       lambda d: d.chk_times) if key.obstacles else ca.MX(0)
    rate = ca.sum1((ca.repmat(W, 1, K) * TAU) ** 2)  # (1, K)
    f_phys = h * ca.mtimes(rate, ca.DM(wq.reshape(-1, 1)))
    return _finish_layout(key, b, f_phys, penalty, sep_specs, fracs)


def _layout_static(key: ShapeKey) -> Layout:
    import casadi as ca

    n, N, m = key.n, key.N, key.segment_checks
    Kc = N * (m + 1) + 1
    fns = _functions(n)
    b = Builder()

    def q_bounds(d: CallData) -> tuple[np.ndarray, np.ndarray]:
        lo, hi = np.tile(d.q_lo.reshape(-1, 1), (1, N + 1)), np.tile(d.q_hi.reshape(-1, 1), (1, N + 1))
        lo[:, 0] = hi[:, 0] = d.problem.start
        lo[:, -1] = hi[:, -1] = d.problem.goal
        return lo, hi

    b.var("q", n, N + 1, q_bounds)
    sep_specs = declare_separating(b, key.obstacles, n, Kc - 2, key.elastic)  # the fixed ends are not constrained
    b.make_x()
    Q = b.get("q")
    ap = b.param("arm", 2 * n + 2)
    tau_max = b.param("tau_max", n)
    W = b.param("torque_weight", n)
    s_ref = b.param("s_ref", 1)
    D = Q[:, 1:] - Q[:, :-1]
    D2 = ca.sum1(D * D)  # (1, N) squared segment lengths
    # equal spacing as neighbour equalities (banded), not one shared length variable: a shared
    # variable couples every point through the objective and made the KKT factorisation fill in
    b.con((D2[:, 1:] - D2[:, :-1]) / s_ref**2, lambda d: (0.0, 0.0), name="equal spacing",
          scale=lambda d: d.s_ref**2, unit="rad^2", row_label="segment", col_times=lambda d: np.linspace(0, 1, N - 1))
    r = np.arange(m + 1) / (m + 1)
    Qc = ca.horzcat(*[Q[:, :-1] + float(t) * D for t in r])  # (n, N(m+1)), grouped by fraction
    order = np.argsort(np.concatenate([np.arange(N) * (m + 1) + j for j in range(m + 1)]), kind="stable")
    Qc = ca.horzcat(Qc[:, [int(i) for i in order]], Q[:, -1])[:, 1:-1]  # path order, inner columns
    b.con(fns["static"].map(Kc - 2)(Qc, ap) / ca.repmat(tau_max, 1, Kc - 2), lambda d: (-d.tau_lim, d.tau_lim),
          name="static torque limit", scale=lambda d: d.problem.tau_max, unit="N·m", row_label="joint",
          col_times=lambda d: d.chk_times)
    penalty = add_obstacle_constraints(b, fns["fk"].map(Kc - 2)(Qc, ap), key.obstacles, n, sep_specs, key.elastic,
                                       lambda d: d.chk_times) if key.obstacles else ca.MX(0)
    rate = ca.sum1((ca.repmat(W, 1, N + 1) * fns["static"].map(N + 1)(Q, ap)) ** 2) + b.param("length_weight", 1)
    seg_len = ca.sqrt(D2 + 1e-12 * s_ref**2)
    f_phys = ca.sum2(seg_len * (rate[:, :-1] + rate[:, 1:]) / 2)
    return _finish_layout(key, b, f_phys, penalty, sep_specs, ())


def _finish_layout(key: ShapeKey, b: Builder, f_phys: Any, penalty: Any, sep_specs: list[tuple],
                   fracs: tuple[float, ...]) -> Layout:
    import casadi as ca

    f_ref = b.param("f_ref", 1)
    names = list(b.params)
    p = ca.vertcat(*[b.params[k] for k in names])
    offs, off = {}, 0
    for k in names:
        size = int(b.params[k].numel())
        offs[k] = (off, size)
        off += size
    g = ca.vertcat(*[c[0] for c in b.cons]) if b.cons else ca.MX(0, 1)
    return Layout(key, b.x, p, f_phys / f_ref + penalty, g, ca.Function("f_phys", [b.x, p], [f_phys]),
                  b.vars, b.blocks, offs, [c[1:] for c in b.cons], b.groups, sep_specs, fracs)


# ---------------------------------------------------------------- the numbers of one call


def call_data(layout: Layout, problem: Problem, opt: CollocationOptions, backoff: Backoff) -> CallData:
    """The numbers of one solve (times of the columns, clearances)."""
    key = layout.key
    d = CallData(problem, opt, backoff, arm_r=problem.link_radius_m + opt.clearance_margin_m)
    if key.mode == "dynamic":
        T = float(problem.duration_s)
        if not (T > 0):
            raise PlannerOptionError(f"problem.duration_s must be > 0 for the dynamic mode, got {T!r}")
        d.K = 2 * key.N + 1 if key.hs else key.N + 1
        d.times = np.linspace(0.0, T, d.K)
        h = T / key.N
        tk = d.times[::2] if key.hs else d.times
        d.chk_times = np.concatenate([d.times[1:-1], *[tk[:-1] + fr * h for fr in layout.fracs]])
    else:
        m = key.segment_checks
        d.K = key.N * (m + 1) + 1
        d.times = np.linspace(0.0, 1.0, d.K)
        d.chk_times = d.times[1:-1]
    return d


def initial_point(layout: Layout, d: CallData, path: np.ndarray,
                  guess: tuple[np.ndarray, np.ndarray, np.ndarray] | None,
                  lbx: np.ndarray, ubx: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
    """x0 (inside the bounds) from ``path`` (timed by the minimum-jerk law in dynamic mode) or, dynamic
    mode, from ``guess`` = (q, qd, qdd) at the columns, each (n, K); and the parameters but f_ref."""
    key, problem = layout.key, d.problem
    x0 = np.zeros(layout.nx)
    values: dict[str, Any] = {"arm": arm_parameters(problem), "tau_max": problem.tau_max,
                              "torque_weight": problem.torque_weight, "elastic_weight": d.opt.elastic_weight}
    for k, v in zip([i for i, kind in enumerate(key.obstacles) if kind != "floor"], obstacle_parameters(problem),
                    strict=True):
        values[f"ob{k}"] = v
    if key.mode == "dynamic":
        T = float(problem.duration_s)
        values["T"] = T
        qg, qdg, qddg = timed_guess(path, T, d.K) if guess is None else guess
        for name, val in (("q", qg), ("qd", qdg), ("qdd", qddg)):
            layout.set_x0(x0, name, val)
        h = T / key.N
        kg = [knots(x, key.hs) for x in (qg, qdg, qddg)]
        cols = np.hstack([qg[:, 1:-1], *[quintic_at(*kg, fr, h) for fr in layout.fracs]]).T
    else:
        length = arc_length(path)
        qg = resample(path, np.linspace(0.0, length[-1], key.N + 1))
        values["s_ref"] = max(float(np.mean(np.linalg.norm(np.diff(qg, axis=0), axis=1))), 1e-6)
        values["length_weight"] = problem.length_weight
        layout.set_x0(x0, "q", qg.T)
        m = key.segment_checks
        r = np.arange(m + 1) / (m + 1)
        cols = np.vstack([(qg[:-1, None, :] + r[None, :, None] * (qg[1:] - qg[:-1])[:, None, :]).reshape(-1, problem.n),
                          qg[-1:]])[1:-1]
    d.s_ref = values.get("s_ref", 1.0)
    separating_x0(layout, d, layout.sep_specs, cols, key.elastic, x0)
    return np.clip(x0, lbx, ubx), values


def objective_scale(layout: Layout, x0: np.ndarray, values: dict[str, Any], d: CallData) -> float:
    """The physical objective at the initial guess, to scale the objective to about 1."""
    p = layout.pvec({**values, "f_ref": 1.0})
    try:
        v = float(layout.f_phys(x0, p))
    except RuntimeError:
        v = float("nan")
    problem = d.problem
    fallback = float(np.sum((problem.torque_weight * problem.tau_max) ** 2))
    fallback *= float(problem.duration_s) if layout.key.mode == "dynamic" else max(float(values.get("s_ref", 1.0))
                                                                                    * layout.key.N, 1e-6)
    if not (np.isfinite(v) and v > 1e-9 * max(fallback, 1e-300)):
        v = fallback
    return max(v, 1e-12)


__all__ = ["Backoff", "Builder", "CallData", "Layout", "ShapeKey", "arm_parameters", "build_layout", "call_data",
           "initial_point", "objective_scale", "static_torque_function"]
