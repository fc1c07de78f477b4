"""Closed-loop episodes (the paper's Algorithm 1): world step, planner step, robot move.

Time model (:mod:`jaxplan.cost`): a tick is ``wp.dt`` simulated seconds (the scenario's
clock, the one home of ``dt``). In each tick the planner gets the same compute budget,
``checks_per_second x dt`` time units, and pays for every segment check, every
nearest-neighbour scan and its validation from it. A step that spends more than its budget
keeps the planner busy: the overrun is carried as debt and the planner does not run again
until later ticks' budgets have paid it back, while the robot follows the last plan (a
planner without an executable path leaves the robot waiting). The robot then moves at its
speed along the executable prefix of the planner's path: it checks each segment against the
obstacles known at that tick before entering it and never enters one that collides (these
motion checks are the same for every planner and are reported separately, not charged).

A tick is three phases, each a public function: :func:`observe` (the world steps, the planner
sees the known obstacles), the planner's step under the time model (:func:`plan_step`, its
named stages) and :func:`move` (the motion rule). ``tick(..., hook=...)`` runs every phase and
every planner stage through ``hook(name, fn) -> fn`` (:data:`jaxplan.planners.base.Hook`, at
trace time): tools record or instrument a tick with it (the tests' recorder, the tuning
harvest) instead of re-deriving it.

Everything here is written for one trial; :mod:`jaxplan.runtime` batches it.
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp

from jaxplan import collision, cost, world
from jaxplan import path as P
from jaxplan.planners.base import Hook, Planner, run_stages
from jaxplan.validity import View, make_view
from jaxplan.world import WorldParams, WorldState

GOAL_TOLERANCE = 1e-3  # the robot has arrived when within this (max-norm) of the goal


@dataclasses.dataclass(frozen=True)
class EpisodeConfig:
    """Static episode settings (hashable)."""

    max_ticks: int = 6000  # cutoff / dt
    motion_segments: int = 4  # path segments the robot may traverse in one tick


class Metrics(NamedTuple):
    success: chex.Array  # () bool, reached the goal before the cutoff
    time_to_goal: chex.Array  # () simulated seconds (time of arrival, or the cutoff)
    path_length: chex.Array  # () distance travelled
    contacts: chex.Array  # () int32 ticks where the robot overlapped any obstacle
    waited: chex.Array  # () int32 ticks the robot did not move
    motion_checks: chex.Array  # () int32 checks made by the motion rule
    busy: chex.Array  # () int32 ticks the planner skipped, still paying for earlier work
    spent: chex.Array  # () float32 time units the planner spent (checks + priced scans)


class EpisodeState(NamedTuple):
    world: WorldState
    planner: Any  # the planner's own state pytree
    tick: chex.Array  # () int32
    done: chex.Array  # () bool
    metrics: Metrics
    debt: chex.Array  # () float32 units spent beyond past budgets, not yet paid back


class Observation(NamedTuple):
    """What :func:`observe` gives a tick: the stepped world and what the planner sees."""

    world: WorldState  # after this tick's world step
    boxes: chex.Array  # (K, 4) known obstacles (inflated by the robot), ``mask`` (K,) valid
    mask: chex.Array
    view: View  # the planner's view of them (jaxplan.validity)
    key: chex.Array  # the planner's key for this tick


class Motion(NamedTuple):
    """What :func:`move` did: the plan handed to the motion rule and the result."""

    plan: P.Path  # the planner's path, starting at the robot
    distance: chex.Array  # () the distance allowed this tick (0 without a plan)
    path: P.Path  # what is left of the plan after the move; points[0] is the robot
    moved: chex.Array  # () distance travelled
    checks: chex.Array  # () int32 motion-rule checks (not charged to the planner)


def view_of(wp: WorldParams, ws: WorldState) -> View:
    """The planner's view of the obstacles known in ``ws``."""
    boxes, mask = world.known_obstacles(wp, ws)
    return make_view(boxes, mask, wp.bounds)


def tick_keys(state: EpisodeState, key: chex.Array) -> tuple[chex.Array, chex.Array]:
    """The tick's world and planning keys: ``split(fold_in(key, tick))``."""
    k_world, k_plan = jax.random.split(jax.random.fold_in(key, state.tick))
    return k_world, k_plan


def observe(wp: WorldParams, state: EpisodeState, key: chex.Array,
            stepped: WorldState | None = None) -> Observation:
    """A tick's first phase: step the world (its key ``fold_in(key, tick)``), then the view.

    ``stepped``: the world already stepped with that key (:func:`run_lockstep` steps a whole
    batch's worlds at once, :func:`jaxplan.world.step_batch`)."""
    k_world, k_plan = tick_keys(state, key)
    ws = world.step(wp, state.world, k_world) if stepped is None else stepped
    boxes, mask = world.known_obstacles(wp, ws)
    return Observation(ws, boxes, mask, make_view(boxes, mask, wp.bounds), k_plan)


