"""Local repair of a near-valid path: push the points of its invalid segments back into the valid set.

A path descended from a grid value function (``fast_marching``) follows the optimum, which
hugs the boundary of the valid set around an obstacle's corner; between the grid's nodes it can
cut that corner by a few millimetres (shelf at 2 deg: link 3 up to 4.5 mm into the board over
6 of 444 segments). Rather than discard it, :func:`repair_path` moves only the points of the
segments the certified check rejects:

1. every such point (start and goal excepted) whose margin G(q) is below ``target`` is pushed
   along grad G (central differences, step ``FD_STEP_RAD``) less its component along the
   path, by Newton steps on G = target, staying inside the joint bounds;
2. every segment still rejected gets its midpoint, pushed the same way;

and repeats, so the rejected stretch is resampled ever finer until each of its segments is a
certified valid motion (``problem.motion_valid``), or gives up after ``max_rounds``.

The margin is the smallest of the links' signed clearances (penetration depth inside a box)
over the arm's reach, and of the relative static torque margins (tau_max - |tau|) / tau_max:
dimensionless, continuous, and positive only where the configuration is valid. The repaired
path is at most the pushes' size away from the original one, so its cost changes by
O(depth); it is certified like any other path by the caller.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from planners.problem import Problem
from planners.problem.motion import VALID, ValidityData, certify_from_ends, certify_scratch, margin_rows, stock_margins
from planners.problem.static_cost import pair_weights, segment_cost_nocount

FD_STEP_RAD = 1e-6  # central differences of the margin: smooth pieces, errors ~1e-12 in G
PUSH_TARGET_M = 1e-3  # clearance a pushed point gets (and 1e-3 relative torque margin)
PUSH_TARGET_GROWTH = 16.0  # a point's target grows to at most this x PUSH_TARGET_M
PUSH_ITERATIONS = 24
PUSH_MAX_STEP_RAD = float(np.deg2rad(0.5))  # longest Newton step of a push


@dataclass
class RepairResult:
    """A repaired path and what it took.

    Attributes:
        path: (k, n) rad, or None when the repair gave up.
        rounds: resampling rounds used; pushed: points moved; inserted: midpoints added.
        message: why it gave up ('' on success).
    """

    path: np.ndarray | None
    rounds: int
    pushed: int
    inserted: int
    message: str = ""


def supports_repair(problem: Problem) -> bool:
    """The margin is built from the problem's own torque and clearance functions: not for overridden validity."""
    return type(problem).is_valid is Problem.is_valid


def margins(problem: Problem, q: np.ndarray) -> np.ndarray:
    """G(q), dimensionless (see the module docstring); (..., n) -> (...). Positive means valid (inside bounds)."""
    q = np.asarray(q, dtype=float)
    tau = problem.arm.static_torques(q)
    g = np.min((problem.tau_max - np.abs(tau)) / problem.tau_max, axis=-1)
    if problem.obstacles:
        reach = float(np.sum(problem.arm.lengths))
        g = np.minimum(g, np.min(problem.link_clearances(q, depth=True), axis=-1) / reach)
    return g


