"""Fit the reproduction's free quantities on one published table, and only that one.

The paper leaves the robot's speed and the computer's speed unstated, and our units of work
are not the paper's. Three quantities are therefore fit, on the dynamic office table
(``dynamic-office`` in ``configs/experiments/paper.toml``) and on seeds disjoint from the
reported ones (``--seed 1000``; the tables use seed 0):

1. ``robot_speed`` (units/s; the movers' speeds are fractions of it, so it sets the time
   scale): the multi-stage planner spends little of its budget, so its mean time is nearly
   distance / speed. The speed is rescaled until its mean time matches the published 6.62 s.
2. ``checks_per_second`` (the compute budget, :mod:`jaxplan.cost`) and ``nn_weight`` (time
   units per node a nearest-neighbour lookup scans): chosen on a grid to minimise, over the
   four baselines, the squared log ratio ours / published of the mean time (over successful
   trials, as published) plus the squared success-rate miss in units of 10 points, with the
   speed of step 1; then the speed is refit at the chosen budget.

The fit's residuals (log ours / published mean time, every planner) are written beside the
parameters into the ``[calibration]`` table of the experiment file. The other four tables and
the mover sweep are the validation: nothing is fit on them. Run::

    python scripts/calibrate.py --write configs/experiments/paper.toml
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import math
import re
import sys
import time
from pathlib import Path

import numpy as np

from jaxplan import experiment, runtime
from jaxplan.planners import get_planner
from jaxplan.reproduce.config import load_experiment
from jaxplan.scenario import load_scenario

BASELINES = ("drrt-noadv", "drrt-adv", "mprrt-noadv", "mprrt-adv")


# A 10-point miss of the success rate weighs as much as a factor e in the mean time.
SUCCESS_SCALE = 0.10


def summary(records) -> tuple[float, float]:
    """``(mean time over the successful trials, success rate)``: the published statistics."""
    ok = [r["time_s"] for r in records if r["success"]]
    return (float(np.mean(ok)) if ok else math.inf), len(ok) / len(records)


class Fit:
    def __init__(self, exp_file: str, table: str, trials: int, seed: int):
        self.exp = load_experiment(exp_file)
        self.table = next(t for t in self.exp.tables if t.name == table)
        self.published = dict(self.table.published)
        self.scenario = load_scenario(self.table.scenario)
        self.trials, self.seed = trials, seed
        # The planners with published figures on the fitted table (the others, such as
        # RRTX, are not in the paper and take no part in the fit).
        self.planners = tuple(p for p in self.exp.planners if p in self.published)
        self.runners = {p: runtime.Runner(get_planner(p),
                                             experiment.episode_config(self.scenario))
                        for p in self.planners}
        self.log: list[str] = []

    def run(self, planner, speed, cps, w) -> float:
        sc = dataclasses.replace(self.scenario,
                                 robot=dataclasses.replace(self.scenario.robot, speed=speed))
        t = time.perf_counter()
        recs = experiment.run_trials(sc, planner, self.trials, seed=self.seed,
                                     runner=self.runners[planner], checks_per_second=cps,
                                     nn_weight=w)
        m, sr = summary(recs)
        pub = self.published[planner]
        line = (f"{planner:12s} speed {speed:7.2f} cps {cps:7.0f} w {w:.4f}: {m:7.2f} s, "
                f"S.R. {100 * sr:3.0f} % (published {pub.time} s, {pub.success} %) "
                f"[{time.perf_counter() - t:.0f} s]")
        print(line, flush=True)
        return m, sr

    def residual(self, planner, m) -> float:
        return math.log(m / self.published[planner].time)

    def loss(self, planner, m, sr) -> float:
        miss = (sr - self.published[planner].success / 100) / SUCCESS_SCALE
        return self.residual(planner, m) ** 2 + miss ** 2

    def fit_speed(self, speed, cps, w, rounds=2) -> float:
        target = self.published["multistage"].time
        for _ in range(rounds):
            speed *= self.run("multistage", speed, cps, w)[0] / target
        return speed

    def objective(self, speed, cps, w) -> float:
        return sum(self.loss(p, *self.run(p, speed, cps, w)) for p in BASELINES)


def write_calibration(path: Path, text: str) -> None:
    """Replace (or append) the ``[calibration]`` tables of the experiment file."""
    src = path.read_text()
    src = re.sub(r"\n# Written by scripts/calibrate\.py.*?(?=\n\[(?!calibration)|\Z)", "", src,
                 flags=re.S)
    path.write_text(src.rstrip("\n") + "\n\n" + text)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--experiment", default="configs/experiments/paper.toml")
    ap.add_argument("--table", default="dynamic-office")
    ap.add_argument("--trials", type=int, default=16)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--speed", type=float, default=150.0, help="starting robot speed")
    ap.add_argument("--budgets", default="6750,9000,13500")
    ap.add_argument("--weights", default="0,0.005,0.02")
    ap.add_argument("--write", help="experiment file to write the [calibration] table into")
    a = ap.parse_args(argv)
    from jaxplan.compile_options import enable_cache
    enable_cache()
    if a.seed == load_experiment(a.experiment).seed:
        print(f"--seed must differ from the reported seed {a.seed}", file=sys.stderr)
        return 2
    fit = Fit(a.experiment, a.table, a.trials, a.seed)
    budgets = [float(x) for x in a.budgets.split(",")]
    weights = [float(x) for x in a.weights.split(",")]
    mid = budgets[len(budgets) // 2]
    speed = fit.fit_speed(a.speed, mid, weights[0])
    scores = {}
    for cps, w in itertools.product(budgets, weights):
        scores[(cps, w)] = fit.objective(speed, cps, w)
        print(f"  objective {scores[(cps, w)]:.4f}", flush=True)
    cps, w = min(scores, key=scores.get)
    speed = fit.fit_speed(speed, cps, w, rounds=1)
    final = {p: fit.run(p, speed, cps, w)[0] for p in fit.planners}
    res = {p: fit.residual(p, m) for p, m in final.items()}
    grid = "; ".join(f"({c:g}, {ww:g}) {s:.3f}" for (c, ww), s in sorted(scores.items()))
    cmd = ("python scripts/calibrate.py " + " ".join(argv if argv is not None else sys.argv[1:]))
    text = "\n".join([
        "# Written by scripts/calibrate.py: the free quantities, fit on one table only (seeds",
        "# disjoint from the reported ones). The other tables and the sweep are validation.",
        f"# Grid (checks_per_second, nn_weight) -> loss (log time ratios, success misses): {grid}",
        "[calibration]",
        f'table = "{a.table}"',
        f"seed = {a.seed}",
        f"trials = {a.trials}",
        f'command = "{cmd}"',
        "[calibration.parameters]",
        f"robot_speed = {speed:.2f}",
        f"checks_per_second = {cps:g}",
        f"nn_weight = {w:g}",
        "[calibration.residuals]",
        *(f'"{p}" = {r:.4f}' for p, r in res.items()),
        ""])
    print(text)
    if a.write:
        write_calibration(Path(a.write), text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
