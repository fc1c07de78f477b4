"""The batch engine against a baseline commit (``python scripts/bench.py engine``).

Issue 28's speed rule: per episode, every planner, ``--calibration paper``, this tree's
default mode and a vmapped batch against an older tree's default mode, measured side by side
(alternating subprocesses, one per tree and round: this machine is noisy, ratios count).
"""

from __future__ import annotations

import json
import subprocess
import sys

from .common import ROOT, child_env, md_table, median_spread, met, section

TARGET_VS_BASELINE = 3.0  # default mode against the baseline's default mode (issue 28)

CHILD = """
import hashlib, json, os, sys, time
from jaxplan import experiment
from jaxplan.reproduce.config import load_calibration
from jaxplan.scenario import load_scenario
cal = load_calibration("paper")
out = []
for sc_name in {scenarios!r}:
    sc = cal.scenario(load_scenario(sc_name))
    for name, trials in {planners!r}:
        for mode, batch, workers in (("default", None, None), ("batch", {batch}, None))[:{modes}]:
            runner = experiment.Runner(experiment.get_planner(name),
                                       experiment.episode_config(sc))
            kw = dict(batch=batch, workers=workers, runner=runner, **cal.cost())
            if batch is not None:
                kw["workers"] = os.cpu_count() or 1
            t = time.perf_counter()  # compile and warm: the same schedule, other trials
            experiment.run_trials(sc, name, trials, first_trial=10**6, **kw)
            warm = time.perf_counter() - t
            t = time.perf_counter()
            recs = experiment.run_trials(sc, name, trials, **kw)
            wall = time.perf_counter() - t
            digest = hashlib.sha256(json.dumps(recs, sort_keys=True, default=str).encode()
                                    ).hexdigest()[:16]
            out.append(dict(scenario=sc_name, planner=name, mode=mode, trials=trials,
                            ms=1e3 * wall / trials, warm_s=warm, records=digest))
print(json.dumps(out))
"""


def engine_runs(src: str | None, scenarios, planners, batch: int, rounds: int) -> dict:
    """``{"before": [rows...], "after": [rows...]}``: each tree's per-episode wall time in
    the default mode and with ``batch`` slots per core (0: the default mode only), ``rounds``
    alternating subprocesses
    (``src``: the baseline tree, a folder holding an older ``jaxplan``; None: this tree
    only)."""
    trees = [("after", str(ROOT))] if src is None else [("before", src), ("after", str(ROOT))]
    out: dict[str, list] = {tag: [] for tag, _ in trees}
    for _ in range(rounds):
        for tag, where in trees:
            code = CHILD.format(scenarios=tuple(scenarios), planners=tuple(planners),
                                batch=max(batch, 1), modes=2 if batch else 1)
            run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                 env=child_env(where), cwd=where)
            if run.returncode:
                raise SystemExit(f"{tag} ({where}) failed:\n{run.stderr[-3000:]}")
            out[tag].extend(json.loads(run.stdout.strip().splitlines()[-1]))
    return out


def _times(rows, scenario, planner, mode):
    return [r["ms"] for r in rows if (r["scenario"], r["planner"], r["mode"])
            == (scenario, planner, mode)]


def _digests(rows, scenario, planner, mode):
    return {r["records"] for r in rows if (r["scenario"], r["planner"], r["mode"])
            == (scenario, planner, mode)}


def _head(before: list, batch: int) -> list[str]:
    if before:
        return ["scenario", "planner", "trials", "before: default ms", f"before: batch {batch}",
                "after: default ms", f"after: batch {batch}", "default vs before",
                "batch vs before", "records: trees / modes"]
    return ["scenario", "planner", "trials", "default ms", f"batch {batch} ms",
            "batch vs default", "records: runs / modes"]


def engine_section(runs: dict, src: str | None, batch: int, command: str) -> dict:
    """The table: per (scenario, planner) each tree's default mode and batch, the ratios
    against the baseline's default mode, and whether every run's records agree."""
    after = runs["after"]
    before = runs.get("before", [])
    cells = sorted({(r["scenario"], r["planner"]) for r in after}, key=str)
    rows, verdicts = [], []

    def fmt(xs):
        if not xs:
            return "-"
        m, lo, hi = median_spread(xs)
        return f"{m:.2f} ({lo:.2f}-{hi:.2f})"

    for sc, p in cells:
        a_def, a_bat = _times(after, sc, p, "default"), _times(after, sc, p, "batch")
        modes = ("default", "batch") if a_bat else ("default",)
        modes_equal = _digests(after, sc, p, "default") == _digests(after, sc, p, "batch")
        trees_equal = all(len(_digests(after, sc, p, m)) == 1 for m in modes)
        row = [sc, p, next(r["trials"] for r in after if (r["scenario"], r["planner"]) == (sc, p))]
        if before:
            b_def = _times(before, sc, p, "default")
            trees_equal = all(len(_digests(before, sc, p, m) | _digests(after, sc, p, m)) == 1
                              for m in modes)
            base = median_spread(b_def)[0]
            r_def = base / median_spread(a_def)[0]
            r_bat = base / median_spread(a_bat)[0] if a_bat else 0.0
            best = max(r_def, r_bat)
            verdicts.append(best >= TARGET_VS_BASELINE)
            row += [fmt(b_def), fmt(_times(before, sc, p, "batch")), fmt(a_def), fmt(a_bat),
                    f"{r_def:.2f}x", f"{r_bat:.2f}x" if a_bat else "-"]
        else:
            row += [fmt(a_def), fmt(a_bat),
                    f"{median_spread(a_def)[0] / median_spread(a_bat)[0]:.2f}x" if a_bat else "-"]
        row.append(("yes" if trees_equal else "NO") + " / "
                   + (("yes" if modes_equal else "NO") if a_bat else "-"))
        rows.append(row)
    if not batch:  # the default mode alone: no batch columns
        keep = [i for i, h in enumerate(_head(before, batch)) if "batch" not in h]
        rows = [[r[i] for i in keep] for r in rows]
    head = [h for h in _head(before, batch) if batch or "batch" not in h]
    if before:
        verdict = (f" Target: the default mode at least {TARGET_VS_BASELINE:g}x the "
                   f"baseline's default mode, every cell: {sum(verdicts)} of {len(verdicts)} "
                   f"cells reach it with the better of the two modes "
                   f"({met(all(verdicts))}).")
    else:
        verdict = ""
    notes = ("Wall milliseconds per episode after compilation (each mode warmed on other "
             "trials first), median (min-max) over alternating subprocesses, `--calibration "
             "paper` (its cost fields), seed 0, trials 0..n-1. *default*: `run_trials` with no "
             "`batch` or `workers` (what `jaxplan run` does)"
             + (f"; *batch {batch}*: one vmapped program of {batch} refilled slots per core"
                if batch else "") + ". *records*: whether each mode's records "
             "(a digest) are the same in both trees and every round, and whether the two "
             "modes agree (RRT-EP/N's do not: its known rounding exception, README)." + verdict)
    return section("Batch engine: default mode and batches against a baseline"
                   + (f" ({src})" if src else ""), command, md_table(head, rows), notes, runs)
