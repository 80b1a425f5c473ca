"""Compiled inner loops of the arm model (numba), for the batch sizes of lattices (10^6 and more).

The static torques tau_i = sum_{j >= i} k_j cos(phi_j) of a batch are bound by the cosines
(one per joint and configuration). libm's ``cos`` is a scalar call the compiler cannot
vectorise, so :func:`poly_cos` is a branch-free cosine that it can: Cody-Waite reduction
by pi/2 in three parts (the 33 + 33 + 53 bit split of fdlibm's ``__ieee754_rem_pio2``, exact
products for |x| < 2^19 pi/2) and fdlibm's minimax kernels ``__kernel_cos`` /
``__kernel_sin`` on |r| <= pi/4, the quadrant chosen by selects. It agrees with libm's cos
within 1 ulp (tested against numpy on random angles, near +-pi and near multiples of
pi/2). The kernels are compiled without ``fastmath``: re-association would undo the
reduction's compensation. The polynomials are evaluated by explicit fused multiply-adds
(:func:`fma`), not by the compiler's contraction, which would round differently where the
cosine is inlined into callers compiled with other flags: 1.6x faster a cosine, 1.15x a batch of
static torques (3 joints), still within 1 ulp, and the same bits in every caller.
"""

from __future__ import annotations

import itertools
import os

import numba
import numpy as np
from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic

# pi/2 split for Cody-Waite reduction (fdlibm e_rem_pio2.c: pio2_1, pio2_2, pio2_2t)
_INVPIO2 = 6.36619772367581382433e-01
_PIO2_1 = 1.57079632673412561417e+00
_PIO2_2 = 6.07710050630396597660e-11
_PIO2_2T = 2.02226624879595063154e-21
_ROUND = 6755399441055744.0  # 1.5 * 2^52: x + _ROUND - _ROUND rounds x to an integer (|x| < 2^51)
# fdlibm k_cos.c and k_sin.c minimax coefficients on [-pi/4, pi/4]
_C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
_C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11
_S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
_S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10

BLOCK = 256  # configurations per block: the cosines of a block run over contiguous scratch arrays
# Batches of at least this many rows are split over the cores; None: never. Python threads, each
# running the serial kernel on a contiguous part (it releases the GIL): numba's prange variant was
# 1.4-2x faster on a quiet 2-core VM but 5-10x slower when other processes shared the cores (its
# workers spin), while threads that share a core only take turns. Below ~2^18 rows the serial
# kernel (~100 M configurations/s) is done before threads pay off.
PARALLEL_MIN: int | None = 1 << 18
_POOL: list = []  # the thread pool, made on first use


@intrinsic
def fma(typingctx, a, b, c):  # pragma: no cover - compiled
    """a * b + c rounded once (LLVM's ``llvm.fma``: the hardware's fused multiply-add, vectorised with the
    loop). Explicit, not left to the compiler's contraction, so every caller computes the same bits."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        d = ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [d], ir.FunctionType(d, [d, d, d]))
        return builder.call(fn, args)

    return sig, codegen


@numba.njit(cache=True, inline="always")
def poly_cos(x: float) -> float:  # pragma: no cover
    """cos(x) within 1 ulp of libm for |x| < 2^19 pi/2 (~8e5 rad), branch-free so loops vectorise."""
    kf = (x * _INVPIO2 + _ROUND) - _ROUND  # nearest integer to x / (pi/2)
    # x - k pi/2, |r| <= pi/4 (+ rounding); k pio2_1 and k pio2_2 are exact (33-bit parts), so the first two
    # fused steps equal fdlibm's, the third rounds once where fdlibm rounds twice
    r = fma(-kf, _PIO2_2T, fma(-kf, _PIO2_2, fma(-kf, _PIO2_1, x)))
    z = r * r
    hz = 0.5 * z
    w = 1.0 - hz
    pc = fma(z, fma(z, fma(z, fma(z, fma(z, _C6, _C5), _C4), _C3), _C2), _C1)
    c = w + fma(z, z * pc, (1.0 - w) - hz)
    ps = fma(z, fma(z, fma(z, fma(z, _S6, _S5), _S4), _S3), _S2)
    s = fma(z * r, fma(z, ps, _S1), r)
    # the quadrant k mod 4 in doubles (exact for |k| < 2^51): an int64 conversion does not vectorise on AVX2
    q4 = kf - 4.0 * np.floor(kf * 0.25)
    val = s if (q4 == 1.0 or q4 == 3.0) else c  # cos(r + k pi/2) = cos r, -sin r, -cos r, sin r
    return -val if (q4 == 1.0 or q4 == 2.0) else val


@numba.njit(cache=True, inline="always")
def _block(q, k, out, r0, nb, phi, cb):  # pragma: no cover
    n = q.shape[1]
    for i in range(nb):
        phi[i] = 0.0
    for j in range(n):
        kj = k[j]
        for i in range(nb):
            phi[i] += q[r0 + i, j]
        for i in range(nb):  # contiguous: vectorised
            cb[j, i] = kj * poly_cos(phi[i])
    for i in range(nb):  # phi now holds the sums from the outermost joint in
        phi[i] = 0.0
    for j in range(n - 1, -1, -1):  # over the rows innermost (vectorised), in the row kernel's order
        for i in range(nb):
            phi[i] += cb[j, i]
            out[r0 + i, j] = phi[i]


@numba.njit(cache=True, nogil=True)
def _static_serial(q, k, out):  # pragma: no cover
    m, n = q.shape
    phi = np.empty(BLOCK)
    cb = np.empty((n, BLOCK))
    for r0 in range(0, m, BLOCK):
        _block(q, k, out, r0, min(BLOCK, m - r0), phi, cb)
    return out


@numba.njit(cache=True)
def joint_positions_kernel(q: np.ndarray, lengths: np.ndarray, out: np.ndarray) -> np.ndarray:  # pragma: no cover
    """Base, joints and tip of each row of q (m, n): writes out (m, n+1, 2), m; x = sum L_j cos(phi_j), y with sin."""
    joint_positions_into(q, lengths, out)
    return out


@numba.njit(cache=True, _nrt=False)
def joint_positions_into(q: np.ndarray, lengths: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover
    """:func:`joint_positions_kernel` returning nothing, compiled without reference counting (see
    :mod:`planners.problem.motion`, "one configuration"), for the certified check's per-configuration calls."""
    m, n = q.shape
    for r in range(m):
        phi = 0.0
        x = 0.0
        y = 0.0
        out[r, 0, 0] = 0.0
        out[r, 0, 1] = 0.0
        for j in range(n):
            phi += q[r, j]
            x += lengths[j] * np.cos(phi)
            y += lengths[j] * np.sin(phi)
            out[r, j + 1, 0] = x
            out[r, j + 1, 1] = y


