"""The certified motion check, and the one compiled validity of a configuration.

Everything that decides validity calls the compiled code here: ``Problem.is_valid``,
``collision_free``, ``link_clearances``, ``motion_valid`` and ``path_valid`` (batched), and the
scalar callbacks OMPL calls (:mod:`planners.sampling.ompl_callbacks`), so that there is one copy
of each formula: the static torques are :func:`dynamics._kernels.static_torques_row` (a row of
:func:`dynamics._kernels.static_torques_kernel`, bit for bit), the
link positions :func:`dynamics._kernels.joint_positions_kernel`, the distances the kernels
of :mod:`planners.problem.obstacles`.

**Verdicts.** :func:`certify_motion` answers, for the straight joint-space motion
q(s) = q_a + s (q_b - q_a), s in [0, 1]:

* ``VALID``: certified: every configuration of the continuous segment is inside the joint
  bounds, holds its static torques within the limits and keeps every thickened link off every
  obstacle (by the bound below, not by samples);
* ``INVALID``: a witness s whose configuration is invalid (``Problem.is_valid`` is False there);
* ``BELOW_TOLERANCE``: conservatively invalid: the segment could not be certified with
  sub-segments so short that no link point moves more than ``TOL_M`` = 1e-6 m (1 µm) and no
  static torque changes by more than ``TOL_NM`` = 1e-6 N·m over one of them. The failing
  sub-segment then has c(s0) + c(s1) <= D <= TOL_M (or the torque analogue), so its witness end
  lies within TOL_M / 2 of touching an obstacle (or TOL_NM / 2 of a torque limit). Conversely a
  motion whose every configuration keeps its links more than TOL_M / 2 clear and its torques
  more than TOL_NM / 2 inside the limits is always certified (at sub-segments with D <= TOL_M
  both ends' clearances sum to more than D). Tested against an independent oracle.

**The bound.** Let phi_j = q_1 + ... + q_j be the absolute angle of link j. Along a
sub-segment [s0, s1] of width w each phi_j moves linearly by w dphi_j, with
dphi_j = |sum_{l <= j} (q_b - q_a)_l|.

* Torques. tau_i(q) = sum_{j >= i} k_j cos phi_j (ERRATA sec. 4), so
  |d tau_i / ds| <= sum_{j >= i} |k_j| dphi_j and over the sub-segment tau_i changes by at most
  B_i = w sum_{j >= i} |k_j| dphi_j. The margin m_i = tau_max_i - |tau_i| is then bounded below by
  two lines, m_i(s) >= m_i(s0) - (s - s0) B_i / w and m_i(s) >= m_i(s1) - (s1 - s) B_i / w; the
  larger of the two is smallest where they cross, at (m_i(s0) + m_i(s1) - B_i) / 2. So
  m_i(s0) + m_i(s1) > B_i proves |tau_i| < tau_max_i on the whole sub-segment. Second order:
  along the sub-segment, in its own parameter, |d^2 tau_i / dt^2| <= 8 C_i with
  C_i = w^2 sum_{j >= i} |k_j| dphi_j^2 / 8, and a function that far from linear lies at most C_i
  below the chord between its ends; both tau_max_i - tau_i and tau_max_i + tau_i are such functions
  and at least min(m_i(s0), m_i(s1)) at the ends, so min(m_i(s0), m_i(s1)) > C_i also proves it.
  The joint passes when either test does: the first order certifies short segments with large
  margins, the second long ones whose margins are small but positive (C_i shrinks as w^2, B_i as w:
  on the 98-direction lattice at 2 deg it certified 80-90 % of the edges the first order left).
* Collisions. A point of link l is p = sum_{l' < l} L_l' u(phi_l') + t L_l u(phi_l), t in [0, 1],
  with u(phi) = (cos phi, sin phi), |du/dphi| = 1; it moves by at most
  D_l = w sum_{l' <= l} L_l' dphi_l' over the sub-segment. The distance from a set of points
  to an obstacle is 1-Lipschitz in every point (it changes by at most the largest displacement),
  and the kernels' clearances c_l (segment distance minus link radius) are exact when apart, so
  c_l(s) >= c_l(s0) - (s - s0) D_l / w and >= c_l(s1) - (s1 - s) D_l / w, and
  c_l(s0) + c_l(s1) > D_l proves link l clear on the whole sub-segment.
* Joint bounds. The joint box is convex: a segment whose ends are inside stays inside.

**Subdivision.** If every joint and link passes its test on [0, 1] the motion is certified.
Otherwise the midpoint is evaluated: invalid there ends the check with that witness; else both
halves are checked the same way (depth first). A sub-segment whose failing tests all have
bounds below the tolerances is not split further (``BELOW_TOLERANCE``). Rounding: B and D are
inflated by a relative 1e-9, and each end's margins lowered by 1e-12 m (clearances) and
1e-12 (1 + sum |k_j|) N·m (torques), far above the float64 error of the kernels (about 1e-15
relative), so rounding cannot certify an invalid segment.

A problem whose obstacles include kinds other than circle, box and floor runs the same
subdivision (:func:`certify_motion_py`, the uncompiled source of the compiled function) in
Python, with the obstacles' own ``segment_distance``; the certificate then assumes that
method returns the exact signed distance, or a lower bound of it.

:func:`sampled_motion_valid_reference` is the old sampled check (1 degree, inf-norm). It is
**not a validity check**: it is kept only as the reference that ``liftbench perf`` measures the
certified check against.
"""

