"""The fast marching method, compiled: scikit-fmm's travel-time scheme, node for node, without its overheads.

``fast_marching`` used ``skfmm.travel_time`` for the value function; on the 2 deg grids (2 M nodes)
it took 1.3-2 s, and the masked-array passes around the call another 0.3-0.5 s. Its C++ finds a
neighbour by recomputing the node's coordinates with a division per axis, twice per lookup, and
builds an empty ``std::set`` per update. This kernel runs the same scheme:

- **Source.** Nodes with phi = 0 are frozen at 0; a node with a neighbour across the zero level
  set of phi is frozen at 1 / sqrt(sum over axes of 1 / d_a^2), d_a = h phi_i / (phi_i - phi_n)
  the linear interpolation's distance (the nearer side per axis), divided by its speed.
- **Update** of a node from its frozen axis neighbours: per axis the neighbour of smaller |T|
  (value1) and, at order 2, the one beyond it (value2) when frozen and not above value1
  (its sign flipped when phi changes sign between them), giving the second-order upwind term
  (4 value1 - value2) / 3 with weight 9/4; the root (-b + sqrt(b^2 - 4ac)) / 2a of the quadratic
  with c reduced by 1 / speed^2. A negative discriminant: at order 2, one axis is dropped at a
  time (recursively, the first least of the roots found); if none solves, "Unreachable voxel"
  (scikit-fmm raises it; here status ``UNREACHABLE``); at order 1, scikit-fmm 2025.6 returns
  -b / 2a (the discriminant taken as 0; found by comparing with it, its source raises instead),
  and so does this kernel. As in scikit-fmm, value2 is kept from the first direction when the
  second direction's value1 is smaller but has no usable second neighbour. Both quirks are kept
  so that scikit-fmm stays the tests' oracle value for value, and the planner's results do not move.
- **March.** Pop the least tentative value (a 4-ary heap whose keys are *set*, not lowered: a
  recomputed value replaces the old one), freeze it and every entry of exactly the same value,
  then update their non-frozen axis neighbours (and, at order 2, the narrow node two steps away
  behind a frozen one). A computed value of exactly 0 is not stored. With ``narrow`` > 0 the
  march stops at the first popped value above it (that node stays unfrozen); with ``watch``
  nodes, once all of them are frozen.

Arithmetic is written in scikit-fmm's order of operations (``pow(x, 2)`` is the correctly
rounded x * x), so the values agree with it to the last bit (``tests/test_fmm_kernel.py``:
random grids and the planner's own); ties are frozen together, so the heap's tie order cannot
change them.

Layout: every array is flat in C order over a *padded* grid, two layers of masked nodes around
it, so a neighbour and the one beyond it are index offsets, with no bounds to check and no
coordinates to compute. State per node: phi, speed (1 / speed^2 once the source is frozen), T
(8 B each), one flag byte (state, phi's sign, watched), the heap back pointer (4 B) and a heap
entry (12 B). The march is bound by instructions and registers more than by memory (per frozen
node about the same time at 6 deg, 70 k nodes, as at 2 deg, 1.5 M). What paid, measured one at
a time, then together (thesis-lift, heavy-lift, shelf at 2 deg, 1.1-1.5 M frozen nodes,
interleaved, best of 7: 2.1-2.5x, e.g. heavy-lift 0.92 s -> 0.37 s): a hot loop small enough for
the registers, which was most of it: the 3-D update inlined with the strides in registers, more
dimensions' update a call (inlining both: 0.56 s, this: 0.35 s; 1-D and 2-D grids run the 3-D
update with the missing strides 0, the same floats: two-link's 2 deg march 2.4 -> 1.4 ms), no
unused arguments;
1 / speed^2 once per node; the sign and watch mark in the flag byte (one line per neighbour, not
three); the tie group's buffer allocated once; unsigned indices (no wraparound). What did not: a
bottom-up or branchless heap pop (5-15 % slower), a binary heap (12 % slower), the strides as a
tuple (slower), the rare raise of a key as a call (30 % slower: the loop's code layout is fragile,
so every change here is measured), software prefetch of the neighbours (2-7 %, not worth an LLVM
intrinsic), the heap's sifts called instead of inlined, with or without reference counting (29 %
slower; the search kernel's sifts measured the other way). On thesis-lift's whole 2 deg grid
(2.1 M nodes, no early stop), best of 4: scikit-fmm 1.68 s, this kernel 0.51 s.
Passes over the whole grid: four, not nine (numpy's fills counted): the padded arrays written once, padding
included; 1 / speed^2 in the pass that freezes the source's borders; the first narrow band found from the
source's frozen nodes; at the end only the band's tentative values reset to inf (t starts at inf: a
node's t is read only once it is frozen) and the flags' sign bits cleared. heavy-lift's 2 deg grid, the
set-up alone (a front stopped at once), interleaved, best of 6: 65 ms -> 50 ms; the whole 2 deg plan,
interleaved in one process, geometric mean of 10-16 rounds: 1.00-1.13x on the four scenes (the march
itself unchanged).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from planners.grid.lattice import step_coords

FAR, NARROW, FROZEN, MASK = 0, 1, 2, 3
# One byte per node: the state above in bits 0-1, phi's sign in bits 2-3 (the march reads phi only
# for its sign, in the second-order term's flip), bit 4 a watched node; one line of memory, not three.
STATE, PHI_POS, PHI_NEG, SIGNS, WATCHED = 3, 4, 8, 12, 16
# Indices are cast to unsigned for array access: every index is >= 0 on the padded grid, and numba
# then leaves out its negative-index wraparound (measured: the march 10 % faster).
U = np.uint64
MAX_DOUBLE = np.finfo(np.float64).max
EPS = np.finfo(np.float64).eps
PAD = 2  # mask layers on every side of the padded grid: a neighbour and the one beyond it are always inside
# return codes
OK, NO_SOURCE, UNREACHABLE, NEGATIVE_DISC = 0, 1, 2, 3
STATUS_TEXT = {
    OK: "",
    NO_SOURCE: "the zero level set of phi crosses no valid node",
    UNREACHABLE: "Unreachable voxel",
    NEGATIVE_DISC: "Negative discriminant in time marcher quadratic.",
}
_AA = 9.0 / 4.0
_ONE_THIRD = 1.0 / 3.0


# The heap: 4-ary like the search kernel's, but ordered by key alone. The search kernel's sift orders
# by (key, node) for reproducible ties; the march freezes a tie group together, so it needs no tie
# order, and reusing that sift cost 25-30 % of the march (2.1 M nodes, interleaved, best of 5).
@njit(cache=True, inline="always")
def _sift_up(hk, hv, pos, i, k, v):
    """Move the hole at i up until key k (node v) fits, then place it there."""
    while i > 0:
        p = (i - 1) >> 2
        if hk[U(p)] <= k:
            break
        hk[U(i)], hv[U(i)] = hk[U(p)], hv[U(p)]
        pos[U(hv[U(i)])] = i
        i = p
    hk[U(i)], hv[U(i)] = k, v
    pos[U(v)] = i


@njit(cache=True, inline="always")
def _sift_down(hk, hv, pos, i, size, k, v):
    """Move the hole at i down until key k (node v) fits, then place it there."""
    while True:
        c = 4 * i + 1
        if c >= size:
            break
        m = c
        km = hk[U(c)]
        e = min(c + 4, size)
        for q in range(c + 1, e):
            if hk[U(q)] < km:
                m, km = q, hk[U(q)]
        if km >= k:
            break
        hk[U(i)], hv[U(i)] = km, hv[U(m)]
        pos[U(hv[U(i)])] = i
        i = m
    hk[U(i)], hv[U(i)] = k, v
    pos[U(v)] = i


@njit(cache=True, inline="always")
def _set_key(hk, hv, pos, i, key, size):
    """Set entry i's key (up or down: scikit-fmm's heap replaces a recomputed value)."""
    old = hk[U(i)]
    if key < old:
        _sift_up(hk, hv, pos, i, key, hv[U(i)])
    elif key > old:
        _sift_down(hk, hv, pos, i, size, key, hv[U(i)])


@njit(cache=True, error_model="numpy", inline="always")
def _axis(i, s, order, t, flag, a, b, c, idx2):
    """Axis of stride s's terms of node i's quadratic, added to (a, b, c): its frozen neighbour of
    smaller |T| (value1) and, at order 2, the one beyond it (value2). (Padded grid: two mask
    layers, no bounds to check.)"""
    v1 = MAX_DOUBLE
    v2 = MAX_DOUBLE
    for jj in range(2):
        off = s if jj else -s
        na = i + off
        fa = flag[U(na)]
        if fa & STATE != FROZEN:
            continue
        if abs(t[U(na)]) < abs(v1):
            v1 = t[U(na)]
            if order == 2:
                na2 = na + off
                f2 = flag[U(na2)]
                if f2 & STATE == FROZEN and ((t[U(na2)] <= v1 and v1 >= 0) or (t[U(na2)] >= v1 and v1 <= 0)):
                    v2 = t[U(na2)]
                    if (f2 ^ fa) & SIGNS == SIGNS or (f2 ^ flag[U(i)]) & SIGNS == SIGNS:  # phi's signs opposite
                        v2 = -v2
    if v2 < MAX_DOUBLE:
        tp = _ONE_THIRD * (4 * v1 - v2)
        a += idx2 * _AA
        b -= idx2 * 2 * _AA * tp
        c += idx2 * _AA * (tp * tp)
    elif v1 < MAX_DOUBLE:
        a += idx2
        b -= idx2 * 2 * v1
        c += idx2 * (v1 * v1)
    return a, b, c


@njit(cache=True, error_model="numpy", inline="always")
def _root(i, order, speed, a, b, c):
    """The quadratic's root; for a negative discriminant, -b / 2a at order 1 and nan at order 2."""
    c -= speed[U(i)]  # 1 / speed^2, precomputed by the march
    det = b * b - 4 * a * c
    if det >= 0:
        return (-b + np.sqrt(det)) / 2.0 / a
    if order == 1:
        return (-b + 0.0) / 2.0 / a  # what scikit-fmm's order 1 returns: the discriminant taken as 0
    return np.nan


