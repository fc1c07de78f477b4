"""How a run's trials are split into compiled programs and threads: the one rule.

The default is one trial per program with one worker thread per core (XLA releases the GIL
while a program runs): no compilation per batch size, and a ``cond`` skips what a trial does
not need. Only the multi-stage planner runs faster per episode in vmapped batches
(:data:`BATCHED`, from docs/benchmarks.md), and only enough so for thousands of trials to pay
for the batch's longer compile; the other planners run slower per trial in a batch, whose
loops run to their slowest lane and whose conds run both branches. So nobody needs ``batch``
or ``workers`` to be fast.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import numpy as np

from jaxplan.runtime.threads import default_workers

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


def schedule(trials: int, batch: int | None = None, workers: int | None = None,
             devices: Sequence[jax.Device] | None = None, planner: str | None = None
             ) -> tuple[int, list[np.ndarray], int]:
    """How :func:`jaxplan.experiment.run_trials` runs ``trials`` trials:
    ``(batch, groups, threads)``.

    ``groups`` are positions ``0..trials-1``, each group one :meth:`jaxplan.runtime.Runner.run`
    call:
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