from __future__ import annotations

import math
import types
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from numba import njit

from dynamics._kernels import joint_positions_into, joint_positions_kernel, static_torques_row
from planners.problem.obstacles import (
    box_segment_distance,
    circle_segment_distance,
    floor_segment_distance,
    pack_obstacles,
)

VALID, INVALID, BELOW_TOLERANCE = 1, 0, -1
VERDICTS = {VALID: "valid", INVALID: "invalid", BELOW_TOLERANCE: "below_tolerance"}
#: certification tolerance on link-point movement per sub-segment, m (1 µm)
TOL_M = 1e-6
#: certification tolerance on the static torque change per sub-segment, N·m
TOL_NM = 1e-6
BOUND_TOL_RAD = 1e-12  # as Problem.in_bounds
_STACK = 64  # sub-segments pending at once; a width of 2^-62 is far below any tolerance
_EPS_M = 1e-12
_REL = 1e-9


# ----------------------------------------------------------------------------- one configuration
#
# The check evaluates configurations and segments by the million, so what a call costs beyond its
# arithmetic matters. Two costs were most of it, both reference counting of arrays, each count an
# atomic add: numba counts an array taken out of a tuple, and every array argument of a compiled
# function at its entry and exit (and of an inlined one around it), and LLVM removes those counts
# only in simple code. So a stock problem's constants travel as the tuple c = (k, tau_max, lengths,
# circles, boxes, floors, link_radius) (:class:`ValidityData`) only to the batch kernels, which take
# it apart once and pass the seven as arguments; the work arrays are arguments too; and the
# per-configuration and per-segment functions (:func:`link_clearance`, :func:`stock_margins`, the
# subdivision, :func:`certify_from_ends`) are compiled without reference counting (numba's
# ``_nrt=False``: they allocate nothing, return no array, and their callers hold every array they
# are given). Measured, interleaved in one process, the same verdicts and witnesses: the margins of a
# two-link configuration 185 ns (the tuple read per call) -> 109 ns (arguments) -> 33 ns (no counts);
# a certified motion on two-link 1250 -> 700 -> 150 ns, on shelf (obstacles) 2040 -> 1020 -> 500 ns.


@njit(cache=True, _nrt=False)
def link_clearance(circles, boxes, floors, radius, pos, r, l, depth):  # pragma: no cover - compiled
    """Clearance of link l (row r of joint positions ``pos`` (m, n+1, 2)): min distance - link radius, m."""
    ax, ay, bx, by = pos[r, l, 0], pos[r, l, 1], pos[r, l + 1, 0], pos[r, l + 1, 1]
    d = np.inf
    for i in range(circles.shape[0]):
        d = min(d, circle_segment_distance(circles[i, 0], circles[i, 1], circles[i, 2], ax, ay, bx, by))
    for i in range(boxes.shape[0]):
        d = min(d, box_segment_distance(boxes[i, 0], boxes[i, 1], boxes[i, 2], boxes[i, 3], ax, ay, bx, by, depth))
    for i in range(floors.shape[0]):
        d = min(d, floor_segment_distance(floors[i], ay, by))
    return d - radius