@njit(cache=True, error_model="numpy", inline="always")
def _solve(i, avoid, order, speed, t, flag, shift, idx2):
    """The root of node i's quadratic from its frozen neighbours on the axes not in the bit mask ``avoid``."""
    a = 0.0
    b = 0.0
    c = 0.0
    for dim in range(shift.shape[0]):
        if not (avoid >> dim) & 1:
            a, b, c = _axis(i, shift[dim], order, t, flag, a, b, c, idx2)
    return _root(i, order, speed, a, b, c)


@njit(cache=True, error_model="numpy", inline="always")
def _solve3(i, order, speed, t, flag, s0, s1, s2, idx2):
    """:func:`_solve` of a 3-D grid on every axis, the strides in registers (see the module docstring)."""
    a, b, c = _axis(i, s0, order, t, flag, 0.0, 0.0, 0.0, idx2)
    a, b, c = _axis(i, s1, order, t, flag, a, b, c, idx2)
    a, b, c = _axis(i, s2, order, t, flag, a, b, c, idx2)
    return _root(i, order, speed, a, b, c)


@njit(cache=True, error_model="numpy")
def _redo(i, order, speed, t, flag, shift, idx2):
    """Order 2, a negative discriminant: scikit-fmm's recursion (drop one axis at a time, the first
    least of the roots; nan when every axis is dropped, an error for the march), evaluated from the
    full mask down, not recursively (a recursive compiled function crashed when loaded from numba's
    cache)."""
    n = shift.shape[0]
    full = (1 << n) - 1
    memo = np.empty(full + 1)
    for mask in range(full, -1, -1):
        r = _solve(i, mask, order, speed, t, flag, shift, idx2)
        if r == r or mask == full:  # every axis dropped: 0 / 0, nan (scikit-fmm's too)
            memo[mask] = r
        else:
            first = True
            best = np.nan
            for ind in range(n):
                if (mask >> ind) & 1:
                    continue
                r = memo[mask | (1 << ind)]
                # std::min_element: the first of the least (a nan first stays; later nans never win)
                if first or r < best:
                    best = r
                    first = False
            memo[mask] = best
    return memo[0]


