"""RRTX's graph (Otte & Frazzoli, IJRR 2016) in fixed-size arrays, for one trial.

A search graph rooted at the goal (node 0): every node keeps its cost-to-goal ``g``, its
look-ahead estimate ``lmc`` (the best one-step value through a neighbour), a parent (the
shortest-path subtree) and a list of at most ``K`` neighbours found when it or they were
inserted, each with its length and whether an obstacle now blocks it. The functions follow the
paper's pseudocode (its Algorithms 2-14), vectorised over a node's neighbour list:

* :func:`insert` is ``extend`` (``near``, ``findParent``, the neighbour lists) after
  ``saturate``; :func:`rewire_neighbors` and :func:`update_lmc` are the paper's;
* :func:`reduce_inconsistency` pops the queue (a mask with keys ``(min(g, lmc), g)`` read off
  the node arrays: a pop is an argmin) until the robot's node is consistent;
* :func:`update_edges` re-checks the neighbour edges near the obstacles that changed, then does
  ``removeObstacle`` (edges freed: ``updateLMC`` and the queue) and ``addNewObstacle`` with
  ``propogateDescendants`` (edges cut: orphans and their descendants lose their costs, their
  neighbours are queued) as the paper orders them.

Choices where arrays make one (docs/planners.md, "RRTX"): the edges are symmetric (a point
robot's trajectory is the same both ways), each held in both ends' lists of ``K`` entries, so
a node whose list is full takes no new neighbour and the new node looks at its ``K`` nearest;
culling is lazy (a running neighbour farther than the current radius is skipped where the
paper would have removed it, the parent link excepted); ``updateLMC`` after freed edges runs
on their nodes ``rows`` at a time; a call of :func:`reduce_inconsistency` pops at most
``max_pops`` nodes.
"""

from __future__ import annotations

import math
from functools import partial
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp

from jaxplan import collision, compact, validity
from jaxplan.collision.segment import EMPTY
from jaxplan.trees import treeops as T

INF = float("inf")


class Graph(NamedTuple):
    """RRTX's search graph; rows at and after ``count`` are unused."""

    nodes: chex.Array  # (N, 2) positions (node 0: the goal)
    count: chex.Array  # () int32 nodes in use
    parent: chex.Array  # (N,) int32 parent toward the goal, -1 none (root, orphans, unused)
    g: chex.Array  # (N,) float32 cost-to-goal (inf: unknown)
    lmc: chex.Array  # (N,) float32 one-step look-ahead cost-to-goal
    nbr: chex.Array  # (N, K) int32 neighbours, -1 empty
    nbr_n: chex.Array  # (N,) int32 entries used in each list
    dist: chex.Array  # (N, K) float32 length of each neighbour edge
    orig: chex.Array  # (N, K) bool found when the row's node was inserted (never culled)
    blocked: chex.Array  # (N, K) bool an obstacle blocks the edge now
    inq: chex.Array  # (N,) bool in the priority queue


def init(goal: chex.Array, capacity: int, neighbours: int) -> Graph:
    """The graph holding only the goal (``g = lmc = 0``)."""
    chex.assert_shape(goal, (2,))
    n, k = capacity, neighbours
    goal = jnp.asarray(goal, jnp.float32)
    zero = jnp.arange(n) == 0
    return Graph(nodes=jnp.broadcast_to(goal, (n, 2)), count=jnp.ones((), jnp.int32),
                 parent=jnp.full((n,), -1, jnp.int32),
                 g=jnp.where(zero, 0.0, INF).astype(jnp.float32),
                 lmc=jnp.where(zero, 0.0, INF).astype(jnp.float32),
                 nbr=jnp.full((n, k), -1, jnp.int32), nbr_n=jnp.zeros((n,), jnp.int32),
                 dist=jnp.zeros((n, k), jnp.float32), orig=jnp.zeros((n, k), bool),
                 blocked=jnp.zeros((n, k), bool),
                 inq=jnp.zeros((n,), bool))


