"""Batched Monte Carlo runs: N trials of a scenario x planner, run by :mod:`jaxplan.runtime`.

:func:`run_trials` builds the planner and its :class:`jaxplan.runtime.Runner`, splits the
trials as :func:`jaxplan.runtime.schedule` says (one-trial programs on every core by default,
vmapped batches of refilled slots where they were measured faster) and returns the records
(:data:`jaxplan.runtime.RECORD_FIELDS`) in trial order. Trial ``i`` draws every random number
from ``jax.random.fold_in(jax.random.key(seed), i)``, so its record does not depend on the
batch size, the chunking, the threads or which trials run beside it (one exception, in
README: RRT-EP/N's vmapped programs round some arithmetic differently, through XLA's fused
multiply-adds).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from jaxplan import episode, world
from jaxplan.planners import get_planner
from jaxplan.runtime import (
    Interrupted,
    Runner,
    batch_sizes,
    map_threads,
    schedule,
    trial_keys,
    trial_record,
)
from jaxplan.scenario import Scenario


def episode_config(scenario: Scenario) -> episode.EpisodeConfig:
    return episode.EpisodeConfig(max_ticks=scenario.max_ticks)


def with_cost(params, checks_per_second: float | None = None, nn_weight: float | None = None):
    """``params`` with the cost model's fields replaced where given (traced: no recompile)."""
    kw = {k: jnp.asarray(v, jnp.float32) for k, v in
          (("checks_per_second", checks_per_second), ("nn_weight", nn_weight)) if v is not None}
    return params._replace(**kw) if kw else params


def run_trials(scenario: Scenario, planner_name: str, trials: int, *, seed: int = 0,
               first_trial: int = 0, batch: int | None = None, chunk_ticks: int = 200,
               params=None, capacity: world.Capacity | None = None,
               checks_per_second: float | None = None, nn_weight: float | None = None,
               progress: Callable[[int, float], None] | None = None,
               runner: Runner | None = None, compact: bool = False,
               workers: int | None = None,
               devices: Sequence[jax.Device] | None = None) -> list[dict]:
    """Trial records (see :data:`RECORD_FIELDS`) of ``trials`` trials, in trial order.

    ``batch`` is how many trials one program runs at once (default :data:`DEFAULT_BATCH`).
    ``workers`` threads run them: with ``batch == 1`` one-trial programs in turn (default one
    thread per core), else one program of ``batch`` slots per thread, each over a contiguous
    share of the trials (default one thread; one program for all when sharded over devices).
    ``devices`` (default: every local device when there are several) spreads the work: a
    batch is sharded over them, one-trial programs go to them in turn. Results are identical
    for any batch size, worker count, chunking, compaction or device count (RRT-EP/N's
    vmapped batches excepted: see the module docstring).
    """
    planner = runner.planner if runner else get_planner(planner_name)
    runner = runner or Runner(planner, episode_config(scenario), chunk_ticks)
    wp = world.make_params(scenario, capacity)
    params = planner.default_params() if params is None else params
    params = with_cost(params, checks_per_second, nn_weight)
    ids = np.arange(first_trial, first_trial + trials)
    keys = trial_keys(seed, ids)
    if devices is None:
        local = jax.local_devices()
        devices = local if len(local) > 1 else None
    batch, groups, workers = schedule(trials, batch, workers, devices, planner.name)
    records: dict[int, dict] = {}
    lock = threading.Lock()

    def report(n, t):
        if progress is not None:
            with lock:
                progress(len(records), t)

    def one_group(rows, where=devices):
        runner.run(wp, params, keys[rows], ids[rows], progress=report, batch=batch, compact=compact,
                   out=records, devices=where)

    for size in batch_sizes(batch, groups):
        runner.warm(wp, params, size)  # compile once per size, before any thread starts
    def group(j):
        # One group (a streaming batch, maybe sharded) on every device; one-trial programs
        # on threads go to the devices in turn (trial i to device i mod D).
        one_group(groups[j], devices if workers == 1 or not devices
                  else [devices[j % len(devices)]])

    try:
        map_threads(group, len(groups), workers)
    except KeyboardInterrupt:
        raise Interrupted([trial_record(i, seed, records[int(i)]) for i in ids
                           if int(i) in records]) from None
    return [trial_record(i, seed, records[int(i)]) for i in ids]


