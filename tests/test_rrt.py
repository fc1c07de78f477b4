"""The bidirectional RRT (jaxplan.trees.rrt): EXTEND on hand cases, tree and path validity,
collision-check accounting, budgets and batch invariance."""

from __future__ import annotations

import dataclasses
import functools
from fractions import Fraction
from unittest import mock

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplan import collision as C
from jaxplan import validity
from jaxplan.trees import rrt
from tests import reference as ref

BOUNDS = np.array([100.0, 100.0], np.float32)
K = 4  # every test map is padded to K boxes so that all share one compiled program
CFG = rrt.RRTConfig(capacity=128, path_capacity=64)


def _boxes(*rows):
    b = np.zeros((K, 4), np.float32)
    m = np.zeros((K,), bool)
    for i, r in enumerate(rows):
        b[i], m[i] = r, True
    return b, m


def _view(boxes, mask):
    return validity.make_view(jnp.asarray(boxes), jnp.asarray(mask), jnp.asarray(BOUNDS))


# A wall at x in [45, 55] with a gap y in (70, 85): the straight line start -> goal is blocked.
GAP = _boxes([45, 0, 55, 70], [45, 85, 55, 100])
# The goal (90, 50) walled in by a closed ring: no solution.
RING = _boxes([75, 35, 80, 65], [95, 35, 100, 65], [75, 35, 100, 40], [75, 60, 100, 65])
START = np.array([10.0, 50.0], np.float32)
GOAL = np.array([90.0, 50.0], np.float32)


@functools.partial(jax.jit, static_argnames="cfg")
def _solve(keys, view, start, goal, budget, cfg):
    def one(key):
        state = rrt.birrt_init(start, goal, cfg)
        state, counters = rrt.grow(state, view, key, max_checks=budget, cfg=cfg)
        path, ok = rrt.extract_path(state, cfg)
        return state, counters, path, ok

    return jax.vmap(one)(keys)


def _keys(n, seed=0):
    base = jax.random.key(seed)
    return jax.vmap(lambda i: jax.random.fold_in(base, i))(jnp.arange(n))


@functools.cache
def _run(name, n, budget, seed=0):
    """``n`` trials with keys ``fold_in(key(seed), i)``, vmapped in batches of 8.

    All tests share the compiled programs for batch sizes 8 and 1 (compiles dominate the time).
    """
    boxes, mask = {"gap": GAP, "ring": RING}[name]
    keys = _keys(n, seed)
    outs = [_solve(keys[i:i + 8], _view(boxes, mask), jnp.asarray(START), jnp.asarray(GOAL),
                   jnp.int32(budget), CFG) for i in range(0, n, 8)]
    out = jax.tree_util.tree_map(lambda *a: np.concatenate([np.asarray(x) for x in a]), *outs)
    return out, (boxes, mask)


_extract = jax.jit(rrt.extract_path, static_argnums=1)


# Calls of the geometry layer, counted at run time by callbacks traced into _iterate.
CALLS = {"nn": 0, "checks": 0}


def _count_nn(_):
    CALLS["nn"] += 1


def _count_check(a, b):
    CALLS["checks"] += int(np.any(a != b))  # a zero-length segment is not a check


def _counted_nearest(tree, q, mask=None, real=rrt.nearest):
    jax.debug.callback(_count_nn, q)
    return real(tree, q, mask)


def _counted_contact(view, a, b, real=validity.segment_contact):
    jax.debug.callback(_count_check, a, b)
    return real(view, a, b)


@jax.jit
def _iterate(state, view, key, goal_bias):
    """birrt_iteration, instrumented (the patches are active only while tracing)."""
    cfg = dataclasses.replace(CFG, goal_bias=goal_bias)  # used arithmetically only
    with (mock.patch.object(rrt, "nearest", _counted_nearest),
          mock.patch.object(validity, "segment_contact", _counted_contact)):
        return rrt.birrt_iteration(state, view, key, cfg)


_add_node = jax.jit(rrt.add_node)
_nearest = jax.jit(rrt.nearest)
_branch = jax.jit(rrt.branch_to_root, static_argnums=2)


