"""RRT-EP/N: the first author's thesis's sixth planner (``shared/paper/RRT-EPN.md``).

The multi-stage planner's bidirectional RRT finds a first path; an evolutionary
planner/navigator (EP/N, Xiao et al. 1997) then keeps a population of paths from the robot to
the goal, regains feasibility when movers or newly seen obstacles cut the best one and keeps
optimising it. One tick (``step``), within the tick's budget (:mod:`jaxplan.cost`):

1. re-evaluate every individual against the known world (the world changed): charged as
   validation;
2. while there is no first path (or a restart is under way), grow the RRT; its path, shortened
   by postProcess (the paper's Algorithm 5, as the multi-stage planner does), seeds the
   population with ``population - 1`` random paths (robot, 1 to ``random_nodes`` uniform
   points, goal), or, on a restart, replaces the worst individual of the kept population;
3. steady-state EP/N with what is left: pick an operator by its adaptive probability, parents
   by binary tournament, make one offspring, evaluate it, and let it replace the worst
   individual; the operator's success (offspring better than its parent) updates its
   probability;
4. the best individual is the plan when it is feasible (the robot waits otherwise); after 2 s
   (``restart_after``) without a feasible individual an RRT is grown again from the robot.

When the robot moves, the best individual becomes the path the robot follows from its new
position and every other individual's first node is moved to the robot. Every modelling choice
the thesis leaves open is listed, with its evidence, in docs/planners.md.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp

from jaxplan import compact, cost, shortcut
from jaxplan import path as P
from jaxplan.planners import epn_ops as E
from jaxplan.planners import first_path
from jaxplan.planners.base import Carry, Planner, PlannerStats, Stage, step_of
from jaxplan.trees import rrt
from jaxplan.validity import Counters

N_OPS = len(E.OPERATORS)


@dataclasses.dataclass(frozen=True)
class EPNConfig:
    """Static configuration (hashable)."""

    rrt: rrt.RRTConfig = rrt.PLANNER_RRT  # as multi-stage
    population: int = 10  # individuals
    capacity: int = 16  # points per individual
    random_nodes: int = 3  # a random initial path has 1 to this many intermediate points
    max_generations: int = 64  # static bound of params.offspring
    # Under vmap the RRT stage runs only on the trials growing an RRT, in compacted groups of
    # this many lanes (jaxplan.compact; results do not depend on it).
    group: int = 8
    adapt_rate: float = 0.1  # rate of the operators' success averages
    min_prob: float = 0.02  # floor of every operator's probability
    # The RRT path's shortening: "greedy" (the paper's Algorithm 5, as the multi-stage planner)
    # or "converge" (jaxplan.shortcut, an option).
    shorten: str = "greedy"


class EPNParams(NamedTuple):
    """Traced parameters (changing them never recompiles)."""

    vicinity: chex.Array  # () insert-delete's range around a segment midpoint, per axis
    small_step: chex.Array  # () mutate_1's Gaussian std, world units
    large_step: chex.Array  # () mutate_2's uniform range per axis, world units
    offspring: chex.Array  # () int32 offspring per tick at most (the budget may stop it first)
    restart_after: chex.Array  # () seconds without a feasible individual before a new RRT
    clearance: chex.Array  # () wanted clearance in the feasible cost
    w_length: chex.Array  # () weight of length
    w_smooth: chex.Array  # () weight of turning (per radian)
    w_clear: chex.Array  # () weight of clearance shortfall
    checks_per_second: chex.Array  # () the compute budget (jaxplan.cost)
    nn_weight: chex.Array  # () units per node scanned by a nearest-neighbour lookup


class Population(NamedTuple):
    points: chex.Array  # (N, C, 2) individuals (Path rows)
    length: chex.Array  # (N,) int32
    score: chex.Array  # (N,) float32 lower is better (epn_ops.evaluate)
    feasible: chex.Array  # (N,) bool
    hits: chex.Array  # (N, C-1) int32 obstacles each segment crosses
    blocked: chex.Array  # (N, C) bool interior node in an obstacle


class EPNState(NamedTuple):
    tree: rrt.BiRRT  # the RRT (rooted at the robot when it was started)
    growing: chex.Array  # () bool: the RRT is running (no first path yet, or a restart)
    has_pop: chex.Array  # () bool: the population exists
    pop: Population
    best: chex.Array  # () int32 index of the best individual
    success: chex.Array  # (8,) float32 each operator's running success ratio
    infeasible_for: chex.Array  # () seconds without a feasible individual
    counters: Counters
    restarts: chex.Array  # () int32 RRTs started after the first
    goal: chex.Array  # (2,)
    validation: chex.Array  # () int32 checks of the tick-start re-evaluation (in counters;
    #                         its gap queries are in counters.gap)


def default_params() -> EPNParams:
    c = cost.default_params()
    f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    return EPNParams(vicinity=f(50.0), small_step=f(5.0), large_step=f(80.0),
                     offspring=jnp.asarray(8, jnp.int32), restart_after=f(2.0),
                     clearance=f(10.0), w_length=f(1.0), w_smooth=f(10.0), w_clear=f(2.0),
                     checks_per_second=c.checks_per_second, nn_weight=c.nn_weight)


def weights(params: EPNParams) -> E.Weights:
    return E.Weights(params.w_length, params.w_smooth, params.w_clear, params.clearance)


def probabilities(success: chex.Array, min_prob: float) -> chex.Array:
    """``(8,)`` operator probabilities: a floor of ``min_prob`` each, the rest shared in
    proportion to the operators' running success ratios (uniformly while all are 0)."""
    total = jnp.sum(success)
    share = jnp.where(total > 0, success / jnp.where(total > 0, total, 1.0), 1.0 / N_OPS)
    return min_prob + (1.0 - N_OPS * min_prob) * share


