"""The bidirectional RRT of Barriga, Solar & Araya-Lopez (the multi-stage planner's first stage).

Two trees, rooted at the robot and at the goal, are grown toward the same random sample in
every iteration; when both EXTENDs reach the sample the trees are merged through it
(Kuffner & LaValle's RRT-Connect bookkeeping with the paper's departures, see
``docs/planners.md``, section "RRT"). A blocked EXTEND adds the midpoint between the nearest
node and the first contact with the obstacles.

Everything here is written for one trial; vmap over trials at the caller. Nothing is jitted.
All geometry goes through :mod:`jaxplan.validity`, which defines the unit costs: one EXTEND
is one nearest-neighbour lookup plus at most one collision check.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp

from jaxplan import audit, compact, compile_options, cost, validity
from jaxplan.path import Path
from jaxplan.validity import Counters, View

# EXTEND statuses.
TRAPPED = 0
ADVANCED = 1
REACHED = 2


@dataclasses.dataclass(frozen=True)
class RRTConfig:
    """Static configuration (hashable: pass it as a static argument)."""

    capacity: int = 512  # nodes per tree
    goal_bias: float = 0.05  # probability the sample is the goal (tried on both trees)
    max_step: float = float("inf")  # EXTEND advances at most this far toward the sample
    min_advance: float = 1.0  # a blocked EXTEND adds the midpoint only if it advances this far
    path_capacity: int = 64  # capacity of extracted paths


PLANNER_RRT = RRTConfig(capacity=1024, path_capacity=128)
"""The trees every planner and the paper-RRT query use: 1,024 nodes per tree; raw paths are
extracted into 128 points (the blocked-midpoint rule makes short edges: median 36 points on
office, 60 on 800) and shortened before they enter a planner's working path."""


class Tree(NamedTuple):
    """A fixed-capacity tree; rows at and after ``count`` are unused."""

    nodes: chex.Array  # (N, 2) positions; unused rows hold the root
    parent: chex.Array  # (N,) int32 parent index, -1 for the root and unused rows
    count: chex.Array  # () int32 number of nodes in use (>= 1)


class BiRRT(NamedTuple):
    """The two trees of the bidirectional RRT."""

    start: Tree  # rooted at the robot (node 0)
    goal: Tree  # rooted at the goal (node 0)
    connected: chex.Array  # () bool: the trees have merged
    bridge: chex.Array  # (2,) int32 shared node's index in start and goal tree (-1 until then)


# --------------------------------------------------------------------------------------------
# Trees


def _assert_tree(tree: Tree) -> None:
    n = tree.nodes.shape[0]
    chex.assert_shape(tree.nodes, (n, 2))
    chex.assert_shape(tree.parent, (n,))
    chex.assert_shape(tree.count, ())


def tree_init(root: chex.Array, capacity: int) -> Tree:
    """A tree holding only ``root (2,)``, with room for ``capacity`` nodes."""
    chex.assert_shape(root, (2,))
    if capacity < 1:
        raise ValueError(f"capacity must be >= 1, got {capacity}")
    root = jnp.asarray(root)
    return Tree(nodes=jnp.broadcast_to(root, (capacity, 2)),
                parent=jnp.full((capacity,), -1, jnp.int32),
                count=jnp.ones((), jnp.int32))


def nearest(tree: Tree, q: chex.Array, mask: chex.Array | None = None) -> chex.Array:
    """Index ``() int32`` of the node nearest to ``q (2,)`` (Euclidean; ties: lowest index).

    ``mask (N,)`` (optional) restricts the search to some used nodes (the root must be among
    them). One nearest-neighbour lookup; the caller counts it.
    """
    audit.note("nn", 1)
    chex.assert_shape(q, (2,))
    _assert_tree(tree)
    n = tree.nodes.shape[0]
    # Per-axis arithmetic and two masked reductions: a sum over the size-2 axis and argmin
    # are each several times slower inside vmapped loops on CPU (measured: 31 -> 6 us per
    # lookup over 1024 nodes at batch 16).
    d2 = jnp.square(tree.nodes[:, 0] - q[0]) + jnp.square(tree.nodes[:, 1] - q[1])
    live = jnp.arange(n) < tree.count
    if mask is not None:
        chex.assert_shape(mask, (n,))
        live = live & mask
    d2 = jnp.where(live, d2, jnp.finfo(d2.dtype).max)
    best = jnp.min(d2)
    return jnp.min(jnp.where(d2 == best, jnp.arange(n, dtype=jnp.int32), n)).astype(jnp.int32)