@njit(cache=True, error_model="numpy", inline="always")
def _update(i, order, speed, t, flag, shift, idx2):
    """The tentative value of node i from its frozen neighbours (see :func:`_redo`)."""
    v = _solve(i, 0, order, speed, t, flag, shift, idx2)
    if v == v or order == 1:
        return v
    return _redo(i, order, speed, t, flag, shift, idx2)


@njit(cache=True, error_model="numpy")
def _update_once(i, order, speed, t, flag, shift, idx2):
    """:func:`_update` as a call (the band's first nodes, and the march's loop when not 3-D: see there)."""
    return _update(i, order, speed, t, flag, shift, idx2)


@njit(cache=True, inline="always")
def _push(hk, hv, pos, size, key, v):
    _sift_up(hk, hv, pos, size, key, v)
    return size + 1


@njit(cache=True, nogil=True, error_model="numpy")
def march(phi, speed, flag, shift, h, order, narrow, watch, t, stats, work):
    """Travel time from the zero level set of phi at the given speed; scikit-fmm's ``travel_time``.

    On a *padded* grid (see :func:`padded_shape`): two layers of masked nodes around the grid on
    every side, so that a neighbour (and the one beyond it) is an index offset, never out of bounds.

    Args:
        phi: (P,) float64, flat C order of the padded shape; its zero level set is the source.
        speed: (P,) float64 (> 0 where not masked; a speed below machine epsilon is masked, as in scikit-fmm);
            overwritten with 1 / speed^2.
        flag: (P,) int8 in: ``MASK`` on invalid nodes and the padding, ``FAR`` elsewhere; out: ``FROZEN``
            where t is final.
        shift: (n,) int64 strides of the padded shape; h: spacing (the same on every axis).
        order: 1 or 2; narrow: stop at the first popped value above it (0: none).
        watch: (k,) int64 nodes: once all of them that are not masked are frozen, the march stops
            (after the tie group it is in); empty (or all masked): no such stop. Every frozen value is
            final either way.
        t: (P,) float64 out: the travel time, inf where not frozen.
        stats: (3,) int64 out: frozen nodes, heap pushes, watched nodes frozen.
        work: the scratch arrays of :func:`scratch` (allocated by the caller).

    Returns:
        status: ``OK`` or one of the error codes (``STATUS_TEXT``).
    """
    n = shift.shape[0]
    P = phi.shape[0]
    s0 = shift[0]
    s1 = shift[1] if n > 1 else 0
    s2 = shift[2] if n > 2 else 0
    idx2 = 1 / h / h
    hk, hv, pos = work
    # the frozen nodes, first the source's (for the narrow band below), then the tie groups of the march
    todo = np.empty(P, np.int64)
    frozen = 0
    # source, first the zeros of phi; phi's sign into the flag byte. t of a node not frozen is never read
    # (every read of a neighbour's t is behind its frozen flag): inf from the start, so that at the end
    # only the narrow band's tentative values are reset, not the grid
    for i in range(P):
        f = flag[U(i)]
        if f != MASK and not (speed[U(i)] >= EPS):
            f = MASK
        t[U(i)] = np.inf
        if f != MASK and phi[U(i)] == 0.0:
            f = FROZEN
            t[U(i)] = 0.0
            todo[U(frozen)] = i
            frozen += 1
        flag[U(i)] = f | (PHI_POS if phi[U(i)] > 0 else (PHI_NEG if phi[U(i)] < 0 else 0))
    # then the nodes next to a sign change (linear interpolation's distance, per axis the nearer),
    # their distance turned into time at once (this pass reads only phi, the masks and the node's own
    # speed); in the same pass the update's 1 / speed^2, computed once per node, not once per update
    for i in range(P):
        sp = speed[U(i)]
        speed[U(i)] = 1 / (sp * sp)
        if flag[U(i)] & STATE != FAR:
            continue
        borders = False
        dsum = 0.0
        for d in range(n):
            ld = 0.0
            for jj in range(2):
                na = i + (shift[d] if jj else -shift[d])
                if flag[U(na)] & STATE == MASK:
                    continue
                if phi[U(i)] * phi[U(na)] < 0:
                    borders = True
                    dd = h * phi[U(i)] / (phi[U(i)] - phi[U(na)])
                    if ld == 0 or ld > dd:
                        ld = dd
            if ld > 0:
                dsum += 1 / ld / ld
        if borders:
            dist = -np.sqrt(1 / dsum) if phi[U(i)] < 0 else np.sqrt(1 / dsum)
            t[U(i)] = abs(dist / sp)
            flag[U(i)] += FROZEN - FAR
            todo[U(frozen)] = i
            frozen += 1
    stats[0] = frozen
    if frozen == 0:
        for i in range(P):
            flag[U(i)] &= STATE
        return NO_SOURCE
    size = 0
    pushes = 0
    status = OK
    bad = UNREACHABLE if order == 2 else NEGATIVE_DISC
    # the narrow band: far nodes with a frozen neighbour, each updated once from all of them (found from the
    # frozen nodes, not by a pass over the grid; the order of the pushes changes no value: see the march)
    for k in range(frozen):
        for d in range(n):
            for jj in range(2):
                i = todo[U(k)] + (shift[d] if jj else -shift[d])
                if flag[U(i)] & STATE != FAR:
                    continue
                flag[U(i)] += NARROW - FAR
                v = _update_once(i, order, speed, t, flag, shift, idx2)
                if not (v < np.inf):
                    status = bad
                    break
                t[U(i)] = v
                size = _push(hk, hv, pos, size, abs(v), i)
                pushes += 1
            if status != OK:
                break
        if status != OK:
            break
    n_watch = watch.shape[0]
    seen = 0
    distinct = 0
    for k in range(n_watch):
        w = watch[k]
        # a masked node is never frozen: it cannot be waited for
        if flag[U(w)] & WATCHED == 0 and flag[U(w)] & STATE != MASK:
            flag[U(w)] |= WATCHED
            distinct += 1
            if flag[U(w)] & STATE == FROZEN:
                seen += 1
    if n_watch > 0 and distinct == 0:
        distinct = -1  # only masked nodes watched: no stop
    n_watch = distinct
    while size > 0 and status == OK:
        if n_watch > 0 and seen == n_watch:
            break
        value = hk[0]
        if narrow != 0 and value > narrow:
            break
        nt = 0
        # pop it and every entry of exactly its value
        while size > 0 and hk[0] == value:
            a = hv[0]
            size -= 1
            if size > 0:
                _sift_down(hk, hv, pos, 0, size, hk[U(size)], hv[U(size)])
            flag[U(a)] += FROZEN - NARROW
            frozen += 1
            if flag[U(a)] & WATCHED:
                seen += 1
            todo[U(nt)] = a
            nt += 1
        for k in range(nt):
            addr = todo[U(k)]
            for d in range(n):
                for jj in range(2):
                    off = shift[d] if jj else -shift[d]
                    na = addr + off
                    fl = flag[U(na)] & STATE
                    if fl == FROZEN and order == 2:
                        # the narrow node two steps away, behind a frozen one
                        na = na + off
                        if flag[U(na)] & STATE != NARROW:
                            continue
                    elif fl != NARROW and fl != FAR:
                        continue
                    # the update of the neighbour, or of the node behind it: up to 3-D inlined, once; more
                    # dimensions a call (two inlined copies spill registers: 1.6x slower). Below 3-D the
                    # missing strides are 0: that "neighbour" is the node itself, never frozen when updated,
                    # so the axis adds nothing and the sums are :func:`_solve`'s, bit for bit
                    if n <= 3:  # :func:`_update`'s rule, written out (through a shared inline helper: 1.6x slower)
                        v = _solve3(na, order, speed, t, flag, s0, s1, s2, idx2)
                        if not (v == v or order == 1):
                            v = _redo(na, order, speed, t, flag, shift, idx2)
                    else:
                        v = _update_once(na, order, speed, t, flag, shift, idx2)
                    if not (v < np.inf):
                        status = bad
                        break
                    if v != 0:
                        t[U(na)] = v
                        if fl == NARROW or fl == FROZEN:  # the neighbour, or the narrow node behind it
                            _set_key(hk, hv, pos, pos[U(na)], abs(v), size)
                        else:
                            flag[U(na)] += NARROW - FAR
                            size = _push(hk, hv, pos, size, abs(v), na)
                            pushes += 1
                if status != OK:
                    break
            if status != OK:
                break
    for k in range(size):  # the narrow band's tentative values (every narrow node is on the heap)
        t[U(hv[U(k)])] = np.inf
    for i in range(P):
        flag[U(i)] &= STATE
    stats[0] = frozen
    stats[1] = pushes
    stats[2] = seen
    return status