def _individuals(pop: Population) -> P.Path:
    return P.Path(pop.points, pop.length)


def _charged(ev: E.Evaluation) -> Counters:
    """The work of one evaluation (or the sum of a batch of them) as counters."""
    return Counters.zero().add(checks=jnp.sum(ev.checks), gap=jnp.sum(ev.gaps))


def _evaluate_all(pop: Population, view, w) -> tuple[Population, Counters]:
    ev = jax.vmap(E.evaluate, in_axes=(0, None, None))(_individuals(pop), view, w)
    return pop._replace(score=ev.score, feasible=ev.feasible, hits=ev.hits,
                        blocked=ev.blocked), _charged(ev)


def _put(pop: Population, i, path: P.Path, ev: E.Evaluation) -> Population:
    """Individual ``i`` := ``path`` with evaluation ``ev`` (a no-op for ``i < 0``)."""
    rows = jnp.arange(pop.length.shape[0]) == i

    def put(a, b):
        return jnp.where(rows.reshape((-1,) + (1,) * (a.ndim - 1)), b[None], a)

    return Population(put(pop.points, path.points), put(pop.length, path.length),
                      put(pop.score, ev.score), put(pop.feasible, ev.feasible),
                      put(pop.hits, ev.hits), put(pop.blocked, ev.blocked))


def _random_path(key, robot, goal, view, cfg: EPNConfig) -> P.Path:
    kn, kp = jax.random.split(key)
    n = jax.random.randint(kn, (), 1, cfg.random_nodes + 1)
    mids = jax.random.uniform(kp, (cfg.random_nodes, 2)) * view.bounds
    rows = jnp.arange(cfg.capacity)
    pts = jnp.where((rows == 0)[:, None], robot,
                    jnp.where((rows <= n)[:, None], mids[jnp.clip(rows - 1, 0,
                                                                  cfg.random_nodes - 1)], goal))
    return P.Path(pts.astype(robot.dtype), (n + 2).astype(jnp.int32))


