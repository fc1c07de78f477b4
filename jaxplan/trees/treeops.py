"""Fixed-capacity tree surgery for the replanning RRTs (DRRT and MP-RRT).

Everything works on one :class:`jaxplan.trees.rrt.Tree` (nodes, parent, count) of one trial, with
gathers, masked writes and pointer doubling instead of per-node Python loops; nothing is
jitted. Node order carries no meaning here (re-rooting reverses edges), so nothing relies on
parents having lower indices.

* :func:`changed_rows` / :func:`invalidate`: which tree edges the obstacles that changed since
  the last tick now cut, and what that costs (Ferguson et al.'s InvalidateNodes: only edges
  near a changed obstacle are re-checked).
* :func:`component_roots`: for every node, the root of its component once cut edges are removed.
* :func:`compact`: keep some nodes, close the gaps, remap the parent pointers.
* :func:`route`: the node indices from the root down to a node.
* :func:`reroot`: move the root to the robot's new position (MP-RRT's re-rooting).
* :func:`append_chain`: hang a branch of the other tree below a node (the merge of the trees).
"""

from __future__ import annotations

from functools import partial

import chex
import jax
import jax.numpy as jnp

from jaxplan import collision, compile_options, validity
from jaxplan.collision.segment import EMPTY
from jaxplan.trees.rrt import Tree


def _in_use(tree: Tree) -> chex.Array:
    return jnp.arange(tree.nodes.shape[0]) < tree.count


def edges(tree: Tree) -> tuple[chex.Array, chex.Array, chex.Array]:
    """``(child (N,2), parent end (N,2), has_edge (N,))`` of every tree edge."""
    par = jnp.clip(tree.parent, 0)
    return tree.nodes, tree.nodes[par], _in_use(tree) & (tree.parent >= 0)


def changed_rows(prev: collision.BoxSet, cur: collision.BoxSet) -> chex.Array:
    """``(K,) bool``: obstacle rows that differ between two ticks' known sets.

    A row that appeared (newly sensed) or moved counts; padding and unknown rows are empty
    boxes in a prepared set, so they compare equal.
    """
    return ((prev.lox != cur.lox) | (prev.loy != cur.loy) | (prev.hix != cur.hix)
            | (prev.hiy != cur.hiy))


def _chunk(cur: collision.BoxSet, changed: chex.Array, offset: chex.Array, size: int
           ) -> collision.BoxSet:
    """The changed rows ``offset .. offset + size`` (in row order) as a small box set."""
    csum = jnp.cumsum(changed.astype(jnp.int32))  # a changed row's place among them, + 1
    want = offset + jnp.arange(size)
    rows = compile_options.for_loop_kernels(_rows_counted, _rows_scattered)(changed, csum, want)
    ok = want <= csum[-1] - 1
    lo = lambda a: jnp.where(ok, a[rows], EMPTY)  # noqa: E731
    hi = lambda a: jnp.where(ok, a[rows], -EMPTY)  # noqa: E731
    return collision.BoxSet(lo(cur.lox), lo(cur.loy), hi(cur.hix), hi(cur.hiy), cur.mag)


def _rows_counted(changed: chex.Array, csum: chex.Array, want: chex.Array) -> chex.Array:
    """``(S,)``: the index of the ``want[s]``-th changed row, the number of rows with
    ``csum <= want[s]`` (a compare and a sum, for loop kernels)."""
    return jnp.sum((csum[None, :] <= want[:, None]).astype(jnp.int32), axis=1)


def _rows_scattered(changed: chex.Array, csum: chex.Array, want: chex.Array) -> chex.Array:
    """:func:`_rows_counted` by a scatter: each changed row of the chunk writes its index into
    its slot (one kernel, where a binary search per slot is a loop of them)."""
    size, k = want.shape[0], changed.shape[0]
    slot = csum - 1 - want[0]
    mine = changed & (slot >= 0) & (slot < size)
    return jnp.zeros((size,), jnp.int32).at[jnp.where(mine, slot, size)].set(
        jnp.arange(k, dtype=jnp.int32), mode="drop")


