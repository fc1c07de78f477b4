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
* what changes when obstacles move (``updateObstacles``) is in
  :mod:`jaxplan.trees.rrtx_changes`.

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
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp

from jaxplan import compact, validity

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


__all__ = ["INF", "Graph", "chain", "gamma", "init", "insert", "near", "radius", "reaches_goal",
           "reduce_inconsistency", "rewire_neighbors", "top", "update_lmc", "usable"]