def _seed(cfg, params, state, *, view, key, first: P.Path) -> tuple[EPNState, Counters]:
    """Take the RRT's path: a new population (first path) or the worst's place (restart)."""
    w = weights(params)
    robot = first.points[0]
    keys = jax.random.split(key, cfg.population)
    randoms = jax.vmap(_random_path, in_axes=(0, None, None, None, None))(
        keys, robot, state.goal, view, cfg)
    pts = randoms.points.at[0].set(first.points)
    lengths = randoms.length.at[0].set(first.length)
    z = jnp.zeros((cfg.population,), jnp.float32)
    fresh = Population(pts, lengths, z, z > 0,
                       jnp.zeros((cfg.population, cfg.capacity - 1), jnp.int32),
                       jnp.zeros((cfg.population, cfg.capacity), bool))
    fresh, c_fresh = _evaluate_all(fresh, view, w)
    # The RRT's path is row 0 of the fresh population; on a restart it alone is charged.
    ev = E.Evaluation(fresh.score[0], fresh.feasible[0], fresh.hits[0], fresh.blocked[0],
                      *E.evaluate_cost(first.length, fresh.feasible[0]))
    kept = _put(state.pop, jnp.argmax(state.pop.score), first, ev)
    pop = jax.tree.map(lambda a, b: jnp.where(state.has_pop, a, b), kept, fresh)
    charged = jax.tree.map(lambda a, b: jnp.where(state.has_pop, a, b), _charged(ev), c_fresh)
    return state._replace(pop=pop, has_pop=jnp.ones((), bool)), charged


def rrt_stage(cfg, params, state, *, view, key, budget, used):
    """Grow the RRT with what is left of the budget (while ``growing``); seed from its path."""
    k_grow, k_seed = jax.random.split(key)
    k_short = jax.random.fold_in(k_seed, shortcut.KEY_TAG)  # used by "converge" only
    fp = first_path.grow_first_path(
        state.tree, view, growing=state.growing,
        allowance=jnp.where(state.growing, budget.units - used, 0.0), grow_key=k_grow,
        shorten_key=k_short, restart_at=state.pop.points[state.best, 0], goal=state.goal,
        rrt_cfg=cfg.rrt, capacity=cfg.capacity, shorten=cfg.shorten,
        shortcut_cfg=shortcut.ShortcutConfig(), nn_weight=budget.nn_weight)
    take = fp.take
    seeded, c_seed = _seed(cfg, params, state, view=view, key=k_seed, first=fp.path)
    extra = jax.tree.map(lambda x: jnp.where(take, x, 0), c_seed).add(
        checks=jnp.where(fp.need & fp.extracted, fp.shorten_checks, 0))
    state = jax.tree.map(lambda a, b: jnp.where(take, a, b), seeded, state)
    state = state._replace(
        tree=fp.tree, growing=state.growing & ~take,
        counters=state.counters.plus(fp.grown).plus(extra),
        restarts=state.restarts + fp.restart.astype(jnp.int32),
        infeasible_for=jnp.where(take, 0.0, state.infeasible_for))
    return state, used + cost.units(fp.grown.plus(extra), budget.nn_weight)


@functools.cache
def _compacted_rrt_stage(cfg: EPNConfig):
    """:func:`rrt_stage` through :func:`jaxplan.compact.on_active`: under ``vmap`` only the
    trials growing an RRT run it (it is the identity on the others: their allowance is 0)."""
    def fn(carry, consts):
        state, used = carry
        params, view, key, budget = consts
        return rrt_stage(cfg, params, state, view=view, key=key, budget=budget, used=used)

    return compact.on_active(fn, cfg.group)


def _tournament(key, score, eligible):
    """Binary tournament among ``eligible`` (all when none is)."""
    eligible = jnp.where(jnp.any(eligible), eligible, jnp.ones_like(eligible))
    ka, kb = jax.random.split(key)
    a, b = E.pick(ka, eligible), E.pick(kb, eligible)
    return jnp.where(score[a] <= score[b], a, b)