@njit(cache=True, nogil=True)
def _point_source(valid, rate, shape, q_lo, h, goal, r0, floor, phi, speed, flag):
    """Fill the padded arrays of a point source, every node: phi = ||q - goal|| - r0 (summed over the axes
    in order, as numpy's broadcast sum does), speed = 1 / max(rate, floor) (1 where invalid), the flags;
    the padding phi 0, speed 1, masked. Row by row of the last axis: the other axes' squares are summed
    once per row, the last axis's once per grid."""
    n = shape.shape[0]
    last = shape[n - 1]
    plast = last + 2 * PAD
    rows = 1
    for d in range(n - 1):
        rows *= shape[d] + 2 * PAD
    xsq = np.empty(last)
    for c in range(last):
        x = q_lo[n - 1] + c * h - goal[n - 1]
        xsq[c] = x * x
    prow = np.zeros(n - 1, np.int64)  # the row's padded coordinates (step_coords, once per row)
    pshape = np.empty(n - 1, np.int64)
    for d in range(n - 1):
        pshape[d] = shape[d] + 2 * PAD
    i = 0  # the node's index in the grid (unpadded)
    pi = 0
    for _ in range(rows):
        inside = True
        s = 0.0
        for d in range(n - 1):
            kd = prow[d] - PAD
            if kd < 0 or kd >= shape[d]:
                inside = False
            x = q_lo[d] + kd * h - goal[d]
            s += x * x
        for c in range(plast):
            if inside and PAD <= c < PAD + last:
                phi[pi] = np.sqrt(s + xsq[c - PAD]) - r0
                if valid[i]:
                    speed[pi] = 1.0 / max(rate[i], floor)
                    flag[pi] = FAR
                else:
                    speed[pi] = 1.0
                    flag[pi] = MASK
                i += 1
            else:
                phi[pi] = 0.0
                speed[pi] = 1.0
                flag[pi] = MASK
            pi += 1
        if n > 1:
            step_coords(prow, pshape)


