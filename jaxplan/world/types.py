"""World state and parameters (pytrees, vmappable over trials)."""

from __future__ import annotations

from typing import NamedTuple

import chex


class Capacity(NamedTuple):
    """Static array sizes shared by scenarios so one compiled program serves them all."""

    boxes: int  # static + hidden obstacle rows
    movers: int  # moving obstacle rows


class WorldParams(NamedTuple):
    """A scenario in array form (traced: changing it never recompiles).

    Obstacles are stored raw (not inflated); :func:`jaxplan.world.known_obstacles` returns them
    inflated by ``plan_margin`` (the robot's half-size for a square robot, 0 for the paper's
    point robot), so planners always plan for a point.
    """

    boxes: chex.Array  # (B, 4) static obstacles [xmin, ymin, xmax, ymax], padded
    box_mask: chex.Array  # (B,) bool, False for padding
    box_hidden: chex.Array  # (B,) bool, True where unknown until sensed
    bounds: chex.Array  # (2,) map width, height
    start: chex.Array  # (2,) robot start
    goal: chex.Array  # (2,) goal
    robot_half: chex.Array  # () half the robot's side (contacts are measured with the square)
    plan_margin: chex.Array  # () planner's obstacle inflation: 0 for a point robot, else half
    robot_speed: chex.Array  # () units / s
    dt: chex.Array  # () seconds per tick
    sensing_radius: chex.Array  # ()
    mover_mask: chex.Array  # (M,) bool, False for padding
    mover_half: chex.Array  # () half a mover's side
    mover_speed_range: chex.Array  # (2,) units / s
    turn_rate: chex.Array  # () random-turns: new headings per second (0 disables)
    heading_noise: chex.Array  # () brownian: rad / sqrt(s) (0 disables)
    # () the cost model's beta (jaxplan.cost.check_price): a check costs 1 + beta x (known
    # obstacles) time units; 0 (the default) prices every check at 1 unit
    check_price_per_box: chex.Array


class WorldState(NamedTuple):
    """Everything that changes as the world runs."""

    time: chex.Array  # () simulated seconds
    robot: chex.Array  # (2,) robot centre
    mover_pos: chex.Array  # (M, 2) mover centres
    mover_heading: chex.Array  # (M,) radians
    mover_speed: chex.Array  # (M,) units / s
    sensed: chex.Array  # (B,) bool, hidden obstacles seen so far (stay known)