THREADS_ENV = "LIFTBENCH_THREADS"  # threads liftbench's own parallel parts may use (the runner's workers: 1)


def usable_cores() -> int:
    """The threads liftbench's parallel parts may use: ``LIFTBENCH_THREADS`` when set (a whole number >= 1;
    the runner sets 1 in its workers, so that ``--jobs N`` uses N cores, as for the libraries' pools), else
    the cores this process may run on."""
    env = os.environ.get(THREADS_ENV, "").strip()
    if env:
        try:
            return max(1, int(env))
        except ValueError:
            raise ValueError(f"{THREADS_ENV} must be a whole number of threads, got {env!r}") from None
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def _static_parallel(q: np.ndarray, k: np.ndarray, out: np.ndarray) -> np.ndarray:
    """:func:`_static_serial` on contiguous parts of the rows, one thread per core (rows are independent,
    so the result equals the serial one bit for bit)."""
    m = q.shape[0]
    t = min(usable_cores(), max(1, m // BLOCK))
    if t <= 1:
        return _static_serial(q, k, out)
    if not _POOL:
        from concurrent.futures import ThreadPoolExecutor

        _POOL.append(ThreadPoolExecutor(max(2, usable_cores()), thread_name_prefix="static-torques"))
    edges = [(m * i // t) // BLOCK * BLOCK for i in range(t)] + [m]
    parts = [(a, b) for a, b in itertools.pairwise(edges) if b > a]
    list(_POOL[0].map(lambda ab: _static_serial(q[ab[0]:ab[1]], k, out[ab[0]:ab[1]]), parts))
    return out


def static_torques_kernel(q: np.ndarray, k: np.ndarray, out: np.ndarray) -> np.ndarray:
    """tau_i = sum_{j >= i} k_j cos(q_1 + ... + q_j) for each row of q (m, n) float64 C-contiguous; writes out (m, n).

    Every row is computed by the same operations whichever variant runs, so the serial and
    the parallel (``PARALLEL_MIN`` rows and more, when set) results are identical.
    """
    if PARALLEL_MIN is not None and q.shape[0] >= PARALLEL_MIN:
        return _static_parallel(q, k, out)
    return _static_serial(q, k, out)


@numba.njit(cache=True)
def poly_cos_array(x: np.ndarray, out: np.ndarray) -> np.ndarray:  # pragma: no cover
    """:func:`poly_cos` over a 1-D array (for tests and benchmarks)."""
    for i in range(x.shape[0]):
        out[i] = poly_cos(x[i])
    return out


@numba.njit(cache=True, nogil=True, inline="always")
def static_torques_row(q: np.ndarray, k: np.ndarray, out: np.ndarray) -> np.ndarray:  # pragma: no cover
    """The static torques of one configuration q (n,) into out (n,), N·m, for compiled callers.

    The same operations, in the same order, as a row of :func:`static_torques_kernel` (so the two
    agree bit for bit), without the block scratch arrays a one-row batch would allocate.
    """
    n = q.shape[0]
    phi = 0.0
    for j in range(n):
        phi += q[j]
        out[j] = k[j] * poly_cos(phi)
    acc = 0.0
    for j in range(n - 1, -1, -1):
        acc += out[j]
        out[j] = acc
    return out


def warmup() -> None:
    """Compile (or load from numba's cache) both static-torque variants and the cosine."""
    q = np.zeros((1, 1))
    k = np.ones(1)
    _static_serial(q, k, np.empty_like(q))
    poly_cos_array(np.zeros(1), np.empty(1))
    static_torques_row(np.zeros(1), k, np.empty(1))
