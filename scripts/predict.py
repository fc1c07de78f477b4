"""Commit the frozen model's predictions before the reported run (issue 31, item 3).

Runs the experiment's held-out cells (the tables its calibration did not fit, and every point
of the mover sweep) on seeds disjoint from the reported ones and from the fit's (``--seed``,
default 2000), through the reproduction's own cell runner (resumable: ``--out`` keeps finished
cells), and writes ``predictions.csv`` and ``predictions.md`` into ``--docs``. The reproduction's
report sets each prediction beside its outcome (``jaxplan.reproduce.predictions``). Run::

    python scripts/predict.py --out results/predictions --docs docs
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

from jaxplan import outputs
from jaxplan.reproduce import predictions as P
from jaxplan.reproduce.config import load_experiment
from jaxplan.reproduce.report import _results
from jaxplan.reproduce.run import reproduce


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--experiment", default="paper")
    ap.add_argument("--seed", type=int, default=2000)
    ap.add_argument("--trials", type=int, default=None, help="default: the experiment's")
    ap.add_argument("--out", type=Path, default=Path("results/predictions"))
    ap.add_argument("--docs", type=Path, default=Path("docs"))
    a = ap.parse_args(argv)
    from jaxplan.compile_options import enable_cache
    enable_cache()
    exp = load_experiment(a.experiment, a.trials)
    cal = exp.calibration
    if cal is None:
        print(f"{a.experiment}: no [calibration]: nothing is frozen to predict from",
              file=sys.stderr)
        return 2
    if a.seed in (exp.seed, cal.seed):
        print(f"--seed {a.seed} must differ from the reported seed ({exp.seed}) and the fit's "
              f"({cal.seed})", file=sys.stderr)
        return 2
    held = tuple(t for t in exp.tables if t.name not in cal.fitted_tables)
    pred = dataclasses.replace(exp, seed=a.seed, tables=held)
    t0 = time.perf_counter()
    reproduce(pred, a.out, resume=True)
    tables, sweep, missing = _results(pred, a.out)
    if missing:
        print(f"cells missing: {missing[:3]}", file=sys.stderr)
        return 1
    rows = []
    for t in held:
        pub = dict(t.published)
        rows += [P.row(t.name, p, None, tables[t.name][p], seed=a.seed, published=pub.get(p))
                 for p in exp.planners]
    for m in sorted(sweep):
        rows += [P.row(exp.sweep.name, p, m, sweep[m][p], seed=a.seed, published=None)
                 for p in exp.planners]
    a.docs.mkdir(parents=True, exist_ok=True)
    outputs.write_text(a.docs / P.CSV_NAME, P.to_csv(rows))
    pred_rows = P.read(a.docs / P.CSV_NAME)
    n = sum(r["predicted_within"] != "-" for r in pred_rows)
    k = sum(r["predicted_within"] == "yes" for r in pred_rows)
    head = (
        "# Predictions, committed before the reported run\n\n"
        f"Written by `python scripts/predict.py --seed {a.seed}` from the frozen model "
        f"(`configs/experiments/{exp.name}.toml`, experiment fingerprint "
        f"`{exp.fingerprint()}`): {exp.trials} trials per cell on seed {a.seed}, disjoint from "
        f"the reported trials (seed {exp.seed}) and from the fit's (seed {cal.seed}). The "
        f"held-out cells are the tables not fitted ({', '.join(f'`{t.name}`' for t in held)}) "
        f"and the mover sweep. {k} of {n} held-out published mean times are predicted within "
        "target (±25 % or the published 95 % interval). *Trials restarted*: trials in which a "
        "tree filled without a solution and restarted (the capacity's evidence). The "
        "reproduction (docs/reproduction.md) sets each prediction beside its outcome; nothing "
        "here is changed after it.\n\n"
        f"Made in {time.perf_counter() - t0:.0f} s.\n\n")
    outputs.write_text(a.docs / "predictions.md", head + P.markdown(pred_rows))
    print(f"{k} of {n} held-out published mean times predicted within target; "
          f"wrote {a.docs / P.CSV_NAME} and {a.docs / 'predictions.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
