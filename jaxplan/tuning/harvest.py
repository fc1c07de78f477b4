"""Harvest real repair problems from the multi-stage planner's episodes.

The episodes are the ones :mod:`jaxplan.experiment` runs (trial ``i`` keyed by
``fold_in(key(seed), i)``, :func:`jaxplan.episode.tick` unchanged, default planner parameters).
Before every tick the world step of that tick is replayed with the tick's own key to get the
planner's :class:`~jaxplan.validity.View`, and the planner's blocked check is repeated: a tick
whose path is blocked and whose restart is not due is a tick where the local search runs, and
its path, first collision and known obstacles are recorded.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxplan import episode, experiment, world
from jaxplan import path as P
from jaxplan.planners import MultiStageConfig, make_multistage
from jaxplan.scenario import Scenario
from jaxplan.tuning.types import RepairSet
from jaxplan.validity import make_view


class HarvestInfo(NamedTuple):
    """What the harvest measured (plain Python numbers)."""

    trials: int  # episodes run
    ticks: int  # ticks recorded per episode
    blocked_ticks: int  # ticks where the local search ran (before subsampling)
    problems: int  # problems kept
    restart_cost: float  # s: mean time from a (re)start of the RRT to its first path
    mean_rounds: float  # mean arc+mutate rounds per tick the budget allows
    robot_blocked: float  # fraction of problems whose first collision is the robot's segment
    boxes_dropped: int  # problems where boxes within reach did not fit the box capacity
    budget: int  # collision checks per tick
    dt: float  # seconds per tick
    speed: float  # robot speed, units / s
    restart_ticks: int  # restart_after / dt


@dataclasses.dataclass(frozen=True)
class HarvestConfig:
    trials: int = 16  # episodes (trial ids 0 .. trials-1)
    ticks: int = 200  # ticks recorded per episode (10 s at dt 0.05)
    max_problems: int = 96  # N: problems kept (evenly spaced over all blocked ticks)
    attempts: int = 32  # K: cap on rounds per tick (the budget allows ~40 on office)
    box_capacity: int = 32  # B: nearest known boxes kept per problem
    reach: float = 160.0  # boxes within this of the blocked segment's neighbourhood are kept


def _recorder(scenario: Scenario, ticks: int):
    planner = make_multistage(MultiStageConfig())
    cfg = experiment.episode_config(scenario)

    def one(wp, params, key):
        state = episode.init(planner, wp, params, key)

        def body(st, _):
            k_world, _ = jax.random.split(jax.random.fold_in(key, st.tick))  # as episode.tick
            ws = world.step(wp, st.world, k_world)
            boxes, mask = world.known_obstacles(wp, ws)
            ps = st.planner
            idx, obstacle, _ = P.first_collision(ps.path, make_view(boxes, mask, wp.bounds))
            blocked = ps.has_path & (idx >= 0) & ~st.done
            same = blocked & (obstacle == ps.blocked_by)
            due = same & (ps.blocked_for + wp.dt >= params.restart_after - 1e-6)
            rec = dict(points=ps.path.points, length=ps.path.length, first=idx, boxes=boxes,
                       mask=mask, search=blocked & ~due, waiting=~ps.has_path & ~st.done,
                       restarts=ps.restarts)
            return episode.tick(planner, cfg, wp, params, st, key), rec

        return jax.lax.scan(body, state, None, length=ticks)[1]

    return planner, cfg, jax.jit(jax.vmap(one, in_axes=(None, None, 0)))


def harvest(scenario: Scenario, seed: int = 0, hc: HarvestConfig = HarvestConfig()
            ) -> tuple[RepairSet, HarvestInfo]:
    """Repair problems of ``hc.trials`` episodes of ``scenario`` (seed ``seed``).

    Returns a :class:`RepairSet` of ``N <= hc.max_problems`` problems (``P`` the planner's path
    capacity, ``B = hc.box_capacity``) and what was measured on the way (:class:`HarvestInfo`).
    Raises ``ValueError`` when no episode ever blocked.
    """
    for name in ("trials", "ticks", "max_problems", "attempts", "box_capacity"):
        if getattr(hc, name) < 1:
            raise ValueError(f"harvest: {name} must be >= 1, got {getattr(hc, name)}")
    planner, cfg, rec_fn = _recorder(scenario, hc.ticks)
    wp = world.make_params(scenario)
    params = planner.default_params()
    keys = experiment.trial_keys(seed, np.arange(hc.trials))
    rec = jax.device_get(rec_fn(wp, params, keys))  # arrays (T, ticks, ...)
    dt = float(scenario.clock.dt)
    restart_cost = _restart_cost(rec["waiting"], rec["restarts"], dt)
    where = np.argwhere(rec["search"])  # (n, 2) trial, tick
    if len(where) == 0:
        raise ValueError(f"harvest: no blocked tick in {hc.trials} episodes of {scenario.name}")
    pick = where[np.unique(np.linspace(0, len(where) - 1, min(hc.max_problems, len(where)))
                           .round().astype(int))]
    get = {k: rec[k][pick[:, 0], pick[:, 1]] for k in ("points", "length", "first", "boxes",
                                                        "mask")}
    boxes, mask, dropped = _near_boxes(get["points"], get["first"], get["boxes"], get["mask"],
                                       hc.box_capacity, hc.reach)
    budget = int(round(float(episode.budget(wp, params).units)))
    rounds = _rounds(get["length"], get["first"], budget, hc.attempts)
    data = RepairSet(points=jnp.asarray(get["points"]), length=jnp.asarray(get["length"]),
                     first=jnp.asarray(get["first"]), boxes=jnp.asarray(boxes),
                     mask=jnp.asarray(mask), rounds=jnp.asarray(rounds), bounds=wp.bounds)
    info = HarvestInfo(
        trials=hc.trials, ticks=hc.ticks, blocked_ticks=len(where), problems=len(pick),
        restart_cost=restart_cost, mean_rounds=float(np.mean(rounds)),
        robot_blocked=float(np.mean(get["first"] == 0)), boxes_dropped=dropped,
        budget=budget, dt=dt, speed=float(scenario.robot.speed),
        restart_ticks=max(1, int(round(float(params.restart_after) / dt))))
    return data, info


def round_cost(first: np.ndarray) -> np.ndarray:
    """Checks of one failed round: arc ~1.5, mutate ~1.5 (of 1-3 and 1-2), re-check first+1."""
    return 3 + np.asarray(first) + 1


def _rounds(length: np.ndarray, first: np.ndarray, budget: int, cap: int) -> np.ndarray:
    """Rounds ``multistage._local_search`` runs before its budget test stops it (all failing).

    A round starts while ``used + 5 + 2 (length + 2) <= budget``; ``used`` starts at the
    blocked check (``first + 1``) and grows by :func:`round_cost` per failed round.
    """
    room = budget - (first + 1) - (5 + 2 * (length + 2))
    n = np.where(room >= 0, room // round_cost(first) + 1, 0)
    return np.clip(n, 0, cap).astype(np.int32)


def _restart_cost(waiting: np.ndarray, restarts: np.ndarray, dt: float) -> float:
    """Mean seconds without a path per (re)start of the RRT (the first start included)."""
    starts = 1 + restarts.max(axis=1)  # (T,)
    return float(waiting.sum() * dt / starts.sum())


def _near_boxes(points, first, boxes, mask, capacity: int, reach: float):
    """Per problem, the ``capacity`` known boxes nearest the blocked segment's neighbourhood.

    The neighbourhood is the bounding box of points ``first - 1 .. first + 2`` (every point an
    arc or a mutation on segment ``first`` touches) grown by ``reach`` (the largest offset the
    tuner may try, times sqrt 2); boxes outside it cannot meet a new segment. Returns
    ``(boxes (N, B, 4), mask (N, B), dropped)``, ``dropped`` counting problems with more
    boxes in reach than ``capacity`` (the farthest are left out).
    """
    n, p = points.shape[:2]
    out_b = np.zeros((n, capacity, 4), boxes.dtype)
    out_m = np.zeros((n, capacity), bool)
    dropped = 0
    for i in range(n):
        f = int(first[i])
        local = points[i, max(f - 1, 0): min(f + 3, p)]
        lo, hi = local.min(axis=0) - reach, local.max(axis=0) + reach
        b = boxes[i]
        near = mask[i] & (b[:, 0] <= hi[0]) & (b[:, 2] >= lo[0]) & (b[:, 1] <= hi[1]) \
            & (b[:, 3] >= lo[1])
        rows = np.nonzero(near)[0]
        mid = 0.5 * (points[i, f] + points[i, min(f + 1, p - 1)])
        centre = 0.5 * (b[rows, :2] + b[rows, 2:])
        gap = np.maximum(np.abs(centre - mid) - 0.5 * (b[rows, 2:] - b[rows, :2]), 0.0)
        rows = rows[np.argsort(np.hypot(gap[:, 0], gap[:, 1]), kind="stable")]
        dropped += len(rows) > capacity
        rows = rows[:capacity]
        out_b[i, : len(rows)] = b[rows]
        out_m[i, : len(rows)] = True
    return out_b, out_m, dropped
