"""RRTX: Otte & Frazzoli, "RRTX: Asymptotically optimal single-query sampling-based motion
planning with quick replanning" (IJRR 2016). Not one of the paper's planners.

A search graph rooted at the goal (:mod:`jaxplan.trees.rrtx`) grows by the paper's main loop
(sample, ``nearest``, ``saturate`` to ``delta``, ``extend`` in the shrinking ball,
``rewireNeighbors``, ``reduceInconsistency``) for as long as each tick's budget allows; when
the known obstacles change, the neighbour edges near their old and new places are re-checked,
and the costs are repaired by the rewiring cascade (``updateObstacles``). The robot heads for
a graph node ``bot`` and then follows its parents to the goal; where the paper leaves the
robot's link to the graph open, the choices are these (docs/planners.md, "RRTX"):

* the tree grows from the goal; with probability ``start_bias`` the sample is the robot's
  position (the other planners' goal bias, turned around), so the robot's place joins the
  graph as a node;
* each tick the robot's node must reach the goal and the segment to it must be free; when not
  (at the start, after a change cut it off), the robot links to the node of least
  ``d + g`` among its ``K`` nearest whose segment is free (one neighbour scan, the segments
  checked in cost order until one is free); without one it waits;
* when the graph is full (``capacity`` nodes) sampling stops; repairs go on.

Every operation the other planners are charged for is charged here by the same rules
(:mod:`jaxplan.cost`): a segment or point check 1 unit; ``nearest``, ``near`` and the robot's
link scan ``nn_weight`` units per node. The cascade's pops and rewires read stored edges and
check nothing, so they are free, as the other planners' tree bookkeeping is.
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
from jaxplan.trees import rrtx as X
from jaxplan.trees import rrtx_changes as C
from jaxplan.trees import treeops as T
from jaxplan.validity import Counters


@dataclasses.dataclass(frozen=True)
class RRTXConfig:
    """Static configuration (hashable: part of the compiled program)."""

    name: str = "rrtx"
    capacity: int = 1024  # graph nodes
    neighbours: int = 48  # entries per neighbour list
    path_capacity: int = 128  # points of the robot's path (its position + the node chain)
    max_pops: int = 4096  # queue pops per reduceInconsistency call
    recheck_rows: int = 32  # nodes whose neighbour edges are re-checked at once after a change
    changed_chunk: int = 32  # changed obstacles tested at once by the broad phase

    def __post_init__(self):
        for f in ("capacity", "neighbours", "max_pops", "recheck_rows", "changed_chunk"):
            if getattr(self, f) < 1:
                raise ValueError(f"{f} must be >= 1, got {getattr(self, f)}")
        if self.path_capacity < 2:
            raise ValueError(f"path_capacity must be >= 2, got {self.path_capacity}")


class RRTXParams(NamedTuple):
    """Traced parameters."""

    start_bias: chex.Array  # () probability the sample is the robot's position
    delta: chex.Array  # () saturation distance and the ball's largest radius
    gamma_scale: chex.Array  # () the ball's constant over the bound RRTX requires
    eps: chex.Array  # () epsilon-consistency: g - lmc above it is inconsistent
    checks_per_second: chex.Array  # () the compute budget (jaxplan.cost), units per second
    nn_weight: chex.Array  # () units per node scanned by a nearest-neighbour lookup


def default_params() -> RRTXParams:
    # delta 60 (six robot sizes), set by hand and not tuned on any table (seed 1000's runs,
    # docs/planners.md, reached every goal with it); eps 0.5 (half a unit of path length, a
    # twentieth of the robot); gamma 1.1 times the bound (the paper requires it larger).
    c = cost.default_params()
    return RRTXParams(start_bias=jnp.asarray(0.05), delta=jnp.asarray(60.0),
                      gamma_scale=jnp.asarray(1.1), eps=jnp.asarray(0.5),
                      checks_per_second=c.checks_per_second, nn_weight=c.nn_weight)


class RRTXState(NamedTuple):
    graph: X.Graph  # the search graph, rooted at the goal
    bot: chex.Array  # () int32 the node the robot heads for, -1 none
    pos: chex.Array  # (2,) the robot's position
    prev: collision.BoxSet  # the known obstacles of the previous tick
    route: chex.Array  # (P - 1,) int32 bot, its parent, ... the goal
    route_len: chex.Array  # () int32
    has_plan: chex.Array  # () bool
    clock: chex.Array  # () int32 steps taken
    counters: Counters
    restarts: chex.Array  # () int32 (always 0: RRTX repairs, never restarts)
    goal: chex.Array  # (2,)
    validation: chex.Array  # () int32 checks spent re-checking edges after changes


def _radius(params, graph, view):
    g = jnp.sqrt(3.0 * view.bounds[0] * view.bounds[1] / jnp.pi) * params.gamma_scale
    return X.radius(graph.count, g, params.delta)


def make_rrtx(cfg: RRTXConfig = RRTXConfig()) -> Planner:
    """RRTX as a :class:`Planner` bundle."""
    cap = cfg.path_capacity - 1

    def init(params, key, robot, goal, view):
        del params, key
        chex.assert_shape([robot, goal], (2,))
        return RRTXState(graph=X.init(goal, cfg.capacity, cfg.neighbours),
                         bot=jnp.full((), -1, jnp.int32), pos=jnp.asarray(robot, jnp.float32),
                         prev=view.boxes, route=jnp.zeros((cap,), jnp.int32),
                         route_len=jnp.zeros((), jnp.int32), has_plan=jnp.zeros((), bool),
                         clock=jnp.zeros((), jnp.int32), counters=Counters.zero(),
                         restarts=jnp.zeros((), jnp.int32),
                         goal=jnp.asarray(goal, jnp.float32),
                         validation=jnp.zeros((), jnp.int32))

    named = stages(cfg)

    def plan(state):
        pts = jnp.concatenate([state.pos[None], state.graph.nodes[state.route]])
        return Path(pts, jnp.where(state.has_plan, state.route_len + 1, 1).astype(jnp.int32)), \
            state.has_plan

    def moved(params, state, path):
        del params
        passed = jnp.clip(state.route_len + 1 - path.length, 0, state.route_len)
        j = jnp.arange(cap)
        rte = state.route[jnp.clip(j + passed, 0, jnp.maximum(state.route_len - 1, 0))]
        left = jnp.maximum(state.route_len - passed, 1)
        return state._replace(pos=path.points[0], route=rte.astype(jnp.int32),
                              route_len=left.astype(jnp.int32), bot=rte[0])

    def stats(state):
        return PlannerStats(state.counters, state.restarts, state.validation)

    def visual(state):
        g = state.graph
        return {"trees": [(g.nodes, g.parent, g.count)]}

    return Planner(cfg.name, init, step_of(named), plan, moved, stats, default_params, visual,
                   named)


def stages(cfg: RRTXConfig) -> tuple[Stage, ...]:
    """One tick as three named stages (``Carry.used`` counts time units):

    * ``update``: the paper's ``updateObstacles`` for the obstacles that changed since the last
      tick (:func:`update`);
    * ``grow``: the main loop's iterations within what is left of the budget (:func:`grow`);
    * ``plan``: the robot's node and its chain to the goal (:func:`link_robot`).
    """
    def update_(carry, t):
        state, checks, pops = update(cfg, t.params, carry.state, t.view)
        del pops
        return Carry(state, checks.astype(jnp.float32), checks)

    def grow_(carry, t):
        allowance = jnp.maximum(t.budget.units - carry.used, 0.0)
        state, spent = grow(cfg, t.params, carry.state, view=t.view, key=t.key,
                            allowance=allowance, nn_weight=t.budget.nn_weight)
        return Carry(state, carry.used, (carry.aux, spent))

    def plan_(carry, t):
        validation, spent = carry.aux
        state, linked = link_robot(cfg, t.params, carry.state, t.view)
        state = state._replace(counters=state.counters.plus(spent).plus(linked)
                               .add(checks=validation),
                               validation=state.validation + validation, prev=t.view.boxes,
                               clock=state.clock + 1)
        return Carry(state, carry.used)

    return (Stage("update", update_), Stage("grow", grow_), Stage("plan", plan_))


def update(cfg: RRTXConfig, params, state: RRTXState, view: validity.View):
    """``updateObstacles``: re-check the neighbour edges near a changed obstacle's old or new
    place (charged one check per edge) and the robot's segment to its node (one check when
    near), then repair the costs (:func:`jaxplan.trees.rrtx_changes.update_edges`). Returns
    ``(state, checks, pops)``; when nothing changed no edge is re-checked (the robot's node is
    still queued and settled, a no-op when it is consistent)."""
    graph = state.graph
    r = _radius(params, graph, view)
    near = C.entries_near(graph, state.prev, view.boxes, chunk=cfg.changed_chunk)
    blocked, checks = C.recheck(graph, near, view, cfg.recheck_rows)
    graph, _, pops = C.update_edges(graph, blocked, bot=state.bot, r=r, eps=params.eps,
                                    max_pops=cfg.max_pops)
    # The robot's segment to its node.
    b = jnp.clip(state.bot, 0)
    a, z = state.pos, graph.nodes[b]
    lo, hi = jnp.minimum(a, z), jnp.maximum(a, z)
    touched = (state.bot >= 0) & jnp.any(T.changed_rows(state.prev, view.boxes) & (
        C.meets(lo, hi, state.prev) | C.meets(lo, hi, view.boxes)))
    cut = touched & ~validity.segment_free(view, a, z)
    bot = jnp.where(cut, -1, state.bot).astype(jnp.int32)
    checks = checks + touched.astype(jnp.int32)
    return state._replace(graph=graph, bot=bot), checks.astype(jnp.int32), pops


def _sample(params, state, view, key):
    ku, kq = fastrng.split(key, 2)
    q = validity.sample_free_space(kq, view).astype(jnp.float32)
    return jnp.where(fastrng.uniform(ku, ()) < params.start_bias, state.pos, q)


def iteration_bound(count: chex.Array, k: int, nn_weight: chex.Array) -> chex.Array:
    """``() float32``: the most one iteration costs: a point check, ``k`` edge checks and two
    scans of ``count`` nodes (``nearest`` and ``near``)."""
    return 1.0 + k + 2.0 * jnp.asarray(nn_weight, jnp.float32) * count.astype(jnp.float32)


def grow(cfg: RRTXConfig, params, state: RRTXState, *, view, key, allowance, nn_weight):
    """The main loop's iterations (sample, ``nearest``, ``saturate``, a point check,
    ``extend``, ``rewireNeighbors``, ``reduceInconsistency``) while the next one fits in
    ``allowance`` time units (the first always runs) and the graph has room. Returns
    ``(state, counters)``. :func:`jaxplan.compact.while_lanes`: under ``vmap`` every lane runs
    its own iterations, writing by index."""
    n, k = cfg.capacity, cfg.neighbours

    def cond(c, consts):
        graph, cnt, i = c
        allowance, w = consts[:2]
        nxt = iteration_bound(graph.count, k, w)
        return (graph.count < n) & ((i == 0) | (cost.units(cnt, w) + nxt <= allowance)) & (
            i < jnp.maximum(allowance, 1.0))

    def body(c, consts, live):
        graph, cnt, i = c
        _, _, params, state, view, key = consts
        q = _sample(params, state, view, fastrng.fold_in(key, i))
        scan = graph.count
        d2 = jnp.square(graph.nodes[:, 0] - q[0]) + jnp.square(graph.nodes[:, 1] - q[1])
        d2 = jnp.where(jnp.arange(n) < graph.count, d2, jnp.inf)
        near_ = graph.nodes[jnp.argmin(d2)]
        d = jnp.sqrt(jnp.min(d2))
        q = jnp.where(d > params.delta, near_ + (q - near_) * (params.delta / d), q)
        free = ~validity.points_blocked(view, q[None])[0]
        r = _radius(params, graph, view)
        graph, v, checks = X.insert(graph, q, view, r, live & free)
        ok = v >= 0
        graph = X.rewire_neighbors(graph, jnp.clip(v, 0), r, params.eps, ok)
        graph, _ = X.reduce_inconsistency(graph, state.bot, r, params.eps,
                                          max_pops=cfg.max_pops, do=ok)
        looks = jnp.where(free, 2, 1) * live
        cnt = cnt.add(checks=live * (1 + jnp.where(free, checks, 0)), nn=looks,
                      scanned=looks * scan)
        return graph, cnt, i + live.astype(jnp.int32)

    w = jnp.asarray(nn_weight, jnp.float32)
    graph, cnt, _ = compact.while_lanes(
        cond, body, (state.graph, Counters.zero(), jnp.zeros((), jnp.int32)),
        (jnp.asarray(allowance, jnp.float32), w, params, state, view, key))
    return state._replace(graph=graph), cnt


def link_robot(cfg: RRTXConfig, params, state: RRTXState, view: validity.View):
    """The robot's node and its chain to the goal. A node that no longer reaches the goal is
    replaced by the node of least ``d + g`` among the robot's ``K`` nearest whose segment from
    the robot is free (one scan; the segments checked in cost order until one is free).
    Returns ``(state, counters)``."""
    graph, k = state.graph, cfg.neighbours
    cap = cfg.path_capacity - 1
    keep = (state.bot >= 0) & X.reaches_goal(graph, state.bot, cap)

    def relink(_):  # the robot's K nearest in cost order, the first with a free segment
        idx, d, inside = X.near(graph, state.pos, jnp.inf, k)
        reach = jnp.isfinite(graph.g[idx]) & jnp.isfinite(graph.lmc[idx])
        cost_ = jnp.where(inside & reach, d + graph.g[idx], jnp.inf)
        order = jnp.argsort(cost_, stable=True)
        cand = idx[order]
        live = jnp.isfinite(cost_[order])
        free = live & validity.segments_free(view, jnp.broadcast_to(state.pos, (k, 2)),
                                             graph.nodes[cand])
        first = jnp.argmax(free)
        found = jnp.any(free)
        tested = jnp.where(found, first + 1, jnp.sum(live.astype(jnp.int32)))
        return jnp.where(found, cand[first], -1).astype(jnp.int32), tested.astype(jnp.int32)

    # Most ticks keep the node: a cond skips the scan and the segment tests (under vmap both
    # branches run, as a select would).
    look = ~keep
    bot, tested = jax.lax.cond(look, relink, lambda _: (state.bot.astype(jnp.int32),
                                                        jnp.zeros((), jnp.int32)), None)
    rte, length = X.chain(graph, bot, cap)
    has = (bot >= 0) & (length > 0) & (rte[jnp.maximum(length - 1, 0)] == 0)
    used = Counters.zero().add(checks=jnp.where(look, tested, 0), nn=look.astype(jnp.int32),
                               scanned=jnp.where(look, graph.count, 0))
    return state._replace(bot=bot, route=rte, route_len=jnp.maximum(length, 1),
                          has_plan=has), used


def grow_until(cfg: RRTXConfig, params, state: RRTXState, *, view, nodes, key,
               units: float = 40.0) -> RRTXState:
    """Grow on a fixed ``view`` until the graph holds ``nodes`` nodes (an anytime static
    query), ``units`` time units of iterations per round; round ``i`` draws from
    ``fold_in(key, i)``. At most ``64 x nodes`` rounds, so a map where samples stop joining
    the graph ends the loop too."""
    def body(s):
        st, i = s
        st, _ = grow(cfg, params, st, view=view, key=fastrng.fold_in(key, i),
                     allowance=jnp.float32(units), nn_weight=jnp.float32(0.0))
        return st, i + 1

    want = jnp.minimum(nodes, cfg.capacity)
    return jax.lax.while_loop(lambda s: (s[0].graph.count < want) & (s[1] < 64 * want),
                              body, (state, jnp.zeros((), jnp.int32)))[0]


def robot_path_length(cfg: RRTXConfig, params, state: RRTXState, view) -> tuple[chex.Array,
                                                                               chex.Array]:
    """``(length, has_plan)``: the robot's path once linked (:func:`link_robot`): its segment
    to its node, then the node's cost-to-goal (inf without a plan)."""
    linked, _ = link_robot(cfg, params, state, view)
    b = jnp.clip(linked.bot, 0)
    length = jnp.linalg.norm(state.pos - state.graph.nodes[b]) + state.graph.g[b]
    return jnp.where(linked.has_plan, length, jnp.inf), linked.has_plan