@njit(cache=True, _nrt=False)
def stock_margins(k, tau_max, lengths, circles, boxes, floors, radius, q, pos, tm, cm):  # pragma: no cover
    """Torque margins tm (n,) = tau_max - |tau|, N·m, and link clearances cm (n,), m, of one q (n,).

    The first seven arguments are the constants of :class:`ValidityData` (``consts``, unpacked);
    ``pos`` a (1, n+1, 2) work array. Returns whether q is valid apart from its joint bounds
    (every |tau_j| <= tau_max_j and every clearance > 0, the rule of ``Problem.valid_from``).
    """
    n = q.shape[0]
    static_torques_row(q, k, tm)
    ok = True
    for i in range(n):
        tm[i] = tau_max[i] - abs(tm[i])
        ok &= tm[i] >= 0.0
    if circles.shape[0] + boxes.shape[0] + floors.shape[0] == 0:
        for i in range(n):
            cm[i] = np.inf
    else:
        joint_positions_into(q.reshape((1, n)), lengths, pos)
        for i in range(n):
            cm[i] = link_clearance(circles, boxes, floors, radius, pos, 0, i, False)
            ok &= cm[i] > 0.0
    return ok


@njit(cache=True, nogil=True)
def clearance_rows(c, Q, depth, out):  # pragma: no cover - compiled
    """Link clearances (m, n) of the configurations Q (m, n), m; ``depth``: boxes' penetration depth."""
    _, _, lengths, circles, boxes, floors, radius = c
    m, n = Q.shape
    pos = np.empty((m, n + 1, 2))
    joint_positions_kernel(Q, lengths, pos)
    for r in range(m):
        for i in range(n):
            out[r, i] = link_clearance(circles, boxes, floors, radius, pos, r, i, depth)
    return out


def _in_bounds(lo, hi, q):
    for j in range(q.shape[0]):
        if not (q[j] >= lo[j] - BOUND_TOL_RAD and q[j] <= hi[j] + BOUND_TOL_RAD):
            return False
    return True


in_bounds_nb = njit(cache=True)(_in_bounds)


@njit(cache=True, _nrt=False, inline="always")
def ends_in_bounds(lo, hi, qa, qb, witness):  # pragma: no cover - compiled
    """Whether both ends of the motion qa -> qb are inside the joint bounds; the first check of the
    certified motion check (witness[0] = 0 or 1: the end outside, else 0)."""
    witness[0] = 0.0
    if not in_bounds_nb(lo, hi, qa):
        return False
    if not in_bounds_nb(lo, hi, qb):
        witness[0] = 1.0
        return False
    return True


@njit(cache=True, inline="always")
def valid_row(lo, hi, tau_max, Q, TAU, CLEAR, r, has_clear):  # pragma: no cover - compiled
    """The rule of ``Problem.valid_from`` for row r of the configurations Q (m, n), their static
    torques TAU (m, n) and link clearances CLEAR (m, n) (read only when ``has_clear``): inside the
    joint bounds, every |tau_j| <= tau_max_j and every clearance > 0 (nan fails every test).
    (One accumulated flag, no early return: numba compiled the early-return form of this inlined
    function 25x slower.)"""
    ok = True
    for j in range(Q.shape[1]):
        ok &= (Q[r, j] >= lo[j] - BOUND_TOL_RAD) & (Q[r, j] <= hi[j] + BOUND_TOL_RAD) & (abs(TAU[r, j]) <= tau_max[j])
        if has_clear:
            ok &= CLEAR[r, j] > 0.0
    return ok


@njit(cache=True, nogil=True)
def valid_rows(lo, hi, tau_max, Q, TAU, CLEAR, has_clear, out):  # pragma: no cover - compiled
    """:func:`valid_row` of every row of Q, TAU, CLEAR (m, n) into out (m,) bool."""
    for r in range(Q.shape[0]):
        out[r] = valid_row(lo, hi, tau_max, Q, TAU, CLEAR, r, has_clear)
    return out


# ----------------------------------------------------------------------------- the certified motion


