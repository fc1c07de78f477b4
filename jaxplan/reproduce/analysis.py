"""Tables beside the published figures, the paper's four claims tested, and plots.

Statistics: success rates with Wilson 95 % intervals; means with t intervals; times over the
successful trials (as the paper reports them). Claims are decided by one-sided Mann-Whitney
rank tests (times, counts) and Brown-Forsythe tests (spread), each at level 0.01 and for every
baseline; the criteria are printed with the verdicts.
"""

from __future__ import annotations

import csv
import io
import math

import numpy as np
from scipy import stats as st

from jaxplan.reproduce.config import Experiment, Table
from jaxplan.stats import summarize

ALPHA = 0.01
FAR = 2.0  # "far fewer": at least this ratio of means
LABELS = {"multistage": "Multi-stage", "drrt-noadv": "DRRT-noadv", "drrt-adv": "DRRT-adv",
          "mprrt-noadv": "MP-RRT-noadv", "mprrt-adv": "MP-RRT-adv"}


def _f(x, d=0):
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:,.{d}f}"


def _pos(x):
    """Counts are never negative: clip the t interval's lower end at 0."""
    return x if math.isnan(x) else max(x, 0.0)


def table_rows(table: Table, results: dict[str, list[dict]]) -> list[dict]:
    """One row per planner: our summary and the published figures."""
    pub = dict(table.published)
    rows = []
    for planner, recs in results.items():
        s = summarize(recs)
        p = pub.get(planner)
        rows.append(dict(
            planner=planner, trials=s["trials"],
            success=100 * s["success_rate"]["mean"], success_lo=100 * s["success_rate"]["lo"],
            success_hi=100 * s["success_rate"]["hi"],
            checks=s["collision_checks"]["mean"], checks_lo=_pos(s["collision_checks"]["lo"]),
            checks_hi=s["collision_checks"]["hi"],
            nn=s["nn_lookups"]["mean"], nn_lo=_pos(s["nn_lookups"]["lo"]),
            nn_hi=s["nn_lookups"]["hi"],
            time=s["time_s"]["mean"], time_std=s["time_s"]["std"], time_lo=s["time_s"]["lo"],
            time_hi=s["time_s"]["hi"], contacts=s["contacts"]["mean"],
            path_length=s["path_length"]["mean"],
            paper_success=p.success if p else None, paper_checks=p.checks if p else None,
            paper_nn=p.nn if p else None, paper_time=p.time if p else None,
            paper_time_std=p.std if p else None))
    return rows


def markdown(table: Table, rows: list[dict]) -> str:
    head = ("| Algorithm | S.R. % (95 % CI) | paper | C.C. (95 % CI) | paper | N.N. (95 % CI) "
            "| paper | Time s ± std (95 % CI) | paper |\n|---|---|---|---|---|---|---|---|---|\n")
    out = [f"**{table.title}** (`{table.scenario}`, {rows[0]['trials']} trials)\n\n", head]
    for r in rows:
        pt = _f(r["paper_time"], 2) + (f" ± {r['paper_time_std']:g}"
                                       if r["paper_time_std"] is not None else "")
        out.append(
            f"| {LABELS.get(r['planner'], r['planner'])} "
            f"| {r['success']:.0f} ({r['success_lo']:.0f}-{r['success_hi']:.0f}) "
            f"| {_f(r['paper_success'])} "
            f"| {_f(r['checks'])} ({_f(r['checks_lo'])}-{_f(r['checks_hi'])}) "
            f"| {_f(r['paper_checks'])} "
            f"| {_f(r['nn'])} ({_f(r['nn_lo'])}-{_f(r['nn_hi'])}) | {_f(r['paper_nn'])} "
            f"| {_f(r['time'], 2)} ± {_f(r['time_std'], 2)} ({_f(r['time_lo'], 2)}-"
            f"{_f(r['time_hi'], 2)}) | {pt} |\n")
    return "".join(out)


def csv_text(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if v is None else (f"{v:.6g}" if isinstance(v, float) else v))
                    for k, v in r.items()})
    return buf.getvalue()


# ---------------------------------------------------------------------------------------------
# Claims


def _times(recs):
    return np.array([r["time_s"] for r in recs if r["success"]])


def _vals(recs, key):
    return np.array([r[key] for r in recs], float)


def _less(a, b):
    """One-sided Mann-Whitney p-value that ``a`` tends to be smaller than ``b``."""
    if len(a) < 2 or len(b) < 2:
        return math.nan
    return float(st.mannwhitneyu(a, b, alternative="less").pvalue)


def _ratio(a, b):
    return float(np.mean(b) / np.mean(a)) if len(a) and len(b) and np.mean(a) > 0 else math.nan