def add_node(tree: Tree, q: chex.Array, parent: chex.Array) -> tuple[Tree, chex.Array]:
    """Append ``q (2,)`` with parent index ``parent``. Returns ``(tree, index)``.

    When the tree is full the index is -1 and the tree is unchanged.
    """
    return _maybe_add(tree, q, parent, jnp.ones((), bool))


def _maybe_add(tree: Tree, q: chex.Array, parent: chex.Array, do: chex.Array
               ) -> tuple[Tree, chex.Array]:
    """:func:`add_node` when ``do`` (traced bool), else the tree unchanged and index -1.

    One-row writes (``.at[i].set`` with an out-of-range index when nothing is added), never
    a select over the whole tree: inside loops XLA updates the buffers in place, so adding a
    node costs O(1) instead of O(capacity).
    """
    chex.assert_shape(q, (2,))
    _assert_tree(tree)
    n = tree.nodes.shape[0]
    ok = do & (tree.count < n)
    at = jnp.where(ok, tree.count, n)  # n: dropped
    nodes = tree.nodes.at[at].set(q.astype(tree.nodes.dtype), mode="drop")
    par = tree.parent.at[at].set(jnp.asarray(parent, jnp.int32), mode="drop")
    index = jnp.where(ok, tree.count, -1).astype(jnp.int32)
    return Tree(nodes, par, tree.count + ok.astype(jnp.int32)), index


def extend(tree: Tree, view: View, q: chex.Array, cfg: RRTConfig,
           mask: chex.Array | None = None) -> tuple[Tree, chex.Array, chex.Array, Counters]:
    """EXTEND(T, q) with the paper's blocked-midpoint rule.

    Returns ``(tree, status, new_index, counters)``: ``status`` one of TRAPPED / ADVANCED /
    REACHED (``() int32``); ``new_index`` the index of the node added (or of the existing node
    equal to ``q`` on a degenerate REACHED), -1 when TRAPPED; ``counters`` the work done
    (1 nearest-neighbour lookup, 1 collision check unless ``q`` coincides with its nearest node).
    ``mask (N,)`` (optional) restricts the nearest-node search (see :func:`nearest`).
    """
    return _extend(tree, view, q, cfg=cfg, mask=mask, live=jnp.ones((), bool))


class _Proposal(NamedTuple):
    """What an EXTEND decides before it writes: the point to add and why."""

    point: chex.Array  # (2,) the node to add (the target, or the blocked midpoint)
    near: chex.Array  # () int32 the nearest node, its parent
    do_add: chex.Array  # () bool whether to add it (a full tree still refuses)
    degenerate: chex.Array  # () bool q coincides with its nearest node
    reached: chex.Array  # () bool the point is q itself
    counters: Counters


def _propose(tree: Tree, view: View, q: chex.Array, *, cfg: RRTConfig,
             mask: chex.Array | None, live: chex.Array) -> _Proposal:
    """EXTEND's lookup, step and check (everything but the write), adding nothing unless
    ``live`` (traced bool). With loop kernels the lookup scans only the smallest working size
    (:func:`lookup_sizes`) holding the used rows (:func:`jaxplan.compact.by_size`): the same
    result, as unused rows are masked out and ties go to the lowest index."""
    if not compile_options.loop_kernels_on():
        return _propose_at((tree, mask), (view, q, live), tree.nodes.shape[0], cfg=cfg)
    return compact.by_size(tree.count, lookup_sizes(tree.nodes.shape[0]),
                           functools.partial(_propose_at, cfg=cfg), (tree, mask), (view, q, live))


def _propose_at(c, consts, s: int, *, cfg: RRTConfig) -> _Proposal:
    """:func:`_propose` on the first ``s`` rows of the tree (all of them: ``s = N``)."""
    tree, mask = c
    view, q, live = consts
    if s < tree.nodes.shape[0]:
        tree = Tree(tree.nodes[:s], tree.parent[:s], tree.count)
        mask = None if mask is None else mask[:s]
    chex.assert_shape(q, (2,))
    q = jnp.asarray(q, tree.nodes.dtype)
    near = nearest(tree, q, mask)
    scanned = tree.count if mask is None else lookup_size(tree, mask)
    q_near = tree.nodes[near]
    diff = q - q_near
    dist = jnp.sqrt(jnp.sum(jnp.square(diff)))
    degenerate = dist == 0
    whole = dist <= cfg.max_step  # the step reaches q
    scale = jnp.minimum(1.0, cfg.max_step / jnp.where(degenerate, 1.0, dist))
    target = jnp.where(whole, q, q_near + scale * diff)
    target = jnp.clip(target, 0.0, view.bounds)  # rounding of the convex combination

    t, box = validity.segment_contact(view, q_near, target)
    free = box < 0
    half = 0.5 * t
    mid = jnp.clip(q_near + half * (target - q_near), 0.0, view.bounds)
    advance = jnp.sqrt(jnp.sum(jnp.square(mid - q_near)))
    mid_ok = (advance >= cfg.min_advance) & (advance > 0)

    point = jnp.where(free, target, mid)
    do_add = ~degenerate & (free | mid_ok) & live
    reached = free & jnp.all(point == q)  # exactly the sample (not only its direction)
    counters = Counters.zero().add(checks=(~degenerate).astype(jnp.int32), nn=1,
                                   scanned=scanned)
    return _Proposal(point, near, do_add, degenerate, reached, counters)