def certify_motion_py(c, kabs, lengths, lo, hi, qa, qb, tol_m, tol_nm, witness):
    """The certified check of the motion qa -> qb ((n,) each, rad); see the module docstring.

    Configurations are evaluated by the global ``_margins(k, tau_max, lengths, circles, boxes,
    floors, radius, q, pos, tm, cm) -> bool`` (the constants ``c`` unpacked), which fills the torque
    margins tm (N·m) and link clearances cm (m) of q: :func:`stock_margins` in the compiled
    :func:`certify_motion`; a problem's Python function in :func:`python_certifier`'s copy of this
    same code. (A global, not an argument: numba cannot cache functions that take functions as
    arguments.)

    Args:
        c: the constants ``_margins`` reads (:class:`ValidityData` ``consts``); kabs: |k_j| (n,), N·m;
        lengths: L_j (n,), m; lo, hi: joint bounds (n,), rad; tol_m, tol_nm: the tolerances, m and N·m.
        witness: (1,) array; receives the witness parameter s in [0, 1] (INVALID, BELOW_TOLERANCE).

    Returns:
        VALID, INVALID or BELOW_TOLERANCE.
    """
    k, tau_max, _, circles, boxes, floors, radius = c
    V, S, ST, pos, q, tm, cm = _scratch(qa.shape[0])
    return _certify_with(k, tau_max, lengths, circles, boxes, floors, radius, kabs, lo, hi, qa, qb, tol_m, tol_nm,
                         witness, V, S, ST, pos, q, tm, cm)


def _scratch_py(n):
    """The work arrays of :func:`_certify_with` for n joints (one set serves any number of motions): V (4, n)
    the motion's dq and bounds B, C, D per joint; S (STACK, 2) the pending sub-segments [s0, s1]; ST
    (4, STACK, n) their ends' torque margins and clearances (s0: rows 0, 1; s1: rows 2, 3); pos
    (1, n+1, 2); q, tm, cm (n,) a configuration and its margins."""
    return (np.empty((4, n)), np.empty((_STACK, 2)), np.empty((4, _STACK, n)), np.empty((1, n + 1, 2)), np.empty(n),
            np.empty(n), np.empty(n))


def _certify_with_py(k, tau_max, lengths, circles, boxes, floors, radius, kabs, lo, hi, qa, qb, tol_m, tol_nm,
                     witness, V, S, ST, pos, q, tm, cm):
    """:func:`certify_motion_py` with the constants unpacked and its work arrays given (from
    :func:`_scratch_py`): the ends."""
    n = qa.shape[0]
    if not ends_in_bounds(lo, hi, qa, qb, witness):
        return INVALID
    for j in range(n):
        q[j] = qa[j]
    if not _margins(k, tau_max, lengths, circles, boxes, floors, radius, q, pos, tm, cm):
        return INVALID
    for j in range(n):
        ST[0, 0, j] = tm[j]
        ST[1, 0, j] = cm[j]
        q[j] = qb[j]
    if not _margins(k, tau_max, lengths, circles, boxes, floors, radius, q, pos, tm, cm):
        witness[0] = 1.0
        return INVALID
    for j in range(n):
        ST[2, 0, j] = tm[j]
        ST[3, 0, j] = cm[j]
    return _bisect(k, tau_max, lengths, circles, boxes, floors, radius, kabs, qa, qb, tol_m, tol_nm, witness,
                   V, S, ST, pos, q, tm, cm)


