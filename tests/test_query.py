"""One-shot queries (jaxplan.query), both algorithms (the paper's RRT and RRT-Connect): paths
free under a float64 recheck, ends, batch determinism (single query, batch loop and refilled
lanes agree per query), clean failure."""

from __future__ import annotations

import functools
import importlib.util
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplan import query, validity
from jaxplan.trees import connect, rrt

_SPEC = importlib.util.spec_from_file_location(
    "bench_rrt", pathlib.Path(__file__).parents[1] / "scripts" / "bench_rrt.py")
bench = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(bench)

# Small budget: enough for most queries on both maps, and fast to run. Greedy shortcutting
# (Algorithm 5): it compiles faster; the default (shortcut.converge) is tested through
# solve_stream in tests/test_shortcut.py.
CFG = query.QueryConfig(algorithm="paper", rrt=rrt.RRTConfig(capacity=256, path_capacity=128),
                        max_checks=1024, shorten="greedy")
CFG_C = query.QueryConfig(algorithm="connect", connect=connect.ConnectConfig(capacity=256),
                          max_checks=1024, shorten="greedy")
Q = 8


def _ring(pb):
    """Four boxes walling in the goal, ``(4, 4)``."""
    gx, gy = pb["goal"]
    return np.array([[gx - 20, gy - 20, gx - 15, gy + 20], [gx + 15, gy - 20, gx + 20, gy + 20],
                     [gx - 20, gy - 20, gx + 20, gy - 15], [gx - 20, gy + 15, gx + 20, gy + 20]])


K = 416  # every view is padded to K boxes: all tests share one program per function


def padded_view(pb, blocked=False):
    """The map's view, then the goal's ring (masked out unless ``blocked``), then padding."""
    boxes = np.zeros((K, 4))
    n = len(pb["boxes"])
    boxes[:n], boxes[n:n + 4] = pb["boxes"], _ring(pb)
    mask = np.arange(K) < n + (4 if blocked else 0)
    return validity.make_view(jnp.asarray(boxes, jnp.float32), jnp.asarray(mask),
                              jnp.asarray(pb["bounds"], jnp.float32))


# Shared with tests/test_shortcut.py (one compiled program per function for both files).


@functools.cache
def problem(name):
    """``scripts/bench_rrt.py``'s query problem ``name`` (``"office"`` or ``"800"``): a dict
    with ``boxes (B, 4)``, ``bounds (2,)``, ``start (2,)``, ``goal (2,)``."""
    return bench.problem(name)


def query_ends(pb, q=Q):
    """``(starts (q, 2), goals (q, 2))``: ``q`` copies of the problem's start and goal."""
    s = jnp.broadcast_to(jnp.asarray(pb["start"], jnp.float32), (q, 2))
    g = jnp.broadcast_to(jnp.asarray(pb["goal"], jnp.float32), (q, 2))
    return s, g


_batch = jax.jit(query.solve_batch, static_argnames="cfg")
stream = jax.jit(query.solve_stream, static_argnames=("cfg", "lanes"))  # solve_stream, jitted
_one = jax.jit(query.solve, static_argnames="cfg")


@functools.cache
def _run(name):
    pb = problem(name)
    s, g = query_ends(pb)
    return jax.tree_util.tree_map(np.asarray,
                                  _batch(s, g, padded_view(pb), jax.random.key(3), CFG))


def _paths(p):
    return [np.asarray(pts[:n], np.float64) for pts, n in zip(p.points, p.length, strict=True)]


@pytest.mark.parametrize("name", ["office", "800"])
def test_paths_are_free_under_float64_recheck_and_join_start_to_goal(name):
    out = _run(name)
    assert out.success.any()  # the budget solves some queries on both maps
    _assert_free_joined_paths(out, problem(name))
    assert np.all(out.short.length <= out.raw.length)


def _assert_free_joined_paths(out, pb, distinct: bool = False) -> None:
    """Successful raw and short paths: free under the float64 recheck, start to goal, inside
    the map (``distinct``: no two consecutive points equal); shortcutting never lengthens;
    a failed query returns the start alone."""
    for p in (out.raw, out.short):
        ok_paths = [pts for pts, k in zip(_paths(p), out.success, strict=True) if k]
        assert not bench.paths_clip(ok_paths, pb["boxes"]).any()
        for pts in ok_paths:
            np.testing.assert_array_equal(pts[0], pb["start"])
            np.testing.assert_array_equal(pts[-1], pb["goal"])
            assert np.all((pts >= 0) & (pts <= pb["bounds"]))
            if distinct:
                assert np.all(np.any(np.diff(pts, axis=0) != 0, axis=1))
    raw_len, short_len = bench.lengths(_paths(out.raw)), bench.lengths(_paths(out.short))
    assert np.all(short_len <= raw_len + 1e-3)
    assert np.all(out.raw.length[~out.success] == 1)


