"""The interface every planner implements (multi-stage, DRRT, MP-RRT).

A planner is a bundle of pure functions over its own state pytree, written for one trial. Its
static configuration (capacities, modes) is a frozen, hashable dataclass fixed when the planner
is built; its tunable parameters (the vicinity, the restart delay) are a traced pytree passed to
every call, so changing them never recompiles and they can be differentiated.

Every tick the episode calls, in this order::

    state = planner.step(params, state, view, key, budget)   # plan within a cost.Budget
    path, has_plan = planner.plan(state)                     # what the robot should follow
    ...the episode moves the robot along the executable prefix of `path`...
    state = planner.moved(params, state, path_after_move)    # the robot's new position

``stats(state)`` returns the counters the experiment reports.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import chex

from jaxplan.path import Path
from jaxplan.validity import Counters, View


class PlannerStats(NamedTuple):
    counters: Counters  # collision checks and nearest-neighbour lookups charged to the planner
    restarts: chex.Array  # () int32, how often the planner started over from scratch
    validation: chex.Array  # () int32 of the checks, those spent validating what it had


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
