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

from jaxplan import collision, compact, cost, fastrng, validity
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
    # "tree" (MP-RRT's PruneAndPrepend) every node and edge of both trees and the forest;
    # "tree-lazy" the same but the forest's subtrees unpriced (validated lazily: a robustness
    # level, docs/robustness.md; their invalid edges are still cut, only the charge differs).
    validation: str = "near"
    # MP-RRT: a forest-root sample is CONNECTed (EXTEND repeated while it advances, at most
    # this many times), as in Zucker et al.; 0 = one EXTEND like any sample.
    connect_steps: int = 0
    # Greedy smoothing of a newly found solution (Zucker et al.), see treeops.shortcut_route.
    smooth: bool = False
    # Under vmap the growth stage runs only on the trials without a solution, in compacted
    # groups of this many lanes (jaxplan.compact; results do not depend on it).
    group: int = 8

    def __post_init__(self):
        if self.validation not in ("near", "all", "path", "tree", "tree-lazy"):
            raise ValueError("validation must be 'near', 'all', 'path', 'tree' or 'tree-lazy', "
                             f"got {self.validation!r}")
        if self.edge_block < 1:
            raise ValueError(f"edge_block must be >= 1, got {self.edge_block}")
        if self.group < 1:
            raise ValueError(f"group must be >= 1, got {self.group}")


