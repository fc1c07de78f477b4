"""Harvest real repair problems from the multi-stage planner's episodes.

The episodes are the ones :mod:`jaxplan.experiment` runs (trial ``i`` keyed by
``fold_in(key(seed), i)``, :func:`jaxplan.episode.tick` unchanged, default planner parameters).
Each tick runs with a hook (:func:`jaxplan.episode.tick`'s ``hook``) that reads the known
obstacles off its ``observe`` phase and the segment to repair off the planner's ``check``
stage (:func:`jaxplan.planners.multistage.stages`): a tick whose path is blocked and whose
restart is not due is a tick where the local search runs, and its path (as the tick found
it), first collision and known obstacles are recorded.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxplan import episode, experiment, runtime, world
from jaxplan.planners import MultiStageConfig, make_multistage
from jaxplan.scenario import Scenario
from jaxplan.tuning.config import HarvestConfig
from jaxplan.tuning.types import RepairSet


class HarvestInfo(NamedTuple):
    """What the harvest measured (plain Python numbers)."""

    trials: int  # episodes run
    ticks: int  # ticks recorded per episode
    blocked_ticks: int  # ticks where the local search ran (before subsampling)
    problems: int  # problems kept
    restart_cost: float  # s: mean time from a (re)start of the RRT to its first path
    mean_rounds: float  # mean arc+mutate rounds per tick the budget allows, capped at K
    budget_rounds: float  # the same without the cap
    attempts: int  # K: the cap (HarvestConfig.attempts, or what the budget allows)
    robot_blocked: float  # fraction of problems whose first collision is the robot's segment
    boxes_dropped: int  # problems where boxes within reach did not fit the box capacity
    budget: int  # collision checks per tick
    dt: float  # seconds per tick
    speed: float  # robot speed, units / s
    restart_ticks: int  # restart_after / dt


def _recorder(scenario: Scenario, ticks: int):
    """A jitted, trial-vmapped episode of ``ticks`` ticks recording each tick's planner input."""
    planner = make_multistage(MultiStageConfig())
    cfg = experiment.episode_config(scenario)

    def one(wp, params, key):
        state = episode.init(planner, wp, params, key)

        def body(st, _):
            seen = {}

            def hook(name, fn):
                def wrapped(*a):
                    out = fn(*a)
                    if name == "observe":
                        seen["boxes"], seen["mask"] = out.boxes, out.mask
                    elif name == "check":  # Carry.aux: the blocked segment to repair, or -1
                        seen["first"] = out.aux
                    return out
                return wrapped

            new = episode.tick(planner, cfg, wp, params=params, state=st, key=key, hook=hook)
            ps, first = st.planner, seen["first"]
            rec = dict(points=ps.path.points, length=ps.path.length, first=first,
                       boxes=seen["boxes"], mask=seen["mask"], search=(first >= 0) & ~st.done,
                       waiting=~ps.has_path & ~st.done, restarts=ps.restarts)
            return new, rec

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
        if getattr(hc, name) is not None and getattr(hc, name) < 1:
            raise ValueError(f"harvest: {name} must be >= 1, got {getattr(hc, name)}")
    if hc.stride < 1 or hc.mover_capacity < 1 or not hc.horizon >= 0:
        raise ValueError(f"harvest: need stride >= 1, mover_capacity >= 1, horizon >= 0, got "
                         f"{hc.stride}, {hc.mover_capacity}, {hc.horizon}")
    dt = float(scenario.clock.dt)
    extra = hc.windows(dt) * hc.stride  # ticks recorded past the last harvested one
    planner, cfg, rec_fn = _recorder(scenario, hc.ticks + extra)
    wp = world.make_params(scenario)
    params = experiment.with_cost(planner.default_params(), hc.checks_per_second,
                                  hc.nn_weight)
    keys = runtime.trial_keys(seed, np.arange(hc.trials))
    rec = jax.device_get(rec_fn(wp, params, keys))  # arrays (T, ticks + extra, ...)
    restart_cost = _restart_cost(rec["waiting"][:, :hc.ticks], rec["restarts"][:, :hc.ticks],
                                 dt)
    where = np.argwhere(rec["search"][:, :hc.ticks])  # (n, 2) trial, tick
    if len(where) == 0:
        raise ValueError(f"harvest: no blocked tick in {hc.trials} episodes of {scenario.name}")
    pick = where[np.unique(np.linspace(0, len(where) - 1, min(hc.max_problems, len(where)))
                           .round().astype(int))]
    get = {k: rec[k][pick[:, 0], pick[:, 1]] for k in ("points", "length", "first", "boxes",
                                                        "mask")}
    boxes, mask, dropped = near_boxes(get["points"], get["first"], get["boxes"], mask=get["mask"],
                                      capacity=hc.box_capacity, reach=hc.reach)
    budget = int(round(float(episode.budget(wp, params).units)))
    allowed = allowed_rounds(get["length"], get["first"], budget, 10**6)
    k = hc.attempts or max(8, -(-int(allowed.max()) // 8) * 8)
    rounds = np.minimum(allowed, k).astype(np.int32)
    movers = mover_mask = None
    if extra:
        rows = wp.boxes.shape[0] + np.arange(wp.mover_mask.shape[0])  # the movers' rows
        frames = pick[:, 1, None] + hc.stride * np.arange(hc.windows(dt) + 1)  # (N, W + 1)
        track = rec["boxes"][pick[:, 0, None, None], frames[:, :, None], rows]  # (N, W+1, M, 4)
        movers, mover_mask = future_movers(
            get["points"], get["length"], get["first"], track=track,
            valid=np.broadcast_to(np.asarray(wp.mover_mask), track.shape[:1] + track.shape[2:3]),
            capacity=hc.mover_capacity, horizon=hc.horizon, window_s=hc.stride * dt,
            speed=float(scenario.robot.speed))
        movers, mover_mask = jnp.asarray(movers), jnp.asarray(mover_mask)
    data = RepairSet(points=jnp.asarray(get["points"]), length=jnp.asarray(get["length"]),
                     first=jnp.asarray(get["first"]), boxes=jnp.asarray(boxes),
                     mask=jnp.asarray(mask), rounds=jnp.asarray(rounds), bounds=wp.bounds,
                     movers=movers, mover_mask=mover_mask)
    info = HarvestInfo(
        trials=hc.trials, ticks=hc.ticks, blocked_ticks=len(where), problems=len(pick),
        restart_cost=restart_cost, mean_rounds=float(np.mean(rounds)),
        budget_rounds=float(np.mean(allowed)), attempts=k,
        robot_blocked=float(np.mean(get["first"] == 0)), boxes_dropped=dropped,
        budget=budget, dt=dt, speed=float(scenario.robot.speed),
        restart_ticks=max(1, int(round(float(params.restart_after) / dt))))
    return data, info


def round_cost(first: np.ndarray) -> np.ndarray:
    """Checks of one failed round: arc ~1.5, mutate ~1.5 (of 1-3 and 1-2), re-check first+1."""
    return 3 + np.asarray(first) + 1


def allowed_rounds(length: np.ndarray, first: np.ndarray, budget: int, cap: int) -> np.ndarray:
    """Rounds ``multistage.local_search`` runs before its budget test stops it (all failing).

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


def near_boxes(points, first, boxes, *, mask, capacity: int, reach: float):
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


def future_movers(points, length, first, *, track, valid, capacity: int, horizon: float,
                  window_s: float, speed: float):
    """The movers a repair meets before the robot has passed it.

    ``track (N, W + 1, M, 4)``: every mover's box at the blocked tick and every ``window_s``
    seconds after it (``valid (N, M)``: real movers). Keeps the ``capacity`` movers nearest
    the blocked segment at the blocked tick; window ``w`` is the box each sweeps from frame
    ``w`` to ``w + 1`` (the bounding box of the two: it covers the straight move between
    them). Window ``w`` counts while ``w window_s`` is below both ``horizon`` and the time the
    robot needs to reach the end of the repaired piece (the path's length up to point
    ``first + 1``, at ``speed``): after that the repair is behind the robot. Returns
    ``(boxes (N, W, capacity, 4), mask (N, W, capacity))``.
    """
    n, w1, m = track.shape[:3]
    w = w1 - 1
    out_b = np.zeros((n, w, capacity, 4), track.dtype)
    out_m = np.zeros((n, w, capacity), bool)
    seg = np.linalg.norm(np.diff(points, axis=1), axis=-1)  # (N, P - 1)
    for i in range(n):
        f = int(first[i])
        end = min(f + 1, int(length[i]) - 1)
        reach_s = float(seg[i, :end].sum()) / speed  # robot -> end of the repaired piece
        mid = 0.5 * (points[i, f] + points[i, min(f + 1, points.shape[1] - 1)])
        now = track[i, 0]  # (M, 4)
        centre = 0.5 * (now[:, :2] + now[:, 2:])
        dist = np.where(valid[i], np.hypot(*(centre - mid).T), np.inf)
        rows = np.argsort(dist, kind="stable")[:capacity]
        rows = rows[np.isfinite(dist[rows])]
        a, b = track[i, :-1][:, rows], track[i, 1:][:, rows]  # (W, k, 4)
        out_b[i, :, : len(rows)] = np.concatenate([np.minimum(a[..., :2], b[..., :2]),
                                                   np.maximum(a[..., 2:], b[..., 2:])], -1)
        live = np.arange(w) * window_s < min(horizon, reach_s)
        out_m[i, :, : len(rows)] = live[:, None]
    return out_b, out_m