def _outcome(p: _Proposal, index: chex.Array) -> tuple[chex.Array, chex.Array]:
    """``(status, new_index)`` of an EXTEND whose write gave ``index`` (-1: nothing added)."""
    added = index >= 0
    status = jnp.where(added, jnp.where(p.reached, REACHED, ADVANCED), TRAPPED)
    status = jnp.where(p.degenerate, REACHED, status).astype(jnp.int32)
    new_index = jnp.where(p.degenerate, p.near, index).astype(jnp.int32)
    return status, new_index


def _extend(tree: Tree, view: View, q: chex.Array, *, cfg: RRTConfig, mask: chex.Array | None,
            live: chex.Array) -> tuple[Tree, chex.Array, chex.Array, Counters]:
    """:func:`extend`, adding nothing to the tree unless ``live`` (traced bool)."""
    p = _propose(tree, view, q, cfg=cfg, mask=mask, live=live)
    tree, index = _maybe_add(tree, p.point, p.near, p.do_add)
    status, new_index = _outcome(p, index)
    return tree, status, new_index, p.counters


def extend_pair(pair: Tree, view: View, q: chex.Array, *, cfg: RRTConfig,
                mask: chex.Array, live: chex.Array | None = None
                ) -> tuple[Tree, chex.Array, chex.Array, Counters]:
    """:func:`extend` of both trees of a stacked ``pair`` (every leaf with a leading axis of
    2; ``mask (2, N)``) toward the same sample ``q (2,)``, as one vmapped call.

    Returns ``(pair, status (2,), new_index (2,), counters)`` with ``counters`` leaves
    ``(2,)``: each tree's :func:`extend`, bit for bit. One call instead of two about halves
    the scalar kernels a trial run alone executes (most of an EXTEND is scalar work; the
    replanning baselines' growth: MP-RRT-noadv 922 -> 755 thunks per tick). The audit sees
    two lookups and the non-degenerate segment checks, as from two calls. ``live`` (traced
    bool, default True): False adds nothing to either tree (the counters are still those of
    the lookups made: callers mask them).
    """
    chex.assert_shape(pair.nodes, (2, None, 2))
    chex.assert_shape(mask, pair.parent.shape)
    with audit.muted():  # one trace stands for both calls: report for them below
        live = jnp.ones((), bool) if live is None else jnp.asarray(live, bool)
        if not compile_options.loop_kernels_on():  # one vmapped call, a scatter per write
            out = jax.vmap(lambda t, m: _extend(t, view, q, cfg=cfg, mask=m, live=live))(
                pair, mask)
        else:
            p = jax.vmap(lambda t, m: _propose(t, view, q, cfg=cfg, mask=m, live=live))(
                pair, mask)
            out = _write_pair(pair, p)
    audit.note("nn", 2)
    audit.note("segment_contact", lambda: out[3].checks[0] + out[3].checks[1])
    return out


LOOKUP_SIZE = 128  # the smallest working size of an EXTEND's lookup with loop kernels


def lookup_sizes(n: int) -> tuple[int, ...]:
    """The working sizes of an EXTEND's lookup (loop kernels) in trees of ``n`` rows: powers of two
    from :data:`LOOKUP_SIZE` below ``n``, then ``n``."""
    sizes, s = [], LOOKUP_SIZE
    while s < n:
        sizes.append(s)
        s *= 2
    return (*sizes, n)