def point_source_march(valid: np.ndarray, rate: np.ndarray, shape: tuple[int, ...], q_lo: np.ndarray, h: float,
                       goal: np.ndarray, r0: float, floor: float, order: int, narrow: float = 0.0,
                       watch: np.ndarray | None = None) -> tuple[np.ndarray, int, np.ndarray]:
    """The travel time from the sphere ||q - goal|| = r0 on the grid q_lo + k h at speed 1 / max(rate, floor).

    Args:
        valid, rate: (N,) node validity and cost rate, flat C order of ``shape``.
        order, narrow, watch: as :func:`travel_time` (watch: node indices of the grid, unpadded).

    Returns:
        (t (shape) float64, inf where not frozen; status; stats [frozen, pushes, watched frozen]).
        Equal to ``skfmm.travel_time`` on the same phi and speed (``tests/test_fmm_kernel.py``).
    """
    shape = tuple(int(m) for m in shape)
    pshape = padded_shape(shape)
    P = int(np.prod(pshape, dtype=np.int64))
    phi = np.empty(P)  # every node written by _point_source, the padding too
    speed = np.empty(P)
    flag = np.empty(P, np.int8)
    _point_source(np.ascontiguousarray(valid, np.bool_), np.ascontiguousarray(rate, np.float64),
                  np.asarray(shape, np.int64), np.asarray(q_lo, np.float64), float(h), np.asarray(goal, np.float64),
                  float(r0), float(floor), phi, speed, flag)
    w = _padded_nodes(watch, shape)
    t = np.empty(P)
    stats = np.zeros(3, np.int64)
    status = march(phi, speed, flag, strides(pshape), float(h), int(order), float(narrow), w, t, stats, scratch(P))
    del phi, speed, flag
    return t.reshape(pshape)[inner(shape)].copy(), int(status), stats


