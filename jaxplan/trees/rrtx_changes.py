"""RRTX's ``updateObstacles`` (Otte & Frazzoli, IJRR 2016) on the graph of
:mod:`jaxplan.trees.rrtx`, for one trial.

When known obstacles change, :func:`entries_near` finds the neighbour edges whose bounding
box meets a changed obstacle's old or new place (the broad phase), :func:`recheck` tests them
against the whole known set, and :func:`update_edges` repairs the costs in the paper's order:
``removeObstacle`` for the freed edges (``updateLMC`` of their nodes, :func:`update_rows`, the
inconsistent ones queued, ``reduceInconsistency``), then ``addNewObstacle`` for the cut ones
(a node whose parent edge is cut is an orphan), ``propogateDescendants`` (:func:`descendants`:
orphans and their descendants lose their costs, their neighbours are queued), the robot's node
queued and ``reduceInconsistency``.
"""

from __future__ import annotations

import math
from functools import partial

import chex
import jax
import jax.numpy as jnp

from jaxplan import collision, validity
from jaxplan.collision.segment import EMPTY
from jaxplan.trees import treeops as T
from jaxplan.trees.rrtx import INF, Graph, reduce_inconsistency, usable


def update_rows(graph: Graph, todo: chex.Array, r: chex.Array, rows: int) -> Graph:
    """:func:`update_lmc` of every node in ``todo (N,) bool``, ``rows`` at a time (each reads
    its neighbours' ``lmc`` as they were before)."""
    n = graph.parent.shape[0]
    rows = max(1, min(rows, n))
    rank = jnp.cumsum(todo.astype(jnp.int32))

    def body(c):
        start, parent, lmc = c
        (at,) = jnp.nonzero(todo & (rank > start), size=rows, fill_value=n)
        v = jnp.clip(at, 0, n - 1)
        u = graph.nbr[v]
        uc = jnp.clip(u, 0)
        ok = usable(graph, v, r) & (graph.parent[uc] != v[:, None])
        cand = jnp.where(ok, graph.dist[v] + graph.lmc[uc], INF)
        k = jnp.argmin(cand, axis=1)
        best = jnp.min(cand, axis=1)
        at = jnp.where(best < graph.lmc[v], at, n)
        return (start + rows, parent.at[at].set(jnp.take_along_axis(u, k[:, None], 1)[:, 0],
                                                mode="drop"),
                lmc.at[at].set(best, mode="drop"))

    _, parent, lmc = jax.lax.while_loop(lambda c: c[0] < rank[-1], body,
                                        (jnp.zeros((), jnp.int32), graph.parent, graph.lmc))
    return graph._replace(parent=parent, lmc=lmc)


def descendants(graph: Graph, orphan: chex.Array) -> chex.Array:
    """``(N,) bool``: ``orphan`` closed under children (pointer doubling over the parents)."""
    n = graph.parent.shape[0]
    flag, anc = orphan, graph.parent
    for _ in range(max(1, math.ceil(math.log2(n)))):
        a = jnp.clip(anc, 0)
        flag = flag | ((anc >= 0) & flag[a])
        anc = jnp.where(anc >= 0, anc[a], -1)
    return flag


def changed_boxes(prev: collision.BoxSet, cur: collision.BoxSet, offset: chex.Array,
                  size: int) -> collision.BoxSet:
    """The changed rows ``offset .. offset + size`` (in row order) of two ticks' known sets,
    each as the box covering both its old and its new place (empty rows beyond the last)."""
    changed = T.changed_rows(prev, cur)
    csum = jnp.cumsum(changed.astype(jnp.int32))
    (rows,) = jnp.nonzero(changed & (csum > offset), size=size, fill_value=0)
    ok = offset + jnp.arange(size) < csum[-1]

    def cover(f, a, b, empty):
        return jnp.where(ok, f(a[rows], b[rows]), empty)

    return collision.BoxSet(cover(jnp.minimum, prev.lox, cur.lox, EMPTY),
                            cover(jnp.minimum, prev.loy, cur.loy, EMPTY),
                            cover(jnp.maximum, prev.hix, cur.hix, -EMPTY),
                            cover(jnp.maximum, prev.hiy, cur.hiy, -EMPTY),
                            jnp.maximum(prev.mag, cur.mag))


def meets(lo: chex.Array, hi: chex.Array, bs: collision.BoxSet) -> chex.Array:
    """``(B,) bool``: the boxes of ``bs`` that the box ``[lo, hi]`` (each ``(2,)``) meets."""
    return (lo[0] <= bs.hix) & (hi[0] >= bs.lox) & (lo[1] <= bs.hiy) & (hi[1] >= bs.loy)