def _bisect_py(k, tau_max, lengths, circles, boxes, floors, radius, kabs, qa, qb, tol_m, tol_nm, witness,
               V, S, ST, pos, q, tm, cm):
    """The subdivision of the motion qa -> qb whose ends are valid, their margins in slot 0 of the stack ST
    (torque margins and clearances of qa in ST[0, 0], ST[1, 0], of qb in ST[2, 0], ST[3, 0]); returns VALID
    or BELOW_TOLERANCE, or INVALID at a midpoint."""
    n = qa.shape[0]
    phi = 0.0
    reach = 0.0
    for j in range(n):
        V[0, j] = qb[j] - qa[j]  # dq
        phi += V[0, j]
        reach += lengths[j] * abs(phi)
        V[3, j] = reach * (1.0 + _REL)  # D
        V[1, j] = abs(phi)  # B: dphi_j for now
    eps_t = 1e-12
    acc = 0.0
    acc2 = 0.0
    for j in range(n - 1, -1, -1):
        acc += kabs[j] * V[1, j]
        acc2 += kabs[j] * (V[1, j] * V[1, j])
        eps_t += 1e-12 * kabs[j]
        V[1, j] = acc * (1.0 + _REL)  # B
        V[2, j] = 0.125 * acc2 * (1.0 + _REL)  # C
    S[0, 0] = 0.0
    S[0, 1] = 1.0
    sp = 1
    while sp > 0:
        sp -= 1
        s0 = S[sp, 0]
        s1 = S[sp, 1]
        w = s1 - s0
        fail = False
        split = False
        worst = np.inf
        worst_s = s0
        for i in range(n):
            bound = V[1, i] * w
            ta, tb = ST[0, sp, i], ST[2, sp, i]
            if ta + tb - 2.0 * eps_t <= bound and min(ta, tb) - eps_t <= V[2, i] * w * w:
                fail = True
                if bound > tol_nm:
                    split = True
                if ta < worst:
                    worst, worst_s = ta, s0
                if tb < worst:
                    worst, worst_s = tb, s1
        for i in range(n):
            bound = V[3, i] * w
            ca, cb = ST[1, sp, i], ST[3, sp, i]
            if ca + cb - 2.0 * _EPS_M <= bound:
                fail = True
                if bound > tol_m:
                    split = True
                if ca < worst:
                    worst, worst_s = ca, s0
                if cb < worst:
                    worst, worst_s = cb, s1
        if not fail:
            continue
        if not split or sp + 2 > _STACK:
            witness[0] = worst_s
            return BELOW_TOLERANCE
        sm = 0.5 * (s0 + s1)
        for j in range(n):
            q[j] = qa[j] + sm * V[0, j]
        if not _margins(k, tau_max, lengths, circles, boxes, floors, radius, q, pos, tm, cm):
            witness[0] = sm
            return INVALID
        # left half [s0, sm] goes on top (checked next), right half [sm, s1] below it
        S[sp + 1, 0] = s0
        S[sp + 1, 1] = sm
        S[sp, 0] = sm
        for j in range(n):
            ST[0, sp + 1, j] = ST[0, sp, j]
            ST[1, sp + 1, j] = ST[1, sp, j]
            ST[2, sp + 1, j] = tm[j]
            ST[3, sp + 1, j] = cm[j]
            ST[0, sp, j] = tm[j]
            ST[1, sp, j] = cm[j]
        sp += 2
    return VALID


_margins = stock_margins
_scratch = njit(cache=True)(_scratch_py)
certify_scratch = _scratch  # the work arrays of the compiled check, for kernels that call it (one set per thread)
_bisect = njit(cache=True, _nrt=False)(_bisect_py)
_certify_with = njit(cache=True, _nrt=False)(_certify_with_py)
certify_motion = njit(cache=True)(certify_motion_py)


def python_certifier(margins: Callable) -> Callable:
    """:func:`certify_motion_py` (the same code objects) run in Python with ``margins`` as ``_margins``."""
    g = {**globals(), "_margins": margins, "_scratch": _scratch_py}
    g["_bisect"] = types.FunctionType(_bisect_py.__code__, g, "_bisect_py")
    g["_certify_with"] = types.FunctionType(_certify_with_py.__code__, g, "_certify_with_py")
    return types.FunctionType(certify_motion_py.__code__, g, "certify_motion_py")


@njit(cache=True, nogil=True)
def motion_rows(c, kabs, lengths, lo, hi, QA, QB, tol_m, tol_nm, verdict, witness):  # pragma: no cover
    """:func:`certify_motion` for each row of QA, QB (m, n); writes verdict (m,) int8 and witness s (m,).

    Releases the GIL (a lattice build checks its pending edges on one thread per core). One set of
    work arrays serves every row (allocating them per motion took 9 % of the check on shelf's lattice)."""
    k, tau_max, _, circles, boxes, floors, radius = c
    m, n = QA.shape
    w = np.empty(1)
    qa = np.empty(n)
    qb = np.empty(n)
    V, S, ST, pos, q, tm, cm = _scratch(n)
    for r in range(m):
        for j in range(n):
            qa[j] = QA[r, j]
            qb[j] = QB[r, j]
        verdict[r] = _certify_with(k, tau_max, lengths, circles, boxes, floors, radius, kabs, lo, hi, qa, qb, tol_m,
                                   tol_nm, w, V, S, ST, pos, q, tm, cm)
        witness[r] = w[0]


