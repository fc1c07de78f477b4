"""Tree surgery of the replanning RRTs (``jaxplan.trees.treeops``, ``forest`` and
``replan.prune``) against plain-Python references on random trees.

Random trees have random parents with their node indices permuted (root kept at 0), so
parents are often not lower than their children. Wherever collisions are checked, coordinates
are small integers (nodes in [0, 100], boxes below 150): the float64 reference of
``tests/reference.py`` is then exact, touching counts (closed boxes) and happens often, and a
box corner off a segment's line is at least 1e-2 from it in the kernel's normalised line
function, far beyond the kernel's conservative margin (about 1e-4 here), so library and
reference must agree exactly. Every function is jitted once at fixed shapes (capacity 64,
route capacity 16) and called on many cases.
"""

from __future__ import annotations

import functools
from collections import Counter

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplan import validity
from jaxplan.collision.segment import prepare_boxes
from jaxplan.planners import drrt, mprrt, replan
from jaxplan.trees import forest as F
from jaxplan.trees import rrt
from jaxplan.trees import treeops as T
from jaxplan.trees.rrt import Tree
from tests import reference as ref

N = 64  # tree capacity
CAP = 16  # route / path capacity
K = 16  # obstacle rows
SCALE = 100  # coordinates in [0, SCALE]
TOL = 1e-4  # collinearity tolerance of the re-rooting checks (float32 interpolation)

_prep = jax.jit(prepare_boxes)
_view = jax.jit(validity.make_view)
_invalidate4 = jax.jit(functools.partial(T.invalidate, chunk=4, block=16))  # several passes
_changed = jax.jit(lambda bp, mp, bc, mc: T.changed_rows(prepare_boxes(bp, mp),
                                                         prepare_boxes(bc, mc)))
_roots = jax.jit(T.component_roots)
_compact = jax.jit(T.compact)
_compact_order = jax.jit(T.compact_order)
_route = jax.jit(functools.partial(T.route, cap=CAP))
_reroot = jax.jit(lambda tree, rte, length, passed, pos, pair: T.reroot(
    tree, rte, length, passed=passed, pos=pos, pair=pair))
_append = jax.jit(T.append_chain)
_select = jax.jit(F.select, static_argnames="min_nodes")
_add_node = jax.jit(rrt.add_node)


# ---------------------------------------------------------------------------------------------
# Helpers: random trees and boxes, plain-Python tree walks.


def i32(x):
    return np.asarray(x, np.int32)


def f32(x):
    return np.asarray(x, np.float32)


def make_tree(nodes, parent, count) -> Tree:
    return Tree(f32(nodes), i32(parent), i32(count))


def np_tree(tree: Tree):
    return (np.asarray(tree.nodes).copy(), np.asarray(tree.parent).astype(int).copy(),
            int(tree.count))


def random_tree(rng, n=N, count=None, chain=0.5, integer=True, dup=0.05):
    """``(nodes (n,2) float32, parent (n,) int, count)``: a random tree on ``count`` nodes.

    Built in topological order (node j's parent is j-1 with probability ``chain``, else a
    uniform earlier node), then the labels 1..count-1 are permuted. A few nodes (``dup``)
    sit exactly on their parent (zero-length edges). Unused rows hold the root, parent -1.
    """
    m = int(rng.integers(1, n + 1)) if count is None else int(count)
    topo = np.full(m, -1)
    for j in range(1, m):
        topo[j] = j - 1 if rng.random() < chain else int(rng.integers(0, j))
    label = np.concatenate([[0], 1 + rng.permutation(m - 1)]).astype(int)
    if integer:
        pos = rng.integers(0, SCALE + 1, (m, 2)).astype(np.float32)
    else:
        pos = rng.uniform(0, SCALE, (m, 2)).astype(np.float32)
    for j in range(1, m):
        if rng.random() < dup:
            pos[j] = pos[topo[j]]
    nodes = np.repeat(pos[:1], n, 0)
    parent = np.full(n, -1, int)
    nodes[label] = pos
    parent[label[1:]] = label[topo[1:]]
    return nodes, parent, m


def random_boxes(rng, k=K, max_size=30):
    lo = rng.integers(0, SCALE, (k, 2))
    size = rng.integers(0, max_size + 1, (k, 2))
    return np.concatenate([lo, lo + size], 1).astype(np.float32)


def walk(parent, i):
    """Node indices from ``i`` up to its root (parent -1), failing on a cycle."""
    out = [int(i)]
    while parent[out[-1]] >= 0:
        out.append(int(parent[out[-1]]))
        assert len(out) <= len(parent), f"cycle through node {i}"
    return out


def roots(parent, count):
    """``(count,) int``: the root of every in-use node (memoised walks), failing on a cycle."""
    out = {}
    for i in range(count):
        path, j = [], i
        while j not in out and parent[j] >= 0:
            path.append(j)
            j = int(parent[j])
            assert len(path) <= len(parent), f"cycle through node {i}"
        r = out.get(j, j)
        for v in path:
            out[v] = r
        out[j] = r
    return np.array([out[i] for i in range(count)], int)


def edge_free(nodes, parent, count, boxes):
    """``(n,) bool``: the edge from node i to its parent touches none of ``boxes`` (float64
    reference); True for nodes without an edge."""
    n = len(parent)
    has = (np.arange(n) < count) & (parent >= 0)
    if len(boxes) == 0:
        return np.ones(n, bool)
    hit = ref.seg_box_f64(nodes, nodes[np.clip(parent, 0, None)], boxes).any(1)
    return ~(has & hit)


def path_free(nodes, parent, count, boxes):
    """``(n,) bool``: in-use nodes whose whole path to the root is free."""
    free = edge_free(nodes, parent, count, boxes)
    out = np.zeros(len(parent), bool)
    for i in range(count):
        out[i] = all(free[j] for j in walk(parent, i)[:-1])
    return out


def expected_compact(nodes, parent, count, keep):
    """Plain-Python compaction: ``(nodes, parent, count, remap)``."""
    n = len(parent)
    kept = [i for i in range(count) if keep[i]]
    remap = np.full(n, -1, int)
    remap[kept] = np.arange(len(kept))
    new_nodes = np.repeat(nodes[:1], n, 0)
    new_parent = np.full(n, -1, int)
    for j, i in enumerate(kept):
        new_nodes[j] = nodes[i]
        new_parent[j] = remap[parent[i]] if parent[i] >= 0 else -1
    return new_nodes, new_parent, len(kept), remap