def _generation(cfg, params, view, *, pop, success, key):
    """One steady-state generation: ``(pop, success, work)`` (work as :class:`Counters`)."""
    k_op, k_a, k_b, k_apply = jax.random.split(key, 4)
    probs = probabilities(success, cfg.min_prob)
    op = jax.random.categorical(k_op, jnp.log(probs)).astype(jnp.int32)
    wants_bad = jnp.asarray(E.NEEDS_INFEASIBLE)[op]
    i = _tournament(k_a, pop.score, jnp.where(wants_bad, ~pop.feasible, True))
    j = _tournament(k_b, pop.score, jnp.ones_like(pop.feasible))
    ind = _individuals(pop)
    parent = jax.tree.map(lambda x: x[i], ind)
    mate = jax.tree.map(lambda x: x[j], ind)
    z = jnp.zeros((), jnp.int32)
    ev_parent = E.Evaluation(pop.score[i], pop.feasible[i], pop.hits[i], pop.blocked[i], z, z)
    child, c_op = E.apply(op, k_apply, parent, ev_parent, mate=mate, view=view, prm=params)
    ev = E.evaluate(child, view, weights(params))
    pop = _put(pop, jnp.argmax(pop.score), child, ev)
    won = (ev.score < ev_parent.score).astype(jnp.float32)
    rate = jnp.where(jnp.arange(N_OPS) == op, cfg.adapt_rate, 0.0)
    success = (1.0 - rate) * success + rate * won
    return pop, success, _charged(ev).add(checks=c_op)


def epn_stage(cfg, params, state, *, view, key, budget, used):
    """Steady-state EP/N while the budget allows another generation."""

    def bound(pop):
        # the operator's check, then the child's evaluation (child points <= longest + 1)
        checks, gaps = E.evaluate_cost(jnp.max(pop.length) + 1, True)
        return 1.0 + cost.units(Counters.zero().add(checks=checks, gap=gaps), budget.nn_weight)

    def cond(c):
        pop, _, used, g, _ = c
        more = g < jnp.minimum(params.offspring, cfg.max_generations)
        return state.has_pop & (used + bound(pop) <= budget.units) & more

    def body(c):
        pop, success, used, g, work = c
        pop, success, dc = _generation(cfg, params, view, pop=pop, success=success,
                                       key=jax.random.fold_in(key, g))
        return pop, success, used + cost.units(dc, budget.nn_weight), g + 1, work.plus(dc)

    pop, success, used, _, work = jax.lax.while_loop(
        cond, body, (state.pop, state.success, used, jnp.zeros((), jnp.int32),
                     Counters.zero()))
    return state._replace(pop=pop, success=success,
                          counters=state.counters.plus(work)), used


def follow(pop: Population, best: chex.Array, path: P.Path) -> Population:
    """The robot moved along individual ``best``; ``path`` is what is left of it.

    Every individual then starts at the robot: the waypoints the robot passed are dropped
    from the front of every individual that shares them (crossover spreads the best's head
    through the population), and every first node is moved to the robot's position.
    """
    n, c = pop.length.shape[0], pop.points.shape[1]
    i = jnp.arange(c)
    old = pop.points[best]
    passed = (i >= 1) & (i <= pop.length[best] - path.length)  # rows of the old best
    px, py = pop.points[..., 0], pop.points[..., 1]
    same = ((px[:, :, None] == old[None, None, :, 0]) & (py[:, :, None] == old[None, None, :, 1])
            & passed[None, None, :])
    match = jnp.any(same, axis=-1) & (i >= 1)[None] & (i < pop.length[:, None] - 1)
    drop = jnp.sum(jnp.cumprod(match[:, 1:].astype(jnp.int32), axis=1), axis=1)  # (N,)
    length = pop.length - drop
    src = jnp.where(i[None] >= 1, i[None] + drop[:, None], 0)
    src = jnp.minimum(src, pop.length[:, None] - 1)
    points = jnp.take_along_axis(pop.points, src[..., None], axis=1)
    points = points.at[:, 0].set(path.points[0])
    rows = (jnp.arange(n) == best)
    points = jnp.where(rows[:, None, None], path.points[None], points)
    length = jnp.where(rows, path.length, length)
    return pop._replace(points=points, length=length.astype(jnp.int32))


