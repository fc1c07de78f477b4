"""The shape of the time distributions beside the paper's: per cell our spread and worst time,
an empirical CDF of the time to goal per table, and the baselines' failures pooled over the
tables against the paper's (Fisher's exact test).

The paper reports a mean and a std per cell and a success rate out of 100 runs; nothing else
of its distributions, so the failures are the one count that can be tested. A published
success rate of ``s`` % is read as ``100 - s`` failed runs of ``PUBLISHED_TRIALS`` (100).
"""

from __future__ import annotations

import math

import numpy as np

from jaxplan.reproduce.analysis import (
    PAPER_BASELINES,
    PUBLISHED_TRIALS,
    pyplot,
    save_figure,
    worst_time,
)
from jaxplan.reproduce.config import Experiment, Table


def ecdf(recs: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """``(times, fraction)``: the fraction of all trials at the goal by each successful time
    (sorted); it ends at the success rate."""
    t = np.sort([r["time_s"] for r in recs if r["success"]])
    return t, np.arange(1, len(t) + 1) / max(len(recs), 1)


def ecdf_plot(table: Table, results: dict[str, list[dict]], folder, labels: dict) -> str:
    """One figure per table: the ECDF of every planner's time to goal (log time axis)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 3.8), dpi=100)
    for planner, recs in results.items():
        t, f = ecdf(recs)
        if len(t):
            ax.step(np.concatenate([[t[0]], t]), np.concatenate([[0.0], f]), where="post",
                    label=labels.get(planner, planner), lw=1.3)
    ax.set_xscale("log")
    ax.set_xlabel("time to goal [s]")
    ax.set_ylabel("fraction of trials at the goal")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, loc="lower right")
    ax.set_title(f"{table.title}: time to goal", fontsize=10)
    fig.tight_layout()
    name = f"{table.name}-ecdf.png"
    save_figure(fig, folder, name)
    return name


def _fisher(a_fail: int, a_n: int, b_fail: int, b_n: int) -> float:
    from scipy.stats import fisher_exact

    return float(fisher_exact([[a_fail, a_n - a_fail], [b_fail, b_n - b_fail]])[1])


def pooled_failures(exp: Experiment, tables: dict[str, dict[str, list[dict]]]) -> list[dict]:
    """The paper's baselines' failed runs, ours and the paper's, pooled over all tables and
    over the tables not fitted (rows ``which``, ``ours``, ``ours_n``, ``paper``, ``paper_n``,
    ``p`` two-sided Fisher)."""
    fitted = exp.calibration.fitted_tables if exp.calibration else ()
    out = []
    held_out = [t.name for t in exp.tables if t.name not in fitted]
    for which, names in (("all tables", [t.name for t in exp.tables]),
                         ("tables not fitted", held_out)):
        ours = ours_n = paper = paper_n = 0
        for t in exp.tables:
            if t.name not in names:
                continue
            pub = dict(t.published)
            for p in PAPER_BASELINES:
                if p not in pub or p not in tables.get(t.name, {}):
                    continue
                recs = tables[t.name][p]
                ours += sum(not r["success"] for r in recs)
                ours_n += len(recs)
                paper += round((100.0 - pub[p].success) * PUBLISHED_TRIALS / 100.0)
                paper_n += PUBLISHED_TRIALS
        if ours_n and paper_n:
            out.append(dict(which=which, ours=ours, ours_n=ours_n, paper=paper, paper_n=paper_n,
                            p=_fisher(ours, ours_n, paper, paper_n)))
    return out


def spread_rows(exp: Experiment, tables: dict[str, dict[str, list[dict]]]) -> list[dict]:
    """Per table x planner with a published std: our std/mean of the time beside the paper's."""
    from jaxplan.stats import summarize

    out = []
    for t in exp.tables:
        pub = dict(t.published)
        for p, recs in tables.get(t.name, {}).items():
            if p not in pub or pub[p].std is None:
                continue
            s = summarize(recs)["time_s"]
            ours = s["std"] / s["mean"] if s["mean"] else float("nan")
            out.append(dict(table=t.name, planner=p, ours=ours,
                            paper=pub[p].std / pub[p].time, worst=worst_time(recs)))
    return out


SPREAD_TOLERANCE = 0.30  # issue 31's target: DRRT's std/mean within this of the paper's


def drrt_spread_count(rows: list[dict]) -> tuple[int, int]:
    """(DRRT cells whose std/mean is within :data:`SPREAD_TOLERANCE` of the paper's, cells)."""
    d = [r for r in rows if r["planner"].startswith("drrt") and r["paper"]]
    ok = sum(abs(r["ours"] / r["paper"] - 1) <= SPREAD_TOLERANCE for r in d
             if r["ours"] == r["ours"])
    return ok, len(d)


def markdown(exp: Experiment, tables: dict[str, dict[str, list[dict]]], figdir: str,
             figs: set[str], labels: dict) -> str:
    """The section: the pooled failures, the spread per cell, the ECDF figures."""
    out = ["The paper gives a mean, a std and a success rate per cell. Failed runs of the "
           "paper's four baselines, ours against the paper's (a published S.R. of s % read as "
           f"100 - s failures of {PUBLISHED_TRIALS} runs), two-sided Fisher exact test:\n\n",
           "| tables | ours failed | paper failed | Fisher p |\n|---|---|---|---|\n"]
    for r in pooled_failures(exp, tables):
        out.append(f"| {r['which']} | {r['ours']} of {r['ours_n']:,} | {r['paper']} of "
                   f"{r['paper_n']:,} | {r['p']:.3g} |\n")
    rows = spread_rows(exp, tables)
    if rows:
        out += ["\nSpread of the time to goal (std / mean, successful trials), ours and the "
                "paper's, with our worst time:\n\n",
                "| table | planner | ours std/mean | paper std/mean | ours/paper | our worst s |"
                "\n|---|---|---|---|---|---|\n"]
        for r in rows:
            ratio = r["ours"] / r["paper"] if r["paper"] else float("nan")
            out.append(f"| {r['table']} | {labels.get(r['planner'], r['planner'])} "
                       f"| {_g(r['ours'])} | {_g(r['paper'])} | {_g(ratio)} "
                       f"| {_g(r['worst'], 1)} |\n")
        k, n = drrt_spread_count(rows)
        out.append(f"\nDRRT's std/mean within ±{SPREAD_TOLERANCE:.0%} of the paper's: **{k} of "
                   f"{n}** cells.\n")
    out.append("\n")
    for t in exp.tables:
        name = f"{t.name}-ecdf.png"
        if name in figs:
            out.append(f"![{t.title}: time to goal]({figdir}/{name})\n")
    return "".join(out)


def _g(x: float, d: int = 2) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{d}f}"
