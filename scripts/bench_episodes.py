"""Closed-loop episodes per second: batched against one at a time, in the same run.

    python scripts/bench_episodes.py [--scenario office-dynamic] [--planner multistage]
                                     [--batches 1 16 128 1024] [--single 16]

For each batch size B it runs trials 0..B-1 of the scenario in one batched call (vmapped,
chunked, finished trials retired) and reports episodes per second, after a separate warm-up
that compiles the program (compile time is reported on its own). The baseline runs trials
0..S-1 one at a time with the batch-1 program; its mean seconds per episode gives the ratio.
Records of the trials both runs share are compared (they must be identical).
Run it with the persistent compilation cache off (the default here) for honest compile times.
Targets on the project's 2-core machine (issue 3): 100 multi-stage trials on office-dynamic in
<= 20 s wall including compilation, and batched >= 20x faster per episode than one at a time.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from jaxplan import world
from jaxplan.experiment import Runner, episode_config, run_trials
from jaxplan.planners import get_planner
from jaxplan.scenario import load_scenario


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="office-dynamic")
    ap.add_argument("--planner", default="multistage")
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 16, 128, 1024])
    ap.add_argument("--single", type=int, default=16, help="trials run one at a time")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    scenario = load_scenario(args.scenario)
    planner = get_planner(args.planner, scenario.clock.dt)
    cfg = episode_config(scenario)
    wp = world.make_params(scenario)
    params = planner.default_params()
    runner = Runner(planner, cfg)

    # Baseline: one at a time (the batch-1 program, compiled once).
    t_c1 = runner.warm(wp, params, 1)
    single, t0 = [], time.perf_counter()
    for i in range(args.single):
        single += run_trials(scenario, args.planner, 1, seed=args.seed, first_trial=i,
                             batch=1, runner=runner, workers=1)
    per_single = (time.perf_counter() - t0) / args.single
    print(f"{scenario.name}, {args.planner}; one at a time: {per_single:.3f} s per episode "
          f"(mean of trials 0..{args.single - 1}; compile {t_c1:.1f} s)")
    print("| batch | compile s | wall s | episodes/s | s per episode | vs one at a time "
          "| success | sim s (mean) |")
    print("|---|---|---|---|---|---|---|---|")
    t = time.perf_counter()
    recs = run_trials(scenario, args.planner, args.single, seed=args.seed, batch=1,
                      runner=runner, workers=os.cpu_count())
    wall = time.perf_counter() - t
    print(f"| 1 x {os.cpu_count()} threads (default) | {t_c1:.1f} | {wall:.1f} | "
          f"{args.single / wall:.2f} | {wall / args.single:.4f} | "
          f"{per_single / (wall / args.single):.1f}x | "
          f"{np.mean([r['success'] for r in recs]):.2f} | "
          f"{np.mean([r['time_s'] for r in recs]):.1f} |"
          + ("" if recs == single else " RECORDS DIFFER FROM ONE-AT-A-TIME"))
    for b in args.batches:
        t_c = runner.warm(wp, params, b) if b != 1 else t_c1  # batch 1: compiled above
        t = time.perf_counter()
        recs = run_trials(scenario, args.planner, b, seed=args.seed, batch=b, runner=runner,
                          workers=1)
        wall = time.perf_counter() - t
        shared = min(b, args.single)
        same = recs[:shared] == single[:shared]
        print(f"| {b} | {t_c:.1f} | {wall:.1f} | {b / wall:.2f} | {wall / b:.4f} | "
              f"{per_single / (wall / b):.1f}x | {np.mean([r['success'] for r in recs]):.2f} | "
              f"{np.mean([r['time_s'] for r in recs]):.1f} |"
              + ("" if same else " RECORDS DIFFER FROM ONE-AT-A-TIME"))


if __name__ == "__main__":
    main()