def entries_near(graph: Graph, prev: collision.BoxSet, cur: collision.BoxSet, *,
                 chunk: int = 64, block: int = 64) -> chex.Array:
    """``(N, K) bool``: used neighbour entries whose bounding box meets the old or the new
    place of a known obstacle that changed (the broad phase: the only edges a change can block
    or free). Changed rows ``chunk`` at a time, used nodes ``block`` rows at a time."""
    n, k = graph.nbr.shape
    block = max(1, min(block, n))
    rows = -(-n // block) * block
    pad = rows - n
    nodes = jnp.pad(graph.nodes, ((0, pad), (0, 0)))
    nbr = jnp.pad(graph.nbr, ((0, pad), (0, 0)), constant_values=-1)
    total = jnp.sum(T.changed_rows(prev, cur).astype(jnp.int32))
    blocks = (graph.count + block - 1) // block

    def edge_block(bs, c):
        e, out = c
        at = e * block
        a = jax.lax.dynamic_slice_in_dim(nodes, at, block)[:, None, :]
        u = jax.lax.dynamic_slice_in_dim(nbr, at, block)
        b = graph.nodes[jnp.clip(u, 0)]
        lo, hi = jnp.minimum(a, b), jnp.maximum(a, b)  # (block, K, 2)
        over = ((lo[..., 0:1] <= bs.hix) & (hi[..., 0:1] >= bs.lox)
                & (lo[..., 1:2] <= bs.hiy) & (hi[..., 1:2] >= bs.loy))
        hit = jnp.any(over, axis=-1) & (u >= 0)
        old = jax.lax.dynamic_slice_in_dim(out, at, block)
        return e + 1, jax.lax.dynamic_update_slice_in_dim(out, old | hit, at, 0)

    def changed_chunk(c):
        offset, out = c
        bs = changed_boxes(prev, cur, offset, chunk)
        _, out = jax.lax.while_loop(lambda d: d[0] < blocks, partial(edge_block, bs),
                                    (jnp.zeros((), jnp.int32), out))
        return offset + chunk, out

    _, out = jax.lax.while_loop(lambda c: c[0] < total, changed_chunk,
                                (jnp.zeros((), jnp.int32), jnp.zeros((rows, k), bool)))
    return out[:n]


def recheck(graph: Graph, near_: chex.Array, view: validity.View, rows: int
            ) -> tuple[chex.Array, chex.Array]:
    """``(blocked (N, K), checks ())``: the entries in ``near_`` tested against the whole
    known set, ``rows`` nodes' lists at a time (the nodes with a near entry, in order); the
    other entries keep their flag. An edge is charged once (at the row of its lower end)."""
    n, k = near_.shape
    rows = max(1, min(rows, n))
    todo = jnp.any(near_, axis=1)
    rank = jnp.cumsum(todo.astype(jnp.int32))  # a row's place among those to do, + 1
    total = rank[-1]
    idx = jnp.arange(n)

    def body(c):
        start, blocked = c
        (at,) = jnp.nonzero(todo & (rank > start), size=rows, fill_value=n)
        a = graph.nodes[jnp.clip(at, 0, n - 1)]
        b = graph.nodes[jnp.clip(graph.nbr[jnp.clip(at, 0, n - 1)], 0)]  # (rows, K, 2)
        hit = ~validity.segments_free(view, jnp.broadcast_to(a[:, None], b.shape).reshape(-1, 2),
                                      b.reshape(-1, 2)).reshape(rows, k)
        old = blocked[jnp.clip(at, 0, n - 1)]
        new = jnp.where(near_[jnp.clip(at, 0, n - 1)], hit, old)
        return start + rows, blocked.at[at].set(new, mode="drop")

    _, blocked = jax.lax.while_loop(lambda c: c[0] < total, body,
                                    (jnp.zeros((), jnp.int32), graph.blocked))
    lower = idx[:, None] < graph.nbr
    checks = jnp.sum((near_ & lower).astype(jnp.int32))
    return blocked, checks


def update_edges(graph: Graph, blocked: chex.Array, *, bot: chex.Array, r: chex.Array,
                 eps: chex.Array, max_pops: int, rows: int = 32
                 ) -> tuple[Graph, chex.Array, chex.Array]:
    """The paper's ``updateObstacles`` once the edges' new flags are known: freed edges first
    (``removeObstacle``: ``updateLMC`` of their nodes, the inconsistent ones queued,
    ``reduceInconsistency``), then cut ones (``addNewObstacle``: a node whose parent edge is
    cut is an orphan; ``propogateDescendants``; the robot's node queued;
    ``reduceInconsistency``). Returns ``(graph, orphans (N,) bool, pops ())``."""
    n = blocked.shape[0]
    freed = graph.blocked & ~blocked
    cut = ~graph.blocked & blocked
    # removeObstacle
    graph = graph._replace(blocked=graph.blocked & ~freed)
    touched = jnp.any(freed, axis=1)
    graph = update_rows(graph, touched, r, rows)
    graph = graph._replace(inq=graph.inq | (touched & (graph.lmc != graph.g)))
    graph, p1 = reduce_inconsistency(graph, bot, r, eps, max_pops=max_pops)
    # addNewObstacle + propogateDescendants (edges are in both lists: a cut parent edge is in
    # the child's, and an orphan's neighbours hold it in theirs)
    graph = graph._replace(blocked=graph.blocked | cut)
    orphan = jnp.any(cut & (graph.nbr == graph.parent[:, None]), axis=1)

    def propagate(graph, orphan):
        orphan = descendants(graph, orphan)
        nb = jnp.clip(graph.nbr, 0)
        hit = jnp.any(orphan[nb] & (graph.nbr >= 0), axis=1)
        hit &= ~orphan & (jnp.arange(n) < graph.count)
        return graph._replace(
            g=jnp.where(orphan | hit, INF, graph.g), lmc=jnp.where(orphan, INF, graph.lmc),
            parent=jnp.where(orphan, -1, graph.parent), inq=(graph.inq | hit) & ~orphan), orphan

    graph, orphan = jax.lax.cond(jnp.any(orphan), propagate, lambda g, o: (g, o), graph, orphan)
    b = jnp.clip(bot, 0)
    graph = graph._replace(inq=graph.inq.at[b].set(graph.inq[b] | (bot >= 0)))
    graph, p2 = reduce_inconsistency(graph, bot, r, eps, max_pops=max_pops)
    return graph, orphan, p1 + p2


__all__ = ["changed_boxes", "descendants", "entries_near", "meets", "recheck", "update_edges",
           "update_rows"]
