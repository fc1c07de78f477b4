"""The replanning RRTs the paper compares against (DRRT and MP-RRT), on one shared core.

Both keep the paper's two trees ("we always use two trees rooted at q_init and q_goal"), a
robot tree whose root is always the robot (re-rooted as it moves, :func:`treeops.reroot`) and
a goal tree rooted at the goal, grown with the RRT stage's EXTEND (blocked midpoint) and
merged when both reach the same sample. When they merge, the goal tree's branch is hung below
the bridge in the robot tree, which then holds the solution: the robot follows the tree path
from its root to that goal node. Every tick (one ``step``):

1. **Validate.** The edges an obstacle that changed since the last tick (a mover moved, a
   hidden obstacle was sensed) now cuts are found (:func:`treeops.near_changed`, a broad phase
   that skips edges whose answer cannot change); cut edges split the trees into components.
   What is charged is what the original algorithm validates (``ReplanConfig.validation``,
   :mod:`jaxplan.cost`): DRRT every edge of its trees whenever the known obstacles changed
   (Ferguson et al.'s InvalidateNodes), MP-RRT every node and edge of both trees and the
   forest every tick (Zucker et al.'s PruneAndPrepend).
2. **Prune.** DRRT trims every component cut off from a root (Ferguson et al.'s TrimRRT) and
   caches the trimmed nodes as waypoints; MP-RRT keeps the ones with at least
   ``forest_min_nodes`` nodes as its forest (Zucker et al.'s PruneAndPrepend, at most
   ``forest_size`` subtrees, the oldest replaced).
3. **Regrow** while the solution is broken, within what is left of the tick's budget. Samples:
   the goal (``goal_bias``), a point near a cached waypoint (DRRT, ``waypoint_bias``), a forest
   root (MP-RRT, ``forest_bias``; reaching it re-attaches the whole subtree), or uniform.
4. **Smooth** (``ReplanConfig.smooth``): a newly found solution is shortened greedily, as
   Zucker et al. smooth MP-RRT's paths, by the paper's Algorithm 5 written into the robot tree
   (:func:`treeops.shortcut_route`).
5. **Plan.** Connected: the path to the goal. Otherwise ``adv`` moves toward the robot tree's
   node nearest the goal (one nearest-neighbour lookup), ``noadv`` waits.

Work a tick spends beyond its budget (validation of large trees, the last EXTENDs) keeps the
planner busy in the next ticks (:func:`jaxplan.episode.plan_step`), the same rule for every
planner. See ``docs/planners.md`` for every choice.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp

from jaxplan import collision, cost, fastrng, validity
from jaxplan.path import Path
from jaxplan.planners.base import Carry, Planner, PlannerStats, Stage, step_of
from jaxplan.trees import forest as F
from jaxplan.trees import rrt
from jaxplan.trees import treeops as T
from jaxplan.validity import Counters


@dataclasses.dataclass(frozen=True)
class ReplanConfig:
    """Static configuration (hashable: part of the compiled program)."""

    name: str = "drrt-noadv"
    advance: bool = False  # adv: move toward the robot tree's node nearest the goal meanwhile
    rrt: rrt.RRTConfig = rrt.PLANNER_RRT
    waypoints: int = 0  # DRRT's waypoint cache size (trimmed nodes), 0 for none
    forest_size: int = 0  # MP-RRT's forest capacity (subtrees), 0 for none (DRRT trims)
    forest_min_nodes: int = 5  # smallest subtree saved to the forest
    changed_chunk: int = 64  # changed obstacles re-checked per pass
    edge_block: int = T.EDGE_BLOCK  # tree rows re-checked per pass (only the used ones)
    # What validation charges (the answer is the same; jaxplan.cost): "near" the edges whose
    # bounding box meets a changed obstacle; "all" every edge whenever anything changed;
    # "path" (DRRT) the solution path's edges every tick and the edges near changed obstacles;
    # "tree" (MP-RRT's PruneAndPrepend) every node and edge of both trees and the forest.
    validation: str = "near"
    # MP-RRT: a forest-root sample is CONNECTed (EXTEND repeated while it advances, at most
    # this many times), as in Zucker et al.; 0 = one EXTEND like any sample.
    connect_steps: int = 0
    # Greedy smoothing of a newly found solution (Zucker et al.), see treeops.shortcut_route.
    smooth: bool = False

    def __post_init__(self):
        if self.validation not in ("near", "all", "path", "tree"):
            raise ValueError("validation must be 'near', 'all', 'path' or 'tree', "
                             f"got {self.validation!r}")
        if self.edge_block < 1:
            raise ValueError(f"edge_block must be >= 1, got {self.edge_block}")


class ReplanParams(NamedTuple):
    """Traced parameters (probabilities per sample; they must sum to at most 1)."""

    goal_bias: chex.Array  # () the sample is the goal
    waypoint_bias: chex.Array  # () DRRT: near a cached (trimmed) node
    waypoint_radius: chex.Array  # () half-width of the square "vicinity" of a waypoint
    forest_bias: chex.Array  # () MP-RRT: the root of a forest subtree
    checks_per_second: chex.Array  # () the compute budget (jaxplan.cost), units per second
    nn_weight: chex.Array  # () units per node scanned by a nearest-neighbour lookup


class ReplanState(NamedTuple):
    start: rrt.Tree  # the robot tree: node 0 is the robot; forest subtrees cut from it too
    goal_tree: rrt.Tree  # the goal tree: node 0 is the goal; forest subtrees cut from it too
    goal_at: chex.Array  # () int32 index of the goal in the robot tree (-1 none)
    pair: chex.Array  # (2,) int32 ends of the edge the robot (root) stands on, -1 none
    forest: F.Forest  # (forest_size,) saved subtrees
    cache: chex.Array  # (max(waypoints, 1), 2) cached waypoints
    cache_n: chex.Array  # () int32 number of cached waypoints
    prev: collision.BoxSet  # the known obstacles of the previous tick
    route: chex.Array  # (P,) int32 robot-tree nodes of the plan, route[0] = 0 (the robot)
    route_len: chex.Array  # () int32
    has_plan: chex.Array  # () bool
    clock: chex.Array  # () int32 steps taken
    counters: Counters
    restarts: chex.Array  # () int32
    goal: chex.Array  # (2,)
    # (2, N) int32 component roots of both trees as :func:`_main` computes them, kept up to
    # date by prune and regrow (re-rooting keeps them, except when it cuts branches off a full
    # tree: the next prune then recomputes them).
    ups: chex.Array
    validation: chex.Array  # () int32 checks charged for validation (in counters too)


def _fresh_trees(cfg, robot, goal):
    n = cfg.rrt.capacity
    same = jnp.all(robot == goal)
    return (rrt.tree_init(robot, n), rrt.tree_init(jnp.asarray(goal, robot.dtype), n),
            jnp.where(same, 0, -1).astype(jnp.int32), jnp.full((2,), -1, jnp.int32))


def _where(c, a, b):
    return jax.tree.map(lambda x, y: jnp.where(c, x, y), a, b)


def _main(tree: rrt.Tree) -> chex.Array:
    """``up (N,)``: component roots, 0 for unused rows (so appended nodes join the main tree)."""
    up = T.component_roots(tree.parent)
    return jnp.where(jnp.arange(up.shape[0]) < tree.count, up, 0)


def make_replan(cfg: ReplanConfig, default: ReplanParams) -> Planner:
    """A replanning RRT (DRRT or MP-RRT, by ``cfg``) as a :class:`Planner` bundle."""
    w = max(cfg.waypoints, 1)

    def default_params():
        return ReplanParams(*(jnp.asarray(v, jnp.float32) for v in default))

    def init(params, key, robot, goal, view):
        del params, key
        chex.assert_shape([robot, goal], (2,))
        start, gtree, goal_at, pair = _fresh_trees(cfg, robot, goal)
        cap = cfg.rrt.path_capacity
        return ReplanState(
            start=start, goal_tree=gtree, goal_at=goal_at, pair=pair,
            forest=F.empty(cfg.forest_size), cache=jnp.broadcast_to(robot, (w, 2)),
            cache_n=jnp.zeros((), jnp.int32), prev=view.boxes,
            route=jnp.zeros((cap,), jnp.int32), route_len=jnp.ones((), jnp.int32),
            has_plan=goal_at >= 0,
            clock=jnp.zeros((), jnp.int32), counters=Counters.zero(),
            restarts=jnp.zeros((), jnp.int32), goal=jnp.asarray(goal, robot.dtype),
            ups=jnp.zeros((2, cfg.rrt.capacity), jnp.int32),
            validation=jnp.zeros((), jnp.int32))

    named = stages(cfg)
    step = step_of(named)

    def plan(state):
        return Path(state.start.nodes[state.route], jnp.maximum(state.route_len, 1)), \
            state.has_plan

    def moved(params, state, path):
        del params
        passed = state.route_len - path.length
        start, pair = T.reroot(state.start, state.route, state.route_len, passed,
                               path.points[0], state.pair)
        j = jnp.arange(state.route.shape[0])
        rte = jnp.where(j == 0, 0, state.route[jnp.clip(j + passed, 0, j.shape[0] - 1)])
        return state._replace(start=start, pair=pair, route=rte.astype(jnp.int32),
                              route_len=jnp.maximum(path.length, 1).astype(jnp.int32))

    def stats(state):
        return PlannerStats(state.counters, state.restarts, state.validation)

    def visual(state):
        out = {"trees": [], "forest": []}
        for t in (state.start, state.goal_tree):
            main = _main(t) == 0
            out["trees"].append((t.nodes, jnp.where(main, t.parent, -1), t.count))
            out["forest"].append((t.nodes, jnp.where(main, -1, t.parent), t.count))
        return out

    return Planner(cfg.name, init, step, plan, moved, stats, default_params, visual, named)


def stages(cfg: ReplanConfig) -> tuple[Stage, ...]:
    """One tick of the replanning RRT as four named stages (``Carry.used`` counts checks):

    * ``invalidate``: the known obstacles that changed since the last tick, the tree edges
      near them that they cut, and the validation the original charges (:func:`validation_checks`);
    * ``prune``: cut those edges, keep the main trees (and MP-RRT's forest), compact
      (:func:`prune`; skipped by a ``cond`` when it could change nothing);
    * ``grow``: regrow while the solution is broken, within what is left of the budget
      (:func:`grow`), then smooth a new solution (DRRT);
    * ``plan``: the route the robot follows (:func:`plan_route`); the tick's counters.
    """
    def invalidate(carry, t):
        state = carry.state
        changed = T.changed_rows(state.prev, t.view.boxes)
        cut_s, near_s = T.near_changed(state.start, t.view.boxes, changed, cfg.changed_chunk,
                                       cfg.edge_block)
        cut_g, near_g = T.near_changed(state.goal_tree, t.view.boxes, changed,
                                       cfg.changed_chunk, cfg.edge_block)
        used = validation_checks(cfg, state, changed, near_s, near_g)
        return Carry(state, used, (cut_s, cut_g))

    def prune_(carry, t):
        cut_s, cut_g = carry.aux
        state = jax.lax.cond(prune_needed(cfg, carry.state, cut_s, cut_g),
                             lambda s: prune(cfg, s, cut_s, cut_g), lambda s: s, carry.state)
        return Carry(state, carry.used)

    def grow_(carry, t):
        state = carry.state
        allowance = jnp.maximum(t.budget.units - carry.used, 0.0)
        linked = _linked(state.goal_at, state.ups[0])
        state, grown = grow(cfg, t.params, state, t.view, t.key, allowance, t.budget.nn_weight)
        smoothed = jnp.zeros((), jnp.int32)
        if cfg.smooth:
            state, smoothed = _smooth_new(cfg, state, t.view, ~linked)
        return Carry(state, carry.used, (grown, smoothed))

    def plan_(carry, t):
        grown, smoothed = carry.aux
        state, used = carry.state, carry.used
        state, nn = plan_route(cfg, state, state.ups[0])
        state = state._replace(
            counters=state.counters.plus(grown).plus(nn).add(checks=used + smoothed),
            validation=state.validation + used, prev=t.view.boxes, clock=state.clock + 1)
        return Carry(state, used)

    return (Stage("invalidate", invalidate), Stage("prune", prune_), Stage("grow", grow_),
            Stage("plan", plan_))


def validation_checks(cfg, state, changed, near_s, near_g) -> chex.Array:
    """``() int32``: the checks this tick's validation is charged (``cfg.validation``)."""
    n = cfg.rrt.capacity
    if cfg.validation == "tree":  # every node: its edge, or for a root a point check
        return state.start.count + state.goal_tree.count
    if cfg.validation == "all":
        edges = sum(jnp.sum(T.edges(t)[2].astype(jnp.int32))
                    for t in (state.start, state.goal_tree))
        return jnp.where(jnp.any(changed), edges, 0).astype(jnp.int32)
    if cfg.validation == "path":
        near_s = near_s | (T.on_route(n, state.route, state.route_len) & state.has_plan)
    return (jnp.sum(near_s.astype(jnp.int32)) + jnp.sum(near_g.astype(jnp.int32))
            ).astype(jnp.int32)


def _smooth_new(cfg, state, view, was_broken):
    """Greedy smoothing of a solution found this tick, in the robot tree; ``(state, checks)``.

    The robot's own edge is kept when it stands inside one (``pair``), so re-rooting still
    finds it."""
    fresh = was_broken & _linked(state.goal_at, state.ups[0])
    rte, length = T.route(state.start, jnp.where(fresh, state.goal_at, -1),
                          cfg.rrt.path_capacity)
    first = jnp.where(state.pair[0] >= 0, 1, 0)
    start, checks = T.shortcut_route(state.start, rte, jnp.where(fresh, length, 0), view, first)
    return state._replace(start=start), checks


def prune_needed(cfg, state, cut_s, cut_g) -> chex.Array:
    """``() bool``: whether :func:`prune` could change anything.

    After a prune the trees hold their main component and the forest's subtrees only, and the
    forest table lists the subtrees in select order (newest first, no gaps). Until an edge is
    cut, a branch is cut off (re-rooting a full tree), or a subtree rejoins a tree (leaving a
    gap or an uncleared slot in the table), pruning again keeps everything where it is, so it
    is skipped.
    """
    n = cfg.rrt.capacity
    idx = jnp.arange(n)
    f = state.forest
    valid = f.tree >= 0
    same = ~jnp.any(cut_s) & ~jnp.any(cut_g)
    for k, t in enumerate((state.start, state.goal_tree)):
        roots = jnp.sum(((idx < t.count) & (t.parent < 0)).astype(jnp.int32))
        same &= roots == 1 + jnp.sum((valid & (f.tree == k)).astype(jnp.int32))
    if cfg.forest_size:
        same &= jnp.all(valid[1:] <= valid[:-1])  # no gaps
        same &= jnp.all(valid | ((f.root < 0) & (f.age < 0)))  # rejoined slots were cleared
    return ~same


def prune(cfg, state, cut_s, cut_g):
    """Cut the invalid edges; keep the main trees (and MP-RRT's forest); compact. Also
    recomputes ``state.ups``."""
    trees = [t._replace(parent=jnp.where(c, -1, t.parent))
             for t, c in ((state.start, cut_s), (state.goal_tree, cut_g))]
    n = cfg.rrt.capacity
    up = jnp.stack([T.component_roots(t.parent) for t in trees])
    in_use = jnp.arange(n)[None] < jnp.stack([t.count for t in trees])[:, None]
    forest, keep = F.select(state.forest, up, in_use, state.clock, cfg.forest_min_nodes)
    (start, r_s, o_s), (gtree, r_g, o_g) = (T.compact_order(t, k)
                                            for t, k in zip(trees, keep, strict=True))
    # The kept nodes' component roots, after compaction: a gather instead of pointer doubling.
    j = jnp.arange(n)
    ups = jnp.stack([jnp.where(j < t.count, r[u[o]], 0)
                     for t, r, u, o in ((start, r_s, up[0], o_s), (gtree, r_g, up[1], o_g))])
    state = state._replace(
        start=start, goal_tree=gtree, forest=F.remap(forest, jnp.stack([r_s, r_g])),
        goal_at=T.remap_index(r_s, state.goal_at), pair=T.remap_index(r_s, state.pair),
        ups=ups.astype(jnp.int32))
    if cfg.waypoints:
        state = _cache_trimmed(cfg, state, trees, in_use & ~keep)
    return state


def _cache_trimmed(cfg, state, trees, removed):
    """DRRT's waypoint cache: up to ``waypoints`` of the nodes trimmed this tick, evenly
    spread over them (kept from earlier ticks when nothing was trimmed)."""
    w = cfg.waypoints
    flat = removed.reshape(-1)
    pos = jnp.concatenate([t.nodes for t in trees])
    total = jnp.sum(flat.astype(jnp.int32))
    csum = jnp.cumsum(flat.astype(jnp.int32))
    k = jnp.arange(w)
    want = jnp.where(total <= w, k, (k * total) // w) + 1
    rows = jnp.clip(jnp.searchsorted(csum, want, side="left"), 0, flat.shape[0] - 1)
    some = total > 0
    return state._replace(cache=jnp.where(some, pos[rows], state.cache),
                          cache_n=jnp.where(some, jnp.minimum(total, w), state.cache_n))


def _sample(cfg, params, state, view, key, start, gtree, forest):
    """``(q (2,), slot ())``: the next sample and, for a forest root, its slot (else -1)."""
    ku, kq, kw, kj, kf = fastrng.split(key, 5)
    u = fastrng.uniform(ku, ())
    q = validity.sample_free_space(kq, view).astype(start.nodes.dtype)
    gb = params.goal_bias
    wb = params.waypoint_bias * (state.cache_n > 0) if cfg.waypoints else 0.0
    q = jnp.where(u < gb, state.goal, q)
    slot = jnp.full((), -1, jnp.int32)
    if cfg.waypoints:
        c = state.cache[jax.random.randint(kw, (), 0, jnp.maximum(state.cache_n, 1))]
        near = c + fastrng.uniform(kj, (2,), minval=-1.0, maxval=1.0) * params.waypoint_radius
        q = jnp.where((u >= gb) & (u < gb + wb), jnp.clip(near, 0.0, view.bounds), q)
    if cfg.forest_size:
        used = forest.tree >= 0
        s = jnp.argmax(jnp.where(used, fastrng.uniform(kf, used.shape), -1.0))
        r = jnp.clip(forest.root[s], 0)
        root = jnp.where(forest.tree[s] == 0, start.nodes[r], gtree.nodes[r])
        pick = (u >= gb + wb) & (u < gb + wb + params.forest_bias) & jnp.any(used)
        q = jnp.where(pick, root, q)
        slot = jnp.where(pick, s, -1).astype(jnp.int32)
    return q, slot


def _merge(tree, up, status, index, count_before, ours, root):
    """Re-attach the forest subtree ``root`` when this tree's EXTEND reached it (``ours``:
    the subtree lies in this tree). The EXTEND appended a node at the root's position; the
    root takes its parent instead and the duplicate is dropped. Returns
    ``(tree, up, bridge index, merged)``.

    A ``cond``: a trial run alone skips the bookkeeping in the iterations that merge nothing
    (most of them); under ``vmap`` both branches run and the result is selected."""
    do = ours & (status == rrt.REACHED)

    def merged(tree, up, index):
        # One-row writes, not selects over the whole tree: XLA updates the buffers in place.
        n = tree.nodes.shape[0]
        appended = index >= count_before
        near = jnp.where(appended, tree.parent[jnp.clip(index, 0)], index)
        parent = tree.parent.at[root].set(near.astype(jnp.int32), mode="drop")
        last = jnp.where(appended, tree.count - 1, n)
        nodes = tree.nodes.at[last].set(tree.nodes[0], mode="drop")
        parent = parent.at[last].set(-1, mode="drop")
        tree = rrt.Tree(nodes, parent, tree.count - appended.astype(jnp.int32))
        return tree, jnp.where(up == root, 0, up), jnp.asarray(root, jnp.int32), jnp.ones((), bool)

    def unchanged(tree, up, index):
        return tree, up, jnp.asarray(index, jnp.int32), jnp.zeros((), bool)

    return jax.lax.cond(do, merged, unchanged, tree, up, index)


def connect_steps(tree, view, q, cfg, up, status, index, counters, do, left, w):
    """CONNECT (Zucker et al.): after a first EXTEND toward a forest root ``q`` that ADVANCED,
    EXTEND again while it advances (at most ``cfg.connect_steps`` times and within ``left``
    time units). ``do``: this tree owns the sampled subtree. Returns the last EXTEND's
    ``(tree, status, index)`` and the counters of all of them."""
    def cond(c):
        t, st, _, cnt, k = c
        nxt = 1.0 + w * t.count.astype(jnp.float32)
        return (do & (st == rrt.ADVANCED) & (k < cfg.connect_steps)
                & (cost.units(cnt, w) - cost.units(counters, w) + nxt <= left))

    def body(c):
        t, _, _, cnt, k = c
        t, st, i, d = rrt.extend(t, view, q, cfg.rrt, up == 0)
        return t, st, i, cnt.plus(d), k + 1

    tree, status, index, counters, _ = jax.lax.while_loop(
        cond, body, (tree, status, index, counters, jnp.zeros((), jnp.int32)))
    return tree, status, index, counters


def _linked(goal_at, up_s):
    return (goal_at >= 0) & (up_s[jnp.clip(goal_at, 0)] == 0)


def grow(cfg, params, state, view, key, allowance, nn_weight):
    """Regrow both trees while the solution is broken, within ``allowance`` time units (at
    least one iteration)."""
    n = cfg.rrt.capacity
    w = jnp.asarray(nn_weight, jnp.float32)

    def cond(c):
        start, up_s, gtree, _, _, met, _, cnt, i = c
        full = (start.count >= n) | (gtree.count >= n)
        nxt = cost.iteration_bound(start.count, gtree.count, w)
        # The first iteration always runs: a planner whose validation ate the tick's budget
        # still grows once and pays for it with busy ticks (jaxplan.episode.plan_step), as a
        # real-time loop would take longer per iteration.
        return (~met & ~_linked(state.goal_at, up_s) & ~full
                & ((i == 0) | (cost.units(cnt, w) + nxt <= allowance))
                & (i < jnp.maximum(allowance, 1.0)))

    def body(c):
        start, up_s, gtree, up_g, forest, met, bridge, cnt, i = c
        q, slot = _sample(cfg, params, state, view, fastrng.fold_in(key, i), start, gtree,
                          forest)
        cs, cg = start.count, gtree.count
        start, st_s, i_s, c1 = rrt.extend(start, view, q, cfg.rrt, up_s == 0)
        gtree, st_g, i_g, c2 = rrt.extend(gtree, view, q, cfg.rrt, up_g == 0)
        b_s, b_g = i_s, i_g
        if cfg.forest_size:
            owner = jnp.where(slot >= 0, forest.tree[jnp.clip(slot, 0)], -1)
            if cfg.connect_steps:
                left = allowance - cost.units(cnt.plus(c1).plus(c2), w)
                start, st_s, i_s, c1 = connect_steps(start, view, q, cfg, up_s, st_s, i_s, c1,
                                                owner == 0, left, w)
                left = allowance - cost.units(cnt.plus(c1).plus(c2), w)
                gtree, st_g, i_g, c2 = connect_steps(gtree, view, q, cfg, up_g, st_g, i_g, c2,
                                                owner == 1, left, w)
                b_s, b_g = i_s, i_g
            root = forest.root[jnp.clip(slot, 0)]
            start, up_s, b_s, m_s = _merge(start, up_s, st_s, i_s, cs, owner == 0, root)
            gtree, up_g, b_g, m_g = _merge(gtree, up_g, st_g, i_g, cg, owner == 1, root)
            gone = (m_s | m_g) & (jnp.arange(forest.tree.shape[0]) == slot)
            forest = forest._replace(tree=jnp.where(gone, -1, forest.tree))
        now = (st_s == rrt.REACHED) & (st_g == rrt.REACHED)
        bridge = jnp.where(now, jnp.stack([b_s, b_g]), bridge)
        cnt = cnt.plus(c1).plus(c2)
        return start, up_s, gtree, up_g, forest, met | now, bridge, cnt, i + 1

    init = (state.start, state.ups[0], state.goal_tree, state.ups[1], state.forest,
            jnp.zeros((), bool), jnp.full((2,), -1, jnp.int32), Counters.zero(),
            jnp.zeros((), jnp.int32))
    start, up_s, gtree, up_g, forest, met, bridge, cnt, _ = jax.lax.while_loop(cond, body,
                                                                               init)

    # Merged: hang the goal tree's branch from the bridge below the bridge in the robot tree.
    pts, length = rrt.branch_to_root(gtree, bridge[1], cfg.rrt.path_capacity)
    joined, last, ok = T.append_chain(start, pts, length, bridge[0])
    start = _where(met, joined, start)
    goal_at = jnp.where(met & ok, last, state.goal_at)
    # The chain hangs below a main-tree node, in rows whose ``up`` is already 0.
    stuck = ~_linked(goal_at, up_s) & (
        (start.count >= n) | (gtree.count >= n) | (met & ~ok))
    state = state._replace(start=start, goal_tree=gtree, forest=forest, goal_at=goal_at,
                           ups=jnp.stack([up_s, up_g]))
    # A tree that filled up without a solution (or a merge too long to keep): start over.
    s0, g0, ga0, p0 = _fresh_trees(cfg, state.start.nodes[0], state.goal)
    fresh = state._replace(start=s0, goal_tree=g0, goal_at=ga0, pair=p0,
                           forest=F.empty(cfg.forest_size), cache_n=jnp.zeros((), jnp.int32),
                           ups=jnp.zeros_like(state.ups))
    state = _where(stuck, fresh, state)
    return state._replace(restarts=state.restarts + stuck.astype(jnp.int32)), cnt


def plan_route(cfg, state, up=None):
    """The route the robot follows: to the goal, or (adv) toward the node nearest the goal.
    ``up (N,)``: the robot tree's component roots (:func:`_main`), computed when None."""
    up = _main(state.start) if up is None else up
    linked = _linked(state.goal_at, up)
    target = jnp.where(linked, state.goal_at, -1)
    nn = Counters.zero()
    if cfg.advance:
        best = rrt.nearest(state.start, state.goal, up == 0)
        target = jnp.where(linked, target, best)
        look = (~linked).astype(jnp.int32)
        nn = nn.add(nn=look, scanned=look * rrt.lookup_size(state.start, up == 0))
    rte, length = T.route(state.start, target, cfg.rrt.path_capacity)
    return state._replace(route=rte, route_len=jnp.maximum(length, 1).astype(jnp.int32),
                          has_plan=linked | cfg.advance), nn