@njit(cache=True, _nrt=False)
def certify_from_ends(k, tau_max, lengths, circles, boxes, floors, radius, kabs, lo, hi, qa, qb, TMA, CMA, ra, oka,
                      TMB, CMB, rb, okb, tol_m, tol_nm, w, V, S, ST, pos, q, tm, cm):  # pragma: no cover - compiled
    """:func:`certify_motion` of qa -> qb ((n,) each) whose ends' margins are known: rows ra of TMA, CMA
    ((., n) torque margins and clearances) are qa's, ``oka`` whether it is valid apart from its bounds
    (:func:`stock_margins`'s verdict and outputs); rows rb of TMB, CMB and ``okb`` qb's. The rest as
    :func:`_certify_with`. The same verdict and witness (into w (1,)), bit for bit, as computing the
    ends again."""
    n = qa.shape[0]
    # in the order of _certify_with: both ends' bounds, then the ends' validity
    if not ends_in_bounds(lo, hi, qa, qb, w):
        return INVALID
    if not oka:
        return INVALID
    if not okb:
        w[0] = 1.0
        return INVALID
    for j in range(n):
        ST[0, 0, j] = TMA[ra, j]
        ST[1, 0, j] = CMA[ra, j]
        ST[2, 0, j] = TMB[rb, j]
        ST[3, 0, j] = CMB[rb, j]
    return _bisect(k, tau_max, lengths, circles, boxes, floors, radius, kabs, qa, qb, tol_m, tol_nm, w,
                   V, S, ST, pos, q, tm, cm)


@njit(cache=True, nogil=True)
def motion_rows_ends(c, kabs, lengths, lo, hi, QA, QB, TM, CM, OK, ia, ib, tol_m, tol_nm, verdict,
                     witness):  # pragma: no cover - compiled
    """:func:`motion_rows` of motions between configurations whose margins are known: row r runs from
    the configuration of margins row ia[r] of TM, CM (torque margins, clearances (k, n)) to that of
    row ib[r]; OK (k,) uint8 says whether each is valid apart from its bounds (:func:`stock_margins`'s
    verdict, whose outputs TM, CM are). The same verdicts and witnesses, bit for bit, as computing the
    ends again (a lattice's edges share their ends: on shelf at 2 deg the ends were 2 of the 5
    configurations a pending edge's check evaluates); see :func:`certify_from_ends`."""
    k, tau_max, _, circles, boxes, floors, radius = c
    m, n = QA.shape
    w = np.empty(1)
    qa = np.empty(n)
    qb = np.empty(n)
    V, S, ST, pos, q, tm, cm = _scratch(n)
    for r in range(m):
        a = ia[r]
        b = ib[r]
        for j in range(n):
            qa[j] = QA[r, j]
            qb[j] = QB[r, j]
        verdict[r] = certify_from_ends(k, tau_max, lengths, circles, boxes, floors, radius, kabs, lo, hi, qa, qb,
                                       TM, CM, a, OK[a] != 0, TM, CM, b, OK[b] != 0, tol_m, tol_nm, w,
                                       V, S, ST, pos, q, tm, cm)
        witness[r] = w[0]


@njit(cache=True, nogil=True)
def margin_rows(c, Q, TM, CM, OK):  # pragma: no cover - compiled
    """:func:`stock_margins` of every row of Q (k, n) into TM, CM (k, n) and OK (k,) uint8."""
    k, tau_max, lengths, circles, boxes, floors, radius = c
    n = Q.shape[1]
    pos = np.empty((1, n + 1, 2))
    q = np.empty(n)
    tm = np.empty(n)
    cm = np.empty(n)
    for r in range(Q.shape[0]):
        for j in range(n):
            q[j] = Q[r, j]
        OK[r] = 1 if stock_margins(k, tau_max, lengths, circles, boxes, floors, radius, q, pos, tm, cm) else 0
        for j in range(n):
            TM[r, j] = tm[j]
            CM[r, j] = cm[j]


@njit(cache=True)
def motion_tuple(c, kabs, lengths, lo, hi, tol_m, tol_nm, q):  # pragma: no cover - compiled
    """OMPL's motion callback: is the motion q[:n] -> q[n:] (a tuple of 2n floats) certified valid?"""
    n = len(q) // 2
    qa = np.empty(n)
    qb = np.empty(n)
    for j in range(n):
        qa[j] = q[j]
        qb[j] = q[n + j]
    w = np.empty(1)
    return certify_motion(c, kabs, lengths, lo, hi, qa, qb, tol_m, tol_nm, w) == VALID