def gamma(area: float, d: int = 2, scale: float = 1.0) -> float:
    """The shrinking ball's constant: ``scale`` times the bound RRT* and RRTX require,
    ``(2 (1 + 1/d))^(1/d) (mu(X) / zeta_d)^(1/d)`` (``zeta_2 = pi``)."""
    zeta = math.pi if d == 2 else math.pi ** (d / 2) / math.gamma(d / 2 + 1)
    return scale * (2.0 * (1.0 + 1.0 / d)) ** (1.0 / d) * (area / zeta) ** (1.0 / d)


def radius(count: chex.Array, gamma_: chex.Array, delta: chex.Array) -> chex.Array:
    """``shrinkingBallRadius``: ``min(gamma (log n / n)^(1/2), delta)`` for ``n`` nodes."""
    n = jnp.maximum(count, 2).astype(jnp.float32)
    return jnp.minimum(gamma_ * jnp.sqrt(jnp.log(n) / n), delta)


def usable(graph: Graph, v: chex.Array, r: chex.Array) -> chex.Array:
    """``(..., K) bool`` for nodes ``v`` (any shape): the entries of each one's list the
    paper's ``N+(v)`` holds after ``cullNeighbors(v, r)``, less those an obstacle blocks (their
    length is infinite)."""
    u = graph.nbr[v]
    uc = jnp.clip(u, 0)
    vv = jnp.asarray(v)[..., None]
    kept = graph.orig[v] | (graph.dist[v] <= r) | (graph.parent[vv] == u) | (
        graph.parent[uc] == vv)
    return (u >= 0) & kept & ~graph.blocked[v]


def _scatter(x, idx, val, mask):
    n = x.shape[0]
    return x.at[jnp.where(mask, idx, n)].set(val, mode="drop")


def update_lmc(graph: Graph, v: chex.Array, r: chex.Array, do: chex.Array | bool = True
               ) -> Graph:
    """``updateLMC(v)``: the best parent among ``v``'s neighbours (not its children), when it
    lowers ``lmc(v)``; nothing when not ``do``. Writes one row by index (no select of the
    arrays)."""
    n = graph.parent.shape[0]
    u = graph.nbr[v]
    uc = jnp.clip(u, 0)
    ok = usable(graph, v, r) & (graph.parent[uc] != v)
    cand = jnp.where(ok, graph.dist[v] + graph.lmc[uc], INF)
    k = jnp.argmin(cand)
    at = jnp.where(do & (cand[k] < graph.lmc[v]), v, n)
    return graph._replace(parent=graph.parent.at[at].set(u[k], mode="drop"),
                          lmc=graph.lmc.at[at].set(cand[k], mode="drop"))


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


def rewire_neighbors(graph: Graph, v: chex.Array, r: chex.Array, eps: chex.Array,
                     do: chex.Array | bool = True) -> Graph:
    """``rewireNeighbors(v)``: when ``v`` is inconsistent (``g - lmc > eps``), every neighbour
    that reaches the goal cheaper through ``v`` takes ``v`` as parent and, if it becomes
    inconsistent, enters the queue (nothing when not ``do``)."""
    go = (graph.g[v] - graph.lmc[v] > eps) & do
    u = graph.nbr[v]
    uc = jnp.clip(u, 0)
    ok = usable(graph, v, r) & (u != graph.parent[v]) & go
    cand = graph.dist[v] + graph.lmc[v]
    better = ok & (graph.lmc[uc] > cand)
    lmc = _scatter(graph.lmc, uc, cand, better)
    parent = _scatter(graph.parent, uc, jnp.broadcast_to(v, u.shape).astype(jnp.int32), better)
    queue = better & (graph.g[uc] - lmc[uc] > eps)
    inq = _scatter(graph.inq, uc, True, queue)
    return graph._replace(lmc=lmc, parent=parent, inq=inq)


def _less(a1, a2, b1, b2):
    return (a1 < b1) | ((a1 == b1) & (a2 < b2))


