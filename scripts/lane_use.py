"""How much of a lockstep batch's work is spent on trials still running (issue 28's tails).

    python scripts/lane_use.py --scenario office-dynamic --planner drrt-noadv --trials 128

A batch runs its slots in lockstep (:func:`jaxplan.episode.run_lockstep`): every tick costs
every slot, finished or not, so a batch is only as efficient as the share of its slot-ticks
that belong to running trials. That share follows from each trial's length in ticks alone, so
this script runs the trials once (the default mode: the records do not depend on the mode)
and replays :class:`jaxplan.runtime.Runner`'s slot policy on their lengths, exactly as it
schedules them: ``workers`` contiguous shares, ``batch`` slots each, a program call ending
after ``chunk_ticks`` ticks or once ``batch // refill_fraction`` more trials are done while
trials are pending, finished slots refilled, and (``--compact``) the survivors moved to the
next power of two once nothing is pending and at most half the slots are live. No timing is
involved: the figures are deterministic, so design choices (slot counts, refill, compaction)
can be compared without this machine's noise.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def replay(lengths: np.ndarray, batch: int, chunk_ticks: int = 200, refill_fraction: int = 8,
           compact: bool = False) -> tuple[int, int]:
    """``(slot_ticks, useful)``: slot-ticks the lockstep programs run for trials of these
    lengths (ticks, in trial order) through one streaming batch of ``batch`` slots, and the
    slot-ticks of running trials among them (``lengths.sum()``)."""
    lengths = np.asarray(lengths, np.int64)
    n = len(lengths)
    size = min(batch, n)
    left = lengths[:size].copy()  # ticks each slot's trial still needs (0: done)
    pending = list(range(size, n))
    refill_at = max(1, size // refill_fraction)
    slot_ticks = 0
    while (left > 0).any():
        live = left > 0
        if pending:
            stop = min(refill_at, len(pending))
        elif compact:
            stop = max(1, int(live.sum()) - len(left) // 2)
        else:
            stop = 2 ** 62
        # Ticks until ``stop`` more trials are done, the chunk ends, or all are done.
        finish = np.sort(left[live])
        ticks = min(chunk_ticks, int(finish[min(stop, len(finish)) - 1]))
        slot_ticks += ticks * len(left)
        left = np.maximum(left - ticks, 0)
        free = np.nonzero(left == 0)[0][: len(pending)]
        if len(free):
            take, pending = pending[: len(free)], pending[len(free):]
            left[free] = lengths[take]
        n_live = int((left > 0).sum())
        if compact and not pending and 0 < n_live <= len(left) // 2:
            new_size = 1 << (n_live - 1).bit_length()
            left = np.concatenate([left[left > 0], np.zeros(new_size - n_live, np.int64)])
    return int(slot_ticks), int(lengths.sum())


def shares(n: int, workers: int, batch: int = 2) -> list[np.ndarray]:
    """The shares of trials ``0..n-1`` that ``workers`` batched workers run: what
    :func:`jaxplan.runtime.batching.schedule` gives them."""
    from jaxplan.runtime.batching import schedule

    return schedule(n, batch=max(batch, 2), workers=workers)[1]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="office-dynamic")
    ap.add_argument("--planner", default="drrt-noadv")
    ap.add_argument("--trials", type=int, default=128)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--batches", type=int, nargs="+", default=[8, 16, 32, 64, 128],
                    help="slots per worker to replay")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--calibration", default="paper", help="an experiment's [calibration], "
                    "or 'none'")
    args = ap.parse_args(argv)

    from jaxplan import experiment
    from jaxplan.reproduce.config import load_calibration
    from jaxplan.scenario import load_scenario

    sc = load_scenario(args.scenario)
    cost = {}
    if args.calibration != "none":
        cal = load_calibration(args.calibration)
        sc, cost = cal.scenario(sc), cal.cost()
    recs = experiment.run_trials(sc, args.planner, args.trials, seed=args.seed, **cost)
    lengths = np.array([round(r["time_s"] / sc.clock.dt) for r in recs])  # ticks run
    q = np.percentile(lengths, [50, 90, 100])
    print(f"{args.planner} on {args.scenario}, {args.trials} trials (seed {args.seed}): "
          f"episode ticks median {q[0]:.0f}, p90 {q[1]:.0f}, max {q[2]:.0f}; "
          f"{sum(not r['success'] for r in recs)} failed")
    print(f"| slots per worker (x {args.workers}) | without refill | refilled | "
          "refilled + compacted |")
    print("|---|---|---|---|")
    for b in args.batches:
        row = []
        for mode in ("none", "refill", "compact"):
            run = useful = 0
            for g in shares(len(lengths), args.workers, b):
                if mode == "none":  # consecutive batches, each run to its slowest trial
                    for i in range(0, len(g), b):
                        part = lengths[g[i:i + b]]
                        run += int(part.max()) * len(part)
                        useful += int(part.sum())
                else:
                    r, u = replay(lengths[g], b, compact=mode == "compact")
                    run, useful = run + r, useful + u
            row.append(f"{useful / run:.0%}")
        print(f"| {b} | " + " | ".join(row) + " |")
    print("Share of the slot-ticks run that belong to running trials (lockstep batches pay "
          "for every slot every tick).")


if __name__ == "__main__":
    main()