def make_rrt_epn(cfg: EPNConfig = EPNConfig()) -> Planner:
    """RRT-EP/N as a :class:`Planner` bundle."""
    if cfg.population < 2 or cfg.capacity < 4:
        raise ValueError("EPNConfig: population >= 2 and capacity >= 4 are needed")
    if cfg.shorten not in shortcut.MODES:
        raise ValueError(f"EPNConfig: shorten must be one of {shortcut.MODES}")

    def init(params, key, robot, goal, view):
        del params, view
        chex.assert_shape([robot, goal], (2,))
        n, c = cfg.population, cfg.capacity
        pop = Population(jnp.broadcast_to(robot, (n, c, 2)), jnp.ones((n,), jnp.int32),
                         jnp.full((n,), E.INFEASIBLE * 2, jnp.float32), jnp.zeros((n,), bool),
                         jnp.zeros((n, c - 1), jnp.int32), jnp.zeros((n, c), bool))
        # The operators' probabilities start random (the thesis): random success ratios.
        success = jax.random.uniform(key, (N_OPS,), jnp.float32)
        z = jnp.zeros((), jnp.int32)
        return EPNState(rrt.birrt_init(robot, goal, cfg.rrt), jnp.ones((), bool),
                        jnp.zeros((), bool), pop, z, success, jnp.zeros((), robot.dtype),
                        Counters.zero(), z, goal, z)

    named = stages(cfg)
    step = step_of(named)

    def plan(state):
        path = jax.tree.map(lambda x: x[state.best], _individuals(state.pop))
        return path, state.has_pop & state.pop.feasible[state.best]

    def moved(params, state, path):
        del params
        pop = follow(state.pop, state.best, path)
        return state._replace(pop=pop)

    def stats(state):
        return PlannerStats(state.counters, state.restarts, state.validation)

    def visual(state):
        return {"trees": rrt.drawable(state.tree),
                "population": (state.pop.points, jnp.where(state.has_pop, state.pop.length, 0))}

    return Planner("rrt-epn", init, step, plan, moved, stats, default_params, visual, named)


@functools.cache
def stages(cfg: EPNConfig) -> tuple[Stage, ...]:
    """One tick of RRT-EP/N as four named stages:

    * ``validate``: re-evaluate the population in this tick's view (charged as validation);
    * ``rrt``: grow the RRT while ``growing`` and seed the population from its path
      (:func:`rrt_stage`, compacted under ``vmap``; the first half of ``split(key)``);
    * ``evolve``: generations of the evolutionary planner within what is left
      (:func:`epn_stage`; the second half);
    * ``restart``: pick the best individual; restart the RRT when none has been feasible for
      ``restart_after`` seconds.
    """
    rrt_c = _compacted_rrt_stage(cfg)

    def validate(carry, t):
        state = carry.state
        pop, c_val = _evaluate_all(state.pop, t.view, weights(t.params))
        c_val = jax.tree.map(lambda x: jnp.where(state.has_pop, x, 0), c_val)
        state = state._replace(
            pop=jax.tree.map(lambda a, b: jnp.where(state.has_pop, a, b), pop, state.pop),
            counters=state.counters.plus(c_val), validation=state.validation + c_val.checks)
        return Carry(state, cost.units(c_val, t.budget.nn_weight))

    def grow(carry, t):
        k_rrt = jax.random.split(t.key)[0]
        state, used = rrt_c(carry.state.growing, (carry.state, carry.used),
                            (t.params, t.view, k_rrt, t.budget))
        return Carry(state, used)

    def evolve(carry, t):
        k_epn = jax.random.split(t.key)[1]
        state, used = epn_stage(cfg, t.params, carry.state, view=t.view, key=k_epn, budget=t.budget,
                                used=carry.used)
        return Carry(state, used)

    def restart_(carry, t):
        state, params = carry.state, t.params
        best = jnp.argmin(state.pop.score).astype(jnp.int32)
        feasible = state.has_pop & state.pop.feasible[best]
        waited = jnp.where(feasible, 0.0, state.infeasible_for + t.budget.dt)
        restart = ~state.growing & state.has_pop & (waited >= params.restart_after - 1e-6)
        robot = state.pop.points[state.best, 0]
        fresh = rrt.birrt_init(robot, state.goal, cfg.rrt)
        state = state._replace(
            tree=jax.tree.map(lambda a, b: jnp.where(restart, a, b), fresh, state.tree),
            growing=state.growing | restart, best=best,
            infeasible_for=jnp.where(restart, 0.0, waited).astype(state.infeasible_for.dtype),
            restarts=state.restarts + restart.astype(jnp.int32))
        return Carry(state, carry.used)

    return (Stage("validate", validate), Stage("rrt", grow), Stage("evolve", evolve),
            Stage("restart", restart_))