def assert_tree_equal(tree: Tree, nodes, parent, count, what=""):
    got_nodes, got_parent, got_count = np_tree(tree)
    assert got_count == count, what
    np.testing.assert_array_equal(got_nodes, nodes, err_msg=what)
    np.testing.assert_array_equal(got_parent, parent, err_msg=what)


def test_random_trees_have_parents_above_children():
    # The generator must produce the layouts the library may not assume away.
    rng = np.random.default_rng(0)
    above = 0
    for _ in range(20):
        _, parent, m = random_tree(rng, count=40)
        above += int(np.sum(parent[:m] > np.arange(m)))
        for i in range(m):
            assert walk(parent, i)[-1] == 0
    assert above > 100


# ---------------------------------------------------------------------------------------------
# 1. changed_rows / invalidate


def _reference_invalidate(nodes, parent, count, boxes, live):
    a, b = nodes.astype(np.float64), nodes[np.clip(parent, 0, None)].astype(np.float64)
    has = (np.arange(len(parent)) < count) & (parent >= 0)
    bx = boxes[live].astype(np.float64)
    if len(bx) == 0:
        return np.zeros(len(parent), bool), 0
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    over = ((lo[:, None, 0] <= bx[None, :, 2]) & (hi[:, None, 0] >= bx[None, :, 0])
            & (lo[:, None, 1] <= bx[None, :, 3]) & (hi[:, None, 1] >= bx[None, :, 1]))
    near = has & over.any(1)
    hit = ref.seg_box_f64(a, b, bx).any(1)
    return near & hit, int(near.sum())


def test_invalidate_matches_reference_over_several_passes():
    rng = np.random.default_rng(1)
    late_cuts = 0  # cuts only a box after the first pass (chunk 4) makes
    later_block = 0  # cuts of edges past the first block of 16 rows
    total_cuts = total_checks = 0
    for case in range(300):
        nodes, parent, count = random_tree(rng, dup=0.1)
        boxes = random_boxes(rng, max_size=int(rng.choice([5, 20, 40])))
        mask = rng.random(K) < 0.75
        nc = 11 if case % 3 == 0 else int(rng.integers(0, K + 1))
        changed = np.zeros(K, bool)
        changed[rng.choice(K, nc, replace=False)] = True
        if case % 3 == 0:
            mask[changed] = True
        cut, checks = _invalidate4(make_tree(nodes, parent, count), _prep(boxes, mask),
                                   jnp.asarray(changed))
        want_cut, want_checks = _reference_invalidate(nodes, parent, count, boxes,
                                                      changed & mask)
        np.testing.assert_array_equal(np.asarray(cut), want_cut, err_msg=f"case {case}")
        assert int(checks) == want_checks, f"case {case}"
        first = np.flatnonzero(changed)[:4]
        only_first = np.zeros(K, bool)
        only_first[first] = True
        c1, _ = _reference_invalidate(nodes, parent, count, boxes, only_first & mask)
        late_cuts += int(np.sum(want_cut & ~c1))
        later_block += int(want_cut[16:].sum())
        total_cuts += int(want_cut.sum())
        total_checks += want_checks
    # The cases exercise cuts, near-but-free edges and cuts from later passes.
    assert late_cuts > 20 and total_cuts > 200 and total_checks > total_cuts
    assert later_block > 100


def test_invalidate_by_blocks_equals_all_rows_at_once_under_vmap():
    """Trees of different counts in one vmapped call (the loop runs to the largest): every
    block size gives the answer of testing all rows in one block."""
    rng = np.random.default_rng(4)
    trees = [random_tree(rng, count=c, dup=0.1) for c in (1, 5, 17, 40, 64, 33)]
    nodes, parent, count = (np.stack(x) for x in zip(*trees, strict=True))
    boxes = np.stack([random_boxes(rng, max_size=40) for _ in trees])
    mask = rng.random((len(trees), K)) < 0.75
    changed = jnp.asarray(rng.random((len(trees), K)) < 0.5)
    bs = jax.vmap(prepare_boxes)(f32(boxes), mask)
    tree = make_tree(nodes, parent, count)
    outs = [jax.jit(jax.vmap(functools.partial(T.invalidate, chunk=4, block=blk)))(
        tree, bs, changed) for blk in (N, 16, 7, 1)]
    assert int(outs[0][0].sum()) > 10
    for cut, checks in outs[1:]:
        np.testing.assert_array_equal(np.asarray(cut), np.asarray(outs[0][0]))
        np.testing.assert_array_equal(np.asarray(checks), np.asarray(outs[0][1]))


def test_invalidate_with_nothing_changed_is_free():
    rng = np.random.default_rng(2)
    nodes, parent, count = random_tree(rng, count=N)
    boxes = random_boxes(rng, max_size=60)
    cut, checks = _invalidate4(make_tree(nodes, parent, count), _prep(boxes, np.ones(K, bool)),
                               jnp.zeros(K, bool))
    assert not np.asarray(cut).any() and int(checks) == 0


def test_changed_rows_flags_rows_whose_box_or_mask_differs():
    rng = np.random.default_rng(3)
    both_padding_moved = 0
    for _ in range(100):
        bp = random_boxes(rng)
        mp = rng.random(K) < 0.7
        bc, mc = bp.copy(), mp.copy()
        move = rng.random(K) < 0.3
        for r in np.flatnonzero(move):
            c = rng.integers(0, 4, int(rng.integers(1, 5)))
            bc[r, c] += rng.choice([-1.0, 0.5, 3.0], len(c)).astype(np.float32)
        flip = rng.random(K) < 0.2
        mc[flip] = ~mc[flip]
        want = (mp != mc) | (mp & mc & (bp != bc).any(1))
        both_padding_moved += int(np.sum(~mp & ~mc & (bp != bc).any(1)))
        np.testing.assert_array_equal(np.asarray(_changed(bp, mp, bc, mc)), want)
    assert both_padding_moved > 10  # padding rows compare equal whatever they hold