EDGE_BLOCK = 128  # tree rows a pass of near_changed tests at once


def invalidate(tree: Tree, cur: collision.BoxSet, changed: chex.Array, *, chunk: int = 64,
               every_edge: bool = False, block: int = EDGE_BLOCK
               ) -> tuple[chex.Array, chex.Array]:
    """Edges of ``tree`` that the changed obstacles now cut, and the checks that cost.

    An edge was free when it was made and the unchanged obstacles still leave it free, so
    only the changed rows (``changed (K,)``) can cut it. An edge whose bounding box overlaps
    a changed obstacle is re-checked, and charged one collision check (the broad phase, a
    bounding-box overlap a grid would answer, is free); the others are not touched. The
    changed rows are processed ``chunk`` at a time (usually one pass), the tree's used rows
    ``block`` at a time (:func:`near_changed`). With ``every_edge`` (static) there is no broad
    phase: when anything changed, every edge is re-checked and charged.

    Returns ``(cut (N,) bool, checks () int32)``: ``cut[i]`` when the edge from node ``i`` to
    its parent is cut.
    """
    cut, near = near_changed(tree, cur, changed, chunk, block)
    has = edges(tree)[2]
    charged = has & jnp.any(changed) if every_edge else near
    return cut, jnp.sum(charged.astype(jnp.int32))