def test_recheck_detects_a_clipping_path():
    # The float64 recheck itself must be able to fail: a straight line start -> goal crosses
    # the office's walls, one grazing a box corner touches it, one passing beside it does not.
    pb = problem("office")
    line = np.stack([pb["start"], pb["goal"]])
    assert bench.paths_clip([line], pb["boxes"])[0]
    box = np.array([[10.0, 10.0, 20.0, 20.0]])
    assert bench.paths_clip([np.array([[0.0, 30.0], [30.0, 0.0]])], box)[0]  # through (20, 10)
    assert bench.paths_clip([np.array([[0.0, 40.0], [40.0, 0.0]])], box)[0]  # corner (20, 20)
    assert not bench.paths_clip([np.array([[0.0, 40.0001], [40.0001, 0.0]])], box)[0]


def test_batch_equals_per_query_results():
    name = "office"
    pb = problem(name)
    view = padded_view(pb)
    out = _run(name)
    key = jax.random.key(3)
    for i in (0, 5):
        one = _one(jnp.asarray(pb["start"], jnp.float32), jnp.asarray(pb["goal"], jnp.float32),
                   view, jax.random.fold_in(key, i), CFG)
        for a, b in zip(jax.tree_util.tree_leaves(one), jax.tree_util.tree_leaves(out),
                        strict=True):
            np.testing.assert_array_equal(np.asarray(a), b[i])


def test_stream_equals_the_batch_loop():
    name = "office"
    pb = problem(name)
    s, g = query_ends(pb)
    view = padded_view(pb)
    out = _run(name)
    key = jax.random.key(3)
    streamed = stream(s, g, view, key, CFG, lanes=3)  # lanes refilled several times
    for a, b in zip(jax.tree_util.tree_leaves(streamed), jax.tree_util.tree_leaves(out),
                    strict=True):
        np.testing.assert_array_equal(np.asarray(a), b)
    # Different keys give different trees (the comparison above is not vacuous).
    assert len({int(n) for n in out.counters.nn}) > 1


def test_blocked_goal_fails_cleanly():
    # The goal walled in by four boxes: every query must fail within its budget, returning the
    # start alone, with the budget respected.
    pb = problem("office")
    s, g = query_ends(pb)
    out = jax.tree_util.tree_map(
        np.asarray, stream(s, g, padded_view(pb, blocked=True), jax.random.key(0), CFG, lanes=3))
    assert not out.success.any()
    assert np.all(out.raw.length == 1) and np.all(out.short.length == 1)
    np.testing.assert_array_equal(out.raw.points[:, 0], s)
    assert np.all(out.counters.checks <= CFG.max_checks)
    assert np.all(np.isfinite(out.short.points))


# ----------------------------------------------------------------------------------------------
# RRT-Connect (algorithm="connect"): refilled lanes for every batch (one program per test run).


@functools.cache
def run_connect(name, blocked=False):
    """The ``Q`` RRT-Connect queries of problem ``name`` (key 3, ``CFG_C``, 3 refilled lanes),
    as NumPy."""
    pb = problem(name)
    s, g = query_ends(pb)
    out = stream(s, g, padded_view(pb, blocked), jax.random.key(3), CFG_C, lanes=3)
    return jax.tree_util.tree_map(np.asarray, out)


@pytest.mark.parametrize("name", ["office", "800"])
def test_connect_paths_are_free_under_float64_recheck(name):
    out = run_connect(name)
    assert out.success.any()  # the small budget solves some queries on both maps
    _assert_free_joined_paths(out, problem(name), distinct=True)
    assert np.all(out.counters.checks <= CFG_C.max_checks + CFG_C.path_capacity)


def test_connect_batch_equals_per_query_results():
    # Same trees, counters and path lengths; the interpolated node coordinates may differ by
    # an ulp between the one-query and the batch programs (XLA's rounding choices differ).
    pb = problem("office")
    out = run_connect("office")
    key = jax.random.key(3)
    for i in (0, 6):
        one = _one(jnp.asarray(pb["start"], jnp.float32), jnp.asarray(pb["goal"], jnp.float32),
                   padded_view(pb), jax.random.fold_in(key, i), CFG_C)
        for a, b in zip(jax.tree_util.tree_leaves(one), jax.tree_util.tree_leaves(out),
                        strict=True):
            if np.issubdtype(b.dtype, np.floating):
                np.testing.assert_allclose(np.asarray(a), b[i], rtol=4e-7, atol=0)
            else:
                np.testing.assert_array_equal(np.asarray(a), b[i])
    assert len({int(n) for n in out.counters.nn}) > 1  # the keys differ per query