# ---------------------------------------------------------------------------------------------
# 2. component_roots


def test_component_roots_of_random_forests():
    rng = np.random.default_rng(4)
    for case in range(100):
        order = rng.permutation(N)
        parent = np.full(N, -1, int)
        p_root = rng.choice([0.02, 0.1, 0.3])
        for j in range(1, N):
            if rng.random() > p_root:  # mostly deep: parent among the last few in the order
                parent[order[j]] = order[int(rng.integers(max(0, j - 3), j))]
        got = np.asarray(_roots(i32(parent)))
        want = [walk(parent, i)[-1] for i in range(N)]
        np.testing.assert_array_equal(got, want, err_msg=f"case {case}")
        assert got.dtype == np.int32


def test_component_roots_under_vmap_equal_one_at_a_time():
    # Lanes of different depths in one vmapped call (its loop runs to the deepest lane).
    rng = np.random.default_rng(5)
    chain = np.append(np.arange(1, N), -1)
    flat = np.full(N, -1)
    star = np.where(np.arange(N) == 0, -1, 0)
    rand = np.array([-1] + [int(rng.integers(0, j)) for j in range(1, N)])
    batch = i32(np.stack([chain, flat, star, rand]))
    got = np.asarray(jax.jit(jax.vmap(T.component_roots))(batch))
    for row, parent in zip(got, batch, strict=True):
        np.testing.assert_array_equal(row, [walk(parent, i)[-1] for i in range(N)])


@pytest.mark.parametrize("n", [1, 2, 3, 63, 64, 65, 100])
def test_component_roots_of_longest_chains(n):
    down = np.append(np.arange(1, n), -1)  # i -> i + 1: depth n - 1, parents above children
    np.testing.assert_array_equal(np.asarray(T.component_roots(i32(down))),
                                  np.full(n, n - 1))
    up = np.arange(-1, n - 1)  # i -> i - 1
    np.testing.assert_array_equal(np.asarray(T.component_roots(i32(up))),
                                  np.zeros(n))


# ---------------------------------------------------------------------------------------------
# 3. compact


def test_compact_matches_reference():
    rng = np.random.default_rng(5)
    for case in range(150):
        nodes, parent, count = random_tree(rng)
        # A forest: some in-use nodes lost their parent edge (cut) before compaction.
        cut = (rng.random(N) < 0.1) & (np.arange(N) > 0)
        parent = np.where(cut, -1, parent)
        keep = rng.random(N) < rng.choice([0.2, 0.6, 0.95])  # also True on unused rows
        keep[0] = True
        got, remap = _compact(make_tree(nodes, parent, count), jnp.asarray(keep))
        w_nodes, w_parent, w_count, w_remap = expected_compact(nodes, parent, count, keep)
        assert_tree_equal(got, w_nodes, w_parent, w_count, f"case {case}")
        np.testing.assert_array_equal(np.asarray(remap), w_remap)
        # Unused rows hold the root and parent -1; remap sends each kept node to its row.
        g_nodes, g_parent, g_count = np_tree(got)
        assert (g_nodes[g_count:] == nodes[0]).all() and (g_parent[g_count:] == -1).all()
        r = np.asarray(remap)
        np.testing.assert_array_equal(g_nodes[r[r >= 0]], nodes[r >= 0])
        # compact_order's order: the old index of each new row (its inverse on kept rows).
        order = np.asarray(_compact_order(make_tree(nodes, parent, count), jnp.asarray(keep))[2])
        np.testing.assert_array_equal(order[:g_count], np.nonzero(r >= 0)[0])


def test_remap_index():
    remap = i32([0, -1, 1, 2, -1])
    got = T.remap_index(remap, i32([[-1, 0, 1], [2, 3, 4]]))
    np.testing.assert_array_equal(np.asarray(got), [[-1, 0, -1], [1, 2, -1]])


# ---------------------------------------------------------------------------------------------
# 4. DRRT trimming end to end, 5. MP-RRT pruning and the forest


RRT_CFG = rrt.RRTConfig(capacity=N, path_capacity=CAP)
KB = 8  # obstacle rows of the end-to-end prune tests


def _prune_fn(cfg):
    """``(state, view) -> state``: one tick's invalidation and prune, as ``step`` does it."""
    def f(state, view):
        changed = T.changed_rows(state.prev, view.boxes)
        cut_s, _ = T.invalidate(state.start, view.boxes, changed, chunk=cfg.changed_chunk)
        cut_g, _ = T.invalidate(state.goal_tree, view.boxes, changed, chunk=cfg.changed_chunk)
        return replan.prune(cfg, state, cut_s, cut_g)
    return jax.jit(f)


def _base_state(planner):
    boxes = np.zeros((KB, 4), np.float32)
    view = _view(boxes, np.zeros(KB, bool), f32([SCALE, SCALE]))
    return planner.init(planner.default_params(), jax.random.PRNGKey(0), f32([1.0, 1.0]),
                        f32([99.0, 99.0]), view)


@functools.cache
def _drrt():
    """DRRT-noadv's config, its jitted prune and an initial state (built once)."""
    cfg = drrt.drrt_config(False, rrt=RRT_CFG)
    planner = drrt.make_drrt(advance=False, rrt=RRT_CFG)
    return cfg, _prune_fn(cfg), _base_state(planner)


