"""Scenario -> harvested repair problems -> tuned vicinity (what ``jaxplan tune-vicinity`` runs)."""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxplan import limits
from jaxplan.scenario import Scenario
from jaxplan.tuning.config import TuneConfig
from jaxplan.tuning.harvest import HarvestInfo, harvest
from jaxplan.tuning.relax import draw_noise
from jaxplan.tuning.tune import es_gradient, objective_at, tune_vicinity
from jaxplan.tuning.types import CostModel, RepairSet

NOISE_STREAM = 0x71C1  # fold_in tag of the local-search draws (distinct from the episodes')
ES_STREAM = 0xE5  # fold_in tag of the ES perturbations
MAX_HORIZON = limits.MAX_TUNE_HORIZON


def cost_model(info: HarvestInfo, temperature: float, dtype=jnp.float32) -> CostModel:
    """The cost constants: ``dt``, speed and restart cost as measured by the harvest."""
    f = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    return CostModel(f(temperature), f(info.dt), f(info.speed), f(info.restart_cost))


def check_config(cfg: TuneConfig) -> None:
    """``ValueError`` naming the first bad field of ``cfg``."""
    if cfg.steps < 0:
        raise ValueError(f"steps must be >= 0, got {cfg.steps}")
    if not cfg.lr > 0:
        raise ValueError(f"lr must be > 0, got {cfg.lr}")
    if not 0 < cfg.lo < cfg.hi:
        raise ValueError(f"need 0 < lo < hi, got lo {cfg.lo}, hi {cfg.hi}")
    if cfg.init is not None and not cfg.lo <= cfg.init <= cfg.hi:
        raise ValueError(f"init must lie in [{cfg.lo:g}, {cfg.hi:g}], got {cfg.init:g}")
    if not cfg.temperature >= 0:
        raise ValueError(f"temperature must be >= 0, got {cfg.temperature}")
    if any(not cfg.lo <= v <= cfg.hi for v in cfg.grid):
        raise ValueError(f"grid values must lie in [{cfg.lo:g}, {cfg.hi:g}], got {cfg.grid}")
    if cfg.es_pairs < 0 or not cfg.es_sigma > 0:
        raise ValueError(f"need es_pairs >= 0 and es_sigma > 0, got {cfg.es_pairs}, "
                         f"{cfg.es_sigma}")
    h = cfg.harvest
    for name in ("trials", "ticks", "max_problems", "attempts", "box_capacity", "stride",
                 "mover_capacity"):
        if getattr(h, name) is not None and getattr(h, name) < 1:
            raise ValueError(f"{name} must be >= 1, got {getattr(h, name)}")
    if not 0 <= h.horizon <= MAX_HORIZON:
        raise ValueError(f"horizon must lie in [0, {MAX_HORIZON:g}] s, got {h.horizon}")


def tune_scenario(scenario: Scenario, seed: int = 0, cfg: TuneConfig = TuneConfig(),
                  data: tuple[RepairSet, HarvestInfo] | None = None) -> dict:
    """Harvest ``scenario`` (seed ``seed``), tune the vicinity, return a JSON-able dict.

    Keys: ``trajectory`` (list of ``{step, vicinity, objective, grad}``), ``final`` (the last
    vicinity), ``init`` and ``starts`` (the coarse grid it was chosen from, if any), ``es``
    (ES estimate of the unrelaxed gradient at the final value and its standard error, or
    None), ``grid`` (``{vicinity, relaxed, grad, unrelaxed}`` per ``cfg.grid`` value; the
    unrelaxed J is the same cost with the hard free test), ``harvest`` (:class:`HarvestInfo`
    as a dict), ``config``, ``wall_s`` (harvest and tuning seconds), ``finite``. ``data``
    reuses an earlier harvest.
    """
    check_config(cfg)
    t0 = time.perf_counter()
    rs, info = data if data is not None else harvest(scenario, seed, cfg.harvest)
    t1 = time.perf_counter()
    model = cost_model(info, cfg.temperature, rs.points.dtype)
    key = jax.random.key(seed)
    noise = draw_noise(jax.random.fold_in(key, NOISE_STREAM), rs.points.shape[0],
                       info.attempts, rs.points.dtype)
    # The relaxed J is bumpy (a sample average over ~100 problems): unless told where to
    # start, Adam starts from the best of a coarse grid, evaluated with the --grid values in
    # one program.
    starts = [v for v in cfg.starts if cfg.lo <= v <= cfg.hi] or [float(np.sqrt(cfg.lo * cfg.hi))]
    if cfg.init is not None:
        starts = []
    probe = list(starts) + list(cfg.grid)
    j_soft = g_soft = j_hard = np.zeros(0)
    if probe:
        vs = jnp.asarray(probe, rs.points.dtype)
        j_soft, g_soft = jax.device_get(objective_at(vs, rs, noise, model, info.restart_ticks))
        if cfg.grid:
            hard = model._replace(temperature=jnp.zeros_like(model.temperature))
            j_hard = jax.device_get(objective_at(vs, rs, noise, hard, info.restart_ticks)[0])
    init = cfg.init if cfg.init is not None else float(starts[int(np.argmin(j_soft[:len(starts)]))])
    trace = tune_vicinity(rs, noise, model, restart_ticks=info.restart_ticks, steps=cfg.steps,
                          lr=cfg.lr, init=init,
                          lo=cfg.lo, hi=cfg.hi)
    trace = jax.device_get(trace)
    final = float(trace.vicinity[-1])
    es = None
    if cfg.es_pairs:
        est, err = es_gradient(jnp.asarray(final, rs.points.dtype), rs, noise, model=model,
                               restart_ticks=info.restart_ticks, key=jax.random.fold_in(key,
                                                                                        ES_STREAM),
                               pairs=cfg.es_pairs, sigma=cfg.es_sigma)
        es = dict(grad=float(est), stderr=float(err), pairs=cfg.es_pairs, sigma=cfg.es_sigma)
    n = len(starts)
    start_rows = [dict(vicinity=float(v), relaxed=float(j)) for v, j in zip(starts, j_soft[:n],
                                                                            strict=True)]
    grid = [dict(vicinity=float(v), relaxed=float(a), grad=float(g), unrelaxed=float(b))
            for v, a, g, b in zip(cfg.grid, j_soft[n:], g_soft[n:], j_hard[n:], strict=True)]
    t2 = time.perf_counter()
    rows = [dict(step=i, vicinity=float(v), objective=float(j), grad=float(g))
            for i, (v, j, g) in enumerate(zip(trace.vicinity, trace.objective, trace.grad,
                                              strict=True))]
    return dict(scenario=scenario.name, seed=seed, final=final, init=init, starts=start_rows,
                trajectory=rows, es=es, grid=grid,
                harvest=info._asdict(), config=dataclasses.asdict(cfg),
                wall_s=dict(harvest=t1 - t0, tune=t2 - t1, total=t2 - t0),
                finite=bool(np.all(np.isfinite(trace.objective))
                            and np.all(np.isfinite(trace.grad))))