def move(cfg: EpisodeConfig, wp: WorldParams, robot: chex.Array, path: P.Path,
         has_plan: chex.Array, view: View) -> Motion:
    """A tick's last phase: the robot at ``robot (2,)`` follows ``path`` (when ``has_plan``)
    at its speed, entering only segments free in ``view`` (:func:`jaxplan.path.advance`)."""
    plan = P.Path(path.points.at[0].set(robot), path.length)  # plans start at the robot
    distance = jnp.where(has_plan, wp.robot_speed * wp.dt, 0.0)
    moved_path, moved, checks = P.advance(plan, view, distance, cfg.motion_segments)
    return Motion(plan, distance, moved_path, moved, checks)


def _hooked(hook: Hook | None, name: str, fn):
    return fn if hook is None else hook(name, fn)


def init(planner: Planner, wp: WorldParams, params: Any, key: chex.Array) -> EpisodeState:
    """Episode start for one trial. ``key`` is the trial's key (``fold_in(seed, trial)``)."""
    k_world, k_plan = jax.random.split(jax.random.fold_in(key, 0x5EED))
    ws = world.reset(k_world, wp)
    ps = planner.init(params, k_plan, ws.robot, wp.goal, view_of(wp, ws))
    z = jnp.zeros((), jnp.int32)
    f = jnp.zeros((), jnp.float32)
    metrics = Metrics(jnp.zeros((), bool), jnp.zeros((), wp.dt.dtype), jnp.zeros((), wp.dt.dtype),
                      z, z, z, z, f)
    return EpisodeState(ws, ps, z, jnp.zeros((), bool), metrics, f)


def budget(wp: WorldParams, params: Any) -> cost.Budget:
    """One tick's budget for a planner with these params (their cost fields)."""
    return cost.tick_budget(cost.of(params), wp.dt)


def plan_step(planner: Planner, params: Any, ps: Any, *, view, key: chex.Array,
              tick_budget: cost.Budget, debt: chex.Array, hook: Hook | None = None,
              price: chex.Array | float = 1.0):
    """The planner's step under the time model: ``(state, debt, busy, spent)``.

    A planner still in debt by a whole tick's budget skips the tick (busy); otherwise it steps
    with what the debt leaves of the budget, and what it spends beyond that becomes debt.
    ``price`` (:func:`jaxplan.cost.check_price`, ``()``) is what one check costs this tick:
    the planner sees the budget and the lookup price divided by it (it counts in checks), the
    debt and ``spent`` are in time units. At price 1 this is the unpriced model, bit for bit.
    With a ``hook``, the planner's stages run through it (``planner.stages``).
    """
    price = jnp.asarray(price, jnp.float32)
    w = tick_budget.nn_weight / price
    before = cost.units(planner.stats(ps).counters, w)
    busy = debt >= tick_budget.units
    allowed = tick_budget._replace(units=jnp.maximum(tick_budget.units - debt, 0.0) / price,
                                   nn_weight=w)
    # A select, not a cond: under vmap a cond whose branch holds the planners' compacted
    # stages (custom_vmap) fails to batch, and a vmapped cond runs both branches anyway.
    if hook is None or not planner.stages:
        stepped = planner.step(params, ps, view, key, allowed)
    else:
        stepped = run_stages(planner.stages, params, ps, view=view, key=key, budget=allowed,
                             hook=hook).state
    ps = jax.tree.map(lambda a, b: jnp.where(busy, a, b), ps, stepped)
    spent = price * (cost.units(planner.stats(ps).counters, w) - before)
    debt = jnp.where(busy, debt - tick_budget.units,
                     jnp.maximum(debt + spent - tick_budget.units, 0.0))
    return ps, debt, busy, spent