def top(graph: Graph) -> tuple[chex.Array, chex.Array, chex.Array]:
    """``(index, key1, key2)`` of the queue's smallest key ``(min(g, lmc), g)`` (ties: the
    lowest index); index ``N`` when the queue is empty."""
    n = graph.g.shape[0]
    k1 = jnp.where(graph.inq, jnp.minimum(graph.g, graph.lmc), INF)
    m1 = jnp.min(k1)
    tie = graph.inq & (k1 == m1)
    k2 = jnp.where(tie, graph.g, INF)
    m2 = jnp.min(k2)
    i = jnp.min(jnp.where(tie & (k2 == m2), jnp.arange(n), n))
    return i.astype(jnp.int32), m1, m2


def reduce_inconsistency(graph: Graph, bot: chex.Array, r: chex.Array, eps: chex.Array, *,
                         max_pops: int, do: chex.Array | bool = True
                         ) -> tuple[Graph, chex.Array]:
    """``reduceInconsistency()``: pop the queue while it is not empty and the robot's node
    ``bot`` (-1: none yet, as if its cost were infinite) is inconsistent, queued, unreached or
    keyed above the top (at most ``max_pops`` pops; none when not ``do``). Returns
    ``(graph, pops)``. :func:`jaxplan.compact.while_lanes`: under ``vmap`` each lane pops its
    own nodes, writing by index, without selecting the graph in every iteration."""
    n = graph.g.shape[0]

    def cond(c, consts):
        gr, pops = c
        bot, _, _, do = consts
        b = jnp.clip(bot, 0)
        i, m1, m2 = top(gr)
        gb, lb = jnp.where(bot >= 0, gr.g[b], INF), jnp.where(bot >= 0, gr.lmc[b], INF)
        need = (_less(m1, m2, jnp.minimum(gb, lb), gb) | (lb != gb) | jnp.isinf(gb)
                | ((bot >= 0) & gr.inq[b]))
        return do & (i < n) & need & (pops < max_pops)

    def body(c, consts, live):
        gr, pops = c
        _, r, eps, _ = consts
        v = top(gr)[0]
        gr = gr._replace(inq=gr.inq.at[jnp.where(live, v, n)].set(False, mode="drop"))
        inconsistent = gr.g[v] - gr.lmc[v] > eps
        gr = update_lmc(gr, v, r, live & inconsistent)
        gr = rewire_neighbors(gr, v, r, eps, live)
        gr = gr._replace(g=gr.g.at[jnp.where(live, v, n)].set(gr.lmc[v], mode="drop"))
        return gr, pops + live.astype(jnp.int32)

    consts = (jnp.asarray(bot, jnp.int32), jnp.asarray(r, jnp.float32),
              jnp.asarray(eps, jnp.float32), jnp.asarray(do, bool))
    return compact.while_lanes(cond, body, (graph, jnp.zeros((), jnp.int32)), consts)


def near(graph: Graph, q: chex.Array, r: chex.Array, k: int
         ) -> tuple[chex.Array, chex.Array, chex.Array]:
    """``near(q, r)``: the at most ``k`` used nodes nearest ``q`` within ``r``: ``(index (k,),
    distance (k,), inside (k,) bool)``, nearest first. One linear scan of the nodes."""
    n = graph.nodes.shape[0]
    d2 = jnp.square(graph.nodes[:, 0] - q[0]) + jnp.square(graph.nodes[:, 1] - q[1])
    d2 = jnp.where(jnp.arange(n) < graph.count, d2, INF)
    neg, idx = jax.lax.top_k(-d2, k)
    d = jnp.sqrt(-neg)
    return idx.astype(jnp.int32), d, d <= r


