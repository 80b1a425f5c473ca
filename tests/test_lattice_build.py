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
    assert lat.config(3).shape == (lat.n,)
    with pytest.raises(ValueError):
        lat.config(np.array([lat.n_nodes]))


def test_compiled_round_down_equals_numpy():
    rng = np.random.default_rng(1)
    x = np.concatenate([rng.normal(0, 100, (500, 3)), [[np.inf, -np.inf, 1e-46], [0.1, -0.1, 3.0]]])
    ref = x.astype(np.float32)
    ref = np.where(ref > x, np.nextafter(ref, np.float32(-np.inf)), ref)  # the rule, in numpy
    assert np.all(ref.astype(np.float64) <= x)
    dest = np.zeros((1200, 3), np.float32)
    lattice._store_round_down(dest, slice(10, 10 + len(x)), x)
    assert np.array_equal(dest[10:10 + len(x)], ref)
    rows = np.arange(len(x)) * 2 + 50
    lattice._store_round_down(dest, rows, x)  # fancy-indexed rows (a region evaluation)
    assert np.array_equal(dest[rows], ref)