def test_connect_blocked_goal_fails_cleanly():
    pb = problem("office")
    s, _ = query_ends(pb)
    out = run_connect("office", blocked=True)
    assert not out.success.any()
    assert np.all(out.raw.length == 1) and np.all(out.short.length == 1)
    np.testing.assert_array_equal(out.raw.points[:, 0], s)
    assert np.all(out.counters.checks <= CFG_C.max_checks)
    assert np.all(np.isfinite(out.short.points))


def test_connect_config_is_checked():
    with pytest.raises(ValueError, match="algorithm"):
        query.QueryConfig(algorithm="rrt*")


def test_connect_nearest_is_the_closest_node_of_the_tree():
    # Against brute force in float64: the row found is a used row of the asked tree, its
    # distance is the smallest up to the key's truncation (relative 2^-14 in squared
    # distance, plus float32 rounding), exact duplicates resolve to the lowest row, and rows
    # past the count (stale, here nearer than any used row) are never found.
    rng = np.random.default_rng(5)
    m = 256
    st = connect.init(jnp.zeros(2), jnp.ones(2), jax.random.key(0), connect.ConnectConfig(m))
    counts = np.array([200, 37])
    x = np.full((2, m), 400.0, np.float32)  # stale rows: in the middle of the map
    y = np.full((2, m), 300.0, np.float32)
    for t in range(2):
        x[t, :counts[t]] = rng.uniform(0, 800, counts[t])
        y[t, :counts[t]] = rng.uniform(0, 600, counts[t])
    x[0, 150], y[0, 150] = x[0, 20], y[0, 20]  # an exact duplicate of row 20
    st = st._replace(x=jnp.asarray(x), y=jnp.asarray(y), count=jnp.asarray(counts, jnp.int32))
    qs = np.concatenate([rng.uniform(0, 800, (300, 2)),
                         np.stack([x[0, [20, 3]], y[0, [20, 3]]], 1),
                         np.stack([x[1, [0, 36]], y[1, [0, 36]]], 1)]).astype(np.float32)
    near = jax.jit(jax.vmap(connect.nearest_in, in_axes=(None, None, 0)))
    for t in range(2):
        rows = np.asarray(near(st, jnp.int32(t), jnp.asarray(qs)))
        assert np.all(rows < counts[t])
        d2 = ((x[t, None, :counts[t]].astype(np.float64) - qs[:, :1]) ** 2
              + (y[t, None, :counts[t]].astype(np.float64) - qs[:, 1:]) ** 2)
        got = d2[np.arange(len(qs)), rows]
        assert np.all(got <= d2.min(1) * (1 + 2.0 ** -13) + 1e-9)
    assert int(near(st, jnp.int32(0), jnp.asarray(qs[300:301]))[0]) == 20  # not 150


def test_connect_restarts_when_a_tree_fills_up():
    # Trees of 24 nodes rarely connect on office: without restarts most queries stop when a
    # tree is full; with them the same queries keep searching within the budget, more of
    # them succeed, and their paths are free. The first attempt is the same either way, so a
    # query that succeeded without restarts (never filled a tree) gives the same result.
    pb = problem("office")
    s, g = query_ends(pb, 16)
    view = padded_view(pb)
    cfg = lambda r: query.QueryConfig(  # noqa: E731
        algorithm="connect", connect=connect.ConnectConfig(capacity=24, restart=r),
        max_checks=1024, shorten="greedy")
    out = {r: jax.tree_util.tree_map(np.asarray, stream(s, g, view, jax.random.key(1),
                                                         cfg(r), lanes=4))
           for r in (False, True)}
    assert out[True].success.sum() > out[False].success.sum()
    both = out[False].success
    np.testing.assert_array_equal(out[True].raw.points[both], out[False].raw.points[both])
    np.testing.assert_array_equal(out[True].counters.checks[both],
                                  out[False].counters.checks[both])
    _assert_free_joined_paths(out[True], pb)
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.key(1), i))(jnp.arange(16))
    st = jax.jit(jax.vmap(lambda k: connect.grow(s[0], g[0], view, key=k, cfg=cfg(True).connect,
                                                 max_checks=1024)))(keys)
    np.testing.assert_array_equal(np.asarray(st.connected), out[True].success)
    assert np.any((np.asarray(st.restarts) > 0) & np.asarray(st.connected))