def scratch(P: int) -> tuple[np.ndarray, ...]:
    """The march's work arrays for P padded nodes: the heap (keys, nodes; every node can be narrow at
    once, so it never grows, as scikit-fmm's) and the heap back pointers."""
    return (np.empty(P), np.empty(P, np.int32), np.empty(P, np.int32))


def padded_shape(shape: tuple[int, ...]) -> tuple[int, ...]:
    """The padded grid's shape: ``PAD`` more nodes on both ends of every axis."""
    return tuple(int(m) + 2 * PAD for m in shape)


def strides(shape: tuple[int, ...]) -> np.ndarray:
    """(n,) int64 C-order strides (in nodes) of ``shape``."""
    out = np.ones(len(shape), np.int64)
    for d in range(len(shape) - 2, -1, -1):
        out[d] = out[d + 1] * shape[d + 1]
    return out


def inner(shape: tuple[int, ...]) -> tuple[slice, ...]:
    """The index of the grid inside the padded array of ``padded_shape(shape)``."""
    return tuple(slice(PAD, PAD + int(m)) for m in shape)


def _padded_nodes(nodes: np.ndarray | None, shape: tuple[int, ...]) -> np.ndarray:
    """(k,) int64 indices in the padded grid of the given node indices of the grid of ``shape``."""
    if nodes is None or not len(nodes):
        return np.empty(0, np.int64)
    coords = np.unravel_index(np.asarray(nodes), shape)
    return np.ravel_multi_index(tuple(np.asarray(c) + PAD for c in coords), padded_shape(shape)).astype(np.int64)