def push_points(problem: Problem, q: np.ndarray, target: float | np.ndarray | None = None,
                tangents: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Move each configuration of q ((m, n)) whose margin is below ``target`` until it reaches it.

    ``tangents`` ((m, n), the path's direction at each point): the push follows grad G with its
    component along the path removed, so that points move off the path sideways instead of
    sliding along it onto their neighbours (where that leaves nothing, the whole gradient).
    Returns (moved q, (m,) bool: which were moved). A point whose gradient vanishes stays.
    """
    q = np.array(q, dtype=float, copy=True).reshape(-1, problem.n)
    reach = float(np.sum(problem.arm.lengths))
    base = min(PUSH_TARGET_M / reach, PUSH_TARGET_M)
    tgt = np.broadcast_to(np.asarray(base if target is None else target, dtype=float), (len(q),))
    lo, hi = np.asarray(problem.q_min, float), np.asarray(problem.q_max, float)
    moved = np.zeros(len(q), dtype=bool)
    n = problem.n
    if tangents is not None:
        tangents = np.asarray(tangents, dtype=float).reshape(-1, n)
        tangents = tangents / np.maximum(np.linalg.norm(tangents, axis=1, keepdims=True), 1e-300)
    eye = np.eye(n) * FD_STEP_RAD
    for _ in range(PUSH_ITERATIONS):
        g = margins(problem, q)
        low = g < tgt
        if not low.any():
            break
        qs = q[low]
        probe = np.clip(np.concatenate([qs[:, None, :] + eye, qs[:, None, :] - eye], axis=1), lo, hi)
        gp = margins(problem, probe)  # (m, 2n)
        span = probe[:, :n, :] - probe[:, n:, :]
        width = np.einsum("mii->mi", span)
        grad = np.where(width > 0, (gp[:, :n] - gp[:, n:]) / np.where(width > 0, width, 1.0), 0.0)
        # at a joint bound, a component pointing out of the box cannot be followed
        grad = np.where((qs >= hi) & (grad > 0) | (qs <= lo) & (grad < 0), 0.0, grad)
        if tangents is not None:
            tl = tangents[low]
            side = grad - np.sum(grad * tl, axis=1, keepdims=True) * tl
            use = np.sum(side * side, axis=1) > 1e-6 * np.sum(grad * grad, axis=1)
            grad = np.where(use[:, None], side, grad)
        gg = np.sum(grad * grad, axis=1)
        ok = gg > 0
        step = np.where(ok, (tgt[low] - g[low]) * 1.25 / np.where(ok, gg, 1.0), 0.0)  # 25 % past the target
        # damped: G is only piecewise smooth (another constraint or face takes over), so no long jumps
        step = np.minimum(step, PUSH_MAX_STEP_RAD / np.sqrt(np.where(ok, gg, 1.0)))
        q[low] = np.clip(qs + step[:, None] * grad, lo, hi)
        moved[np.flatnonzero(low)[ok]] = True
    return q, moved


def repair_path(problem: Problem, path: np.ndarray, max_rounds: int = 10) -> RepairResult:
    """Make ``path`` ((k, n), start and goal valid) certified valid by local pushes and midpoints (module docstring).

    Each point has its own margin target, ``PUSH_TARGET_M`` at first; a point that ends a segment
    still rejected after the push gets twice its target the next round (a chord between two
    points just clear of a corner can still cut it: the farther they stand off, the less it can),
    up to ``PUSH_TARGET_GROWTH`` x the first.
    """
    P = np.array(path, dtype=float, copy=True)
    reach = float(np.sum(problem.arm.lengths))
    base = min(PUSH_TARGET_M / reach, PUSH_TARGET_M)
    tg = np.full(len(P), base)
    pushed = inserted = 0
    for r in range(max_rounds):
        ok = np.asarray(problem.motion_valid(P[:-1], P[1:]), dtype=bool)
        if ok.all():
            return RepairResult(P, r, pushed, inserted)
        bad = np.flatnonzero(~ok)
        ends = np.unique(np.concatenate([bad, bad + 1]))
        ends = ends[(ends > 0) & (ends < len(P) - 1)]
        if ends.size:
            P[ends], mv = push_points(problem, P[ends], tg[ends], tangents=P[ends + 1] - P[ends - 1])
            pushed += int(mv.sum())
        ok = np.asarray(problem.motion_valid(P[:-1], P[1:]), dtype=bool)
        bad = np.flatnonzero(~ok)
        if bad.size:
            tg[bad] = np.minimum(2.0 * tg[bad], PUSH_TARGET_GROWTH * base)
            tg[bad + 1] = np.minimum(2.0 * tg[bad + 1], PUSH_TARGET_GROWTH * base)
            tmid = np.maximum(tg[bad], tg[bad + 1])
            mids, _ = push_points(problem, 0.5 * (P[bad] + P[bad + 1]), tmid, tangents=P[bad + 1] - P[bad])
            P = np.insert(P, bad + 1, mids, axis=0)
            tg = np.insert(tg, bad + 1, tmid)
            inserted += int(bad.size)
    ok = np.asarray(problem.motion_valid(P[:-1], P[1:]), dtype=bool)
    if ok.all():
        return RepairResult(P, max_rounds, pushed, inserted)
    return RepairResult(None, max_rounds, pushed, inserted,
                        f"{int((~ok).sum())} segments still invalid after {max_rounds} rounds of local repair")


def _stock_validity(problem: Problem) -> ValidityData | None:
    """The problem's packed validity when its certified check is the stock compiled one (its own
    ``motion_valid`` and validity data, stock obstacles only), else None."""
    own = all(getattr(type(problem), m) is getattr(Problem, m)
              for m in ("motion_valid", "motion_verdicts", "validity_data"))
    vd = problem.validity_data() if own else None
    return vd if vd is not None and vd.compiled else None


def relax_path(problem: Problem, path: np.ndarray, step_rad: float, rounds: int = 30,
               window: np.ndarray | None = None, compiled: bool | None = None) -> tuple[np.ndarray, int]:
    """Lower the exact static cost of ``path`` by moving interior points, each move checked.

    An elastic band: in alternate half-rounds the even, then the odd interior points (so that
    no two moved points share a segment) each try a move of ``step_rad``, ``step_rad`` / 4 or
    ``step_rad`` / 16 against the (forward) finite-difference gradient of the cost of their two
    segments (exact closed form), and keep the longest one that lowers that cost while both
    segments stay certified valid motions (a point is tried again only once it or a neighbour has
    moved: the same result as trying every point). The total cost therefore never rises. ``window``:
    (k,) bool, the points allowed to move (default all interior ones). Returns (path, moves kept).

    Every kept move replaces the point's two segments by two that ``problem.motion_valid`` certifies,
    so a path whose segments were all certified stays so. With the stock compiled check the rounds
    run in one compiled loop (:func:`_relax_compiled`, the same result bit for bit; two-link at 2 deg,
    10 rounds: 2.3 -> 1.0 ms); otherwise, or with ``compiled = False``, batched through
    ``problem.motion_valid``.
    """
    P = np.array(path, dtype=float, copy=True)
    k, n = P.shape
    if k < 3:
        return P, 0
    lo, hi = np.asarray(problem.q_min, float), np.asarray(problem.q_max, float)
    free = np.zeros(k, dtype=bool)
    free[1:-1] = True
    if window is not None:
        free &= np.asarray(window, dtype=bool)
    steps = np.array([step_rad, step_rad / 4, step_rad / 16])
    pw = pair_weights(problem.arm.gravity_coefficients(), problem.torque_weight)
    lw = float(problem.length_weight)
    vd = _stock_validity(problem) if compiled is not False else None
    if vd is not None:
        kept = _relax_compiled(P, free, lo, hi, steps, pw, lw, FD_STEP_RAD, int(rounds), vd.consts, vd.kabs,
                               vd.tol_m, vd.tol_nm)
        return P, int(kept)
    kept = 0
    # A point is tried again only once it or a neighbour has moved: its trials read nothing else, so an
    # unchanged neighbourhood would give the same trials and the same verdicts (the result is the same as
    # trying every point every round; most stop moving after a few rounds).
    stale = free.copy()
    parity_of = np.arange(k) % 2
    for _ in range(rounds):
        moved_round = 0
        for parity in (0, 1):
            idx = np.flatnonzero(stale & (parity_of == parity))
            if idx.size == 0:
                continue
            stale[idx] = False
            trial = np.empty((idx.size, len(steps), n))
            better = np.zeros((idx.size, len(steps)), dtype=np.bool_)
            _relax_trials(P, idx, lo, hi, steps, pw, lw, FD_STEP_RAD, trial, better)
            # the longest step that lowers the cost and keeps both segments valid: the steps are checked
            # longest first, a point's next one only where the longer one failed
            first = np.full(idx.size, -1)
            todo = better.copy()
            while True:
                i = np.flatnonzero(todo.any(axis=1) & (first < 0))
                if i.size == 0:
                    break
                j = np.argmax(todo[i], axis=1)
                todo[i, j] = False
                ti = trial[i, j]
                v = np.asarray(problem.motion_valid(np.concatenate([P[idx[i] - 1], ti]),
                                                    np.concatenate([ti, P[idx[i] + 1]])), dtype=bool)
                ok = v[:i.size] & v[i.size:]
                first[i[ok]] = j[ok]
            sel = np.flatnonzero(first >= 0)
            if sel.size == 0:
                continue
            moved = idx[sel]
            P[moved] = trial[sel, first[sel]]
            stale[moved - 1] = stale[moved] = stale[moved + 1] = True
            stale &= free
            moved_round += int(sel.size)
        kept += moved_round
        if moved_round == 0:
            break
    return P, kept


@njit(cache=True, inline="always")
def _load_segments(P, i, qa, qb):  # pragma: no cover - compiled
    """qa, qb (2n,) = point P[i]'s two segments [P[i-1], P[i]], [P[i], P[i+1]]."""
    n = P.shape[1]
    for a in range(n):
        qa[a] = P[i - 1, a]
        qa[n + a] = P[i, a]
        qb[a] = P[i, a]
        qb[n + a] = P[i + 1, a]


@njit(cache=True, _nrt=False)  # called, without reference counts: 4-11 % faster than inlined
def _point_gradient(P, i, pw, lw, fd, c0, qa, qb, g):  # pragma: no cover - compiled
    """The forward-difference gradient g (n,) of the exact cost of point P[i]'s two segments, whose cost
    is c0; returns its norm. Leaves qa, qb (2n,) = the two segments (:func:`_load_segments`)."""
    n = P.shape[1]
    _load_segments(P, i, qa, qb)
    gn = 0.0
    for a in range(n):  # forward differences: 2n segment costs, not 4n
        x = P[i, a]
        qa[n + a] = x + fd
        qb[a] = x + fd
        cp = segment_cost_nocount(pw, lw, qa) + segment_cost_nocount(pw, lw, qb)
        qa[n + a] = x
        qb[a] = x
        g[a] = (cp - c0) / fd
        gn += g[a] * g[a]
    return np.sqrt(gn)


@njit(cache=True, _nrt=False)  # called, without reference counts: 4-11 % faster than inlined
def _trial_point(P, i, step, g, gn, lo, hi, pw, lw, qa, qb, out):  # pragma: no cover - compiled
    """P[i] moved by ``step`` against the unit gradient g / gn, clipped to the bounds, into out (n,);
    returns the exact costs of its two segments there (qa, qb as :func:`_point_gradient` left them)."""
    n = P.shape[1]
    for a in range(n):
        x = P[i, a] - step * g[a] / gn if gn > 0 else P[i, a]
        x = min(max(x, lo[a]), hi[a])
        out[a] = x
        qa[n + a] = x
        qb[a] = x
    ca = segment_cost_nocount(pw, lw, qa)
    cb = segment_cost_nocount(pw, lw, qb)
    for a in range(n):
        qa[n + a] = P[i, a]
        qb[a] = P[i, a]
    return ca, cb


@njit(cache=True, inline="always")
def _point_trials(P, i, lo, hi, steps, pw, lw, fd, qa, qb, g, trial, better):  # pragma: no cover - compiled
    """Point P[i]'s trial moves (steps along minus the finite-difference gradient of the exact cost of its
    two segments, clipped to the bounds) into trial (s, n), and which lower that cost into better (s,);
    qa, qb (2n,), g (n,) work arrays."""
    _load_segments(P, i, qa, qb)
    c0 = segment_cost_nocount(pw, lw, qa) + segment_cost_nocount(pw, lw, qb)
    gn = _point_gradient(P, i, pw, lw, fd, c0, qa, qb, g)
    for s in range(steps.shape[0]):
        ca, cb = _trial_point(P, i, steps[s], g, gn, lo, hi, pw, lw, qa, qb, trial[s])
        better[s] = gn > 0 and ca + cb < c0


@njit(cache=True, nogil=True)
def _relax_trials(P, idx, lo, hi, steps, pw, lw, fd, trial, better):  # pragma: no cover - compiled
    """:func:`_point_trials` of each point P[idx[r]] into trial[r] (s, n) and better[r] (s,)."""
    n = P.shape[1]
    qa = np.empty(2 * n)
    qb = np.empty(2 * n)
    g = np.empty(n)
    for r in range(idx.shape[0]):
        _point_trials(P, idx[r], lo, hi, steps, pw, lw, fd, qa, qb, g, trial[r], better[r])


@njit(cache=True, nogil=True)
def _relax_compiled(P, free, lo, hi, steps, pw, lw, fd, rounds, c, kabs, tol_m, tol_nm):  # pragma: no cover
    """:func:`relax_path`'s rounds in one compiled loop, for a problem whose certified check is the stock
    compiled one (:class:`planners.problem.motion.ValidityData` ``compiled``, its ``consts`` c); moves P
    in place, returns the moves kept.

    The same moves, bit for bit, as the batched rounds: a half-round's points share no segment, so a
    point's trials read nothing another point of its parity moves, and taking each point's move at once
    equals taking them all at the end; a step's cost is computed only when the longer ones failed (the
    kept step is the first that lowers the cost and is valid either way), and the cost of the point's
    two segments comes from the segment costs kept beside the path (the same floats); each segment's
    verdict is :func:`certify_from_ends` of the margins of its ends, those of the path's points kept
    beside it (a moved point takes its trial's).
    """
    k, tau_max, lengths, circles, boxes, floors, radius = c
    m, n = P.shape
    ns = steps.shape[0]
    TM = np.empty((m, n))
    CM = np.empty((m, n))
    OK = np.empty(m, np.uint8)
    margin_rows(c, P, TM, CM, OK)
    wa = np.empty(2 * n)
    wb = np.empty(2 * n)
    g = np.empty(n)
    segc = np.empty(m - 1)  # the exact cost of every segment, kept up to date
    for i in range(m - 1):
        for a in range(n):
            wa[a] = P[i, a]
            wa[n + a] = P[i + 1, a]
        segc[i] = segment_cost_nocount(pw, lw, wa)
    qt = np.empty(n)  # the trial point, its neighbours, and the trial's margins
    pa = np.empty(n)
    pb = np.empty(n)
    ttm = np.empty(n)
    tcm = np.empty(n)
    TT = np.empty((1, n))
    CT = np.empty((1, n))
    V, S, ST, pos, q, tm, cm = certify_scratch(n)
    w = np.empty(1)
    stale = free.copy()
    kept = 0
    for _ in range(rounds):
        moved_round = 0
        for parity in range(2):
            for i in range(2 - parity, m - 1, 2):  # even points, then odd ones
                if not stale[i]:
                    continue
                stale[i] = False
                c0 = segc[i - 1] + segc[i]
                gn = _point_gradient(P, i, pw, lw, fd, c0, wa, wb, g)
                if not gn > 0:
                    continue
                for a in range(n):
                    pa[a] = P[i - 1, a]
                    pb[a] = P[i + 1, a]
                for s in range(ns):  # the longest step that lowers the cost and keeps both segments valid
                    ca, cb = _trial_point(P, i, steps[s], g, gn, lo, hi, pw, lw, wa, wb, qt)
                    if not ca + cb < c0:
                        continue
                    ok = stock_margins(k, tau_max, lengths, circles, boxes, floors, radius, qt, pos, ttm, tcm)
                    for a in range(n):
                        TT[0, a] = ttm[a]
                        CT[0, a] = tcm[a]
                    if certify_from_ends(k, tau_max, lengths, circles, boxes, floors, radius, kabs, lo, hi, pa, qt,
                                         TM, CM, i - 1, OK[i - 1] != 0, TT, CT, 0, ok, tol_m, tol_nm, w,
                                         V, S, ST, pos, q, tm, cm) != VALID:
                        continue
                    if certify_from_ends(k, tau_max, lengths, circles, boxes, floors, radius, kabs, lo, hi, qt, pb,
                                         TT, CT, 0, ok, TM, CM, i + 1, OK[i + 1] != 0, tol_m, tol_nm, w,
                                         V, S, ST, pos, q, tm, cm) != VALID:
                        continue
                    for a in range(n):
                        P[i, a] = qt[a]
                        TM[i, a] = ttm[a]
                        CM[i, a] = tcm[a]
                    OK[i] = 1 if ok else 0
                    segc[i - 1] = ca
                    segc[i] = cb
                    stale[i - 1] = free[i - 1]
                    stale[i] = True
                    stale[i + 1] = free[i + 1]
                    moved_round += 1
                    break
        kept += moved_round
        if moved_round == 0:
            break
    return kept


def warmup() -> None:
    """Compile (or load from numba's cache) the relaxation's kernels, for n = 2 and 3."""
    from dynamics.arm import PlanarArm

    for n in (2, 3):
        P = np.zeros((3, n))
        P[2] = 0.1
        _relax_trials(P, np.array([1], dtype=np.int64), np.full(n, -2.0), np.full(n, 2.0), np.array([0.1, 0.01]),
                      np.eye(n), 0.0, FD_STEP_RAD, np.empty((1, 2, n)), np.zeros((1, 2), dtype=np.bool_))
        p = Problem(arm=PlanarArm([0.5] * n, [1.0] * n), q_min=np.full(n, -2.0), q_max=np.full(n, 2.0),
                    tau_max=np.full(n, 1e3), start=P[0], goal=P[2])
        relax_path(p, P, 0.01, rounds=1)
