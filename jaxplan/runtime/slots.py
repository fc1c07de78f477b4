"""Slots and refill: a fixed-size batch of trials in one compiled program, run to the end.

A batch runs in lockstep (:func:`jaxplan.episode.run_lockstep`: one loop over ticks for the
whole batch), in a fixed number of slots. A failed trial runs to the cutoff (6,000 ticks),
so the loop leaves its program every ``chunk_ticks`` ticks and as soon as 1/8 of the slots
are free while trials are pending; the finished trials are retired and their slots refilled
with pending trials (same compiled program). When nothing is pending and at most half the
slots are live, the survivors may be compacted into a batch of the next power of two (off by
default: each new size costs a compilation of ~15 s).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from jaxplan import episode, world
from jaxplan.planners.base import Planner
from jaxplan.runtime.batching import NO_STOP, REFILL_FRACTION
from jaxplan.runtime.records import summary, trial_keys
from jaxplan.runtime.threads import check_cancelled
from jaxplan.runtime.vmap import take_rows, vmap_trials, where_rows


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
        self._init_fn = vmap_trials(partial(episode.init, p), in_axes=(None, pa, 0))
        self._run_fn = partial(_lockstep, p, cfg, n, pa)
        self.start = jax.jit(self._init_fn)
        self.advance = jax.jit(self._run_fn)
        # ``start(wp, params, keys) -> states`` and ``advance(wp, params, states, keys, stop)
        # -> states``: the compiled programs (jaxplan.episode.init and run_lockstep over the
        # slots); ``summaries(states)``: every slot's record fields at once (fixed shapes: no
        # compile per number of rows).
        self.summaries = jax.jit(jax.vmap(partial(summary, p)))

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
        state = self.start(wp, params, keys)
        state = state._replace(done=jnp.ones_like(state.done))  # every slot finished: no work
        jax.block_until_ready(self.advance(wp, params, state, keys, jnp.int32(NO_STOP)))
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
            *, progress: Callable[[int, float], None] | None = None, batch: int | None = None,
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
        init, run = self.start, self.advance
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
            check_cancelled()  # Ctrl-C on the main thread: stop between chunks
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
                got = jax.device_get(self.summaries(state))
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
                state = where_rows(jnp.asarray(refill), fresh, state)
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
    return episode.run_lockstep(planner, cfg, wp, params=params, states=states, keys=keys,
                                ticks=ticks, stop=stop,
                                params_axis=params_axis)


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