@jax.jit
def _extend_j(tree, view, q, max_step, min_advance):
    # The float fields are only used arithmetically, so hand cases share one compiled EXTEND.
    return rrt.extend(tree, view, q, rrt.RRTConfig(max_step=max_step, min_advance=min_advance))


def _tree(*points, parents=None, capacity=8):
    t = rrt.tree_init(jnp.asarray(points[0], jnp.float32), capacity)
    for i, p in enumerate(points[1:], start=1):
        par = 0 if parents is None else parents[i - 1]
        t, _ = _add_node(t, jnp.asarray(p, jnp.float32), jnp.int32(par))
    return t


def _extend(tree, boxes_mask, q, max_step=float("inf"), min_advance=1.0):
    t, status, index, counters = _extend_j(tree, _view(*boxes_mask), jnp.asarray(q, jnp.float32),
                                           jnp.float32(max_step), jnp.float32(min_advance))
    return t, int(status), int(index), (int(counters.checks), int(counters.nn))


# --------------------------------------------------------------------------------------------
# Trees and EXTEND on hand cases


def test_tree_init_nearest_add_node():
    t = rrt.tree_init(jnp.array([1.0, 2.0]), 8)
    assert t.nodes.shape == (8, 2) and int(t.count) == 1
    np.testing.assert_array_equal(t.parent, np.full(8, -1))
    t, i = _add_node(t, jnp.array([50.0, 50.0]), jnp.int32(0))
    t, j = _add_node(t, jnp.array([90.0, 90.0]), jnp.int32(1))
    assert (int(i), int(j), int(t.count)) == (1, 2, 3)
    np.testing.assert_array_equal(t.parent[:4], [-1, 0, 1, -1])
    np.testing.assert_array_equal(t.nodes[3:], np.broadcast_to([1.0, 2.0], (5, 2)))
    assert int(_nearest(t, jnp.array([60.0, 55.0]))) == 1
    assert int(_nearest(t, jnp.array([0.0, 0.0]))) == 0
    # Unused rows never win the nearest-neighbour query.
    t1 = rrt.tree_init(jnp.array([99.0, 99.0]), 8)
    t1 = t1._replace(nodes=t1.nodes.at[1:].set(0.0))
    assert int(_nearest(t1, jnp.array([0.0, 0.0]))) == 0
    # A full tree is left unchanged.
    full = _tree([10, 50], *[[20, 10 * k] for k in range(7)])
    assert int(full.count) == 8
    again, k = _add_node(full, jnp.array([5.0, 5.0]), jnp.int32(0))
    assert int(k) == -1
    jax.tree_util.tree_map(np.testing.assert_array_equal, again, full)


def test_extend_free_is_reached_and_adds_the_sample():
    t = _tree([10, 50])
    t2, status, index, counters = _extend(t, GAP, [30, 70])
    assert (status, index, counters) == (rrt.REACHED, 1, (1, 1))
    np.testing.assert_array_equal(t2.nodes[1], [30, 70])
    assert int(t2.parent[1]) == 0 and int(t2.count) == 2


def test_extend_max_step_is_advanced():
    t = _tree([10, 50])
    t2, status, index, counters = _extend(t, GAP, [40, 10], max_step=25.0)
    assert (status, index, counters) == (rrt.ADVANCED, 1, (1, 1))
    np.testing.assert_allclose(t2.nodes[1], [10 + 15, 50 - 20], atol=1e-5)  # |(30,-40)| = 50
    # A sample within max_step is reached exactly.
    _, status, _, _ = _extend(t, GAP, [20, 60], max_step=25.0)
    assert status == rrt.REACHED