def _write_pair(pair: Tree, p: _Proposal) -> tuple[Tree, chex.Array, chex.Array, Counters]:
    """Loop kernels: each tree's row written with a scalar index (a one-row update, not the
    scatter a vmapped write would be), so XLA can compile a loop around it as one kernel."""
    n = pair.nodes.shape[1]
    ok = p.do_add & (pair.count < n)
    at = jnp.where(ok, pair.count, n)
    nodes, parent = pair.nodes, pair.parent
    for i in range(2):
        nodes = nodes.at[i, at[i]].set(p.point[i].astype(nodes.dtype), mode="drop")
        parent = parent.at[i, at[i]].set(p.near[i].astype(jnp.int32), mode="drop")
    pair = Tree(nodes, parent, pair.count + ok.astype(jnp.int32))
    status, new_index = jax.vmap(_outcome)(p, jnp.where(ok, at, -1).astype(jnp.int32))
    return pair, status, new_index, p.counters


def lookup_size(tree: Tree, mask: chex.Array) -> chex.Array:
    """``() int32``: the nodes a linear nearest-neighbour scan of the masked tree visits."""
    live = (jnp.arange(tree.nodes.shape[0]) < tree.count) & mask
    return jnp.sum(live.astype(jnp.int32))


def branch_to_root(tree: Tree, index: chex.Array, max_len: int
                   ) -> tuple[chex.Array, chex.Array]:
    """The branch from node ``index`` up to the root.

    Returns ``(points, length)``: ``points (max_len, 2)`` holds the first
    ``min(length, max_len)`` nodes of the branch, ``points[0] = nodes[index]`` and, when it fits,
    ``points[length - 1]`` the root; later rows repeat the last stored point. ``length () int32``
    is the number of nodes on the whole branch (index and root included), which exceeds
    ``max_len`` when it does not fit; 0 when ``index`` is -1 (then ``points`` holds the root).
    """
    _assert_tree(tree)
    index = jnp.asarray(index, jnp.int32)
    chex.assert_shape(index, ())
    n = tree.nodes.shape[0]
    # A while loop with a per-trial trip count (the branch length): under vmap a batch pays
    # for its longest branch, and nothing at all when no trial asks (index -1).
    def cond(c):
        cur, k, _ = c
        return (cur >= 0) & (k < n)

    def body(c):
        cur, k, pts = c
        pts = jnp.where((jnp.arange(max_len) == k)[:, None], tree.nodes[cur], pts)
        return tree.parent[cur], k + 1, pts

    init = (jnp.asarray(index, jnp.int32), jnp.zeros((), jnp.int32),
            jnp.broadcast_to(tree.nodes[0], (max_len, 2)))
    _, length, points = jax.lax.while_loop(cond, body, init)
    # Rows after the stored part repeat the last stored point.
    last = points[jnp.clip(jnp.minimum(length, max_len) - 1, 0, max_len - 1)]
    points = jnp.where((jnp.arange(max_len) < length)[:, None], points, last)
    return points, length


# --------------------------------------------------------------------------------------------
# Bidirectional RRT


def birrt_init(start: chex.Array, goal: chex.Array, cfg: RRTConfig) -> BiRRT:
    """Two one-node trees at ``start (2,)`` and ``goal (2,)``.

    Already connected (bridge (0, 0)) when start and goal coincide.
    """
    chex.assert_shape([start, goal], (2,))
    start = jnp.asarray(start)
    goal = jnp.asarray(goal, start.dtype)
    same = jnp.all(start == goal)
    return BiRRT(start=tree_init(start, cfg.capacity), goal=tree_init(goal, cfg.capacity),
                 connected=same,
                 bridge=jnp.where(same, jnp.zeros((2,), jnp.int32), jnp.full((2,), -1, jnp.int32)))


def drawable(state: BiRRT) -> list[tuple[chex.Array, chex.Array, chex.Array]]:
    """Both trees as ``(nodes, parent, count)``: what a planner's ``visual`` lists as trees."""
    return [(t.nodes, t.parent, t.count) for t in (state.start, state.goal)]


def _sample(state: BiRRT, view: View, key: chex.Array, cfg: RRTConfig) -> chex.Array:
    k_bias, k_uniform = jax.random.split(key)
    to_goal = jax.random.uniform(k_bias, ()) < cfg.goal_bias
    q = validity.sample_free_space(k_uniform, view).astype(state.goal.nodes.dtype)
    return jnp.where(to_goal, state.goal.nodes[0], q)


