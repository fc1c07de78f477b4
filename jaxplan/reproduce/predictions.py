"""Predictions made before a reported run, and each beside its outcome.

A prediction is the frozen model's figures for one held-out cell (a table the calibration did
not fit, or a point of the mover sweep) from seeds disjoint from the reported ones, written
(``scripts/predict.py``, ``docs/predictions.csv`` and ``.md``) and committed before the reported
trials are run. The reproduction's report then sets every prediction beside the outcome
(:func:`markdown`), so a miss stays visible.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

from jaxplan.reproduce.analysis import LABELS, TARGET, summarize, time_target

FIELDS = ("table", "planner", "movers", "trials", "seed", "success_pct", "time_mean",
          "time_std", "restart_trials", "published_success", "published_time",
          "published_std", "predicted_within")
CSV_NAME = "predictions.csv"


def _num(v):
    return None if v in ("", None) else float(v)


def row(table: str, planner: str, movers, records: list[dict], *, seed: int, published) -> dict:
    """One prediction (or outcome) row from a cell's records; ``published`` the table's
    figure for the planner (a :class:`~jaxplan.reproduce.config.Published`) or None."""
    s = summarize(records)
    t = s["time_s"]
    mean = t["mean"] if s["successes"] else math.nan
    std = t.get("std", math.nan) if s["successes"] else math.nan
    hit = None if published is None else time_target(mean, published.time, published.std)
    return dict(table=table, planner=planner, movers="" if movers is None else int(movers),
                trials=len(records), seed=seed, success_pct=100 * s["success_rate"]["mean"],
                time_mean=mean, time_std=std,
                restart_trials=sum(1 for r in records if r.get("restarts", 0) > 0),
                published_success=None if published is None else published.success,
                published_time=None if published is None else published.time,
                published_std=None if published is None else published.std,
                predicted_within="-" if hit is None else ("yes" if hit["within"] else "no"))


def to_csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, FIELDS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if r[k] is None else (f"{r[k]:.4g}" if isinstance(r[k], float)
                                                  else r[k])) for k in FIELDS})
    return buf.getvalue()


def read(path: Path) -> list[dict]:
    """The rows of a predictions CSV (numbers as floats, missing ones None)."""
    with open(path, newline="") as f:
        out = []
        for r in csv.DictReader(f):
            for k in ("trials", "seed", "success_pct", "time_mean", "time_std",
                      "restart_trials", "published_success", "published_time", "published_std"):
                r[k] = _num(r[k])
            r["movers"] = None if r["movers"] == "" else int(r["movers"])
            out.append(r)
        return out


def _t(mean, std) -> str:
    if mean is None or math.isnan(mean):
        return "-"
    return f"{mean:.2f}" + ("" if std is None or math.isnan(std) else f" ± {std:.2f}")


def where(r: dict) -> str:
    return r["table"] if r["movers"] is None else f"{r['table']} ({r['movers']} movers)"


def markdown(rows: list[dict], title: str = "") -> str:
    """A table of prediction rows (as :func:`read` returns them)."""
    out = [title, "| Cell | Algorithm | S.R. % | Time s ± std | trials restarted | paper S.R. "
           "| paper time | predicted within target |\n", "|---|---|---|---|---|---|---|---|\n"]
    for r in rows:
        ps = "-" if r["published_success"] is None else f"{r['published_success']:g}"
        out.append(f"| {where(r)} | {LABELS.get(r['planner'], r['planner'])} | "
                   f"{r['success_pct']:.0f} | {_t(r['time_mean'], r['time_std'])} | "
                   f"{int(r['restart_trials'])} of {int(r['trials'])} | {ps} | "
                   f"{_t(r['published_time'], r['published_std'])} | "
                   f"{r['predicted_within']} |\n")
    return "".join(out)


def beside(predicted: list[dict], tables: dict, sweep: dict, exp) -> str:
    """Every prediction beside the reported outcome of its cell (``tables`` / ``sweep`` as
    :func:`jaxplan.reproduce.report._results` returns them), and the counts of hits."""
    pubs = {t.name: dict(t.published) for t in exp.tables}
    out = ["| Cell | Algorithm | predicted S.R. / time | outcome S.R. / time | paper | "
           "prediction within target | outcome within target | outcome inside the "
           "prediction's ±25 % |\n", "|---|---|---|---|---|---|---|---|\n"]
    counts = dict(pred=0, out=0, n=0, close=0, closable=0)
    for p in predicted:
        recs = (sweep.get(p["movers"], {}) if p["movers"] is not None
                else tables.get(p["table"], {})).get(p["planner"])
        if not recs:
            continue
        pub = pubs.get(p["table"], {}).get(p["planner"]) if p["movers"] is None else None
        o = row(p["table"], p["planner"], p["movers"], recs, seed=recs[0].get("seed", 0),
                published=pub)
        close = "-"
        if not math.isnan(o["time_mean"]) and p["time_mean"] and not math.isnan(p["time_mean"]):
            ok = abs(o["time_mean"] - p["time_mean"]) <= TARGET * p["time_mean"]
            close = "yes" if ok else "no"
            counts["closable"] += 1
            counts["close"] += ok
        if o["predicted_within"] != "-":
            counts["n"] += 1
            counts["pred"] += p["predicted_within"] == "yes"
            counts["out"] += o["predicted_within"] == "yes"
        paper = ("-" if pub is None else
                 f"{pub.success:g} % / {_t(pub.time, pub.std)}")
        out.append(f"| {where(p)} | {LABELS.get(p['planner'], p['planner'])} | "
                   f"{p['success_pct']:.0f} % / {_t(p['time_mean'], p['time_std'])} | "
                   f"{o['success_pct']:.0f} % / {_t(o['time_mean'], o['time_std'])} | {paper} | "
                   f"{p['predicted_within']} | {o['predicted_within']} | {close} |\n")
    out.append(f"\nOf {counts['n']} held-out published mean times, {counts['pred']} were "
               f"predicted within target and {counts['out']} came out within target; "
               f"{counts['close']} of {counts['closable']} outcomes lie within ±25 % of their "
               "prediction.\n")
    return "".join(out)