def travel_time(phi: np.ndarray, speed: np.ndarray, valid: np.ndarray, h: float, order: int = 2,
                narrow: float = 0.0, watch: np.ndarray | None = None) -> tuple[np.ndarray, int, np.ndarray]:
    """``skfmm.travel_time(np.ma.MaskedArray(phi, ~valid), speed, dx=h, order=order, narrow=narrow)``, compiled.

    Returns (T of phi's shape, inf where not frozen or masked; status, ``STATUS_TEXT[status]`` says
    what failed; stats [frozen, pushes, watched frozen]). ``watch``: node indices of phi's grid
    (see :func:`march`).
    """
    shape = tuple(int(m) for m in phi.shape)
    pshape = padded_shape(shape)
    sl = inner(shape)
    pphi = np.zeros(pshape)
    pphi[sl] = phi
    psp = np.ones(pshape)
    psp[sl] = speed
    flag = np.full(pshape, MASK, np.int8)
    flag[sl] = np.where(np.asarray(valid, bool), FAR, MASK)
    t = np.empty(pshape)
    stats = np.zeros(3, np.int64)
    w = _padded_nodes(watch, shape)
    status = march(pphi.reshape(-1), psp.reshape(-1), flag.reshape(-1), strides(pshape), float(h), int(order),
                   float(narrow), w, t.reshape(-1), stats, scratch(int(pphi.size)))
    return t[sl].copy(), int(status), stats


def warmup() -> None:
    """Compile (or load from numba's cache) the march, both orders."""
    phi = np.linspace(-1.0, 1.0, 27).reshape(3, 3, 3)
    for order in (1, 2):
        travel_time(phi, np.ones_like(phi), np.ones(phi.shape, bool), 0.5, order, watch=np.array([0]))