class ReplanParams(NamedTuple):
    """Traced parameters (probabilities per sample; they must sum to at most 1)."""

    goal_bias: chex.Array  # () the sample is the goal
    waypoint_bias: chex.Array  # () DRRT: near a cached (trimmed) node
    waypoint_radius: chex.Array  # () half-width of the square "vicinity" of a waypoint
    forest_bias: chex.Array  # () MP-RRT: the root of a forest subtree
    # () validation "tree" (MP-RRT): 1 charges PruneAndPrepend every tick, 0 only on the ticks
    # whose known obstacles changed (no node can turn invalid on the others); docs/planners.md
    validate_unchanged: chex.Array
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
        start, pair = T.reroot(state.start, state.route, state.route_len, passed=passed,
                               pos=path.points[0], pair=state.pair)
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
      (:func:`grow`), then smooth a new solution; only on the trials whose solution is broken
      (:func:`jaxplan.compact.on_active`: a ``cond`` for one trial, compacted groups of
      ``cfg.group`` lanes under ``vmap``; the others would grow nothing);
    * ``plan``: the route the robot follows (:func:`plan_route`); the tick's counters.
    """
    def invalidate(carry, t):
        state = carry.state
        changed = T.changed_rows(state.prev, t.view.boxes)
        cut_s, near_s = T.near_changed(state.start, t.view.boxes, changed, cfg.changed_chunk,
                                       cfg.edge_block)
        cut_g, near_g = T.near_changed(state.goal_tree, t.view.boxes, changed,
                                       cfg.changed_chunk, cfg.edge_block)
        used = validation_checks(cfg, state, changed, near_s, near_g,
                                 validate_unchanged=t.params.validate_unchanged)
        return Carry(state, used, (cut_s, cut_g))

    # Only the trials whose prune could change something run it (a cond for one trial).
    on_prune = compact.on_active(lambda s, cuts: prune(cfg, s, *cuts), cfg.group)

    def prune_(carry, t):
        cut_s, cut_g = carry.aux
        state = on_prune(prune_needed(cfg, carry.state, cut_s, cut_g), carry.state,
                         (cut_s, cut_g))
        return Carry(state, carry.used)

    def regrow(c, consts):
        state, _, _ = c
        params, view, key, allowance, w = consts
        linked = _linked(state.goal_at, state.ups[0])
        state, grown = grow(cfg, params, state, view=view, key=key, allowance=allowance,
                            nn_weight=w)
        smoothed = jnp.zeros((), jnp.int32)
        if cfg.smooth:
            state, smoothed = _smooth_new(cfg, state, view, ~linked)
        return state, grown, smoothed

    # A trial whose solution is intact grows nothing (grow's loop does not start, nothing is
    # smoothed): the stage is the identity there, so only the others run it.
    on_broken = compact.on_active(regrow, cfg.group)

    def grow_(carry, t):
        state = carry.state
        allowance = jnp.maximum(t.budget.units - carry.used, 0.0)
        broken = ~_linked(state.goal_at, state.ups[0])
        state, grown, smoothed = on_broken(
            broken, (state, Counters.zero(), jnp.zeros((), jnp.int32)),
            (t.params, t.view, t.key, allowance, t.budget.nn_weight))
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


def validation_checks(cfg, state, changed, near_s, near_g, *,
                      validate_unchanged: chex.Array | float = 1.0) -> chex.Array:
    """``() int32``: the checks this tick's validation is charged (``cfg.validation``).

    ``validate_unchanged`` (``"tree"`` only; ``ReplanParams.validate_unchanged``): above 0,
    every tick is charged; 0, only a tick whose known obstacles changed."""
    n = cfg.rrt.capacity
    if cfg.validation == "tree":  # every node: its edge, or for a root a point check
        every = state.start.count + state.goal_tree.count
        charged = jnp.any(changed) | (jnp.asarray(validate_unchanged) > 0)
        return jnp.where(charged, every, 0).astype(every.dtype)
    if cfg.validation == "tree-lazy":  # the main trees only: the forest's subtrees unpriced
        idx = jnp.arange(n)
        main = sum(jnp.sum(((idx < t.count) & (state.ups[k] == 0)).astype(jnp.int32))
                   for k, t in enumerate((state.start, state.goal_tree)))
        charged = jnp.any(changed) | (jnp.asarray(validate_unchanged) > 0)
        return jnp.where(charged, main, 0).astype(jnp.int32)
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


def _sample(cfg, params, state, *, view, key, pair, forest):
    """``(q (2,), slot ())``: the next sample and, for a forest root, its slot (else -1).
    ``pair``: the robot and goal trees, stacked (:func:`_stack`)."""
    ku, kq, kw, kj, kf = fastrng.split(key, 5)
    u = fastrng.uniform(ku, ())
    q = validity.sample_free_space(kq, view).astype(pair.nodes.dtype)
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
        root = pair.nodes[jnp.where(forest.tree[s] == 0, 0, 1), r]
        pick = (u >= gb + wb) & (u < gb + wb + params.forest_bias) & jnp.any(used)
        q = jnp.where(pick, root, q)
        slot = jnp.where(pick, s, -1).astype(jnp.int32)
    return q, slot


def _stack(a: rrt.Tree, b: rrt.Tree) -> rrt.Tree:
    """The robot tree and the goal tree as one pair: every leaf with a leading axis of 2."""
    return jax.tree.map(lambda x, y: jnp.stack([x, y]), a, b)


def _pick(pair: rrt.Tree, k) -> rrt.Tree:
    """Tree ``k`` (traced ``()`` int: 0 the robot's, 1 the goal's) of a stacked pair."""
    return rrt.Tree(pair.nodes[k], pair.parent[k], pair.count[k])


def _put(pair: rrt.Tree, k, tree: rrt.Tree) -> rrt.Tree:
    """``pair`` with tree ``k`` replaced by ``tree`` (``k`` out of range: unchanged)."""
    return rrt.Tree(pair.nodes.at[k].set(tree.nodes, mode="drop"),
                    pair.parent.at[k].set(tree.parent, mode="drop"),
                    pair.count.at[k].set(tree.count, mode="drop"))


def _merge(pair, ups, status, *, index, count_before, owner, root):
    """Re-attach the forest subtree ``root`` when the EXTEND of the tree it lies in (``owner``,
    -1 none) reached it. That EXTEND appended a node at the root's position; the root takes
    its parent instead and the duplicate is dropped. ``pair``, ``ups (2, N)``, ``status``,
    ``index`` and ``count_before`` ``(2,)`` hold both trees. Returns ``(pair, ups, index,
    merged)``, ``index`` with the owner's bridge (the root) when merged.

    :func:`jaxplan.compact.when`: a trial run alone skips the bookkeeping in the iterations
    that merge nothing (most of them); under ``vmap`` every lane writes its rows by index,
    dropped where it merges nothing (no select of the trees)."""
    k = jnp.clip(owner, 0, 1)
    do = (owner >= 0) & (status[k] == rrt.REACHED)

    def merged(c, consts, do):
        # One-row writes, not selects over the whole tree: XLA updates the buffers in place.
        pair, ups, index, _ = c
        k, root, count_before = consts
        n = pair.nodes.shape[1]
        i = index[k]
        appended = i >= count_before[k]
        near = jnp.where(appended, pair.parent[k, jnp.clip(i, 0)], i)
        parent = pair.parent.at[k, jnp.where(do, root, n)].set(near.astype(jnp.int32),
                                                              mode="drop")
        last = jnp.where(appended & do, pair.count[k] - 1, n)
        nodes = pair.nodes.at[k, last].set(pair.nodes[k, 0], mode="drop")
        parent = parent.at[k, last].set(-1, mode="drop")
        count = pair.count.at[k].add(-(appended & do).astype(jnp.int32))
        up = ups[k]
        return (rrt.Tree(nodes, parent, count), ups.at[k].set(jnp.where(do & (up == root), 0, up)),
                index.at[k].set(jnp.where(do, jnp.asarray(root, jnp.int32), index[k])), do)

    return compact.when(do, merged, (pair, ups, index, jnp.zeros((), bool)),
                        (k, root, count_before))


def connect_steps(tree, view, q, *, cfg, up, status, index, counters, do, left, w):
    """CONNECT (Zucker et al.): after a first EXTEND toward a forest root ``q`` that ADVANCED,
    EXTEND again while it advances (at most ``cfg.connect_steps`` times and within ``left``
    time units). ``do``: this tree owns the sampled subtree. Returns the last EXTEND's
    ``(tree, status, index)`` and the counters of all of them."""
    def cond(c, consts):
        t, st, _, cnt, k = c
        do, left, w, counters, _, _, _ = consts
        nxt = 1.0 + w * t.count.astype(jnp.float32)
        return (do & (st == rrt.ADVANCED) & (k < cfg.connect_steps)
                & (cost.units(cnt, w) - cost.units(counters, w) + nxt <= left))

    def body(c, consts, live):
        t, st, i, cnt, k = c
        view, q, up = consts[4:]
        t, st_new, i_new, d = rrt._extend(t, view, q, cfg=cfg.rrt, mask=up == 0, live=live)
        d = jax.tree.map(lambda x: jnp.where(live, x, 0), d)
        return (t, jnp.where(live, st_new, st), jnp.where(live, i_new, i), cnt.plus(d),
                k + live.astype(jnp.int32))

    tree, status, index, counters, _ = compact.while_lanes(
        cond, body, (tree, status, index, counters, jnp.zeros((), jnp.int32)),
        (do, left, w, counters, view, q, up))
    return tree, status, index, counters


def _linked(goal_at, up_s):
    return (goal_at >= 0) & (up_s[jnp.clip(goal_at, 0)] == 0)


def _connect_owner(cfg, view, q, *, pair, ups, st, idx, c1, c2, owner, left, w):
    """MP-RRT's CONNECT (:func:`connect_steps`) of the tree that owns the sampled forest
    subtree (``owner``, -1 none), when its first EXTEND advanced. Returns ``(pair, st, idx,
    c1, c2)`` with that tree's status, index and counters (``c1`` robot tree, ``c2`` goal
    tree) after it; :func:`jaxplan.compact.when`, so a trial run alone skips it in most
    iterations."""
    k = jnp.clip(owner, 0, 1)
    ck = _where(k == 0, c1, c2)

    def run(args, consts, go):
        pair, st, idx, ck = args
        k, left, view, q, ups, w = consts
        t, s_k, i_k, ck = connect_steps(_pick(pair, k), view, q, cfg=cfg, up=ups[k],
                                        status=st[k], index=idx[k], counters=ck, do=go,
                                        left=left, w=w)
        return (_put(pair, jnp.where(go, k, 2), t), st.at[k].set(s_k), idx.at[k].set(i_k),
                ck)

    go = (owner >= 0) & (st[k] == rrt.ADVANCED)
    pair, st, idx, ck = compact.when(go, run, (pair, st, idx, ck), (k, left, view, q, ups, w))
    return pair, st, idx, _where(owner == 0, ck, c1), _where(owner == 1, ck, c2)


PREDRAWN = 32
"""Growth iterations whose samples DRRT draws before its loop; later ones draw theirs in the
loop. (DRRT-noadv, office-dynamic, ``scripts/batch_anatomy.py``: 12.6 lookups per live tick on
average, p90 38, p99 100, two per iteration.)"""


def _predraw(cfg, params, state, *, view, key, pair):
    """``(PREDRAWN, 2)``: the samples of growth iterations ``0 .. PREDRAWN - 1`` in one vmapped
    draw. Without a forest a sample depends on ``fold_in(key, i)``, the view, the goal and the
    waypoint cache only, none of which the growth loop changes, so each is the one the loop
    would draw (bit for bit), and the loop body loses the draws' scalar kernels (a trial run
    alone executes every one of them as a thunk: 1,118 -> 888 per DRRT-noadv tick)."""
    i = jnp.arange(PREDRAWN, dtype=jnp.int32)
    return jax.vmap(lambda j: _sample(cfg, params, state, view=view, key=fastrng.fold_in(key, j),
                                      pair=pair, forest=state.forest)[0])(i)


def _drawn(cfg, pre, i, consts):
    """Iteration ``i``'s sample: predrawn, or drawn now past :data:`PREDRAWN` iterations
    (:func:`jaxplan.compact.when`: skipped by a trial run alone, masked under ``vmap``)."""
    def late(q, consts, do):  # custom_vmap: the traced values come in as arguments
        params, state, view, key, pair, i = consts
        q_now, _ = _sample(cfg, params, state, view=view, key=fastrng.fold_in(key, i),
                           pair=pair, forest=state.forest)
        return jnp.where(do, q_now, q)

    q = pre[jnp.minimum(i, PREDRAWN - 1)]
    return compact.when(i >= PREDRAWN, late, q, (*consts, i))


def grow(cfg, params, state, *, view, key, allowance, nn_weight):
    """Regrow both trees while the solution is broken, within ``allowance`` time units (at
    least one iteration). The loop carries the two trees stacked (:func:`_stack`): both
    EXTENDs toward a sample are one call (:func:`jaxplan.trees.rrt.extend_pair`)."""
    n = cfg.rrt.capacity
    w = jnp.asarray(nn_weight, jnp.float32)

    def cond(c, consts):
        pair, ups, _, met, _, cnt, i = c
        allowance, w, goal_at = consts[:3]
        full = (pair.count[0] >= n) | (pair.count[1] >= n)
        nxt = cost.iteration_bound(pair.count[0], pair.count[1], w)
        # The first iteration always runs: a planner whose validation ate the tick's budget
        # still grows once and pays for it with busy ticks (jaxplan.episode.plan_step), as a
        # real-time loop would take longer per iteration.
        return (~met & ~_linked(goal_at, ups[0]) & ~full
                & ((i == 0) | (cost.units(cnt, w) + nxt <= allowance))
                & (i < jnp.maximum(allowance, 1.0)))

    def body(c, consts, live):
        # ``live`` False (a vmapped lane that is done): nothing is written, nothing counted.
        pair, ups, forest, met, bridge, cnt, i = c
        allowance, w, _, params, state, view, key = consts[:7]
        if cfg.forest_size:  # MP-RRT: the forest pick reads the forest, which the loop changes
            q, slot = _sample(cfg, params, state, view=view, key=fastrng.fold_in(key, i),
                              pair=pair, forest=forest)
        else:
            q, slot = _drawn(cfg, consts[7], i, (params, state, view, key, pair)), -1
        before = pair.count
        pair, st, idx, cs = rrt.extend_pair(pair, view, q, cfg=cfg.rrt, mask=ups == 0, live=live)
        cs = jax.tree.map(lambda x: jnp.where(live, x, 0), cs)
        c1, c2 = (jax.tree.map(lambda x, k=k: x[k], cs) for k in (0, 1))
        if cfg.forest_size:
            owner = jnp.where((slot >= 0) & live, forest.tree[jnp.clip(slot, 0)], -1)
            if cfg.connect_steps:
                left = allowance - cost.units(cnt.plus(c1).plus(c2), w)
                pair, st, idx, c1, c2 = _connect_owner(cfg, view, q, pair=pair, ups=ups, st=st,
                                                       idx=idx, c1=c1,
                                                       c2=c2, owner=owner, left=left, w=w)
            root = forest.root[jnp.clip(slot, 0)]
            pair, ups, idx, merged = _merge(pair, ups, st, index=idx, count_before=before,
                                            owner=owner, root=root)
            gone = merged & (jnp.arange(forest.tree.shape[0]) == slot)
            forest = forest._replace(tree=jnp.where(gone, -1, forest.tree))
        now = (st[0] == rrt.REACHED) & (st[1] == rrt.REACHED) & live
        bridge = jnp.where(now, idx, bridge)
        cnt = cnt.plus(c1).plus(c2)
        return pair, ups, forest, met | now, bridge, cnt, i + live.astype(jnp.int32)

    init = (_stack(state.start, state.goal_tree), state.ups, state.forest,
            jnp.zeros((), bool), jnp.full((2,), -1, jnp.int32), Counters.zero(),
            jnp.zeros((), jnp.int32))
    # compact.while_lanes: under vmap one loop while any lane grows, without selecting every
    # lane's trees in every iteration (what a vmapped while_loop does).
    pre = (None if cfg.forest_size else
           _predraw(cfg, params, state, view=view, key=key, pair=init[0]))
    pair, ups, forest, met, bridge, cnt, _ = compact.while_lanes(
        cond, body, init, (allowance, w, state.goal_at, params, state, view, key, pre))
    start, gtree = _pick(pair, 0), _pick(pair, 1)
    up_s = ups[0]

    # Merged: hang the goal tree's branch from the bridge below the bridge in the robot tree.
    pts, length = rrt.branch_to_root(gtree, bridge[1], cfg.rrt.path_capacity)
    joined, last, ok = T.append_chain(start, pts, length, bridge[0])
    start = _where(met, joined, start)
    goal_at = jnp.where(met & ok, last, state.goal_at)
    # The chain hangs below a main-tree node, in rows whose ``up`` is already 0.
    stuck = ~_linked(goal_at, up_s) & (
        (start.count >= n) | (gtree.count >= n) | (met & ~ok))
    state = state._replace(start=start, goal_tree=gtree, forest=forest, goal_at=goal_at,
                           ups=ups)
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