@pytest.mark.parametrize("q_near,q,max_step", [
    ([10, 50], [90, 50], float("inf")),   # straight into the wall's face x = 45
    ([10, 10], [90, 70], float("inf")),   # oblique, face x = 45
    ([50, 78], [50, 0], float("inf")),    # inside the gap, down into the face y = 70
    ([20, 99], [90, 90], float("inf")),   # the upper box's face x = 45
    ([44, 72], [70, 40], float("inf")),   # passes the corner (45, 70), enters through the top
    ([10, 50], [90, 50], 60.0),           # a step shorter than the sample, blocked
])
def test_extend_blocked_adds_the_midpoint_to_the_first_contact(q_near, q, max_step):
    boxes, mask = GAP
    corners = np.array([[0, 0], [0, 100], [100, 0], [100, 100]], np.float32)
    far = corners[np.argmax(np.linalg.norm(corners - np.asarray(q), axis=1))]
    t = _tree(q_near, far)  # a second node farther from q, so the new node's index is 2
    t2, status, index, counters = _extend(t, GAP, q, max_step=max_step)
    assert (status, index, counters) == (rrt.ADVANCED, 2, (1, 1))
    a = np.asarray(q_near, np.float64)
    d = np.asarray(q, np.float64) - a
    target = a + min(1.0, max_step / np.linalg.norm(d)) * d
    target32 = np.asarray(target, np.float32)
    ts = [ref.first_contact_exact(a, target32, b) for b in boxes[mask]]
    t_star = min(x for x in ts if x is not None)
    want = [Fraction(float(a[k])) + t_star / 2 * (Fraction(float(target32[k]))
                                                   - Fraction(float(a[k]))) for k in range(2)]
    got = np.asarray(t2.nodes[2])
    np.testing.assert_allclose(got, [float(w) for w in want], rtol=0, atol=1e-4)
    assert int(t2.parent[2]) == 0
    # The new point and edge are free (exact rational tests).
    assert not any(ref.seg_box_exact(got, got, b) for b in boxes[mask])
    assert not any(ref.seg_box_exact(a, got, b) for b in boxes[mask])


def test_extend_blocked_short_advance_is_trapped():
    t = _tree([44, 50])
    # Contact after 1 unit: the midpoint would advance only 0.5 < min_advance = 1.
    t2, status, index, counters = _extend(t, GAP, [90, 50])
    assert (status, index, counters) == (rrt.TRAPPED, -1, (1, 1))
    jax.tree_util.tree_map(np.testing.assert_array_equal, t2, t)
    # With min_advance 0.25 the same EXTEND advances half a unit.
    t3, status, index, _ = _extend(t, GAP, [90, 50], min_advance=0.25)
    assert (status, index) == (rrt.ADVANCED, 1)
    np.testing.assert_allclose(t3.nodes[1], [44.5, 50], atol=1e-4)
    # Touching an obstacle already: no advance at all.
    _, status, _, _ = _extend(_tree([45, 50]), GAP, [90, 50], min_advance=0.0)
    assert status == rrt.TRAPPED


def test_extend_to_an_existing_node_is_reached_without_a_check():
    t = _tree([10, 50], [30, 30])
    t2, status, index, counters = _extend(t, GAP, [30, 30])
    assert (status, index, counters) == (rrt.REACHED, 1, (0, 1))
    jax.tree_util.tree_map(np.testing.assert_array_equal, t2, t)


def test_extend_on_a_full_tree_is_trapped():
    t = _tree([10, 50], *[[20, 10 * k] for k in range(7)])
    assert int(t.count) == t.nodes.shape[0]
    t2, status, index, counters = _extend(t, GAP, [30, 70])
    assert (status, index, counters) == (rrt.TRAPPED, -1, (1, 1))
    jax.tree_util.tree_map(np.testing.assert_array_equal, t2, t)


@jax.jit
def _pair_and_singles(pair, view, q, mask):
    cfg = rrt.RRTConfig(capacity=8, max_step=30.0)
    both = rrt.extend_pair(pair, view, q, cfg=cfg, mask=mask)
    one = [rrt.extend(jax.tree.map(lambda x, k=k: x[k], pair), view, q, cfg, mask[k])
           for k in (0, 1)]
    return both, jax.tree.map(lambda a, b: jnp.stack([a, b]), *one)


