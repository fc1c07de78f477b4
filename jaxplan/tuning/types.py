"""Pytrees of the vicinity tuner: repair problems, the cost model, the tuning trace."""

from __future__ import annotations

from typing import NamedTuple

import chex


class RepairSet(NamedTuple):
    """``N`` repair problems harvested from the multi-stage planner's episodes (stacked).

    A problem is one tick at which the planner's local search runs: the path is blocked (its
    first collision counted from the robot is ``first``) and no restart is due. ``boxes`` are
    the known obstacles of that tick, inflated by the robot's half-size (the planner's
    :class:`jaxplan.validity.View`), restricted to the ``B`` nearest ones (see
    :func:`jaxplan.tuning.harvest.harvest`).
    """

    points: chex.Array  # (N, P, 2) the path, points[:, 0] the robot, padded with the goal
    length: chex.Array  # (N,) int32 valid points of each path
    first: chex.Array  # (N,) int32 first colliding segment (>= 0)
    boxes: chex.Array  # (N, B, 4) known obstacles near the block, inflated, padded
    mask: chex.Array  # (N, B) bool, False for padding rows
    rounds: chex.Array  # (N,) int32 arc+mutate rounds the tick's budget allows (<= K)
    bounds: chex.Array  # (2,) map width, height
    # The movers' future: per problem, ``W`` windows of ``stride`` ticks after the blocked
    # tick, each the box swept by each of the ``M`` nearest movers over that window (inflated
    # like ``boxes``); ``mover_mask`` is False for padding and for windows after the robot has
    # passed the repaired piece (or past the horizon). None: the movers are frozen (a repair
    # is final, the model before issue 16).
    movers: chex.Array | None = None  # (N, W, M, 4)
    mover_mask: chex.Array | None = None  # (N, W, M) bool


class CostModel(NamedTuple):
    """Constants of the relaxed cost (scalars; traced, so changing them never recompiles)."""

    temperature: chex.Array  # () world units: soft free = sigmoid(clearance / temperature)
    dt: chex.Array  # () seconds per tick: time a blocked robot loses per failed tick
    speed: chex.Array  # () robot speed, units / s: detour length -> time
    restart_cost: chex.Array  # () seconds lost to a restart beyond the blocked ticks


class Noise(NamedTuple):
    """Common random numbers of the local search, drawn once (the reparameterisation)."""

    arc: chex.Array  # (N, K, 2) U(-1, 1): [0] the arc's offset / vicinity, [1] < 0: x axis
    mutate: chex.Array  # (N, K, 2) U(-1, 1): the mutation's offset / vicinity (x, y)


class TuneTrace(NamedTuple):
    """The optimiser's trajectory, one row per step (step 0 = the initial value)."""

    vicinity: chex.Array  # (S + 1,) vicinity at each step
    objective: chex.Array  # (S + 1,) relaxed expected cost J(v), seconds per repair problem
    grad: chex.Array  # (S + 1,) dJ/dv at that vicinity, seconds per unit
