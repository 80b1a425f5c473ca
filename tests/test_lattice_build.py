"""The lattice build's parallel node evaluation and compiled helpers against the serial build and numpy."""

from __future__ import annotations

import time

import numpy as np
import pytest

import planners.grid.lattice as lattice
from benchmarks.scenarios import load_scenario
from planners.grid.lattice import LatticeTimeout, build_lattice


def _build(monkeypatch, name: str, res_deg: float, threads: int):
    monkeypatch.setattr(lattice, "BUILD_THREADS", threads)
    monkeypatch.setattr(lattice, "NODE_CHUNK", 1 << 10)  # many chunks, so that the threads interleave
    return build_lattice(load_scenario(name), float(np.deg2rad(res_deg)))


@pytest.mark.parametrize("name,res_deg", [("thesis-lift", 6.0), ("shelf", 12.0), ("heavy-lift", 12.0)])
def test_parallel_build_equals_serial_bit_for_bit(monkeypatch, name, res_deg):
    serial = _build(monkeypatch, name, res_deg, 1)
    parallel = _build(monkeypatch, name, res_deg, 3)
    for key in ("valid", "evaluated", "rate", "edge_bits"):
        a, b = getattr(serial, key), getattr(parallel, key)
        assert a.dtype == b.dtype and np.array_equal(a, b), key
    for key in ("nodes_evaluated", "edges_certified", "edges_dense_checked", "edges_dense_valid"):
        assert serial.stats[key] == parallel.stats[key], key
    assert serial.edge_count() > 0


def test_parallel_build_times_out(monkeypatch):
    monkeypatch.setattr(lattice, "BUILD_THREADS", 2)
    monkeypatch.setattr(lattice, "NODE_CHUNK", 1 << 8)
    with pytest.raises(LatticeTimeout):
        build_lattice(load_scenario("thesis-lift"), float(np.deg2rad(5.0)), deadline=time.perf_counter() - 1.0)


def test_configs_equal_the_numpy_formula():
    lat = build_lattice(load_scenario("shelf"), float(np.deg2rad(10.0)), evaluate=False)
    idx = np.random.default_rng(0).integers(0, lat.n_nodes, (40, 7))
    ref = lat.q_lo + np.stack(np.unravel_index(idx, lat.shape), axis=-1) * lat.resolution_rad
    out = lat.config(idx)
    assert out.shape == (40, 7, lat.n) and np.array_equal(out, ref)
    # runs of consecutive nodes (stepped like an odometer), across rows and planes, mixed with jumps
    run = np.concatenate([np.arange(lat.n_nodes), np.arange(5, 900), [3, 4, lat.n_nodes - 1, 0, 1]])
    ref = lat.q_lo + np.stack(np.unravel_index(run, lat.shape), axis=-1) * lat.resolution_rad
    assert np.array_equal(lat.config(run), ref)
    assert lat.config(3).shape == (lat.n,)
    with pytest.raises(ValueError):
        lat.config(np.array([lat.n_nodes]))


def test_quantized_margins_never_exceed_the_margin():
    """uint16 margins times their quantum are <= the margin in exact rational arithmetic, within a
    quantum of it below saturation; non-positive and nan margins store 0."""
    from fractions import Fraction

    rng = np.random.default_rng(1)
    q = np.array([0.0137, 2.5e-4, 3.0])
    x = np.concatenate([rng.normal(0, 100, (500, 3)) * q * 300, np.arange(40)[:, None] * q[None, :],
                        [[np.inf, -np.inf, 1e-300], [np.nan, -0.1, 3.0 * 65535 * 3.0]]])
    dest = np.zeros((1200, 3), np.uint16)
    lattice._store_quantized(dest, slice(10, 10 + len(x)), x, q)
    got = dest[10:10 + len(x)].copy()
    for i in range(len(x)):
        for j in range(3):
            m = x[i, j]
            stored = Fraction(int(got[i, j])) * Fraction(float(q[j]))
            if not np.isfinite(m) or m <= 0:
                assert got[i, j] == 0 or m == np.inf
                continue
            assert stored <= Fraction(float(m))
            if got[i, j] < 65535:
                assert Fraction(float(m)) - stored < Fraction(float(q[j])) * Fraction(1001, 1000)
    rows = np.arange(len(x)) * 2 + 50
    lattice._store_quantized(dest, rows, x, q)  # fancy-indexed rows (a region evaluation)
    assert np.array_equal(dest[rows], got)