def test_extend_pair_is_two_extends_bit_for_bit():
    """Both trees' EXTEND as one vmapped call: every output equals the two calls', compiled,
    over free, blocked, degenerate, short and full-tree cases and masked nearest searches."""
    rng = np.random.default_rng(3)
    trees = [_tree([10, 50], [30, 60], [40, 20]),
             _tree([90, 50], *[[60 + 3 * k, 10 * k + 5] for k in range(7)])]  # full
    pair = jax.tree.map(lambda a, b: jnp.stack([a, b]), *trees)
    view = _view(*GAP)
    qs = [[30, 60], [90, 50], [70, 50], [46, 10], [50, 80]] + rng.uniform(0, 100, (20, 2)).tolist()
    for i, q in enumerate(qs):
        mask = jnp.asarray(rng.random((2, 8)) < 0.6).at[:, 0].set(True)
        if i % 3 == 0:
            mask = jnp.ones((2, 8), bool)
        both, singles = _pair_and_singles(pair, view, jnp.asarray(q, jnp.float32), mask)
        for a, b in zip(jax.tree.leaves(both), jax.tree.leaves(singles), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        pair = both[0]  # grow on: later cases start from bigger trees
    assert int(pair.count[0]) > 3 and int(pair.count[1]) == 8


def test_extend_pair_reports_two_lookups_to_the_audit():
    from jaxplan import audit

    notes = []
    pair = jax.tree.map(lambda a, b: jnp.stack([a, b]), _tree([10, 50]), _tree([90, 50]))
    with audit.observing(lambda tag, amount: notes.append((tag, amount))):
        _, _, _, c = rrt.extend_pair(pair, _view(*GAP), jnp.array([30.0, 60.0]),
                                     cfg=rrt.RRTConfig(capacity=8), mask=jnp.ones((2, 8), bool))
    assert [t for t, _ in notes] == ["nn", "segment_contact"]
    assert int(notes[0][1]) == 2 and int(notes[1][1]) == int(c.checks[0] + c.checks[1]) == 2


def test_branch_to_root():
    t = _tree([0, 0], [1, 0], [2, 0], [1, 5], [3, 0], parents=[0, 1, 0, 2])
    pts, n = _branch(t, jnp.int32(4), 6)
    assert int(n) == 4
    np.testing.assert_array_equal(pts, [[3, 0], [2, 0], [1, 0], [0, 0], [0, 0], [0, 0]])
    pts, n = _branch(t, jnp.int32(4), 2)  # does not fit: the full length is reported
    assert int(n) == 4
    np.testing.assert_array_equal(pts, [[3, 0], [2, 0]])
    pts, n = _branch(t, jnp.int32(3), 6)
    assert int(n) == 2
    np.testing.assert_array_equal(pts[:3], [[1, 5], [0, 0], [0, 0]])
    _, n = _branch(t, jnp.int32(0), 6)
    assert int(n) == 1
    _, n = _branch(t, jnp.int32(-1), 6)
    assert int(n) == 0


# --------------------------------------------------------------------------------------------
# Bidirectional iterations


def test_goal_sample_on_a_clear_line_connects_in_one_iteration():
    view = _view(*_boxes())
    s = rrt.birrt_init(jnp.asarray(START), jnp.asarray(GOAL), CFG)
    s2, c = _iterate(s, view, jax.random.key(3), jnp.float32(1.0))
    # Goal tree: q is its root (no check). Start tree: one free check.
    assert (int(c.checks), int(c.nn)) == (1, 2)
    assert bool(s2.connected)
    np.testing.assert_array_equal(s2.bridge, [1, 0])
    path, ok = _extract(s2, CFG)
    assert bool(ok) and int(path.length) == 2
    np.testing.assert_array_equal(path.points[:2], [START, GOAL])
    np.testing.assert_array_equal(path.points[2:], np.broadcast_to(GOAL, (62, 2)))
    # Once connected nothing happens and nothing is counted.
    s3, c = _iterate(s2, view, jax.random.key(4), jnp.float32(0.0))
    assert (int(c.checks), int(c.nn)) == (0, 0)
    jax.tree_util.tree_map(np.testing.assert_array_equal, s3, s2)
    # Blocked by the wall: the start tree advances to the midpoint, no merge.
    s4, c = _iterate(s, _view(*GAP), jax.random.key(3), jnp.float32(1.0))
    assert (int(c.checks), int(c.nn)) == (1, 2)
    assert not bool(s4.connected) and int(s4.start.count) == 2 and int(s4.goal.count) == 1
    np.testing.assert_allclose(s4.start.nodes[1], [27.5, 50], atol=1e-4)
    path, ok = _extract(s4, CFG)
    assert not bool(ok) and int(path.length) == 1
    assert (np.asarray(path.points) == START).all()


def test_birrt_init_with_start_at_goal_is_connected():
    s = rrt.birrt_init(jnp.asarray(GOAL), jnp.asarray(GOAL), CFG)
    assert bool(s.connected)
    np.testing.assert_array_equal(s.bridge, [0, 0])
    path, ok = _extract(s, CFG)
    assert bool(ok) and int(path.length) == 1
    assert (np.asarray(path.points) == GOAL).all()


def test_counters_match_an_instrumented_count():
    """NN lookups and (non-degenerate) collision checks counted where they are executed."""

    def run(boxes_mask, key, max_iterations):
        jax.effects_barrier()
        CALLS.update(nn=0, checks=0)
        state = rrt.birrt_init(jnp.asarray(START), jnp.asarray(GOAL), CFG)
        checks = nn = k = 0
        while not bool(state.connected) and k < max_iterations:
            state, c = _iterate(state, _view(*boxes_mask), jax.random.fold_in(key, k),
                                jnp.float32(CFG.goal_bias))
            checks, nn, k = checks + int(c.checks), nn + int(c.nn), k + 1
        jax.effects_barrier()
        assert nn == CALLS["nn"] == 2 * k
        assert checks == CALLS["checks"]
        return state, checks, nn, k

    # Unsolvable map, 40 iterations: free, blocked-midpoint and trapped EXTENDs.
    state, checks, _, k = run(RING, jax.random.key(2), 40)
    assert k == 40 and not bool(state.connected)
    assert k <= checks <= 2 * k and int(state.goal.count) > 1
    # Solvable map until connected; grow reproduces the same iterations and counts.
    key = jax.random.key(7)
    state, checks, nn, k = run(GAP, key, 500)
    assert bool(state.connected) and k >= 3
    assert k <= checks <= 2 * k
    grown, c, _, _ = _solve(key[None], _view(*GAP), jnp.asarray(START), jnp.asarray(GOAL),
                            jnp.int32(10_000), CFG)
    assert (int(c.checks[0]), int(c.nn[0])) == (checks, nn)
    for a, b in zip(jax.tree_util.tree_leaves(grown), jax.tree_util.tree_leaves(state),
                    strict=True):
        np.testing.assert_allclose(np.asarray(a)[0], b, atol=1e-4)


# --------------------------------------------------------------------------------------------
# Grown trees and extracted paths (64 trials each)


_ROWS = 64 * CFG.capacity  # every batch of segments / points is padded to this many rows


def _hits(a, b, boxes):
    """Segments ``a[i] -> b[i]`` hitting a box, through one compiled kernel (fixed shapes)."""
    n = a.shape[0]
    assert n <= _ROWS
    pad = np.zeros((_ROWS - n, 2), np.float32)
    hit = C.segments_hit_any(np.concatenate([a, pad]), np.concatenate([b, pad]), *boxes)
    return np.asarray(hit)[:n]


def _check_trees(tree, boxes):
    """Every node of a batch of trees is in the map and free, every edge is free."""
    nodes, parent, count = tree.nodes, tree.parent, tree.count  # (T, N, 2), (T, N), (T,)
    cap = nodes.shape[1]
    assert ((count >= 1) & (count <= cap)).all()
    used = np.arange(cap)[None, :] < count[:, None]  # (T, N)
    assert (parent[:, 0] == -1).all() and (parent[~used] == -1).all()
    kids = used.copy()
    kids[:, 0] = False
    assert ((parent >= 0) == kids).all()
    assert (parent < np.arange(cap)[None, :]).all()  # parents come first: no cycles
    assert ((nodes[used] >= 0) & (nodes[used] <= BOUNDS)).all()
    # All rows at once (fixed shapes: one compiled test), then keep the used ones.
    v = nodes.reshape(-1, 2)
    inside = _hits(v, v, boxes).reshape(used.shape)  # zero-length segments are points
    assert not inside[used].any()
    par = np.take_along_axis(nodes, np.maximum(parent, 0)[..., None], axis=1)
    hit = _hits(v, par.reshape(-1, 2), boxes).reshape(kids.shape)
    assert not hit[kids].any()


@pytest.mark.parametrize("name", ["gap", "ring"])
def test_every_tree_edge_is_free_and_inside_the_map(name):
    (state, _, _, _), boxes = _run(name, 64, 2000)
    for tree in (state.start, state.goal):
        _check_trees(tree, boxes)
    assert state.start.count.sum() + state.goal.count.sum() > 64 * 2 * 3
    if name == "ring":  # unsolvable: the trees grow until one is full
        assert not state.connected.any()
        assert (np.maximum(state.start.count, state.goal.count) == CFG.capacity).all()


def test_easy_map_is_solved_from_every_seed_and_paths_are_valid():
    (state, counters, path, ok), boxes = _run("gap", 64, 2000)
    assert ok.all() and state.connected.all()
    assert (counters.checks <= 2000).all()
    # Every segment is free (padding segments are zero-length at the free goal).
    pts = path.points
    assert not _hits(pts[:, :-1].reshape(-1, 2), pts[:, 1:].reshape(-1, 2), boxes).any()
    for i in range(64):
        n = int(path.length[i])
        p = path.points[i]
        assert 2 <= n <= CFG.path_capacity
        np.testing.assert_array_equal(p[0], START)
        np.testing.assert_array_equal(p[n - 1], GOAL)
        assert (p[n:] == GOAL).all()
        edges = set()
        for tree in (state.start, state.goal):
            nodes, par = tree.nodes[i], tree.parent[i]
            for j in range(1, int(tree.count[i])):
                a, b = tuple(nodes[j]), tuple(nodes[par[j]])
                edges |= {(a, b), (b, a)}
        for j in range(n - 1):
            assert (tuple(p[j]), tuple(p[j + 1])) in edges
        b0, b1 = state.bridge[i]
        np.testing.assert_array_equal(state.start.nodes[i][b0], state.goal.nodes[i][b1])


def test_path_that_does_not_fit_is_rejected():
    (state, _, paths, oks), _ = _run("gap", 64, 2000)
    i = int(np.argmax(paths.length))
    n = int(paths.length[i])
    assert bool(oks[i]) and n >= 3  # the wall forces a detour
    one = jax.tree_util.tree_map(lambda a: jnp.asarray(a[i]), state)
    path, ok = _extract(one, dataclasses.replace(CFG, path_capacity=n - 1))
    assert not bool(ok) and int(path.length) == 1
    assert path.points.shape == (n - 1, 2)
    assert (np.asarray(path.points) == START).all()
    path, ok = _extract(one, dataclasses.replace(CFG, path_capacity=n))
    assert bool(ok) and int(path.length) == n
    np.testing.assert_array_equal(path.points, paths.points[i][:n])


@pytest.mark.parametrize("budget", [0, 1, 7, 40])
def test_grow_never_spends_more_than_its_budget(budget):
    (state, counters, _, _), _ = _run("ring", 64, budget)
    checks = counters.checks
    assert (checks <= budget).all()
    # It stops only when the next iteration could overrun (or a tree is full).
    full = np.maximum(state.start.count, state.goal.count) == CFG.capacity
    assert ((checks + 2 > budget) | full).all()
    assert (counters.nn % 2 == 0).all()


def test_trials_do_not_depend_on_batch_size():
    (s8, c8, p8, ok8), _ = _run("gap", 8, 2000, seed=5)
    keys = _keys(8, seed=5)
    for i in (0, 3, 7):
        s1, c1, p1, ok1 = _solve(keys[i:i + 1], _view(*GAP), jnp.asarray(START),
                                 jnp.asarray(GOAL), jnp.int32(2000), CFG)
        for a, b in zip(jax.tree_util.tree_leaves((s1, c1, p1, ok1)),
                        jax.tree_util.tree_leaves((s8, c8, p8, ok8)), strict=True):
            np.testing.assert_array_equal(np.asarray(a)[0], b[i])  # bitwise