def insert(graph: Graph, q: chex.Array, view: validity.View, r: chex.Array,
           do: chex.Array | bool = True) -> tuple[Graph, chex.Array, chex.Array]:
    """``extend(q, r)``: ``near``, ``findParent`` and the neighbour lists. Every edge from
    ``q`` to a node of its ball (and to its nearest node) is checked, once. ``q`` joins the
    graph, inconsistent and queued, when some neighbour offers a finite cost. Returns
    ``(graph, index or -1, checks)``; nothing is written when not ``do`` (the checks are
    counted all the same)."""
    n, k = graph.nbr.shape
    idx, d, inside = near(graph, q, r, k)
    # The nearest node is always a candidate (Otte's reference implementation): after
    # ``saturate`` it lies ``delta`` away, which a ball shrunk below ``delta`` leaves out.
    inside = inside | (jnp.arange(k) == 0)
    a = jnp.broadcast_to(q, (k, 2))
    free = inside & validity.segments_free(view, a, graph.nodes[idx])
    checks = jnp.sum(inside.astype(jnp.int32))
    # An edge is kept in both lists, so only neighbours with room in theirs are linked.
    slot = graph.nbr_n[idx]
    link = free & (slot < k)
    cand = jnp.where(link, d + graph.lmc[idx], INF)
    best = jnp.argmin(cand)
    v = graph.count
    ok = jnp.isfinite(cand[best]) & (v < n) & do
    at = jnp.where(ok, v, n)
    # v's own list: its linked neighbours, nearest first (original neighbours).
    order = jnp.argsort(~link, stable=True)
    own = jnp.where(link[order], idx[order], -1)
    m = jnp.sum(link.astype(jnp.int32))
    # The mirrors: v appended to each neighbour's list.
    rows = jnp.where(link & ok, idx, n)
    graph = graph._replace(
        nodes=graph.nodes.at[at].set(q.astype(graph.nodes.dtype), mode="drop"),
        count=graph.count + ok.astype(jnp.int32),
        parent=graph.parent.at[at].set(idx[best], mode="drop"),
        lmc=graph.lmc.at[at].set(cand[best], mode="drop"),
        nbr=graph.nbr.at[at].set(own, mode="drop").at[rows, slot].set(v, mode="drop"),
        nbr_n=graph.nbr_n.at[at].set(m, mode="drop").at[rows].add(1, mode="drop"),
        dist=graph.dist.at[at].set(jnp.where(own >= 0, d[order], 0.0), mode="drop")
        .at[rows, slot].set(d, mode="drop"),
        orig=graph.orig.at[at].set(own >= 0, mode="drop").at[rows, slot].set(False,
                                                                              mode="drop"),
        blocked=graph.blocked.at[at].set(False, mode="drop").at[rows, slot].set(False,
                                                                                mode="drop"),
        # g = inf and a finite lmc: the new node is inconsistent, so it enters the queue (as
        # in Otte's reference implementation), and its first pop sets g = lmc.
        inq=graph.inq.at[at].set(True, mode="drop"))
    return graph, jnp.where(ok, v, -1).astype(jnp.int32), checks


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


def chain(graph: Graph, v: chex.Array, cap: int) -> tuple[chex.Array, chex.Array]:
    """``(nodes (cap,), length ())``: ``v``, its parent, ... up to the goal (node 0), when the
    chain reaches it within ``cap`` nodes (else the first ``cap``, ``length = cap``); ``v``
    -1 gives length 0."""
    def body(c, _):
        cur = c
        nxt = jnp.where(cur > 0, graph.parent[jnp.clip(cur, 0)], -1)
        return nxt, cur

    _, out = jax.lax.scan(body, jnp.asarray(v, jnp.int32), None, length=cap)
    length = jnp.sum((out >= 0).astype(jnp.int32))
    last = out[jnp.maximum(length - 1, 0)]
    return jnp.where(out >= 0, out, last).astype(jnp.int32), length.astype(jnp.int32)


def reaches_goal(graph: Graph, v: chex.Array, cap: int) -> chex.Array:
    """``() bool``: the chain from ``v`` ends at the goal within ``cap`` nodes."""
    nodes, length = chain(graph, v, cap)
    return (length > 0) & (nodes[jnp.maximum(length - 1, 0)] == 0)


__all__ = ["INF", "Graph", "chain", "changed_boxes", "descendants",
           "entries_near", "gamma", "init", "insert", "meets", "near", "radius", "recheck",
           "reaches_goal", "reduce_inconsistency", "rewire_neighbors", "top", "update_edges",
           "update_lmc", "update_rows", "usable"]
