"""Closed-loop episodes (the paper's Algorithm 1): world step, planner step, robot move.

Time model: a tick is ``dt`` simulated seconds. In each tick the planner gets a compute budget
counted in collision checks, the same for every planner (default 4,500 checks per simulated
second, the rate the paper's tables imply: DRRT-noadv did 91,644 checks in 20.57 s); a planner
without an executable path leaves the robot waiting. The robot then moves at its speed along
the executable prefix of the planner's path: it checks each segment against the obstacles
known at that tick before entering it and never enters one that collides (these motion checks
are the same for every planner and are reported separately, not charged to the planner).

Everything here is written for one trial; :mod:`jaxplan.experiment` vmaps it.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp

from jaxplan import collision, world
from jaxplan import path as P
from jaxplan.planners.base import Planner
from jaxplan.validity import make_view
from jaxplan.world import WorldParams, WorldState

GOAL_TOLERANCE = 1e-3  # the robot has arrived when within this (max-norm) of the goal


@dataclasses.dataclass(frozen=True)
class EpisodeConfig:
    """Static episode settings (hashable)."""

    max_ticks: int = 6000  # cutoff / dt
    checks_per_second: float = 4500.0  # the planner's compute budget
    dt: float = 0.05
    motion_segments: int = 4  # path segments the robot may traverse in one tick

    @property
    def budget(self) -> int:
        return max(1, int(round(self.checks_per_second * self.dt)))


class Metrics(NamedTuple):
    success: chex.Array  # () bool, reached the goal before the cutoff
    time_to_goal: chex.Array  # () simulated seconds (time of arrival, or the cutoff)
    path_length: chex.Array  # () distance travelled
    contacts: chex.Array  # () int32 ticks where the robot overlapped any obstacle
    waited: chex.Array  # () int32 ticks the robot did not move
    motion_checks: chex.Array  # () int32 checks made by the motion rule


class EpisodeState(NamedTuple):
    world: WorldState
    planner: Any  # the planner's own state pytree
    tick: chex.Array  # () int32
    done: chex.Array  # () bool
    metrics: Metrics


def _view(wp: WorldParams, ws: WorldState):
    boxes, mask = world.known_obstacles(wp, ws)
    return make_view(boxes, mask, wp.bounds)


def init(planner: Planner, wp: WorldParams, params: Any, key: chex.Array) -> EpisodeState:
    """Episode start for one trial. ``key`` is the trial's key (``fold_in(seed, trial)``)."""
    k_world, k_plan = jax.random.split(jax.random.fold_in(key, 0x5EED))
    ws = world.reset(k_world, wp)
    ps = planner.init(params, k_plan, ws.robot, wp.goal, _view(wp, ws))
    z = jnp.zeros((), jnp.int32)
    metrics = Metrics(jnp.zeros((), bool), jnp.zeros((), wp.dt.dtype), jnp.zeros((), wp.dt.dtype),
                      z, z, z)
    return EpisodeState(ws, ps, z, jnp.zeros((), bool), metrics)


def tick(planner: Planner, cfg: EpisodeConfig, wp: WorldParams, params: Any,
         state: EpisodeState, key: chex.Array) -> EpisodeState:
    """One tick of Algorithm 1 for one trial; a finished trial is returned unchanged."""
    k = jax.random.fold_in(key, state.tick)
    k_world, k_plan = jax.random.split(k)
    ws = world.step(wp, state.world, k_world)
    view = _view(wp, ws)
    ps = planner.step(params, state.planner, view, k_plan, jnp.asarray(cfg.budget, jnp.int32))
    path, has_plan = planner.plan(ps)
    path = P.Path(path.points.at[0].set(ws.robot), path.length)  # plans start at the robot
    distance = jnp.where(has_plan, wp.robot_speed * wp.dt, 0.0)
    moved_path, moved, motion_checks = P.advance(path, view, distance, cfg.motion_segments)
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
    )
    tick_ = state.tick + 1
    new = EpisodeState(ws, ps, tick_, arrived | (tick_ >= cfg.max_ticks), metrics)
    return jax.tree.map(lambda a, b: jnp.where(state.done, a, b), state, new)


def run(planner: Planner, cfg: EpisodeConfig, wp: WorldParams, params: Any,
        state: EpisodeState, key: chex.Array, ticks: int) -> EpisodeState:
    """Up to ``ticks`` ticks (stops early when done): a chunk of one trial's episode."""
    def cond(c):
        s, i = c
        return ~s.done & (i < ticks)

    def body(c):
        s, i = c
        return tick(planner, cfg, wp, params, s, key), i + 1

    return jax.lax.while_loop(cond, body, (state, jnp.zeros((), jnp.int32)))[0]


def vmap_trials(fn, in_axes):
    """``jax.vmap(fn, in_axes)``, except that a batch of one trial runs ``fn`` unbatched.

    A vmapped ``lax.cond`` runs both branches and selects, even for one lane; unbatched, it
    runs only the branch taken (the replanning RRTs skip their prune that way). The batch
    size is read from the shapes at trace time (axis 0 of the first batched argument), so
    each batch size still compiles once; results are identical either way.
    """
    batched = jax.vmap(fn, in_axes=in_axes)

    def call(*args):
        sizes = [jax.tree.leaves(a)[0].shape[0] for a, ax in zip(args, in_axes, strict=True)
                 if ax is not None and jax.tree.leaves(a)]
        if not sizes or sizes[0] != 1:
            return batched(*args)
        one = [a if ax is None else jax.tree.map(lambda x: x[0], a)
               for a, ax in zip(args, in_axes, strict=True)]
        return jax.tree.map(lambda x: x[None], fn(*one))

    return call