def near_changed(tree: Tree, cur: collision.BoxSet, changed: chex.Array, chunk: int = 64,
                 block: int = EDGE_BLOCK) -> tuple[chex.Array, chex.Array]:
    """:func:`invalidate`'s answer with its broad phase: ``(cut (N,), near (N,))``, ``near``
    the edges whose bounding box meets a changed obstacle (the ones it re-checks).

    Only the used rows are tested: ``ceil(count / block)`` blocks of ``block`` edges against
    each chunk of ``chunk`` changed rows, instead of all ``N`` rows.
    Every edge's answer is the same as testing all ``N`` rows at once.
    """
    a, b, has = edges(tree)
    n = a.shape[0]
    block = max(1, min(block, n))
    rows = -(-n // block) * block
    a, b = (jnp.pad(x, ((0, rows - n), (0, 0))) for x in (a, b))
    lo, hi = jnp.minimum(a, b), jnp.maximum(a, b)
    total = jnp.sum(changed.astype(jnp.int32))
    blocks = (tree.count + block - 1) // block
    hits = jax.vmap(collision.segment_hits_any_set, in_axes=(0, 0, None))

    def edge_block(bs, c):
        e, near, cut = c
        at = e * block
        rows_of = lambda x: jax.lax.dynamic_slice_in_dim(x, at, block)  # noqa: E731
        l, h = rows_of(lo), rows_of(hi)
        over = ((l[:, 0:1] <= bs.hix[None]) & (h[:, 0:1] >= bs.lox[None])
                & (l[:, 1:2] <= bs.hiy[None]) & (h[:, 1:2] >= bs.loy[None]))
        near = jax.lax.dynamic_update_slice_in_dim(near, rows_of(near) | jnp.any(over, axis=1),
                                                   at, 0)
        cut = jax.lax.dynamic_update_slice_in_dim(cut, rows_of(cut) | hits(rows_of(a),
                                                                         rows_of(b), bs), at, 0)
        return e + 1, near, cut

    def changed_chunk(c):
        offset, near, cut = c
        bs = _chunk(cur, changed, offset, chunk)
        _, near, cut = jax.lax.while_loop(lambda d: d[0] < blocks, partial(edge_block, bs),
                                          (jnp.zeros((), jnp.int32), near, cut))
        return offset + chunk, near, cut

    init = (jnp.zeros((), jnp.int32), jnp.zeros((rows,), bool), jnp.zeros((rows,), bool))
    _, near, cut = jax.lax.while_loop(lambda c: c[0] < total, changed_chunk, init)
    near = near[:n] & has
    return near & cut[:n], near


def on_route(n: int, rte: chex.Array, length: chex.Array) -> chex.Array:
    """``(N,) bool``: the nodes whose edge to their parent is an edge of the route (every
    route node but its first)."""
    j = jnp.arange(rte.shape[0])
    at = jnp.where((j >= 1) & (j < length), rte, n)
    return jnp.zeros((n,), bool).at[at].set(True, mode="drop")


def shortcut_route(tree: Tree, rte: chex.Array, length: chex.Array, view: validity.View,
                   first: chex.Array) -> tuple[Tree, chex.Array]:
    """The paper's greedy shortening (Algorithm 5, as :func:`jaxplan.path.post_process`) of
    the route ``rte[first:length]``, written into the tree.

    Route position ``a`` tries to reach ``c = b + 1`` past its successor ``b``: when that
    segment is free, node ``rte[c]`` takes ``rte[a]`` as its parent (``rte[b]`` and its other
    branches stay in the tree, hanging from ``rte[a]``), else ``a`` moves on to ``b``. Each
    test is one check; every edge made was tested free, and parents only point to earlier
    route nodes, so the tree stays a tree and the route from the root never gets longer.
    Returns ``(tree, checks)``; the caller recomputes the route.
    """
    cap = rte.shape[0]
    first = jnp.asarray(first, jnp.int32)

    def body(c):
        parent, a, k, checks = c
        node = rte[jnp.clip(k, 0, cap - 1)]
        free = validity.segment_free(view, tree.nodes[rte[a]], tree.nodes[node])
        parent = parent.at[jnp.where(free, node, parent.shape[0])].set(rte[a], mode="drop")
        return parent, jnp.where(free, a, k - 1), k + 1, checks + 1

    init = (tree.parent, first, first + 2, jnp.zeros((), jnp.int32))
    parent, _, _, checks = jax.lax.while_loop(lambda c: c[2] < length, body, init)
    return tree._replace(parent=parent), checks


def component_roots(parent: chex.Array) -> chex.Array:
    """``(N,) int32``: the root (node with parent -1) of each node's component.

    Pointer doubling: rounds of ``up = up[up]`` until nothing changes, at most
    ``ceil(log2 N)`` (what a branch of depth ``d`` needs is about ``log2 d`` rounds, and one
    more to see that nothing changed; the same answer as always doing all of them).
    """
    n = parent.shape[0]
    idx = jnp.arange(n, dtype=jnp.int32)
    up = jnp.where(parent < 0, idx, parent).astype(jnp.int32)
    rounds = max(1, (n - 1).bit_length())

    def body(c):
        up, _, i = c
        nxt = up[up]
        return nxt, jnp.any(nxt != up), i + 1

    return jax.lax.while_loop(lambda c: c[1] & (c[2] < rounds), body,
                              (up, jnp.ones((), bool), jnp.zeros((), jnp.int32)))[0]


def remap_index(remap: chex.Array, i: chex.Array) -> chex.Array:
    """Index ``i`` (any shape, -1 = none) after :func:`compact`'s ``remap``."""
    return jnp.where(i >= 0, remap[jnp.clip(i, 0)], -1).astype(jnp.int32)


def compact(tree: Tree, keep: chex.Array) -> tuple[Tree, chex.Array]:
    """Keep the nodes where ``keep (N,)`` (the root must be kept), in their order.

    Returns ``(tree, remap)``: ``remap[i]`` is node ``i``'s new index, -1 if dropped. A kept
    node whose parent is dropped gets parent -1. Unused rows hold the root, parent -1.
    """
    tree, remap, _ = compact_order(tree, keep)
    return tree, remap


def compact_order(tree: Tree, keep: chex.Array) -> tuple[Tree, chex.Array, chex.Array]:
    """:func:`compact`, also returning ``order (N,) int32``: the old index of each new row
    (rows past the new count hold 0)."""
    n = tree.nodes.shape[0]
    keep = keep & _in_use(tree)
    csum = jnp.cumsum(keep.astype(jnp.int32))
    m = csum[-1]
    j = jnp.arange(n)
    remap = jnp.where(keep, csum - 1, -1).astype(jnp.int32)
    live = j < m
    if compile_options.loop_kernels_on():  # new row t holds the t-th kept row (a search)
        order = jnp.where(live, jnp.searchsorted(csum, j, side="right"), 0).astype(jnp.int32)
    else:  # each kept row writes its old index at its new place (a scatter)
        order = jnp.zeros((n,), jnp.int32).at[jnp.where(keep, remap, n)].set(
            j.astype(jnp.int32), mode="drop")
    nodes = jnp.where(live[:, None], tree.nodes[order], tree.nodes[0])
    parent = jnp.where(live, remap_index(remap, tree.parent[order]), -1)
    return Tree(nodes, parent.astype(jnp.int32), m.astype(jnp.int32)), remap, order


def route(tree: Tree, index: chex.Array, cap: int) -> tuple[chex.Array, chex.Array]:
    """Node indices from the root down to ``index``: ``(route (cap,), length ())``.

    ``route[0]`` is the root and ``route[length - 1]`` is ``index`` when the branch fits in
    ``cap``; a longer branch keeps its first ``cap`` nodes from the root (``length = cap``).
    Rows after ``length`` repeat the last one. ``index`` -1 gives length 0, route all 0.
    """
    n = tree.nodes.shape[0]
    index = jnp.asarray(index, jnp.int32)

    def cond(c):
        cur, k, _ = c
        return (cur >= 0) & (k < n)

    def body(c):  # a ring buffer of the last `cap` nodes walked (the ones nearest the root)
        cur, k, ring = c
        ring = jnp.where(jnp.arange(cap) == k % cap, cur, ring)
        return tree.parent[cur], k + 1, ring

    _, full, ring = jax.lax.while_loop(cond, body, (index, jnp.zeros((), jnp.int32),
                                                    jnp.zeros((cap,), jnp.int32)))
    length = jnp.minimum(full, cap)
    j = jnp.minimum(jnp.arange(cap), jnp.maximum(length - 1, 0))
    out = ring[(full - 1 - j) % cap]
    return jnp.where(length > 0, out, 0).astype(jnp.int32), length.astype(jnp.int32)


def reroot(tree: Tree, rte: chex.Array, rte_len: chex.Array, *, passed: chex.Array,
           pos: chex.Array, pair: chex.Array) -> tuple[Tree, chex.Array]:
    """Make the robot's new position ``pos (2,)`` the root (node 0) after it moved along
    ``rte`` (a :func:`route` from the root), passing ``passed`` of its nodes.

    The robot stands on the edge ``c_k -> c_{k+1}`` (``c = rte``, ``k = passed``). The passed
    nodes' edges are reversed (``c_j``'s parent becomes ``c_{j+1}``, ``c_k``'s the new root) and
    ``c_{k+1}`` hangs from the new root: every edge stays the same segment or a part of one, so
    nothing needs a new check. The old root position is dropped when it was itself a point on
    an edge (``pair (2,)`` holds that edge's ends, -1 when the root is a real node): the edge's
    other end is re-attached along the same edge. Other branches that hung from the old root
    keep it as a node, appended at ``count`` with parent ``c_1`` (or the new root when no node
    was passed); if the tree is full they are cut off (parent -1: trimmed by DRRT, saved to the
    forest by MP-RRT). Returns ``(tree, pair)`` with the new root's edge ends
    ``(c_k, c_{k+1})`` (-1 where there is none). A robot that did not move changes nothing.
    """
    n = tree.nodes.shape[0]
    cap = rte.shape[0]
    idx = jnp.arange(n)
    p0 = tree.nodes[0]
    k = jnp.asarray(passed, jnp.int32)
    c1 = rte[1 % cap]
    ck = rte[jnp.clip(k, 0, cap - 1)]
    nxt = jnp.where(k + 1 < rte_len, rte[jnp.clip(k + 1, 0, cap - 1)], -1)
    moved = jnp.any(pos != p0) & (rte_len >= 2)

    child0 = _in_use(tree) & (tree.parent == 0) & (idx > 0)
    is_pair = (idx == pair[0]) | (idx == pair[1])
    c1_in_pair = (pair[0] == c1) | (pair[1] == c1)
    other_end = jnp.where(pair[0] == c1, pair[1], pair[0])
    o_mask = child0 & is_pair & (idx != c1) & c1_in_pair
    others = child0 & (idx != c1) & ~o_mask
    mat = jnp.any(others)
    room = tree.count < n
    made = mat & room
    m = tree.count
    target = jnp.where(k >= 1, c1, 0)

    # The far end of the root's edge follows the edge: to c_1 when nodes were passed, else to
    # the kept old root (which lies on that edge) or, when it is dropped, to the new root.
    parent = jnp.where(o_mask, jnp.where(made & (k == 0), m, target), tree.parent)
    parent = jnp.where(others, jnp.where(room, m, -1), parent)
    at_m = (idx == m) & made
    nodes = jnp.where(at_m[:, None], p0, tree.nodes)
    parent = jnp.where(at_m, target, parent)
    j = jnp.arange(cap)
    new_par = jnp.where(j < k, rte[jnp.clip(j + 1, 0, cap - 1)], 0)
    # c_1 .. c_k's new parents: one row at a time for loop kernels, else one scatter.
    if compile_options.loop_kernels_on():
        parent = jax.lax.fori_loop(1, jnp.clip(k + 1, 1, cap),
                                   lambda i, p: p.at[rte[i]].set(new_par[i]), parent)
    else:
        active = (j >= 1) & (j <= k)
        parent = parent.at[jnp.where(active, rte, n)].set(new_par, mode="drop")
    parent = jnp.where((idx == nxt) & (nxt >= 0), 0, parent)
    count = tree.count + made.astype(jnp.int32)
    nodes = jnp.where(((idx == 0) | (idx >= count))[:, None], pos.astype(nodes.dtype), nodes)
    new = Tree(nodes, parent.astype(jnp.int32), count)
    behind = jnp.where(made, m, jnp.where(c1_in_pair, other_end, -1))
    new_pair = jnp.where(k >= 1, jnp.stack([ck, nxt]), jnp.stack([behind, c1])).astype(jnp.int32)
    out = jax.tree.map(lambda a, b: jnp.where(moved, a, b), new, tree)
    return out, jnp.where(moved, new_pair, pair)


def append_chain(tree: Tree, points: chex.Array, length: chex.Array, attach: chex.Array
                 ) -> tuple[Tree, chex.Array, chex.Array]:
    """Hang ``points[1:length]`` (``points (C,2)``, a branch whose first point coincides with
    node ``attach``) below ``attach`` as a chain, in order.

    Returns ``(tree, last, ok)``: ``last`` the index of the chain's end (``attach`` when
    ``length`` is 1); ``ok`` False (tree unchanged) when the branch did not fit in ``points``
    (``length > C``) or the chain does not fit in the tree.
    """
    n, c = tree.nodes.shape[0], points.shape[0]
    length = jnp.asarray(length, jnp.int32)
    ok = (length >= 1) & (length <= c) & (tree.count + length - 1 <= n)
    i = jnp.arange(n)
    new = ok & (i >= tree.count) & (i < tree.count + length - 1)
    src = jnp.clip(i - tree.count + 1, 0, c - 1)
    nodes = jnp.where(new[:, None], points[src].astype(tree.nodes.dtype), tree.nodes)
    parent = jnp.where(new, jnp.where(i == tree.count, attach, i - 1), tree.parent)
    out = Tree(nodes, parent.astype(jnp.int32),
               tree.count + jnp.where(ok, length - 1, 0).astype(jnp.int32))
    last = jnp.where(length > 1, tree.count + length - 2, attach)
    return out, jnp.where(ok, last, -1).astype(jnp.int32), ok
