"""The interface every planner implements (multi-stage, DRRT, MP-RRT).

A planner is a bundle of pure functions over its own state pytree, written for one trial. Its
static configuration (capacities, modes) is a frozen, hashable dataclass fixed when the planner
is built; its tunable parameters (the vicinity, the restart delay) are a traced pytree passed to
every call, so changing them never recompiles and they can be differentiated.

Every tick the episode calls, in this order::

    state = planner.step(params, state, view, key, budget)   # plan within a cost.Budget
                                                             # (its named stages, in order)
    path, has_plan = planner.plan(state)                     # what the robot should follow
    ...the episode moves the robot along the executable prefix of `path`...
    state = planner.moved(params, state, path_after_move)    # the robot's new position

``stats(state)`` returns the counters the experiment reports.

A planner's ``step`` is the composition of its ``stages`` (:func:`run_stages`): named,
pure functions ``(carry, tick) -> carry`` that pass a :class:`Carry` (the planner's state,
the time units spent so far this tick and what a stage hands to later ones) and read the
tick's inputs (:class:`Tick`). Tools see a tick stage by stage through a *hook*
(``hook(name, fn) -> fn``, called at trace time: it may record a stage's inputs and
outputs or mark where its geometry runs) or by running a prefix of the stages
(``scripts/bench.py profile``), without reaching into a planner's private functions.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import chex
import jax.numpy as jnp

from jaxplan.path import Path
from jaxplan.validity import Counters, View


class PlannerStats(NamedTuple):
    counters: Counters  # collision checks and nearest-neighbour lookups charged to the planner
    restarts: chex.Array  # () int32, how often the planner started over from scratch
    validation: chex.Array  # () int32 of the checks, those spent validating what it had


class Tick(NamedTuple):
    """What every stage of one planner tick reads."""

    params: Any  # the planner's traced parameters
    view: View  # the known obstacles this tick
    key: chex.Array  # the tick's planning key (stages split it as they need)
    budget: Any  # cost.Budget: what this tick may spend (units, lookup price, dt)


class Carry(NamedTuple):
    """What flows from stage to stage within one tick."""

    state: Any  # the planner's state pytree
    used: chex.Array  # () float32 time units spent so far this tick (or int32 checks)
    aux: Any = None  # what a stage hands to later stages (planner-specific pytree)


class Stage(NamedTuple):
    """A named part of a planner's tick."""

    name: str
    run: Callable[[Carry, Tick], Carry]


Hook = Callable[[str, Callable], Callable]
"""``hook(name, fn) -> fn``: what to run in place of a stage (or episode phase) ``fn``."""


def run_stages(stages: Sequence[Stage], params: Any, state: Any, *, view: View, key: chex.Array,
               budget: Any, hook: Hook | None = None) -> Carry:
    """The stages in order from ``Carry(state, 0)``; each through ``hook`` if given."""
    carry = Carry(state, jnp.zeros((), jnp.float32))
    tick = Tick(params, view, key, budget)
    for stage in stages:
        fn = stage.run if hook is None else hook(stage.name, stage.run)
        carry = fn(carry, tick)
    return carry


def step_of(stages: Sequence[Stage]) -> Callable:
    """``step(params, state, view, key, budget) -> state``: the stages composed."""
    stages = tuple(stages)

    def step(params, state, view, key, budget):
        return run_stages(stages, params, state, view=view, key=key, budget=budget).state

    return step


class Planner(NamedTuple):
    name: str
    init: Callable[[Any, chex.Array, chex.Array, chex.Array, View], Any]
    """``(params, key, robot (2,), goal (2,), view) -> state``"""
    step: Callable[[Any, Any, View, chex.Array, chex.Array], Any]
    """``(params, state, view, key, budget) -> state``: one tick of planning within
    ``budget`` (:class:`jaxplan.cost.Budget`: time units, the lookup price, ``dt``)."""
    plan: Callable[[Any], tuple[Path, chex.Array]]
    """``state -> (path, has_plan)``: the path to follow from the robot's position."""
    moved: Callable[[Any, Any, Path], Any]
    """``(params, state, path) -> state``: the robot moved; ``path.points[0]`` is where."""
    stats: Callable[[Any], PlannerStats]
    default_params: Callable[[], Any]
    """Fresh default parameters (a pytree of arrays)."""
    visual: Callable[[Any], dict]
    """``state -> dict`` of arrays to draw: ``trees``, a list of ``(nodes, parent, count)``."""
    stages: tuple[Stage, ...] = ()
    """The tick as named stages: ``step`` is :func:`step_of` ``(stages)``."""