def claims(exp: Experiment, results: dict[str, dict[str, list[dict]]]) -> list[dict]:
    """The four claims of RESULTS.md, each ``{claim, holds, criterion, evidence: [str]}``."""
    base = [p for p in exp.planners if p != "multistage"]
    if "multistage" not in exp.planners or not base:
        return []
    by_env: dict[str, list[Table]] = {}
    for t in exp.tables:
        by_env.setdefault(t.environment, []).append(t)

    def compare(env, key, far):
        ok, ev = True, []
        for t in by_env.get(env, []):
            ms = results[t.name]["multistage"]
            for b in base:
                other = results[t.name][b]
                a, c = (_times(ms), _times(other)) if key == "time" else (
                    _vals(ms, key), _vals(other, key))
                r, p = _ratio(a, c), _less(a, c)
                good = p < ALPHA and (r >= far if far else r > 1)
                ok &= bool(good)
                ev.append(f"{t.name} vs {b}: {r:.2f}x, p = {p:.1e}" + ("" if good else " (fails)"))
        return ok and bool(ev), ev

    out = []
    t_ok, t_ev = compare("dynamic", "time", None)
    c_ok, c_ev = compare("dynamic", "collision_checks", FAR)
    out.append(dict(claim="1. Dynamic: considerably faster than DRRT and MP-RRT, with far fewer "
                    "collision checks", holds=t_ok and c_ok,
                    criterion=f"every baseline: times (successful trials) and checks smaller by "
                    f"a one-sided Mann-Whitney test at p < {ALPHA}; checks at least {FAR:g}x "
                    "fewer", evidence=["time " + e for e in t_ev] + ["checks " + e for e in c_ev]))
    n_ok, n_ev = compare("dynamic", "nn_lookups", FAR)
    out.append(dict(claim="2. Dynamic: far fewer nearest-neighbour lookups", holds=n_ok,
                    criterion=f"every baseline: at least {FAR:g}x fewer, Mann-Whitney p < {ALPHA}",
                    evidence=n_ev))
    p_ok, p_ev = compare("partial", "time", None)
    margin = {env: np.mean([_ratio(_times(results[t.name]["multistage"]),
                                   _times(results[t.name][b]))
                            for t in by_env.get(env, []) for b in base] or [math.nan])
              for env in ("dynamic", "partial")}
    smaller = margin["partial"] < margin["dynamic"]
    out.append(dict(claim="3. Partially known: also faster, by a smaller margin",
                    holds=p_ok and bool(smaller),
                    criterion="every baseline slower by Mann-Whitney p < 0.01 in the partially "
                    "known tables, and the mean time ratio there below the dynamic tables' one",
                    evidence=p_ev + [f"mean time ratio: dynamic {margin['dynamic']:.2f}x, "
                                     f"partial {margin['partial']:.2f}x"]))
    ok, ev = True, []
    for t in by_env.get("dynamic", []) + by_env.get("partial", []):
        a = _times(results[t.name]["multistage"])
        for b in base:
            c = _times(results[t.name][b])
            p = float(st.levene(a, c, center="median").pvalue) if len(a) > 1 and len(c) > 1 \
                else math.nan
            good = np.std(a, ddof=1) < np.std(c, ddof=1) and p < ALPHA
            ok &= bool(good)
            ev.append(f"{t.name} vs {b}: std {np.std(a, ddof=1):.2f} vs {np.std(c, ddof=1):.2f} s,"
                      f" p = {p:.1e}" + ("" if good else " (fails)"))
    out.append(dict(claim="4. More consistent times (smaller spread)", holds=ok and bool(ev),
                    criterion=f"every baseline, dynamic and partial tables: smaller std of the "
                    f"time, Brown-Forsythe test p < {ALPHA}", evidence=ev))
    return out


# ---------------------------------------------------------------------------------------------
# Plots (matplotlib, the `plot` extra)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def sweep_plots(exp: Experiment, sweep: dict[int, dict[str, list[dict]]], folder) -> list[str]:
    """Time and success rate against the number of moving obstacles (the thesis's figures)."""
    plt = _plt()
    movers = sorted(sweep)
    names = []
    for what in ("time", "success"):
        fig, ax = plt.subplots(figsize=(6, 4), dpi=100)
        for p in exp.planners:
            s = [summarize(sweep[m][p]) for m in movers]
            if what == "time":
                y = [x["time_s"]["mean"] for x in s]
                lo = [x["time_s"]["mean"] - x["time_s"]["lo"] for x in s]
                hi = [x["time_s"]["hi"] - x["time_s"]["mean"] for x in s]
            else:
                y = [100 * x["success_rate"]["mean"] for x in s]
                lo = [100 * (x["success_rate"]["mean"] - x["success_rate"]["lo"]) for x in s]
                hi = [100 * (x["success_rate"]["hi"] - x["success_rate"]["mean"]) for x in s]
            ax.errorbar(movers, y, yerr=[np.nan_to_num(lo), np.nan_to_num(hi)], marker="o",
                        capsize=3, label=LABELS.get(p, p))
        ax.set_xlabel("moving obstacles")
        ax.set_ylabel("time to goal [s]" if what == "time" else "success rate [%]")
        ax.set_title(f"{exp.sweep.title}: {'time' if what == 'time' else 'success rate'}"
                     " (95 % CI)")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        name = f"{exp.sweep.name}-{what}.png"
        fig.tight_layout()
        fig.savefig(folder / name, metadata={"Software": None})
        plt.close(fig)
        names.append(name)
    return names


def table_plot(table: Table, rows: list[dict], folder) -> str:
    """Bars of time, checks and NN per planner with 95 % CIs; the paper's figures as marks."""
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.6), dpi=100)
    x = np.arange(len(rows))
    for ax, (key, label) in zip(axes, (("time", "time to goal [s]"), ("checks", "collision checks"),
                                       ("nn", "NN lookups")), strict=True):
        y = np.array([r[key] for r in rows], float)
        err = np.array([[r[key] - r[f"{key}_lo"], r[f"{key}_hi"] - r[key]] for r in rows]).T
        ax.bar(x, y, yerr=np.nan_to_num(err), capsize=3, color="#7aa6c2", label="jaxplan")
        pub = [r[f"paper_{key}"] for r in rows]
        if any(v is not None for v in pub):
            ax.plot(x, [np.nan if v is None else v for v in pub], "k_", markersize=18,
                    markeredgewidth=2, label="paper")
        ax.set_xticks(x, [LABELS.get(r["planner"], r["planner"]) for r in rows], rotation=30,
                      ha="right", fontsize=8)
        ax.set_title(label, fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(table.title, fontsize=11)
    fig.tight_layout()
    name = f"{table.name}.png"
    fig.savefig(folder / name, metadata={"Software": None})
    plt.close(fig)
    return name
