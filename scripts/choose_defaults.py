"""Choose the multi-stage planner's unstated defaults on seeds disjoint from the reported ones.

The paper states neither the vicinity of the arc/mutate operators nor what Algorithm 3's "drop
new point2" does when the arc is not free (``MultiStageConfig.arc_fail``); the thesis does not
state how many offspring RRT-EP/N makes per tick (``--planner rrt-epn --offspring``). All are
chosen here
on the dynamic office scenario with the experiment's calibration applied, on ``--seed 1000``
(the reported tables use seed 0), by the mean time to goal (successful trials; the success rate
is printed beside it). Run::

    python scripts/choose_defaults.py --trials 64
    python scripts/choose_defaults.py --planner rrt-epn --trials 32 --offspring 2,4,8,16,32
"""

from __future__ import annotations

import argparse
import dataclasses

import jax.numpy as jnp
import numpy as np

from jaxplan import experiment, runtime, stats
from jaxplan.planners.multistage import MultiStageConfig, make_multistage
from jaxplan.reproduce.cells import scenario_of
from jaxplan.reproduce.config import load_experiment


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--experiment", default="configs/experiments/paper.toml")
    ap.add_argument("--table", default="dynamic-office")
    ap.add_argument("--trials", type=int, default=64)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--vicinities", default="10,20,35,50,80")
    ap.add_argument("--arc-fail", default="discard,keep-first-if-free")
    ap.add_argument("--planner", default="multistage", choices=("multistage", "rrt-epn"))
    ap.add_argument("--offspring", default="2,4,8,16,32", help="rrt-epn: values to compare")
    a = ap.parse_args(argv)
    from jaxplan.compile_options import enable_cache
    enable_cache()
    exp = load_experiment(a.experiment)
    if a.seed == exp.seed:
        raise SystemExit(f"--seed must differ from the reported seed {exp.seed}")
    cell = next(c for c in exp.cells() if c.key.startswith(a.table + "/")
                and c.planner == a.planner)
    cal = exp.calibration
    sc = scenario_of(cell, cal)
    cost = {} if cal is None else cal.cost()
    fitted = dict(cal.parameters) if cal else None
    print(f"{sc.name}, seed {a.seed}, {a.trials} trials, calibration {fitted}")
    if a.planner == "rrt-epn":
        return _epn(a, sc, cost)
    print("| arc_fail | vicinity | S.R. % | time s ± std (95 % CI) | C.C. | N.N. |")
    print("|---|---|---|---|---|---|")
    for mode in a.arc_fail.split(","):
        planner = make_multistage(dataclasses.replace(MultiStageConfig(), arc_fail=mode))
        runner = runtime.Runner(planner, experiment.episode_config(sc))
        for v in (float(x) for x in a.vicinities.split(",")):
            params = planner.default_params()._replace(vicinity=jnp.float32(v))
            recs = experiment.run_trials(sc, "multistage", a.trials, seed=a.seed, params=params,
                                         runner=runner, **cost)
            s = stats.summarize(recs)
            t = s["time_s"]
            print(f"| {mode} | {v:g} | {100 * s['success_rate']['mean']:.0f} | "
                  f"{t['mean']:.2f} ± {t['std']:.2f} ({t['lo']:.2f}-{t['hi']:.2f}) | "
                  f"{np.mean([r['collision_checks'] for r in recs]):,.0f} | "
                  f"{np.mean([r['nn_lookups'] for r in recs]):,.0f} |", flush=True)
    return 0


def _row(label: str, recs: list[dict]) -> str:
    s = stats.summarize(recs)
    t = s["time_s"]
    return (f"| {label} | {100 * s['success_rate']['mean']:.0f} | "
            f"{t['mean']:.2f} ± {t['std']:.2f} ({t['lo']:.2f}-{t['hi']:.2f}) | "
            f"{np.mean([r['collision_checks'] for r in recs]):,.0f} | "
            f"{np.mean([r['nn_lookups'] for r in recs]):,.0f} |")


def _epn(a, sc, cost) -> int:
    """RRT-EP/N's offspring per tick (traced: one compiled program for every value)."""
    from jaxplan.planners import get_planner

    planner = get_planner("rrt-epn")
    runner = runtime.Runner(planner, experiment.episode_config(sc))
    print("| offspring | S.R. % | time s ± std (95 % CI) | C.C. | N.N. |")
    print("|---|---|---|---|---|")
    for v in (int(x) for x in a.offspring.split(",")):
        params = planner.default_params()._replace(offspring=jnp.int32(v))
        recs = experiment.run_trials(sc, "rrt-epn", a.trials, seed=a.seed, params=params,
                                     runner=runner, **cost)
        print(_row(str(v), recs), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
