"""Batched Monte Carlo runs: N trials of a scenario x planner, vmapped, chunked, retired.

Trial ``i`` draws every random number from ``jax.random.fold_in(jax.random.key(seed), i)``, so
its record does not depend on the batch size, the chunking or which trials run beside it.

A batch runs in lockstep (:func:`jaxplan.episode.run_lockstep`: one loop over ticks for the
whole batch), in a fixed number of slots. A failed trial runs to the cutoff (6,000 ticks),
so the loop leaves its program every ``chunk_ticks`` ticks and as soon as 1/8 of the slots
are free while trials are pending; the finished trials are retired and their slots refilled
with pending trials (same compiled program). When nothing is pending and at most half the
slots are live, the survivors may be compacted into a batch of the next power of two (off by
default: each new size costs a compilation of ~15 s).

The default (:func:`schedule`) is one trial per program with one worker thread per core (XLA
releases the GIL while a program runs): no compilation per batch size, and a ``cond`` skips
what a trial does not need. Only the multi-stage planner runs faster per episode in vmapped
batches (:data:`BATCHED`, from docs/benchmarks.md), and only enough so for thousands of
trials to pay for the batch's longer compile; the other planners run slower per trial in a
batch, whose loops run to their slowest lane and whose conds run both branches. So nobody
needs ``batch`` or ``workers`` to be fast.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable, Sequence
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from jaxplan import episode, world
from jaxplan.planners import get_planner
from jaxplan.planners.base import Planner
from jaxplan.scenario import Scenario
from jaxplan.threads import default_workers, map_threads

# Trials run at once per program: one, with one worker thread per core (see the module
# docstring for when vmapped batches are faster).
DEFAULT_BATCH = 1
# Planners whose vmapped batches beat one-trial programs on every core, per episode, on a CPU:
# ``(slots per thread, from how many trials)``. docs/benchmarks.md (2 cores, office-dynamic,
# 64 trials): multistage 4.5 ms per episode as 2 threads x 32 refilled slots against 6.7 ms
# by one-trial programs (one at a time 13.7), but its 32-slot program compiles in 12.0 s
# against 5.9 s, so a batch pays off from ~6.1 s / 2.2 ms = 2,800 trials (with an empty
# compilation cache). The other planners run 0.4-0.8x as fast per episode in batches.
BATCHED = {"multistage": (32, 3000)}
# A batch leaves its program to refill slots once 1/REFILL_FRACTION of them are free (while
# trials are pending); NO_STOP: run until every slot is done or the chunk ends.
REFILL_FRACTION = 8
NO_STOP = 2 ** 30
RECORD_FIELDS = ("trial", "seed", "success", "time_s", "collision_checks", "nn_lookups",
                 "contacts", "path_length", "restarts", "waited_ticks", "motion_checks",
                 # the cost breakdown (jaxplan.cost): nodes scanned by the lookups, the checks
                 # spent validating, the time units spent in all, ticks the planner was busy
                 "nn_scanned", "validation_checks", "cost_units", "busy_ticks")
# Written after RECORD_FIELDS in every new record, not required of records read back (files
# written before they existed stay valid): clearance evaluations (the gradient navigator's,
# priced by jaxplan.cost; 0 for every other planner) and gap queries (RRT-EP/N's clearance term,
# priced by jaxplan.cost; 0 for every other planner).
EXTRA_FIELDS = ("clearance_evals", "gap_queries")


def trial_keys(seed: int, trials) -> jax.Array:
    """Keys of the given trial indices: ``fold_in(key(seed), i)``."""
    base = jax.random.key(seed)
    return jax.vmap(lambda i: jax.random.fold_in(base, i))(jnp.asarray(trials, jnp.uint32))


@dataclasses.dataclass
class Runner:
    """Compiled batched episode functions for one planner and episode configuration."""

    planner: Planner
    cfg: episode.EpisodeConfig
    chunk_ticks: int = 200
    # True: ``params`` passed to :meth:`run` carry a leading axis, one row per trial (in the
    # order of ``keys``), and every slot runs with its own row: a parameter sweep is one
    # vmapped program over (value, trial) pairs. False: one ``params`` for every trial.
    per_slot_params: bool = False
    # A batch leaves its program to refill slots once 1/refill_fraction of them are free.
    refill_fraction: int = REFILL_FRACTION

    def __post_init__(self):
        p, cfg, n = self.planner, self.cfg, self.chunk_ticks
        self._warmed: set[int] = set()
        self._meshes: dict = {}
        pa = 0 if self.per_slot_params else None
        # vmap_trials: a batch of one runs unbatched, so the planners' conds skip work.
        self._init_fn = episode.vmap_trials(partial(episode.init, p), in_axes=(None, pa, 0))
        self._run_fn = partial(_lockstep, p, cfg, n, pa)
        self._init = jax.jit(self._init_fn)
        self._run = jax.jit(self._run_fn)
        # Every slot's record fields at once (fixed shapes: no compile per number of rows).
        self._summary = jax.jit(jax.vmap(partial(_summary, p)))

    def warm(self, wp: world.WorldParams, params, batch: int) -> float:
        """Compile the programs for ``batch`` slots (no ticks are run); returns seconds.

        Only the first call per batch size does anything (later calls return 0)."""
        if batch in self._warmed:
            return 0.0
        self._warmed.add(batch)
        t = time.perf_counter()
        keys = trial_keys(0, np.arange(batch))
        if self.per_slot_params:  # any rows will do: nothing runs
            params = take_rows(params, np.zeros(batch, int))
        state = self._init(wp, params, keys)
        state = state._replace(done=jnp.ones_like(state.done))  # every slot finished: no work
        jax.block_until_ready(self._run(wp, params, state, keys, jnp.int32(NO_STOP)))
        return time.perf_counter() - t

    def _per_device(self, mesh):
        """``init`` and ``run`` with the slots split over ``mesh``'s devices: every device runs
        the vmapped program on its own slice (``shard_map``: no cross-device partitioning of
        the episode's loops, and a slice's loop stops when its own trials are done)."""
        if mesh not in self._meshes:
            P = jax.sharding.PartitionSpec
            t = P("trials")
            pp = t if self.per_slot_params else P()
            self._meshes[mesh] = tuple(
                jax.jit(jax.shard_map(f, mesh=mesh, in_specs=specs, out_specs=t,
                                      check_vma=False))
                for f, specs in ((self._init_fn, (P(), pp, t)),
                                 (self._run_fn, (P(), pp, t, t, P()))))
        return self._meshes[mesh]

    def run(self, wp: world.WorldParams, params, keys: jax.Array, trial_ids: np.ndarray,
            progress: Callable[[int, float], None] | None = None, batch: int | None = None,
            compact: bool = True, out: dict[int, dict] | None = None,
            devices: Sequence[jax.Device] | None = None) -> dict[int, dict]:
        """Run the trials with these keys to completion; returns raw per-trial results.

        At most ``batch`` trials run at once, in slots: a slot whose trial finished takes the
        next pending trial (same compiled program). Once nothing is pending and at most half
        the slots are live, ``compact`` moves the survivors into a smaller power-of-two batch.
        Results are added to ``out`` (if given) as trials finish, so an interrupted run keeps
        what it finished. ``devices``: run on these devices, the slots sharded over them
        (``jax.sharding``, when the slot count divides evenly; compaction is then off).
        With ``per_slot_params``, ``params`` has one row per trial (in the order of ``keys``).
        """
        ids_all = np.asarray(trial_ids)
        n = len(ids_all)
        size = min(batch or n, n)
        slot_ids = ids_all[:size].copy()
        slot_pos = np.arange(size)  # positions in keys / trial_ids / params rows
        placement = _placement(devices, size)
        init, run = self._init, self._run
        if placement is not None and len(placement.device_set) > 1:
            compact = False
            init, run = self._per_device(placement.mesh)
        slot_keys = keys[:size] if placement is None else jax.device_put(keys[:size], placement)
        every = params
        params = take_rows(every, slot_pos) if self.per_slot_params else every
        pending = list(range(size, n))
        refill_at = max(1, size // self.refill_fraction)
        state = init(wp, params, slot_keys)
        out = {} if out is None else out
        live = np.ones(size, bool)
        while live.any():
            # Leave the program once a slice of the slots is free while trials are pending
            # (to refill them), or, compacting, once at most half the slots are live.
            if pending:
                stop = min(refill_at, len(pending))
            elif compact:
                stop = max(1, int(live.sum()) - len(live) // 2)
            else:
                stop = NO_STOP
            state = run(wp, params, state, slot_keys, jnp.int32(stop))
            done = np.asarray(state.done)
            newly = done & live
            if newly.any():
                got = jax.device_get(self._summary(state))
                for r in np.nonzero(newly)[0]:
                    out[int(slot_ids[r])] = {k: v[r] for k, v in got.items()}
                live &= ~done
            if progress is not None:
                progress(len(out), float(np.max(np.asarray(state.world.time))))
            free = np.nonzero(~live)[0][: len(pending)]
            if len(free):
                take, pending = pending[: len(free)], pending[len(free):]
                slot_ids[free] = ids_all[take]
                slot_pos[free] = take
                slot_keys = take_rows(keys, slot_pos)  # a fixed-size gather: one compile
                if placement is not None:
                    slot_keys = jax.device_put(slot_keys, placement)
                if self.per_slot_params:
                    params = take_rows(every, slot_pos)
                fresh = init(wp, params, slot_keys)
                refill = np.zeros(size, bool)
                refill[free] = True
                state = _where_rows(jnp.asarray(refill), fresh, state)
                live |= refill
            n_live = int(live.sum())
            if compact and not pending and 0 < n_live <= len(live) // 2:
                new_size = 1 << (n_live - 1).bit_length()
                rows = np.nonzero(live)[0]
                pad = np.nonzero(~live)[0][: new_size - n_live]  # finished rows: no-ops
                take = np.concatenate([rows, pad])
                state = jax.tree.map(lambda a, take=take: a[take], state)
                slot_keys, slot_ids, slot_pos = slot_keys[take], slot_ids[take], slot_pos[take]
                if self.per_slot_params:
                    params = take_rows(every, slot_pos)
                live = np.concatenate([np.ones(n_live, bool), np.zeros(len(pad), bool)])
        return out


def _lockstep(planner, cfg, ticks, params_axis, wp, params, states, keys, stop):
    return episode.run_lockstep(planner, cfg, wp, params, states, keys, ticks, stop,
                                params_axis)


def _placement(devices, size: int):
    """The sharding of ``size`` slots over ``devices``: all of them when ``size`` divides
    evenly (the slot axis split over a one-axis mesh), else the first one; None for none."""
    if not devices:
        return None
    devices = list(devices)
    if len(devices) > 1 and size % len(devices) == 0:
        mesh = jax.sharding.Mesh(np.array(devices), ("trials",))
        return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("trials"))
    return jax.sharding.SingleDeviceSharding(devices[0])


def take_rows(tree, rows: np.ndarray):
    """Rows ``rows`` of every leaf of a batched pytree."""
    return jax.tree.map(lambda a: jnp.asarray(a)[rows], tree)


def _where_rows(rows: jax.Array, a, b):
    """Per-row select between two batched pytrees."""
    def sel(x, y):
        return jnp.where(rows.reshape(rows.shape + (1,) * (x.ndim - 1)), x, y)
    return jax.tree.map(sel, a, b)


def _summary(planner: Planner, state: episode.EpisodeState) -> dict:
    """One trial's record fields (scalars) from its episode state."""
    m, s = state.metrics, planner.stats(state.planner)
    return dict(success=m.success, time_s=m.time_to_goal, path_length=m.path_length,
                contacts=m.contacts, waited_ticks=m.waited, motion_checks=m.motion_checks,
                collision_checks=s.counters.checks, nn_lookups=s.counters.nn,
                nn_scanned=s.counters.scanned, validation_checks=s.validation,
                cost_units=m.spent, busy_ticks=m.busy, restarts=s.restarts,
                clearance_evals=s.counters.clearance, gap_queries=s.counters.gap)