def test_drrt_trims_exactly_the_nodes_whose_path_crosses_an_obstacle():
    cfg, prune, base = _drrt()
    assert cfg.waypoints == 64 and cfg.forest_size == 0 and not cfg.advance
    w = cfg.waypoints
    rng = np.random.default_rng(6)
    seen = Counter()
    for case in range(60):
        trees = [random_tree(rng, chain=rng.choice([0.3, 0.8]), dup=0.1) for _ in range(2)]
        nb = int(rng.integers(0, KB + 1))
        boxes = random_boxes(rng, KB, max_size=int(rng.choice([10, 25, 50])))
        mask = np.arange(KB) < nb
        view = _view(boxes, mask, f32([SCALE, SCALE]))
        ns = trees[0][2]
        goal_at = int(rng.integers(-1, ns))
        pair = rng.integers(-1, ns, 2)
        sentinel = np.full((w, 2), -7.0, np.float32)
        state = base._replace(
            start=make_tree(*trees[0]), goal_tree=make_tree(*trees[1]),
            prev=_prep(boxes, np.zeros(KB, bool)),  # all padding: every box is new
            goal_at=i32(goal_at), pair=i32(pair),
            cache=jnp.asarray(sentinel), cache_n=i32(5))
        out = prune(state, view)

        trimmed_pos = []
        for t, (tree, (nodes, parent, count)) in enumerate(
                zip((out.start, out.goal_tree), trees, strict=True)):
            survive = path_free(nodes, parent, count, boxes[mask])
            w_nodes, w_parent, w_count, remap = expected_compact(nodes, parent, count, survive)
            assert_tree_equal(tree, w_nodes, w_parent, w_count, f"case {case} tree {t}")
            # The same, as the issue states it: surviving (position, parent position) pairs
            # are exactly those of the nodes whose path to the root is free.
            g_nodes, g_parent, g_count = np_tree(tree)
            got = Counter((tuple(g_nodes[i]), tuple(g_nodes[g_parent[i]]) if i else None)
                          for i in range(g_count))
            want = Counter((tuple(nodes[i]), tuple(nodes[parent[i]]) if i else None)
                           for i in range(count) if survive[i])
            assert got == want
            assert all(walk(g_parent, i)[-1] == 0 for i in range(g_count))
            trimmed_pos += [tuple(nodes[i]) for i in range(count) if not survive[i]]
            if t == 0:
                assert int(out.goal_at) == (remap[goal_at] if goal_at >= 0 else -1)
                np.testing.assert_array_equal(
                    np.asarray(out.pair), [remap[p] if p >= 0 else -1 for p in pair])

        total = len(trimmed_pos)
        cache, cache_n = np.asarray(out.cache), int(out.cache_n)
        if total == 0:
            assert cache_n == 5
            np.testing.assert_array_equal(cache, sentinel)
            seen["none trimmed"] += 1
        else:
            assert cache_n == min(total, w)
            cached = Counter(map(tuple, cache[:cache_n]))
            assert not cached - Counter(trimmed_pos)  # only trimmed nodes, each at most once
            if total <= w:
                assert cached == Counter(trimmed_pos)
            seen["more than cache" if total > w else "some trimmed"] += 1
    assert min(seen.values()) >= 5 and len(seen) == 3, seen


@pytest.mark.parametrize("trim_s,trim_g", [(60, 60), (20, 63), (63, 10)])
def test_drrt_waypoint_cache_spreads_over_both_trees(trim_s, trim_g):
    # Every edge crosses a box over the whole map: everything but the roots is trimmed. The
    # robot tree lies left of x = 50, the goal tree right of it, so each cached waypoint
    # tells its tree; an even spread takes them in proportion to the trimmed nodes.
    cfg, prune, base = _drrt()
    w = cfg.waypoints
    rng = np.random.default_rng(trim_s)
    nodes_s, parent_s, _ = random_tree(rng, count=trim_s + 1)
    nodes_g, parent_g, _ = random_tree(rng, count=trim_g + 1)
    nodes_s[:, 0] = nodes_s[:, 0] // 3  # x in [0, 33]
    nodes_g[:, 0] = 67 + nodes_g[:, 0] // 3  # x in [67, 100]
    boxes = np.array([[0, 0, SCALE, SCALE]] + [[0, 0, 0, 0]] * (KB - 1), np.float32)
    mask = np.arange(KB) < 1
    state = base._replace(start=make_tree(nodes_s, parent_s, trim_s + 1),
                          goal_tree=make_tree(nodes_g, parent_g, trim_g + 1),
                          prev=_prep(boxes, np.zeros(KB, bool)))
    out = prune(state, _view(boxes, mask, f32([SCALE, SCALE])))
    assert int(out.start.count) == 1 and int(out.goal_tree.count) == 1
    total = trim_s + trim_g
    assert int(out.cache_n) == min(total, w)
    cached = np.asarray(out.cache)[:int(out.cache_n)]
    from_start = int(np.sum(cached[:, 0] < 50))
    assert abs(from_start - w * trim_s / total) <= 1.5, from_start


def _reference_forest_prune(trees, boxes, saved, now, size, min_nodes):
    """Plain-Python MP-RRT prune: cut every in-use edge touching a box, keep the main
    components and the ``size`` newest components (ties: lower tree, then lower root index)
    with at least ``min_nodes`` nodes; ``saved`` maps (tree, root) to an age. Returns the
    expected trees and forest table (a set of (tree, new root, age)) and statistics."""
    cand, cut_parents, roots_of = [], [], []
    for t, (nodes, parent, count) in enumerate(trees):
        free = edge_free(nodes, parent, count, boxes)
        par = np.where(free, parent, -1)
        comp = roots(par, count)
        cut_parents.append(par)
        roots_of.append(comp)
        for r in np.unique(comp):
            if r == 0:
                continue
            n_r = int(np.sum(comp == r))
            if n_r >= min_nodes:
                age = saved.get((t, int(r)), now)
                cand.append((-age, t * N + int(r), t, int(r), age))
    cand.sort()
    chosen = {(t, r): age for _, _, t, r, age in cand[:size]}
    out, table = [], set()
    stats = Counter(small=0, dropped=len(cand) - len(chosen))
    for t, (nodes, _, count) in enumerate(trees):
        comp = roots_of[t]
        keep = np.array([comp[i] == 0 or (t, comp[i]) in chosen for i in range(count)])
        stats["small"] += sum(1 for r in set(comp.tolist()) - {0}
                              if np.sum(comp == r) < min_nodes)
        w_nodes, w_parent, w_count, remap = expected_compact(nodes, cut_parents[t], count, keep)
        out.append((w_nodes, w_parent, w_count))
        table |= {(t, int(remap[r]), age) for (tt, r), age in chosen.items() if tt == t}
        stats["main"] += int(np.sum(comp == 0))
    stats["saved"] = len(chosen)
    return out, table, stats


