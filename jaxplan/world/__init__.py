"""The world model: moving obstacles, hidden obstacles, sensing (pure, vmappable)."""

from jaxplan.world.dynamics import (
    all_obstacles,
    known_obstacles,
    move_robot,
    mover_boxes,
    reset,
    sense,
    step,
)
from jaxplan.world.params import capacity_for, make_params
from jaxplan.world.types import Capacity, WorldParams, WorldState

__all__ = [
    "Capacity",
    "WorldParams",
    "WorldState",
    "all_obstacles",
    "capacity_for",
    "known_obstacles",
    "make_params",
    "move_robot",
    "mover_boxes",
    "reset",
    "sense",
    "step",
]