def episode_config(scenario: Scenario) -> episode.EpisodeConfig:
    return episode.EpisodeConfig(max_ticks=scenario.max_ticks)


def with_cost(params, checks_per_second: float | None = None, nn_weight: float | None = None):
    """``params`` with the cost model's fields replaced where given (traced: no recompile)."""
    kw = {k: jnp.asarray(v, jnp.float32) for k, v in
          (("checks_per_second", checks_per_second), ("nn_weight", nn_weight)) if v is not None}
    return params._replace(**kw) if kw else params


def run_trials(scenario: Scenario, planner_name: str, trials: int, seed: int = 0,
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
    for any batch size, worker count, chunking, compaction or device count.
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
        runner.run(wp, params, keys[rows], ids[rows], report, batch=batch, compact=compact,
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


def schedule(trials: int, batch: int | None = None, workers: int | None = None,
             devices: Sequence[jax.Device] | None = None, planner: str | None = None
             ) -> tuple[int, list[np.ndarray], int]:
    """How :func:`run_trials` runs ``trials`` trials: ``(batch, groups, threads)``.

    ``groups`` are positions ``0..trials-1``, each group one :meth:`Runner.run` call:
    with ``batch == 1`` one trial each, run by ``threads`` threads in turn (default one per
    core); else one streaming batch of ``batch`` slots per thread over a contiguous share
    (default one thread; one group for all when sharded over several devices). With no
    ``batch``, a planner in :data:`BATCHED` runs that many trials in vmapped batches on
    every core (the fastest mode measured for it), the others one trial per program.
    """
    if batch is None and planner in BATCHED and trials >= BATCHED[planner][1]:
        batch = BATCHED[planner][0]
        workers = workers or default_workers()
    batch = batch or DEFAULT_BATCH
    workers = max(1, workers or (default_workers() if batch == 1 else 1))
    every = np.arange(trials)
    if workers == 1 or (batch > 1 and devices and len(devices) > 1):
        return batch, [every], 1  # one streaming batch of `batch` slots (maybe sharded)
    if batch == 1:
        return batch, [every[i:i + 1] for i in range(trials)], workers
    groups = [g for g in np.array_split(every, workers) if len(g)]
    return batch, groups, len(groups)


def batch_sizes(batch: int, groups: Sequence[np.ndarray]) -> list[int]:
    """The batch sizes (compiled programs) these groups run with."""
    return sorted({min(batch, len(g)) for g in groups})


class Interrupted(KeyboardInterrupt):
    """A run stopped by the user; ``records`` holds the trials that had finished."""

    def __init__(self, records: list[dict]):
        super().__init__(f"interrupted after {len(records)} trials")
        self.records = records


def trial_record(trial: int, seed: int, r: dict) -> dict:
    return dict(trial=int(trial), seed=int(seed), success=bool(r["success"]),
                time_s=float(r["time_s"]), collision_checks=int(r["collision_checks"]),
                nn_lookups=int(r["nn_lookups"]), contacts=int(r["contacts"]),
                path_length=float(r["path_length"]), restarts=int(r["restarts"]),
                waited_ticks=int(r["waited_ticks"]), motion_checks=int(r["motion_checks"]),
                nn_scanned=int(r["nn_scanned"]), validation_checks=int(r["validation_checks"]),
                cost_units=round(float(r["cost_units"]), 3), busy_ticks=int(r["busy_ticks"]),
                **{k: int(r[k]) for k in EXTRA_FIELDS if k in r})

