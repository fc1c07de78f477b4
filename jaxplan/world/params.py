"""Build the padded array form of a scenario."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from jaxplan.scenario import Scenario
from jaxplan.world.types import Capacity, WorldParams


def capacity_for(*scenarios: Scenario) -> Capacity:
    """The smallest capacity that fits every given scenario; at least one box row (a map
    without obstacles gets one padding row, masked out, so every kernel has a box axis)."""
    return Capacity(boxes=max(1, *(s.map.num_boxes + len(s.hidden) for s in scenarios)),
                    movers=max(s.movers.count for s in scenarios))


def make_params(s: Scenario, capacity: Capacity | None = None, dtype=jnp.float32
                ) -> WorldParams:
    """``s`` as :class:`WorldParams`, padded to ``capacity`` (default: exactly its own)."""
    cap = capacity or capacity_for(s)
    n_static, n_hidden = s.map.num_boxes, len(s.hidden)
    n = n_static + n_hidden
    if n > cap.boxes or s.movers.count > cap.movers:
        raise ValueError(f"scenario {s.name} needs {n} boxes and {s.movers.count} movers, "
                         f"capacity is {cap.boxes} and {cap.movers}")
    boxes = np.zeros((cap.boxes, 4))
    boxes[:n] = np.concatenate([s.map.boxes, s.hidden]).reshape(-1, 4)
    mask = np.arange(cap.boxes) < n
    hidden = mask & ((np.arange(cap.boxes) >= n_static) | s.sensing.unknown)
    m = s.movers
    f = lambda v: jnp.asarray(v, dtype)  # noqa: E731
    return WorldParams(
        boxes=f(boxes), box_mask=jnp.asarray(mask), box_hidden=jnp.asarray(hidden),
        bounds=f([s.map.width, s.map.height]), start=f(s.start), goal=f(s.goal),
        robot_half=f(s.robot.size / 2),
        plan_margin=f(0.0 if s.robot.shape == "point" else s.robot.size / 2),
        robot_speed=f(s.robot.speed), dt=f(s.clock.dt),
        sensing_radius=f(s.sensing.radius),
        mover_mask=jnp.asarray(np.arange(cap.movers) < m.count),
        mover_half=f(m.size / 2),
        mover_speed_range=f([m.speed_min * s.robot.speed, m.speed_max * s.robot.speed]),
        turn_rate=f(1.0 / m.turn_interval if m.model == "random-turns" else 0.0),
        heading_noise=f(m.heading_noise if m.model == "brownian" else 0.0),
        check_price_per_box=f(s.check_price_per_box),
    )