def tick(planner: Planner, cfg: EpisodeConfig, wp: WorldParams, *, params: Any,
         state: EpisodeState, key: chex.Array, hook: Hook | None = None,
         stepped: WorldState | None = None) -> EpisodeState:
    """One tick of Algorithm 1 for one trial; a finished trial is returned unchanged.

    ``hook`` (trace time) wraps the phases ``"observe"`` (:func:`observe`) and ``"move"``
    (:func:`move`) and each of the planner's stages (by their names). ``stepped``: this
    tick's world step, already made (see :func:`observe`)."""
    if stepped is None:
        obs = _hooked(hook, "observe", observe)(wp, state, key)
    else:
        obs = _hooked(hook, "observe", partial(observe, stepped=stepped))(wp, state, key)
    ws, view = obs.world, obs.view
    price = cost.check_price(wp.check_price_per_box, jnp.sum(obs.mask.astype(jnp.int32)))
    ps, debt, busy, spent = plan_step(planner, params, state.planner, view=view, key=obs.key,
                                      tick_budget=budget(wp, params), debt=state.debt, hook=hook,
                                      price=price)
    path, has_plan = planner.plan(ps)
    motion = _hooked(hook, "move", move)(cfg, wp, ws.robot, path, has_plan, view)
    moved_path, moved, motion_checks = motion.path, motion.moved, motion.checks
    robot = moved_path.points[0]
    ws = world.move_robot(wp, ws, robot)
    ps = jax.tree.map(lambda a, b: jnp.where(has_plan, a, b),
                      planner.moved(params, ps, moved_path), ps)
    boxes, mask = world.all_obstacles(wp, ws)
    contact = jnp.any(collision.point_in_boxes(robot, boxes, mask))
    arrived = jnp.max(jnp.abs(robot - wp.goal)) <= GOAL_TOLERANCE
    t = ws.time
    m = state.metrics
    metrics = Metrics(
        success=arrived,
        time_to_goal=t,
        path_length=m.path_length + moved,
        contacts=m.contacts + contact.astype(jnp.int32),
        waited=m.waited + (moved <= 0).astype(jnp.int32),
        motion_checks=m.motion_checks + motion_checks,
        busy=m.busy + busy.astype(jnp.int32),
        spent=m.spent + spent,
    )
    tick_ = state.tick + 1
    new = EpisodeState(ws, ps, tick_, arrived | (tick_ >= cfg.max_ticks), metrics, debt)
    return jax.tree.map(lambda a, b: jnp.where(state.done, a, b), state, new)


def run(planner: Planner, cfg: EpisodeConfig, wp: WorldParams, *, params: Any,
        state: EpisodeState, key: chex.Array, ticks: int) -> EpisodeState:
    """Up to ``ticks`` ticks (stops early when done): a chunk of one trial's episode."""
    def cond(c):
        s, i = c
        return ~s.done & (i < ticks)

    def body(c):
        s, i = c
        return tick(planner, cfg, wp, params=params, state=s, key=key), i + 1

    return jax.lax.while_loop(cond, body, (state, jnp.zeros((), jnp.int32)))[0]


def run_lockstep(planner: Planner, cfg: EpisodeConfig, wp: WorldParams, *, params: Any,
                 states: EpisodeState, keys: chex.Array, ticks: int, stop: chex.Array,
                 params_axis: int | None = None) -> EpisodeState:
    """Up to ``ticks`` ticks of a batch of trials (leading axis B), in lockstep.

    One batch-level loop over ticks (the whole batch's ``tick`` per iteration, vmapped):
    not a vmapped per-trial loop, which would select the whole carry once more per tick.
    It ends when every trial is done, after ``ticks`` ticks, or once ``stop`` (``()`` int32)
    more trials than at entry are done, so the caller can refill their slots. A finished
    trial is left unchanged by later ticks (:func:`tick`), so each trial's result is what
    :func:`run` gives it, whatever the batch, ``ticks`` or ``stop``. A batch of one runs
    :func:`run` unbatched (its conds then skip what the trial does not need).
    """
    b = keys.shape[0]
    if b == 1:
        one = (lambda x: x[0]) if params_axis == 0 else (lambda x: x)
        row = jax.tree.map(lambda x: x[0], (states, keys))
        out = run(planner, cfg, wp, params=jax.tree.map(one, params), state=row[0], key=row[1],
                  ticks=ticks)
        return jax.tree.map(lambda x: x[None], out)
    step = jax.vmap(lambda p, s, k, w: tick(planner, cfg, wp, params=p, state=s, key=k, stepped=w),
                    in_axes=(params_axis, 0, 0, 0))
    at_entry = jnp.sum(states.done.astype(jnp.int32))

    def cond(c):
        s, i = c
        done = s.done.astype(jnp.int32)
        return (jnp.min(done) == 0) & (i < ticks) & (jnp.sum(done) - at_entry < stop)

    def body(c):
        s, i = c
        # Every trial's world steps at once (the same as each trial's own step, bit for bit).
        k_world = jax.vmap(tick_keys)(s, keys)[0]
        return step(params, s, keys, world.step_batch(wp, s.world, k_world)), i + 1

    return jax.lax.while_loop(cond, body, (states, jnp.zeros((), jnp.int32)))[0]
