"""Episodes batched against one at a time (``python scripts/bench.py episodes``)."""

from __future__ import annotations

import os
import time

from .common import fmt_ms, md_table, median_spread, met, section

EPISODE_TARGETS = {"multistage": 20.0}  # batched vs one at a time per episode; others 10x
EPISODE_TRIALS = {"multistage": 64, "rrt-epn": 32}  # trials per mode; the baselines' are long


def bench_episodes(scenario_name: str = "office-dynamic", planners=None, trials=None,
                   batch: int = 32, repeats: int = 3, seed: int = 0) -> dict:
    """Seconds per episode of the same trials one at a time (the baseline: the batch-1
    program, one thread), as ``jaxplan run`` runs them by default (``run_trials`` with no
    ``batch`` or ``workers``) and as one vmapped program of ``batch`` slots per core
    (refilled); medians over ``repeats`` rounds, records compared with the baseline's."""
    import numpy as np

    from jaxplan import world
    from jaxplan.experiment import episode_config, run_trials
    from jaxplan.planners import PLANNERS, get_planner
    from jaxplan.runtime import Runner, schedule
    from jaxplan.scenario import load_scenario

    scenario = load_scenario(scenario_name)
    wp = world.make_params(scenario)
    cores = os.cpu_count() or 1
    planners = planners or [p for p in PLANNERS if p != "multistage-grad"]
    data = []
    for name in planners:
        n = trials or EPISODE_TRIALS.get(name, 16)
        planner = get_planner(name)
        runner = Runner(planner, episode_config(scenario))
        params = planner.default_params()
        per = max(1, min(batch, n // cores))
        auto, groups, threads = schedule(n, planner=name)
        modes = [("one at a time (baseline)", 1, 1),
                 (f"default (batch {auto} x {threads} threads)", None, None),
                 (f"{cores} threads x batch {per}, refilled", per, cores)]
        compile_s = {b: runner.warm(wp, params, b) for b in sorted({1, auto, per})}
        times = {m: [] for m, _, _ in modes}
        recs = {}
        for _ in range(repeats):
            for mode, b, w in modes:
                t = time.perf_counter()
                recs[mode] = run_trials(scenario, name, n, seed=seed, batch=b, workers=w,
                                        runner=runner)
                times[mode].append((time.perf_counter() - t) / n)
        base = median_spread(times[modes[0][0]])[0]
        for mode, b, _ in modes:
            data.append(dict(planner=name, mode=mode, trials=n, times=times[mode],
                             compile=compile_s[b or auto],
                             ratio=base / median_spread(times[mode])[0],
                             same=recs[mode] == recs[modes[0][0]],
                             ticks=float(np.mean([r["time_s"] for r in recs[mode]]))
                             / scenario.clock.dt))
    rows = [[d["planner"], d["mode"], d["trials"], f"{d['compile']:.1f}",
             fmt_ms(d["times"]), f"{d['ratio']:.2f}x", "yes" if d["same"] else "NO"]
            for d in data]
    table = md_table(["planner", "mode", "trials", "compile s",
                      "ms per episode: median (min-max)", "vs one at a time",
                      "records equal"], rows)
    verdicts = []
    for name in planners:
        best = max(d["ratio"] for d in data if d["planner"] == name)
        target = EPISODE_TARGETS.get(name, 10.0)
        verdicts.append(f"{name} {best:.2f}x of {target:.0f}x ({met(best >= target)})")
    notes = (f"{scenario_name}, seed {seed}, the planners' default parameters; wall time "
             f"after compilation, per episode, median and spread (min-max) over {repeats} "
             f"rounds, each round running every mode on the same trials (0..n-1). *one at a "
             f"time*: the batch-1 program, one thread, trial after trial. *default*: "
             f"`run_trials` with no `batch` or `workers` (what `jaxplan run` does). *N threads "
             f"x batch B, refilled*: one vmapped program of B slots per thread over a "
             f"contiguous share of the trials, a finished trial's slot refilled with the next "
             f"(`episode.run_lockstep`: the batch leaves its loop once 1/8 of its slots are "
             f"free). Targets (batched against one at a time): " + "; ".join(verdicts) + ".")
    cmd = (f"python scripts/bench.py episodes --scenario {scenario_name} --batch {batch} "
           f"--repeats {repeats}")
    return section(f"Episodes: batched vs one at a time ({scenario_name})", cmd, table, notes,
                   data)
