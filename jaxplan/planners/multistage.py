"""The multi-stage planner (the paper's Algorithms 2-5).

Stage 1, a bidirectional RRT, finds a first path. Stage 2, an informed local search, repairs
the path's first collision (counted from the robot) with the arc operator, then the mutate
operator, repeatedly within the tick's budget (with ``navigator="grad"``, then the gradient
navigator of :mod:`jaxplan.navigate` where both failed). Stage 3, the greedy postProcess,
shortens it. When the path has been blocked by the same obstacle for ``restart_after``
seconds, the RRT starts over from the robot's position.

One tick (``step``) is one call of the paper's ``process(time)``: the while loop "while time
elapsed < time" becomes a loop bounded by the tick's budget of collision checks; the local
search stops early once the path is free (a real-time loop would idle), and postProcess's cost
is reserved from the budget so a tick never spends more than ``budget`` checks.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp

from jaxplan import compact, cost, fastrng, navigate, shortcut
from jaxplan import path as P
from jaxplan.planners import first_path
from jaxplan.planners.base import Carry, Planner, PlannerStats, Stage, step_of
from jaxplan.trees import rrt
from jaxplan.validity import Counters

NAVIGATORS = ("none", "grad")  # MultiStageConfig.navigator: the local search's third operator


@dataclasses.dataclass(frozen=True)
class MultiStageConfig:
    """Static configuration (hashable: part of the compiled program)."""

    # Raw RRT paths are extracted into rrt.PLANNER_RRT's 128 points and shortened by
    # postProcess before they enter the working path of ``path_capacity`` points.
    rrt: rrt.RRTConfig = rrt.PLANNER_RRT
    path_capacity: int = 32
    # Reading of Algorithm 3's "drop new point2" (see docs/planners.md): "discard" keeps the
    # path unchanged when the arc is not free. Chosen on seeds disjoint from the reported ones
    # (scripts/choose_defaults.py: office-dynamic, calibrated, seed 1000, 64 trials): discard
    # 6.54 +- 2.71 s, 3,841 checks; keep-first-if-free 25.18 +- 53.99 s, 344,222 checks.
    arc_fail: str = "discard"
    # Under vmap, the RRT stage and the local search run only on the trials that need them,
    # in compacted groups of this many lanes (jaxplan.compact; results do not depend on it):
    # ``group`` for the RRT stage (its iterations scan 1,024-node trees), ``search_group``
    # for the local search (cheap rounds, whose count is what a group pays for).
    group: int = 8
    search_group: int = 8
    # Where postProcess runs (the RRT stage's new path, every tick's end): "greedy" is the
    # paper's Algorithm 5; "converge" is jaxplan.shortcut.converge (an option, not the
    # paper's; its checks are charged as any others, and can overrun the tick's budget).
    shorten: str = "greedy"
    shortcut: shortcut.ShortcutConfig = shortcut.ShortcutConfig()
    # The local search's third operator (docs/planners.md, "Gradient navigator"): "none" (the
    # paper's arc and mutate) or "grad" (jaxplan.navigate.grad_insert, tried in a round only
    # when arc and mutate both failed and the rest of the tick's budget covers it). Its
    # gradient steps (2 clearance evaluations each) and step size (a fraction of the
    # vicinity) were chosen on seed 1000 (scripts/grad_study.py choose).
    navigator: str = "none"
    grad_steps: int = 2
    grad_step: float = 0.5

    def __post_init__(self):
        if self.shorten not in shortcut.MODES:
            raise ValueError(f"shorten must be one of {shortcut.MODES}, got {self.shorten!r}")
        if self.navigator not in NAVIGATORS:
            raise ValueError(f"navigator must be one of {NAVIGATORS}, got {self.navigator!r}")
        if self.grad_steps < 1:
            raise ValueError(f"grad_steps must be >= 1, got {self.grad_steps}")


class MultiStageParams(NamedTuple):
    """Traced parameters: changing them never recompiles; differentiable where it makes sense."""

    vicinity: chex.Array  # () half-width of the arc/mutate offset range, world units
    restart_after: chex.Array  # () seconds blocked by the same obstacle before restarting
    checks_per_second: chex.Array  # () the compute budget (jaxplan.cost), units per second
    nn_weight: chex.Array  # () units per node scanned by a nearest-neighbour lookup


class MultiStageState(NamedTuple):
    tree: rrt.BiRRT  # the current RRT (rooted at the robot's position when it was started)
    path: P.Path  # the current path, points[0] = robot
    has_path: chex.Array  # () bool: the RRT has delivered a path since the last (re)start
    blocked_by: chex.Array  # () int32 known-obstacle row that blocked the path last tick, -1
    blocked_for: chex.Array  # () float seconds the path has been blocked by that obstacle
    counters: Counters
    restarts: chex.Array  # () int32
    goal: chex.Array  # (2,)
    validation: chex.Array  # () int32 checks of the tick-start path re-check (in counters too)


def default_params() -> MultiStageParams:
    # Vicinity 50 (five robot sizes; the paper does not state it). On seeds disjoint from the
    # reported ones (scripts/choose_defaults.py, seed 1000, 64 trials, discard) 10 -> 6.50 s,
    # 20 -> 6.42 s, 35 -> 6.52 s, 50 -> 6.54 s, 80 -> 6.54 s, all inside each other's 95 %
    # intervals: the data do not choose, so the earlier default is kept.
    c = cost.default_params()
    return MultiStageParams(vicinity=jnp.asarray(50.0), restart_after=jnp.asarray(1.0),
                            checks_per_second=c.checks_per_second, nn_weight=c.nn_weight)


def make_multistage(cfg: MultiStageConfig = MultiStageConfig(),
                    name: str = "multistage") -> Planner:
    """The multi-stage planner as a :class:`Planner` bundle."""

    def init(params, key, robot, goal, view):
        del params, key, view
        chex.assert_shape([robot, goal], (2,))
        return MultiStageState(
            tree=rrt.birrt_init(robot, goal, cfg.rrt),
            path=P.make_path(robot[None], 1, cfg.path_capacity),
            has_path=jnp.zeros((), bool),
            blocked_by=jnp.full((), -1, jnp.int32),
            blocked_for=jnp.zeros((), robot.dtype),
            counters=Counters.zero(),
            restarts=jnp.zeros((), jnp.int32),
            goal=goal,
            validation=jnp.zeros((), jnp.int32),
        )

    named = stages(cfg)
    step = step_of(named)

    def plan(state):
        return state.path, state.has_path

    def moved(params, state, path):
        del params
        # The RRT's start tree stays where it was started; only the path follows the robot.
        return state._replace(path=path)

    def stats(state):
        return PlannerStats(state.counters, state.restarts, state.validation)

    def visual(state):
        return {"trees": rrt.drawable(state.tree)}

    return Planner(name, init, step, plan, moved, stats, default_params, visual, named)


@functools.cache
def stages(cfg: MultiStageConfig) -> tuple[Stage, ...]:
    """One tick (the paper's ``process(time)``) as four named stages; ``Carry.aux`` is the
    index of the path's first blocked segment to repair (``()`` int32, -1: none).

    * ``check``: :func:`check_blocked` (is the path blocked, for how long; restart if stuck);
    * ``rrt``: :func:`rrt_stage` on the trials without a path (compacted under ``vmap``);
    * ``search``: :func:`local_search` on the blocked trials (compacted under ``vmap``);
    * ``shorten``: :func:`post_process` (the paper's postProcess or ``cfg.shorten``).

    The RRT stage draws from the first half of ``split(key)``, the search from the second,
    postProcess (``converge`` only) from ``key`` itself.
    """
    rrt_c, search_c = compacted_stages(cfg)

    def check(carry, t):
        state, used, first = check_blocked(cfg, t.params, carry.state, t.view, t.budget.dt)
        return Carry(state, used, first)

    def grow(carry, t):
        k_rrt = jax.random.split(t.key)[0]
        state, used, first = rrt_c(carry.state, t.view, k_rrt, budget=t.budget, used=carry.used,
                                   first=carry.aux)
        return Carry(state, used, first)

    def search(carry, t):
        k_ls = jax.random.split(t.key)[1]
        state, used = search_c(t.params, carry.state, t.view, key=k_ls, budget=t.budget,
                               used=carry.used,
                               first=carry.aux)
        return Carry(state, used, carry.aux)

    def shorten_(carry, t):
        return Carry(post_process(carry.state, t.view, cfg, t.key), carry.used, carry.aux)

    return (Stage("check", check), Stage("rrt", grow), Stage("search", search),
            Stage("shorten", shorten_))


@functools.cache
def compacted_stages(cfg: MultiStageConfig):
    """``(rrt_c, search_c)``: :func:`rrt_stage` and :func:`local_search` for this
    ``cfg`` (their other arguments in the same order), run through
    :func:`jaxplan.compact.on_active`: under ``vmap`` only the trials that need a stage run
    it, in groups of ``cfg.group`` lanes.

    Each stage is the identity on the trials it is skipped for (the RRT stage on a trial that
    has a path: its allowance is 0; the local search where its loop would not start a round),
    so no result changes.
    """
    def rrt_fn(carry, consts):
        state, used, first = carry
        view, key, budget = consts
        return rrt_stage(cfg, state, view, key=key, budget=budget, used=used, first=first)

    def search_fn(carry, consts):
        state, used, first = carry
        params, view, key, budget = consts
        state, used = local_search(cfg, params, state, view=view, key=key, budget=budget,
                                   used=used, first=first)
        return state, used, first

    on_rrt = compact.on_active(rrt_fn, cfg.group)
    on_search = compact.on_active(search_fn, cfg.search_group)

    def rrt_c(state, view, key, *, budget, used, first):
        return on_rrt(~state.has_path, (state, used, first), (view, key, budget))

    def search_c(params, state, view, *, key, budget, used, first):
        active = _searching(state, used, first, budget)
        # The search reads and writes only the path and the counters: its compacted groups
        # gather and write back the state without the trees (24 KB per trial).
        slim = state._replace(tree=None)
        slim, used, _ = on_search(active, (slim, used, first), (params, view, key, budget))
        return state._replace(path=slim.path, counters=slim.counters), used

    return rrt_c, search_c


def check_blocked(cfg, params, state, view, dt):
    """Tick start: is the path blocked, by which obstacle, for how long; restart if stuck."""
    idx, obstacle, checks = P.first_collision(state.path, view)
    checks = jnp.where(state.has_path, checks, 0)
    blocked = state.has_path & (idx >= 0)
    same = blocked & (obstacle == state.blocked_by)
    blocked_for = jnp.where(same, state.blocked_for + dt, 0.0)
    blocked_by = jnp.where(blocked, obstacle, -1)
    restart = same & (blocked_for >= params.restart_after - 1e-6)
    robot = state.path.points[0]
    fresh = rrt.birrt_init(robot, state.goal, cfg.rrt)
    state = MultiStageState(
        tree=jax.tree.map(lambda a, b: jnp.where(restart, a, b), fresh, state.tree),
        path=jax.tree.map(lambda a, b: jnp.where(restart, a, b),
                          P.make_path(robot[None], 1, cfg.path_capacity), state.path),
        has_path=state.has_path & ~restart,
        blocked_by=jnp.where(restart, -1, blocked_by).astype(jnp.int32),
        blocked_for=jnp.where(restart, 0.0, blocked_for).astype(state.blocked_for.dtype),
        counters=state.counters.add(checks=checks),
        restarts=state.restarts + restart.astype(jnp.int32),
        goal=state.goal,
        validation=state.validation + checks,
    )
    return state, checks.astype(jnp.float32), jnp.where(blocked & ~restart, idx, -1)


def rrt_stage(cfg, state, view, *, key, budget, used, first):
    """Grow the RRT (if no path yet) with what is left of the budget; take its path.

    A path taken from the tree this tick is shortened by postProcess and checked once (its
    older edges may now be cut by movers) so the local search knows where to start; both are
    charged to the planner (this tick's budget may overrun by those checks, once per RRT).
    """
    fp = first_path.grow_first_path(
        state.tree, view, growing=~state.has_path,
        allowance=jnp.where(state.has_path, 0.0, budget.units - used), grow_key=key,
        shorten_key=jax.random.fold_in(key, shortcut.KEY_TAG), restart_at=state.path.points[0],
        goal=state.goal, rrt_cfg=cfg.rrt, capacity=cfg.path_capacity, shorten=cfg.shorten,
        shortcut_cfg=cfg.shortcut, nn_weight=budget.nn_weight)
    take = fp.take
    new_first, _, c_first = P.first_collision(fp.path, view)
    c_extra = jnp.where(take, c_first, 0) + jnp.where(fp.need & fp.extracted, fp.shorten_checks, 0)
    state = state._replace(
        tree=fp.tree,
        path=jax.tree.map(lambda a, b: jnp.where(take, a, b), fp.path, state.path),
        has_path=state.has_path | take,
        counters=state.counters.plus(fp.grown).add(checks=c_extra),
        restarts=state.restarts + fp.restart.astype(jnp.int32),
    )
    used = used + cost.units(fp.grown, budget.nn_weight) + c_extra
    return state, used, jnp.where(take, new_first, first)


def _cost_bound(path):
    # one arc (3) + one mutate (2) + re-check (length - 1) + postProcess reserve (length); the
    # gradient navigator is gated by its own bound inside the round (_grad_round)
    return 5 + 2 * (path.length + 2)


def _searching(state, used, first, budget):
    """Whether the local search starts a round: its loop condition at entry."""
    return state.has_path & (first >= 0) & (used + _cost_bound(state.path) <= budget.units)


def _grad_round(cfg, params, path, *, hits, first, view, budget, used, tried):
    """The gradient navigator's turn in a round (``navigator="grad"``): only when arc and
    mutate both failed (``~tried``: neither accepted) and ``used`` plus its bound plus the
    re-check and postProcess reserve of a path one point longer fits the tick's budget (the
    round's own bound, :func:`_cost_bound`, covers arc and mutate only). Returns ``(path, hits,
    checks, evals)``; ``hits`` is kept up to date as by arc and mutate."""
    reserve = navigate.grad_bound(cfg.grad_steps) + 2 * (path.length + 1)
    go = ~tried & (first >= 0) & (used + reserve <= budget.units)
    out, ok, checks, evals = navigate.grad_insert(
        path, jnp.where(go, first, -1), view, vicinity=params.vicinity, steps=cfg.grad_steps,
        step_frac=cfg.grad_step)
    if hits is not None:
        hits = navigate.hits_after_insert(hits, first, ok)
    return out, hits, checks, evals


def local_search(cfg, params, state, *, view, key, budget, used, first):
    """Algorithm 2's navigation phase: arc then mutate on the first collision, repeatedly
    (then, with ``cfg.navigator == "grad"``, the gradient navigator where both failed).

    The re-check after each round finds the first collision of the repaired path. With
    ``arc_fail="discard"`` it needs no geometry: the path's segment hits are tested once at
    entry and kept up to date (:func:`path.hits_after_arc`, :func:`path.hits_after_mutate`),
    because a round only creates segments it tested free. The checks charged are those of
    :func:`path.first_collision` (the same ``index + 1`` or ``length - 1``), and the result is
    the same; a vmapped batch, which runs the rounds of its slowest lane for every lane, does
    far less work per round. The keep-first modes insert an untested segment, so they re-test
    the whole path.
    """
    tracked = cfg.arc_fail == "discard"
    zero = jnp.zeros((), jnp.int32)

    def cond(carry):
        path, _, used, _, first, _, _ = carry
        return _searching(state._replace(path=path), used, first, budget)

    def body(carry):
        path, hits, used, key, first, checks, evals = carry
        key, k_arc, k_mut = fastrng.split(key, 3)
        path, ok_arc, c_arc = P.arc(path, first, view, key=k_arc, vicinity=params.vicinity,
                                    fail_mode=cfg.arc_fail)
        path, ok_mut, c_mut = P.mutate(path, first, view, k_mut, params.vicinity)
        if tracked:
            hits = P.hits_after_mutate(P.hits_after_arc(hits, first, ok_arc), first, ok_mut)
        c_nav, e_nav = zero, zero
        if cfg.navigator == "grad":
            # Arc and mutate both failed: the path (and ``first``) is as it was (any fail mode
            # that changed the path without accepting counts as tried: ``first`` moved).
            tried = ok_arc | ok_mut | (path.length != carry[0].length)
            path, hits, c_nav, e_nav = _grad_round(
                cfg, params, path, hits=hits if tracked else None, first=first, view=view,
                budget=budget, used=used + c_arc + c_mut, tried=tried)
        if tracked:
            first, c_chk = P.first_hit(hits, path.length)
        else:
            first, _, c_chk = P.first_collision(path, view)
        c = c_arc + c_mut + c_nav + c_chk
        used = used + c
        if cfg.navigator == "grad":
            used = used + cost.CLEARANCE_UNITS * e_nav.astype(jnp.float32)
        return path, hits, used, key, first, checks + c, evals + e_nav

    hits = (P.segment_hits(state.path, view) if tracked
            else jnp.zeros((cfg.path_capacity - 1,), bool))
    path, _, used, _, _, checks, evals = jax.lax.while_loop(
        cond, body, (state.path, hits, used, key, first, zero, zero))
    counters = state.counters.add(checks=checks, clearance=evals)
    return state._replace(path=path, counters=counters), used


def shorten(cfg, path, view, key):
    """postProcess as ``cfg.shorten`` says (``cfg`` None: greedy); ``(path, checks)``.

    :func:`jaxplan.shortcut.shorten` with the key folded by ``shortcut.KEY_TAG`` (the
    randomised modes' draws) and ``cfg.shortcut``."""
    if cfg is None:
        return P.post_process(path, view)
    return shortcut.shorten(path, view, jax.random.fold_in(key, shortcut.KEY_TAG), mode=cfg.shorten,
                            cfg=cfg.shortcut)


def post_process(state, view, cfg=None, key=None):
    """The ``shorten`` stage: the current path through :func:`shorten`, charged."""
    path, checks = shorten(cfg, state.path, view, key)
    checks = jnp.where(state.has_path, checks, 0)
    path = jax.tree.map(lambda a, b: jnp.where(state.has_path, a, b), path, state.path)
    return state._replace(path=path, counters=state.counters.add(checks=checks))