def _check_forest_invariants(cfg, state, now):
    """The structural invariants of a pruned MP-RRT state; returns its table as a set."""
    fr = [np.asarray(a) for a in state.forest]
    used = fr[0] >= 0
    assert used.sum() <= cfg.forest_size
    assert (fr[1][~used] == -1).all() and (fr[2][~used] == -1).all()
    table = {(int(t), int(r), int(a)) for t, r, a in zip(*fr, strict=True) if t >= 0}
    assert len(table) == used.sum()  # no slot twice
    slots = {(t, r) for t, r, _ in table}
    for t, tree in enumerate((state.start, state.goal_tree)):
        _, parent, count = np_tree(tree)
        comp = roots(parent, count)
        for r in set(comp.tolist()) - {0}:
            assert (t, r) in slots, f"component {r} of tree {t} is not in the forest"
        for tt, r, age in table:
            if tt == t:
                assert 0 < r < count and parent[r] == -1
                assert np.sum(comp == r) >= cfg.forest_min_nodes
                assert age <= now
    return table


@pytest.mark.parametrize("forest_size", [25, 3])
def test_mprrt_prune_keeps_the_newest_large_subtrees(forest_size):
    cfg = mprrt.mprrt_config(False, rrt=RRT_CFG, forest_size=forest_size)
    planner = mprrt.make_mprrt(advance=False, rrt=RRT_CFG, forest_size=forest_size)
    assert cfg.forest_min_nodes == 5
    prune = _prune_fn(cfg)
    base = _base_state(planner)
    assert base.forest.tree.shape == (forest_size,)
    rng = np.random.default_rng(7 + forest_size)
    bounds = f32([SCALE, SCALE])
    seen = Counter()
    for case in range(25):
        trees = [random_tree(rng, count=int(rng.integers(N // 2, N + 1)), chain=0.85, dup=0.05)
                 for _ in range(2)]
        boxes = random_boxes(rng, KB, max_size=12)
        first = np.arange(KB) < KB // 2
        both = rng.random(KB) < 0.8
        both[: KB // 2] = True
        view1, view2 = _view(boxes, first, bounds), _view(boxes, both, bounds)
        state = base._replace(start=make_tree(*trees[0]), goal_tree=make_tree(*trees[1]),
                              prev=_prep(boxes, np.zeros(KB, bool)), clock=i32(3))
        # Tick 1 (clock 3): every known box is new; the forest starts empty.
        out1 = prune(state, view1)
        want, table, st = _reference_forest_prune(trees, boxes[first], {}, 3, forest_size, 5)
        for t, tree in enumerate((out1.start, out1.goal_tree)):
            assert_tree_equal(tree, *want[t], f"case {case} tick 1 tree {t}")
            # Nodes whose path to the root is free are exactly the main tree.
            _, g_parent, g_count = np_tree(tree)
            main = sum(walk(g_parent, i)[-1] == 0 for i in range(g_count))
            assert main == path_free(*trees[t], boxes[first]).sum()
        assert _check_forest_invariants(cfg, out1, 3) == table
        seen.update(st)
        # Tick 2 (clock 4): the other boxes appear; saved subtrees keep their age.
        state2 = out1._replace(prev=view1.boxes, clock=i32(4))
        out2 = prune(state2, view2)
        trees2 = [np_tree(out1.start), np_tree(out1.goal_tree)]
        saved = {(t, r): a for t, r, a in table}
        want, table2, st2 = _reference_forest_prune(trees2, boxes[both], saved, 4,
                                                    forest_size, 5)
        for t, tree in enumerate((out2.start, out2.goal_tree)):
            assert_tree_equal(tree, *want[t], f"case {case} tick 2 tree {t}")
        assert _check_forest_invariants(cfg, out2, 4) == table2
        seen["kept old"] += sum(1 for _, _, a in table2 if a == 3)
        seen["replaced old"] += st2["dropped"]
    # The cases cut off large subtrees (saved), small ones (deleted), and overflow the table.
    assert seen["saved"] > 20 and seen["small"] > 20 and seen["kept old"] > 5, seen
    if forest_size == 3:
        assert seen["dropped"] > 5 and seen["replaced old"] > 5, seen


def _select_layout(sizes0, sizes1, main=3):
    """``up (2, N)``, ``in_use (2, N)`` and component roots for trees made of a main
    component of ``main`` nodes followed by components of the given sizes."""
    up = np.tile(np.arange(N), (2, 1))
    in_use = np.zeros((2, N), bool)
    comps = []
    for t, sizes in enumerate((sizes0, sizes1)):
        up[t, :main] = 0
        i = main
        for s in sizes:
            up[t, i:i + s] = i
            comps.append((t, i))
            i += s
        in_use[t, :i] = True
    return up, in_use, comps


def test_forest_select_replaces_the_oldest_saved_subtrees():
    rng = np.random.default_rng(8)
    up, in_use, comps = _select_layout([2] * 14 + [1], [2] * 14, main=3)
    small = comps[14]  # a single node: never eligible at min_nodes 2
    big = [c for c in comps if c != small]
    assert len(big) == 28
    for _ in range(10):
        order = rng.permutation(28)
        saved, new = [big[i] for i in order[:25]], [big[i] for i in order[25:]]
        ages = rng.permutation(50)[:25]  # distinct, all older than now
        forest = F.Forest(i32([t for t, _ in saved]), i32([r for _, r in saved]), i32(ages))
        table, keep = _select(forest, i32(up), in_use, i32(100), min_nodes=2)
        oldest = set(np.argsort(ages)[:3].tolist())
        want = {(t, r, int(a)) for j, ((t, r), a) in enumerate(zip(saved, ages, strict=True))
                if j not in oldest} | {(t, r, 100) for t, r in new}
        got = {(int(t), int(r), int(a)) for t, r, a in zip(*table, strict=True)}
        assert got == want
        kept_roots = {(t, r) for t, r, _ in want}
        want_keep = in_use & np.array([[up[t, i] == 0 or (t, up[t, i]) in kept_roots
                                        for i in range(N)] for t in range(2)])
        np.testing.assert_array_equal(np.asarray(keep), want_keep)
        assert not np.asarray(keep)[small[0], small[1]]


def _sparse_keys(eligible, seed=None):
    rng = np.random.default_rng(eligible if seed is None else seed)
    key = np.full(2048, -1, np.int32)
    key[rng.permutation(2048)[:eligible]] = rng.permutation(10**6)[:eligible]
    return key


# 64 and 65: the last count gathered into SMALL_KEYS slots and the first that is not.
@pytest.mark.parametrize("eligible", [0, 3, 25, F.SMALL_KEYS, F.SMALL_KEYS + 1, 400])
def test_forest_largest_keys_equal_top_k(eligible):
    # select's replacement for lax.top_k: the same values in the same (descending) order,
    # -1 where fewer keys are eligible (the table's slot order depends on it).
    key = _sparse_keys(eligible)
    got = jax.jit(lambda k: F.largest_keys(k, 25))(jnp.asarray(key))
    np.testing.assert_array_equal(np.asarray(got), np.asarray(jax.lax.top_k(key, 25)[0]))


def test_forest_largest_keys_under_vmap_equal_top_k_per_row():
    # Rows on both sides of the gathered buffer's size in one batch (the cond becomes a
    # select): every row still gets its own top k.
    keys = np.stack([_sparse_keys(e, seed=i) for i, e in enumerate([0, 5, 64, 65, 300])])
    got = jax.jit(jax.vmap(lambda k: F.largest_keys(k, 25)))(jnp.asarray(keys))
    np.testing.assert_array_equal(np.asarray(got), np.asarray(jax.lax.top_k(keys, 25)[0]))


def test_forest_select_alone_equals_batched():
    # select's two bodies (compact.per_trial): a trial alone writes rows in loops, a vmapped
    # batch scatters; tables with duplicate and empty rows, ages that collide, every row of a
    # batch against its own trial.
    rng = np.random.default_rng(21)
    up, in_use, comps = _select_layout([2] * 14 + [1], [2] * 14, main=3)
    forests = []
    for _ in range(4):
        pick = rng.integers(0, len(comps), 25)
        t = i32([comps[i][0] for i in pick])
        r = i32([comps[i][1] for i in pick])
        empty = rng.random(25) < 0.3
        forests.append(F.Forest(np.where(empty, -1, t), np.where(empty, -1, r),
                                np.where(empty, -1, rng.integers(0, 6, 25)).astype(np.int32)))
    batch = jax.tree.map(lambda *x: np.stack(x), *forests)
    vm = jax.jit(jax.vmap(lambda f: F.select(f, i32(up), in_use, i32(7), min_nodes=2)))
    tables, keeps = vm(batch)
    for i, f in enumerate(forests):
        table, keep = _select(f, i32(up), in_use, i32(7), min_nodes=2)
        for a, b in zip(table, tables, strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b)[i])
        np.testing.assert_array_equal(np.asarray(keep), np.asarray(keeps)[i])


@pytest.mark.parametrize("fill", [0.0, 0.3, 1.0])
def test_forest_component_sizes_alone_equal_batched(fill):
    rng = np.random.default_rng(22)
    up = rng.integers(0, N, (2, N)).astype(np.int32)
    in_use = rng.random((2, N)) < fill
    alone = jax.jit(F._sizes_alone)(up, in_use)
    np.testing.assert_array_equal(np.asarray(alone), np.asarray(F._sizes_batched(up, in_use)))
    want = np.zeros((2, N), np.int64)
    for t in range(2):
        np.add.at(want[t], up[t][in_use[t]], 1)
    np.testing.assert_array_equal(np.asarray(alone), want)


def test_forest_select_drops_saved_subtrees_cut_below_min_nodes():
    # A saved subtree cut below min_nodes is dropped (its nodes are not kept); a new piece
    # (cut off a saved subtree, say) gets age now, an intact saved one keeps its age.
    up, in_use, comps = _select_layout([4, 2, 3], [4], main=2)
    (_, r0), (_, r1), (_, r2), (_, r3) = comps
    forest = F.Forest(i32([0, 0, -1]), i32([r0, r1, -1]), i32([7, 8, -1]))
    table, keep = _select(forest, i32(up), in_use, i32(9), min_nodes=3)
    got = {(int(t), int(r), int(a)) for t, r, a in zip(*table, strict=True)}
    assert got == {(0, r0, 7), (0, r2, 9), (1, r3, 9)}
    keep = np.asarray(keep)
    assert keep[0, :r1].all() and not keep[0, r1:r2].any() and keep[0, r2:r2 + 3].all()


# ---------------------------------------------------------------------------------------------
# 6. route


def test_route_matches_python_walk():
    rng = np.random.default_rng(9)
    long_ = 0
    for case in range(200):
        nodes, parent, count = random_tree(rng, chain=rng.choice([0.5, 0.95]))
        tree = make_tree(nodes, parent, count)
        index = int(rng.integers(0, count))
        path = walk(parent, index)[::-1]  # root first
        rte, length = _route(tree, i32(index))
        rte, length = np.asarray(rte), int(length)
        if len(path) <= CAP:
            assert length == len(path), f"case {case}"
            np.testing.assert_array_equal(rte[:length], path)
            assert (rte[length:] == index).all()
        else:
            long_ += 1
            assert length == CAP
            np.testing.assert_array_equal(rte, path[:CAP])
        assert rte[0] == 0
    assert long_ > 20
    rte, length = _route(tree, i32(-1))
    assert int(length) == 0 and (np.asarray(rte) == 0).all()


# ---------------------------------------------------------------------------------------------
# 7. reroot: a robot walking along routes


def _seg_dist(p, a, b):
    """Distances ``(E, M)`` of points ``p (E, 2)`` to segments ``a, b (M, 2)``, float64."""
    p, a, b = (np.asarray(x, np.float64).reshape(-1, 2) for x in (p, a, b))
    ab = (b - a)[None]
    ap = p[:, None] - a[None]
    l2 = np.sum(ab * ab, -1)
    t = np.clip(np.sum(ap * ab, -1) / np.where(l2 > 0, l2, 1.0), 0.0, 1.0)
    return np.hypot(*np.moveaxis(ap - t[..., None] * ab, -1, 0))


def _contained(p, q, a, b):
    """``(E,) bool``: is segment ``p[i] q[i]`` inside one of the segments ``a[j] b[j]``
    (within TOL)?"""
    return np.any((_seg_dist(p, a, b) <= TOL) & (_seg_dist(q, a, b) <= TOL), axis=1)


def _edges(nodes, parent, count):
    i = np.flatnonzero((np.arange(len(parent)) < count) & (parent >= 0))
    return nodes[i].astype(np.float64), nodes[parent[i]].astype(np.float64)


def _targets(parent, count, deep=False):
    """Nodes below the root whose route fits in CAP (deep: the deepest of them; else those
    at depth 2 or more when there are any)."""
    comp = roots(parent, count)
    depth = {i: len(walk(parent, i)) for i in range(1, count) if comp[i] == 0}
    fit = {i: d for i, d in depth.items() if d <= CAP}
    best = max(fit.values())
    pick = [i for i, d in fit.items() if d >= (best if deep else min(3, best))]
    return sorted(pick)


def _check_step(old, new, pos, rte, k, pair, new_pair, orig):
    """Invariants of one re-rooting step; returns the count growth."""
    on, op, oc = old
    nn, np_, nc = new
    p0 = on[0]
    n = len(op)
    # Nodes keep their indices and positions; only the old root may be appended.
    assert np.array_equal(nn[0], pos)
    grow = nc - oc
    assert grow in (0, 1) and not (oc == n and grow)
    np.testing.assert_array_equal(nn[1:oc], on[1:oc])
    if grow:
        np.testing.assert_array_equal(nn[oc], p0)
    assert (Counter(map(tuple, nn[1:nc]))
            == Counter(map(tuple, on[1:oc])) + Counter([tuple(p0)] * grow))
    assert (np_[nc:] == -1).all() and (nn[nc:] == pos).all()  # unused rows: the root
    # The old root is kept exactly when it had a child other than the route's next node
    # and the other end of the edge the robot stood on (and there is room).
    c1 = rte[1]
    partner = pair[1] if pair[0] == c1 else pair[0] if pair[1] == c1 else -1
    others = [i for i in range(1, oc) if op[i] == 0 and i != c1 and i != partner]
    assert grow == (1 if others and oc < n else 0)
    # A tree (no cycles): every node reaches the new root, except branches of the old root
    # cut off because the tree was full (and older cut-off branches).
    for r in set(roots(np_, nc).tolist()) - {0}:
        assert oc == n and (op[r] == -1 or (op[r] == 0 and r in others)), r
    # Every edge is part of an edge before the step, or of the two edges through the old
    # root of the edge the robot stood on; and part of an edge the walk started with.
    a, b = _edges(on, op, oc)
    kids = np.flatnonzero(op[:oc] == 0)
    x, y = (v.ravel() for v in np.meshgrid(kids, kids))
    x, y = x[x < y], y[x < y]
    through = _seg_dist(p0, on[x], on[y])[0] <= TOL
    a = np.concatenate([a, on[x[through]]])
    b = np.concatenate([b, on[y[through]]])
    p, q = _edges(nn, np_, nc)
    bad = np.flatnonzero(~_contained(p, q, a, b))
    assert not bad.size, f"edges {bad} are not part of an old edge"
    bad = np.flatnonzero(~_contained(p, q, *orig))
    assert not bad.size, f"edges {bad} are not part of the tree"
    # The new root stands on the edge between its pair, whose ends are its only children (no
    # untracked child on that edge for the next step to keep a breadcrumb for).
    kids_new = {i for i in range(1, nc) if np_[i] == 0}
    assert kids_new == {int(e) for e in new_pair if e >= 0}, (kids_new, new_pair)
    if (new_pair >= 0).all():
        assert _seg_dist(pos, nn[new_pair[0]], nn[new_pair[1]])[0, 0] <= TOL
    return grow


def _walk_robot(rng, tree_np, retarget=False, grow_p=0.0, deep=False, max_steps=40):
    """Walk the robot from the root along routes, re-rooting after every move and checking
    every step; returns the counts after each step, the final tree and the number of nodes
    the re-rootings appended."""
    nodes, parent, count = tree_np
    tree = make_tree(nodes, parent, count)
    orig = _edges(nodes, parent, count)
    pair = np.array([-1, -1])
    target = int(rng.choice(_targets(parent, count, deep)))
    rte, length = (np.asarray(x) for x in _route(tree, i32(target)))
    counts, appended = [count], 0
    for _ in range(max_steps):
        length = int(length)
        old = np_tree(tree)
        rem = length - 1
        k = int(rng.integers(0, min(4, rem) + 1))
        if k == rem:
            pos = old[0][rte[rem]]
        else:
            t = np.float32(0.0 if rng.random() < 0.15 else rng.random())
            pos = old[0][rte[k]] + t * (old[0][rte[k + 1]] - old[0][rte[k]])
        pos = pos.astype(np.float32)
        args = (i32(rte), i32(length), i32(k))
        # Standing still changes nothing, whatever is passed.
        same, same_pair = _reroot(tree, *args, f32(old[0][0]), i32(pair))
        assert_tree_equal(same, *old)
        np.testing.assert_array_equal(np.asarray(same_pair), pair)
        tree, new_pair = _reroot(tree, *args, f32(pos), i32(pair))
        new_pair = np.asarray(new_pair)
        new = np_tree(tree)
        if np.array_equal(pos, old[0][0]):
            assert_tree_equal(tree, *old)
            np.testing.assert_array_equal(new_pair, pair)
        else:
            appended += _check_step(old, new, pos, rte, k, pair, new_pair, orig)
        pair = new_pair
        counts.append(new[2])
        rte2, length2 = (np.asarray(x) for x in _route(tree, i32(target)))
        if not np.array_equal(pos, old[0][0]):  # the rest of the route, from the robot
            want = [0, *rte[k + 1:length]] if k < rem else [0, rte[rem]]
            np.testing.assert_array_equal(rte2[:int(length2)], want)
        rte, length = rte2, length2
        if grow_p and new[2] < N and rng.random() < grow_p:  # EXTEND hangs a node somewhere
            at = 0 if rng.random() < 0.7 else int(rng.integers(0, new[2]))
            q = rng.uniform(0, SCALE, 2).astype(np.float32)
            tree, _ = _add_node(tree, f32(q), i32(at))
            orig = (np.concatenate([orig[0], [q]]), np.concatenate([orig[1], [new[0][at]]]))
            rte, length = (np.asarray(x) for x in _route(tree, i32(target)))
        if k == rem or (retarget and rng.random() < 0.3):
            if not retarget:
                break
            _, parent_now, count_now = np_tree(tree)
            target = int(rng.choice(_targets(parent_now, count_now)))
            rte, length = (np.asarray(x) for x in _route(tree, i32(target)))
    return counts, tree, appended


@pytest.mark.parametrize("mode", ["to-target", "full", "retarget", "grown"])
def test_reroot_keeps_a_valid_tree_along_walks(mode):
    rng = np.random.default_rng({"to-target": 10, "full": 11, "retarget": 12, "grown": 13}[mode])
    grew = cut_off = 0
    for _ in range(12):
        count = N if mode == "full" else int(rng.integers(8, N - 8))
        tree_np = random_tree(rng, count=count, chain=0.6, integer=False, dup=0.0)
        _, tree, appended = _walk_robot(rng, tree_np, retarget=mode in ("retarget", "grown"),
                                        grow_p=0.4 if mode == "grown" else 0.0)
        grew += appended
        _, parent, count = np_tree(tree)
        cut_off += int(np.sum(roots(parent, count) != 0))
    if mode == "full":
        assert grew == 0 and cut_off > 0  # no room: the old root's other branches are cut off
    else:  # the old root was kept for its other branches (grown trees may fill up)
        assert grew > 0 and (cut_off == 0 or mode == "grown")


def test_reroot_walking_a_chain_leaves_no_breadcrumbs():
    rng = np.random.default_rng(14)
    for case in range(12):
        count = N if case % 3 == 0 else int(rng.integers(4, CAP + 1))
        tree_np = random_tree(rng, count=count, chain=1.0, integer=False, dup=0.0)
        counts, _, _ = _walk_robot(rng, tree_np, deep=True)
        assert len(counts) > 2 and counts == [count] * len(counts), f"case {case}"


def test_reroot_at_the_old_root_changes_nothing():
    rng = np.random.default_rng(15)
    for _ in range(20):
        nodes, parent, count = random_tree(rng, count=int(rng.integers(2, N + 1)))
        tree = make_tree(nodes, parent, count)
        rte, length = _route(tree, i32(rng.choice(_targets(parent, count))))
        pair = i32(rng.integers(-1, count, 2))
        k = i32(rng.integers(0, int(length)))
        out, out_pair = _reroot(tree, rte, length, k, f32(nodes[0]), pair)
        assert_tree_equal(out, nodes, parent, count)
        np.testing.assert_array_equal(np.asarray(out_pair), np.asarray(pair))


def test_reroot_unused_rows_hold_the_new_root():
    rng = np.random.default_rng(16)
    nodes, parent, count = random_tree(rng, count=20, integer=False)
    tree = make_tree(nodes, parent, count)
    rte, length = _route(tree, i32(_targets(parent, count)[0]))
    c1 = np.asarray(nodes[int(rte[1])])
    pos = (nodes[0] + np.float32(0.5) * (c1 - nodes[0])).astype(np.float32)
    out, _ = _reroot(tree, rte, length, i32(0), f32(pos), i32([-1, -1]))
    g_nodes, _, g_count = np_tree(out)
    assert g_count < N
    np.testing.assert_array_equal(g_nodes[g_count:], np.broadcast_to(pos, (N - g_count, 2)))


def test_reroot_side_branch_costs_one_node_not_one_per_step():
    # a (-10, 0) <- R (0, 0) -> b (10, 0); the robot walks from R toward b in steps of 2.
    nodes = np.zeros((N, 2), np.float32)
    parent = np.full(N, -1, np.int32)
    nodes[1], nodes[2] = (-10.0, 0.0), (10.0, 0.0)
    parent[1] = parent[2] = 0
    tree, pair = make_tree(nodes, parent, 3), i32([-1, -1])

    def step(tree, pair, x):
        rte, length = _route(tree, i32(2))
        return _reroot(tree, rte, length, i32(0), f32([x, 0.0]), pair)

    tree, pair = step(tree, pair, 2.0)  # R kept for the branch to a: 4 nodes
    assert int(tree.count) == 4
    tree, _ = _add_node(tree, f32([2.0, 5.0]), i32(0))  # EXTEND hangs a node from the robot
    tree, pair = step(tree, pair, 4.0)  # (2, 0) kept for that branch: 6 nodes
    assert int(tree.count) == 6
    counts = []
    for x in (6.0, 8.0):  # nothing new hangs from the robot: nothing to keep
        tree, pair = step(tree, pair, x)
        counts.append(int(tree.count))
    assert counts == [6, 6]


# ---------------------------------------------------------------------------------------------
# 8. append_chain


def test_append_chain():
    rng = np.random.default_rng(17)
    c = 8
    seen = Counter()
    for case in range(150):
        nodes, parent, count = random_tree(rng, count=int(rng.integers(1, N + 1)))
        tree = make_tree(nodes, parent, count)
        points = rng.integers(0, SCALE + 1, (c, 2)).astype(np.float32)
        length = int(rng.integers(0, c + 2))
        attach = int(rng.integers(0, count))
        out, last, ok = _append(tree, points, i32(length), i32(attach))
        fits = 1 <= length <= c and count + length - 1 <= N
        assert bool(ok) == fits, f"case {case}"
        if not fits:
            assert_tree_equal(out, nodes, parent, count)
            seen["no points" if length < 1 else "too long" if length > c else "no room"] += 1
            continue
        w_nodes, w_parent = nodes.copy(), parent.copy()
        prev = attach
        for j in range(1, length):
            w_nodes[count + j - 1] = points[j]
            w_parent[count + j - 1] = prev
            prev = count + j - 1
        assert_tree_equal(out, w_nodes, w_parent, count + length - 1, f"case {case}")
        assert int(last) == prev
        # The chain hangs below attach: from its end, the branch is points[length-1..1],
        # then attach's own branch.
        _, g_parent, _ = np_tree(out)
        chain = list(range(prev, count - 1, -1)) if length > 1 else []
        assert walk(g_parent, prev) == chain + walk(parent, attach)
        seen["single" if length == 1 else "chain"] += 1
    assert min(seen.values()) >= 3 and len(seen) == 5, seen