@njit(cache=True)
def state_tuple(c, lo, hi, q):  # pragma: no cover - compiled
    """OMPL's state callback: is the configuration q (a tuple of n floats) valid?"""
    k, tau_max, lengths, circles, boxes, floors, radius = c
    n = len(q)
    x = np.empty(n)
    for j in range(n):
        x[j] = q[j]
    if not in_bounds_nb(lo, hi, x):
        return False
    return stock_margins(k, tau_max, lengths, circles, boxes, floors, radius, x, np.empty((1, n + 1, 2)),
                         np.empty(n), np.empty(n))


# ----------------------------------------------------------------------------- per-problem data


@dataclass(frozen=True)
class ValidityData:
    """The constants of a problem's validity, packed for the compiled kernels.

    Attributes:
        consts: (k (n,) N·m, tau_max (n,) N·m, lengths (n,) m, circles (m, 3), boxes (m, 4),
            floors (m,), link_radius m), the constants :func:`stock_margins` reads (the kernels take
            them apart once per batch: see the comment above :func:`link_clearance`).
        kabs: |k_j|, N·m; lengths: L_j, m; lo, hi: joint bounds, rad.
        others: obstacles of other kinds (checked by their own ``segment_distance``).
        compiled: the certified check runs compiled (False when ``others`` is not empty; then
            ``certify`` is :func:`python_certifier` of the problem's own batched functions).
        tol_m, tol_nm: the certification tolerances, m and N·m.
    """

    consts: tuple
    kabs: np.ndarray
    lengths: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    others: tuple
    compiled: bool
    certify: Callable | None = None
    tol_m: float = TOL_M
    tol_nm: float = TOL_NM

    @classmethod
    def of(cls, problem: Any) -> ValidityData:
        arm = problem.arm
        k = np.ascontiguousarray(arm.gravity_coefficients(), dtype=float)
        lengths = np.ascontiguousarray(arm.lengths, dtype=float)
        circles, boxes, floors, others = pack_obstacles(problem.obstacles)
        consts = (k, np.ascontiguousarray(problem.tau_max, dtype=float), lengths, circles, boxes, floors,
                  float(problem.link_radius_m))
        certify = python_certifier(_python_margins(problem)) if others else None
        return cls(consts, np.abs(k), lengths, np.ascontiguousarray(problem.q_min, dtype=float),
                   np.ascontiguousarray(problem.q_max, dtype=float), others, not others, certify)

    def clearances(self, Q: np.ndarray, depth: bool) -> np.ndarray:
        """Link clearances (m, n), m, of Q (m, n), stock obstacles only (inf without any)."""
        out = np.empty(Q.shape)
        return clearance_rows(self.consts, np.ascontiguousarray(Q, dtype=float), bool(depth), out)

    def motions(self, QA: np.ndarray, QB: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Verdicts (m,) int8 and witness parameters (m,) of the motions QA -> QB ((m, n) each)."""
        QA = np.ascontiguousarray(QA, dtype=float)
        QB = np.ascontiguousarray(QB, dtype=float)
        verdict = np.empty(QA.shape[0], dtype=np.int8)
        witness = np.empty(QA.shape[0])
        if not self.compiled:  # the same code in Python, with the problem's own functions
            w = np.empty(1)
            for r in range(QA.shape[0]):
                verdict[r] = self.certify(self.consts, self.kabs, self.lengths, self.lo, self.hi, QA[r], QB[r],
                                          self.tol_m, self.tol_nm, w)
                witness[r] = w[0]
            return verdict, witness
        motion_rows(self.consts, self.kabs, self.lengths, self.lo, self.hi, QA, QB, self.tol_m, self.tol_nm,
                    verdict, witness)
        return verdict, witness


def _python_margins(problem: Any) -> Callable:
    """``evaluate`` for problems with obstacles of other kinds: the problem's batched functions."""
    tau_max = np.asarray(problem.tau_max, dtype=float)

    def evaluate(k: Any, tau_max_: Any, lengths: Any, circles: Any, boxes: Any, floors: Any, radius: Any,
                 q: np.ndarray, pos: np.ndarray, tm: np.ndarray, cm: np.ndarray) -> bool:
        tm[:] = tau_max - np.abs(problem.arm.static_torques(q))
        cm[:] = problem.link_clearances(q, depth=False) if problem.obstacles else np.inf
        return bool(np.all(tm >= 0.0) and np.all(cm > 0.0))

    return evaluate


def entry_point(dispatcher: Any, *args: Any) -> Callable:
    """The compiled function for the types of ``args``, called without numba's per-call type dispatch.

    Calling the dispatcher costs about twice as much per call as its compiled entry point, and
    OMPL calls the callbacks hundreds of times per iteration.
    """
    try:
        return dispatcher.compile(tuple(numba.typeof(a) for a in args))
    except Exception:  # pragma: no cover - fall back on the dispatcher
        return dispatcher


# ----------------------------------------------------------------------------- the old sampled check


def sampled_motion_valid_reference(problem: Any, qa: np.ndarray, qb: np.ndarray,
                                   resolution_rad: float = math.radians(1.0)) -> np.ndarray:
    """REFERENCE ONLY, NOT A VALIDITY CHECK: the sampled motion check liftbench used before the
    certified one (both ends and points at most ``resolution_rad`` apart, inf-norm, each tested with
    ``problem.is_valid``; a batch is sampled as finely as its longest motion). Sampling can miss a
    corner cut between two samples; ``liftbench perf`` times it as the reference of the certified
    check. (..., n) -> (...).
    """
    qa, qb = np.broadcast_arrays(np.asarray(qa, dtype=float), np.asarray(qb, dtype=float))
    if qa.size == 0:
        return np.ones(qa.shape[:-1], dtype=bool)
    steps = max(int(np.ceil(np.max(np.abs(qb - qa)) / resolution_rad)), 1)
    ok = problem.is_valid(qa) & problem.is_valid(qb)
    for s in range(1, steps):
        ok &= problem.is_valid(qa + s / steps * (qb - qa))
    return ok


def warmup() -> None:
    """Compile the kernels on a tiny input (numba's on-disk cache makes this fast after the first time)."""
    n = 2
    consts = (np.ones(n), np.full(n, 100.0), np.ones(n), np.array([[5.0, 5.0, 0.1]]),
              np.array([[4.0, 4.0, 4.5, 4.5]]), np.array([-5.0]), 0.0)
    consts_free = (np.ones(n), np.full(n, 100.0), np.ones(n), np.zeros((0, 3)), np.zeros((0, 4)),
                   np.zeros(0), 0.0)
    for c in (consts, consts_free):
        Q = np.zeros((2, n))
        clearance_rows(c, Q, True, np.empty((2, n)))
        motion_rows(c, np.ones(n), np.ones(n), -np.ones(n), np.ones(n), Q, Q + 0.1, TOL_M, TOL_NM,
                    np.empty(2, np.int8), np.empty(2))
        TM, CM, OK = np.empty((2, n)), np.empty((2, n)), np.empty(2, np.uint8)
        margin_rows(c, Q, TM, CM, OK)
        ends = np.arange(2, dtype=np.int64)
        motion_rows_ends(c, np.ones(n), np.ones(n), -np.ones(n), np.ones(n), Q, Q + 0.1, TM, CM, OK, ends,
                         ends[::-1].copy(), TOL_M, TOL_NM, np.empty(2, np.int8), np.empty(2))


@njit(cache=True)
def sampled_motion_tuple_reference(c, lo, hi, resolution, q):  # pragma: no cover - compiled
    """REFERENCE ONLY, NOT A VALIDITY CHECK: :func:`sampled_motion_valid_reference` for one motion given
    as OMPL's callbacks give it (a tuple of 2n floats), compiled, so that ``liftbench perf`` can time
    RRT* with the old sampled check against the certified one on equal terms."""
    k, tau_max, lengths, circles, boxes, floors, radius = c
    n = len(q) // 2
    dmax = 0.0
    for j in range(n):
        dmax = max(dmax, abs(q[n + j] - q[j]))
    steps = max(math.ceil(dmax / resolution), 1)
    x = np.empty(n)
    pos = np.empty((1, n + 1, 2))
    tm = np.empty(n)
    cm = np.empty(n)
    for s in range(steps + 1):
        t = s / steps
        for j in range(n):
            x[j] = q[n + j] if s == steps else q[j] + t * (q[n + j] - q[j])
        if not in_bounds_nb(lo, hi, x):
            return False
        if not stock_margins(k, tau_max, lengths, circles, boxes, floors, radius, x, pos, tm, cm):
            return False
    return True