def birrt_iteration(state: BiRRT, view: View, key: chex.Array, cfg: RRTConfig,
                    live: chex.Array | None = None) -> tuple[BiRRT, Counters]:
    """One iteration: sample, EXTEND both trees toward the sample, merge if both reached it.

    A no-op (zero counters) once the trees are connected, or when ``live`` (optional traced
    bool, default True) is False. The trees are only written where a node is added (no
    select over whole trees), so callers that loop over batches can gate iterations for free.
    """
    done = state.connected
    if live is not None:
        done = done | ~jnp.asarray(live, bool)
    q = _sample(state, view, key, cfg)
    start, s_status, s_index, c_s = _extend(state.start, view, q, cfg=cfg, mask=None, live=~done)
    goal, g_status, g_index, c_g = _extend(state.goal, view, q, cfg=cfg, mask=None, live=~done)
    met = (s_status == REACHED) & (g_status == REACHED) & ~done
    out = BiRRT(start, goal, state.connected | met,
                jnp.where(met, jnp.stack([s_index, g_index]), state.bridge))
    live_i = (~done).astype(jnp.int32)
    counters = Counters((c_s.checks + c_g.checks) * live_i, (c_s.nn + c_g.nn) * live_i,
                        (c_s.scanned + c_g.scanned) * live_i, jnp.zeros_like(live_i),
                        jnp.zeros_like(live_i))
    return out, counters


def exhausted(state: BiRRT) -> chex.Array:
    """``()`` bool: either tree of ``state`` is full. A full tree can no longer reach a fresh
    sample, so the trees can no longer merge (:func:`grow` stops there)."""
    cap = state.start.nodes.shape[0]
    return (state.start.count >= cap) | (state.goal.count >= cap)


def grow(state: BiRRT, view: View, key: chex.Array, *, max_checks: chex.Array, cfg: RRTConfig,
         nn_weight: chex.Array | None = None) -> tuple[BiRRT, Counters]:
    """Iterate :func:`birrt_iteration` within a budget of time units (:mod:`jaxplan.cost`).

    An iteration makes at most 2 checks (1 unit each) and 2 lookups scanning both trees
    (``nn_weight`` units per node scanned; default 0, a budget of checks alone). Stops when the
    trees are connected, when the next iteration could exceed ``max_checks`` units (traced), when
    a tree is full, or after ``max_checks`` iterations (guard against iterations that make no
    check). Iteration ``i`` uses ``jax.random.fold_in(key, i)``. Returns the state and the work
    done in this call.
    """
    max_checks = jnp.asarray(max_checks)
    chex.assert_shape(max_checks, ())
    w = jnp.zeros((), jnp.float32) if nn_weight is None else nn_weight

    def cond(c, consts):
        st, cnt, i = c
        _, _, limit, w = consts
        nxt = cost.iteration_bound(st.start.count, st.goal.count, w)
        within = cost.units(cnt, w) + nxt <= limit
        return ~st.connected & ~exhausted(st) & within & (i < limit)

    def body(c, consts, live):
        # ``live`` False: birrt_iteration adds nothing and counts nothing (index writes only).
        st, cnt, i = c
        view, key, _, _ = consts
        st, d = birrt_iteration(st, view, jax.random.fold_in(key, i), cfg, live)
        return st, cnt.plus(d), i + live.astype(jnp.int32)

    # compact.while_lanes: under vmap one loop while any lane grows, without selecting the
    # trees of every lane in every iteration (what a vmapped while_loop does).
    state, counters, _ = compact.while_lanes(
        cond, body, (state, Counters.zero(), jnp.zeros((), jnp.int32)),
        (view, key, max_checks, w))
    return state, counters


def extract_path(state: BiRRT, cfg: RRTConfig) -> tuple[Path, chex.Array]:
    """The path robot -> ... -> bridge -> ... -> goal through the merged trees.

    Returns ``(path, ok)``: ``ok`` () bool is True when the trees are connected and the path
    fits in ``cfg.path_capacity`` points; otherwise the path is the robot alone (length 1).
    Rows after the path repeat its last point.
    """
    cap = cfg.path_capacity
    s_pts, s_len = branch_to_root(state.start, state.bridge[0], cap)  # bridge -> robot
    g_pts, g_len = branch_to_root(state.goal, state.bridge[1], cap)  # bridge -> goal
    length = s_len + g_len - 1
    ok = state.connected & (s_len >= 1) & (g_len >= 1) & (length <= cap)

    i = jnp.arange(cap)
    from_start = s_pts[jnp.clip(s_len - 1 - i, 0, cap - 1)]  # reversed: robot first
    from_goal = g_pts[jnp.clip(i - s_len + 1, 0, cap - 1)]  # bridge itself skipped
    goal_pt = state.goal.nodes[0]
    pts = jnp.where((i < s_len)[:, None], from_start,
                    jnp.where((i < length)[:, None], from_goal, goal_pt))
    robot = state.start.nodes[0]
    pts = jnp.where(ok, pts, jnp.broadcast_to(robot, pts.shape))
    return Path(pts, jnp.where(ok, length, 1).astype(jnp.int32)), ok