@pytest.mark.parametrize("name", ["thesis-lift", "shelf"])
def test_compiled_node_pass_equals_the_rule_in_numpy(name):
    """The lattice's compiled node pass (validity, rate, quantized margins) against the rule written in
    numpy here: inside the bounds, |tau| <= tau_max, every link clearance > 0; rate ||W tau||^2 + lw."""
    pb = load_scenario(name)
    whole = build_lattice(pb, float(np.deg2rad(8.0)))
    lazy = build_lattice(pb, float(np.deg2rad(8.0)), evaluate=False)
    region = np.random.default_rng(3).choice(lazy.n_nodes, lazy.n_nodes // 3, replace=False)
    lazy.evaluate(region)  # a non-contiguous chunk
    q = whole.config(np.arange(whole.n_nodes))
    tau = pb.arm.static_torques(q)
    ok = np.all((q >= pb.q_min - 1e-12) & (q <= pb.q_max + 1e-12), axis=1) & np.all(np.abs(tau) <= pb.tau_max, axis=1)
    if pb.obstacles:
        ok &= np.min(pb.link_clearances(q, depth=False), axis=1) > 0
    w = np.broadcast_to(np.asarray(pb.torque_weight if pb.torque_weight is not None else 1.0, float), (pb.n,))
    rate = np.where(ok, np.sum((tau * w) ** 2, axis=1) + pb.length_weight, 0.0)
    assert np.array_equal(whole.valid == 1, ok)
    np.testing.assert_allclose(whole.rate, rate, rtol=1e-14, atol=0)
    r = np.sort(region)
    assert np.array_equal(lazy.valid[r], whole.valid[r]) and np.array_equal(lazy.rate[r], whole.rate[r])
    assert ok.any() and not ok.all() if pb.obstacles else ok.any()


def _pair_bits_by_numpy(safe: np.ndarray, shape: tuple[int, ...], steps: np.ndarray, forward: np.ndarray,
                        nbytes: int) -> tuple[np.ndarray, int]:
    """The oracle of _safe_pair_bits: per direction, the shifted boxes of the safe grid (numpy slices)."""
    S = safe.reshape(shape).astype(bool)
    D = len(steps)
    bits = np.zeros((S.size, D), dtype=bool)
    count = 0
    for d in range(D):
        if not (forward[d] or forward[D - 1 - d]):
            continue
        src = tuple(slice(max(0, -s), n - max(0, s)) for s, n in zip(steps[d], shape, strict=True))
        dst = tuple(slice(max(0, s), n - max(0, -s)) for s, n in zip(steps[d], shape, strict=True))
        both = np.zeros(shape, dtype=bool)
        both[src] = S[src] & S[dst]
        bits[:, d] = both.reshape(-1)
        count += int(both.sum()) if forward[d] else 0
    packed = np.packbits(bits, axis=1, bitorder="little")
    out = np.zeros((S.size, nbytes), np.uint8)
    out[:, :packed.shape[1]] = packed
    return out, count


@pytest.mark.parametrize("shape,stencil", [((9, 7, 11), "full"), ((9, 7, 11), "extended"), ((13, 10), "full"),
                                           ((13, 10), "extended"), ((4, 3, 3, 5), "full"), ((17,), "full")])
def test_safe_pair_bits_equal_numpy_slices_in_any_chunking(shape, stencil):
    from planners.grid.lattice import _safe_pair_bits, direction_steps

    rng = np.random.default_rng(len(shape) * 7 + len(stencil))
    steps = direction_steps(len(shape), stencil)
    D = len(steps)
    strides = np.array([int(np.prod(shape[a + 1:])) for a in range(len(shape))], np.int64)
    offs = steps @ strides
    nbytes = (D + 7) // 8
    N = int(np.prod(shape))
    safe = (rng.random(N) < 0.8).astype(np.uint8)
    for forward in ((np.arange(D) >= D // 2).astype(np.uint8), (rng.random(D) < 0.3).astype(np.uint8)):
        ref, ref_count = _pair_bits_by_numpy(safe, shape, steps, forward, nbytes)
        for chunk in (N, 37, 5):  # chunks that start and end inside rows
            bits = np.zeros((N, nbytes), np.uint8)
            count = sum(_safe_pair_bits(safe, np.asarray(shape, np.int64), steps, offs, forward, bits, a,
                                        min(a + chunk, N)) for a in range(0, N, chunk))
            assert count == ref_count and np.array_equal(bits, ref), (chunk, forward.tolist())


@pytest.mark.parametrize("name,res_deg,connectivity", [("shelf", 6.0, "full"), ("shelf", 10.0, "extended")])
def test_pending_edges_checked_from_node_margins_equal_the_per_edge_check(name, res_deg, connectivity):
    """The stock build checks the edges the bound leaves from their end nodes' margins, computed once per
    node; the same edges checked one by one by ``problem.motion_valid`` (given as the lattice's
    ``motion_check``, the generic path) set the same bits."""
    p = load_scenario(name)
    fast = build_lattice(p, float(np.deg2rad(res_deg)), connectivity)
    plain = build_lattice(p, float(np.deg2rad(res_deg)), connectivity, motion_check=p.motion_valid)
    assert fast.stats["edges_dense_checked"] == plain.stats["edges_dense_checked"] > 1000
    assert fast.stats["edges_dense_valid"] == plain.stats["edges_dense_valid"]
    assert np.array_equal(fast.edge_bits, plain.edge_bits)


def test_range_configs_equal_numpys_unravel_of_the_grid():
    """The odometer walk of a run of nodes gives the floats of q_lo + k h with k from numpy's unravel_index."""
    rng = np.random.default_rng(5)
    for n in (1, 2, 3, 4):
        shape = tuple(int(m) for m in rng.integers(2, 9, size=n))
        N = int(np.prod(shape))
        q_lo, h = rng.uniform(-3, 0, size=n), float(rng.uniform(0.01, 0.2))
        a = int(rng.integers(0, N - 1))
        b = int(rng.integers(a + 1, N + 1))
        ref = q_lo + np.stack(np.unravel_index(np.arange(a, b), shape), axis=-1) * h
        assert np.array_equal(lattice.range_configs(a, b, shape, q_lo, h), ref)
