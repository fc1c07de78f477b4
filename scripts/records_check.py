"""Are the records of this tree those of another commit, bit for bit? (issue 28, "Must hold" 1)

    git worktree add ../base 02ec810
    python scripts/records_check.py --baseline-src ../base --trials 16 --batches 1 16

Every planner on every built-in scenario, calibrated as the baseline's reproduction ran them
(the robot speed, budget and lookup price of the baseline tree's
``configs/experiments/paper.toml``, applied to both trees, so a later calibration or cost model
does not enter the comparison): the baseline tree's batch-1 records (a subprocess importing its
``jaxplan``) against this tree's at each ``--batches`` size. Prints one line per cell and the
number of trials that differ; exits 1 if any does. RRT-EP/N's vmapped batches are known to
differ from its one-trial programs (README: XLA's fused multiply-adds), so batches above 1
are reported for it but not counted unless ``--strict``. About 25 minutes for both batch sizes
on a 2-core machine.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ("office-dynamic", "800-dynamic", "office-partial", "800-partial", "office-unknown")
KNOWN = {"rrt-epn"}  # batched programs round differently (README)

CHILD = """
import dataclasses, json, sys
import jaxplan
assert jaxplan.__file__.startswith({src!r}), jaxplan.__file__  # the tree asked for
from jaxplan import experiment
from jaxplan.planners import PLANNERS
from jaxplan.scenario import load_scenario
cal = {cal!r}
out = {{}}
for sc_name in {scenarios!r}:
    sc = load_scenario(sc_name)
    sc = dataclasses.replace(sc, robot=dataclasses.replace(sc.robot, speed=cal["robot_speed"]))
    for p in {planners!r} or PLANNERS:
        recs = experiment.run_trials(sc, p, {trials}, batch={batch}, workers={workers},
                                     checks_per_second=cal["checks_per_second"],
                                     nn_weight=cal["nn_weight"])
        out[sc_name + "/" + p] = json.loads(json.dumps(recs))
print(json.dumps(out))
"""


def calibration_of(src: Path) -> dict:
    """The fitted robot speed, budget and lookup price in ``src``'s paper experiment."""
    with open(src / "configs" / "experiments" / "paper.toml", "rb") as f:
        p = tomllib.load(f)["calibration"]["parameters"]
    return {k: float(p[k]) for k in ("robot_speed", "checks_per_second", "nn_weight")}


def records(src: Path, trials: int, batch: int, scenarios=SCENARIOS, planners=(), *,
            cal: dict) -> dict:
    """``{"scenario/planner": [records]}`` of the tree at ``src`` (a subprocess) with the
    calibration ``cal``; no ``planners``: every built-in one."""
    code = CHILD.format(src=str(src), scenarios=tuple(scenarios), planners=tuple(planners),
                        trials=trials, batch=batch, cal=cal,
                        workers=2 if batch == 1 else 1)
    env = dict(os.environ, PYTHONPATH=str(src), JAXPLAN_CONFIG_DIR=str(ROOT / "configs"))
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         cwd=src)
    if run.returncode:
        raise SystemExit(f"records of {src} at batch {batch} failed:\n{run.stderr[-3000:]}")
    return json.loads(run.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--baseline-src", type=Path, required=True,
                    help="a checkout of the commit whose records must be kept")
    ap.add_argument("--trials", type=int, default=16)
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 16])
    ap.add_argument("--scenarios", nargs="+", default=list(SCENARIOS))
    ap.add_argument("--planners", nargs="+", default=[], help="default: every built-in one")
    ap.add_argument("--strict", action="store_true",
                    help="count RRT-EP/N's batched differences too")
    args = ap.parse_args(argv)
    t = time.perf_counter()
    which = (args.scenarios, args.planners)
    cal = calibration_of(args.baseline_src.resolve())
    base = records(args.baseline_src.resolve(), args.trials, 1, *which, cal=cal)
    print(f"baseline {args.baseline_src} at batch 1: {time.perf_counter() - t:.0f} s",
          flush=True)
    bad = 0
    for b in args.batches:
        t = time.perf_counter()
        mine = records(ROOT, args.trials, b, *which, cal=cal)
        for cell, want in base.items():
            diff = [i for i, (x, y) in enumerate(zip(mine[cell], want, strict=True)) if x != y]
            known = b > 1 and cell.split("/")[1] in KNOWN and not args.strict
            bad += 0 if known else len(diff)
            note = " (known: not counted)" if known and diff else ""
            print(f"batch {b:3d} {cell:32s} {len(diff)} of {args.trials} differ "
                  f"{diff[:5]}{note}", flush=True)
        print(f"batch {b}: {time.perf_counter() - t:.0f} s", flush=True)
    print(f"differing trials (counted): {bad}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
