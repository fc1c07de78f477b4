"""Tables beside the published figures, ours/published per cell, the paper's four claims
tested, and plots.

Intervals (95 %, :mod:`jaxplan.stats`): Wilson for success rates; a BCa bootstrap of the mean
(fixed seed, so reruns are byte-identical; never below 0) for collision checks, NN lookups and
the other counts; t intervals for times, which are over the successful trials (as the paper
reports them). Published intervals are mean ± 1.96 std / sqrt(100) (100 runs per cell).

Claims are tested two ways, for every baseline, at level 0.01:

- unpaired: one-sided Mann-Whitney rank tests (times, counts) and Brown-Forsythe tests
  (spread), as if the planners had seen independent samples;
- paired: every planner sees the same worlds (trial i's draws depend only on i and the
  seed), so trials are matched by their ``trial`` number (for times: the trials both planners
  completed) and compared by one-sided Wilcoxon signed-rank tests on the differences. For the
  spread, the paired analogue of Brown-Forsythe: a Wilcoxon signed-rank test on the matched
  absolute deviations from each planner's median time, |t - median(t)|.

Both p-values and both verdicts are printed per comparison and per claim, with the criteria.

A published mean time is *within target* when ours lies within ±25 % of it or inside its
95 % interval. Per table, pairs of planners whose published intervals do not overlap are
checked for the same order of our mean times. The sweep is compared only with what RESULTS.md
states in words (the experiment file's ``sweep.published``); nothing is read off the figures.
"""

from __future__ import annotations

import csv
import io
import math
import warnings

import numpy as np
from scipy import stats as st

from jaxplan.reproduce.config import Experiment, Table
from jaxplan.scenario import load_scenario
from jaxplan.stats import summarize

ALPHA = 0.01
FAR = 2.0  # "far fewer": at least this ratio of means
PUBLISHED_TRIALS = 100  # runs per published cell
Z95 = 1.96
TARGET = 0.25  # "within target": ours within this fraction of the published mean time
LABELS = {"multistage": "Multi-stage", "rrt-epn": "RRT-EP/N", "drrt-noadv": "DRRT-noadv",
          "drrt-adv": "DRRT-adv", "mprrt-noadv": "MP-RRT-noadv", "mprrt-adv": "MP-RRT-adv",
          "rrtx": "RRTX (not in the paper)"}


def _f(x, d=0):
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:,.{d}f}"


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
            checks=s["collision_checks"]["mean"], checks_lo=s["collision_checks"]["lo"],
            checks_hi=s["collision_checks"]["hi"],
            nn=s["nn_lookups"]["mean"], nn_lo=s["nn_lookups"]["lo"],
            nn_hi=s["nn_lookups"]["hi"],
            time=s["time_s"]["mean"], time_std=s["time_s"]["std"], time_lo=s["time_s"]["lo"],
            time_hi=s["time_s"]["hi"], time_max=worst_time(recs), contacts=s["contacts"]["mean"],
            path_length=s["path_length"]["mean"],
            paper_success=p.success if p else None, paper_checks=p.checks if p else None,
            paper_nn=p.nn if p else None, paper_time=p.time if p else None,
            paper_time_std=p.std if p else None))
    return rows


def worst_time(recs: list[dict]) -> float:
    """The worst time to goal over the successful trials (NaN without one)."""
    t = [r["time_s"] for r in recs if r["success"]]
    return float(max(t)) if t else float("nan")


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
# Ours against the published figures, cell by cell

METRICS = ("success", "checks", "nn", "time")  # the CSV's metrics, as table_rows names them
CELL_COLUMNS = ("table", "planner", "metric", "ours", "ours_lo", "ours_hi", "ours_std",
                "ours_max", "published", "published_std")


def _num(x) -> str:
    """A CSV number: empty for missing or NaN, else 8 significant digits."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return ""
    return f"{x:.8g}"


def cell_rows(tables: list[tuple[Table, list[dict]]]) -> list[dict]:
    """One row per table x planner x metric (success %, checks, nn, time s), ours with its
    95 % interval beside the published figure (for times also our std and worst time, and the
    published std)."""
    out = []
    for t, rows in tables:
        for r in rows:
            for m in METRICS:
                out.append(dict(table=t.name, planner=r["planner"], metric=m, ours=r[m],
                                ours_lo=r[f"{m}_lo"], ours_hi=r[f"{m}_hi"],
                                ours_std=r["time_std"] if m == "time" else None,
                                ours_max=r["time_max"] if m == "time" else None,
                                published=r[f"paper_{m}"],
                                published_std=r["paper_time_std"] if m == "time" else None))
    return out


def cells_csv(rows: list[dict]) -> str:
    """``reproduction-cells.csv``: columns :data:`CELL_COLUMNS`, deterministic text."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CELL_COLUMNS)
    for r in rows:
        w.writerow([r["table"], r["planner"], r["metric"]]
                   + [_num(r[k]) for k in CELL_COLUMNS[3:]])
    return buf.getvalue()


def published_interval(mean: float, std: float | None, n: int = PUBLISHED_TRIALS):
    """The published mean's 95 % interval, mean ± 1.96 std / sqrt(n); None without a std."""
    if std is None:
        return None
    half = Z95 * std / math.sqrt(n)
    return (mean - half, mean + half)


def time_target(ours: float, published: float | None, std: float | None) -> dict | None:
    """Whether our mean time is within target of a published one (None: nothing published).

    ``near``: within ±25 % of the published mean; ``inside``: inside its 95 % interval. Without
    a time of ours (no successful trial) neither holds."""
    if published is None:
        return None
    iv = published_interval(published, std)
    have = ours is not None and not math.isnan(ours)
    near = have and abs(ours - published) <= TARGET * published
    inside = have and iv is not None and iv[0] <= ours <= iv[1]
    return dict(near=bool(near), inside=bool(inside), within=bool(near or inside))


def target_count(tables: list[tuple[Table, list[dict]]]) -> tuple[int, int]:
    """(published mean times within target, published mean times)."""
    hits = [time_target(r["time"], r["paper_time"], r["paper_time_std"])
            for _, rows in tables for r in rows]
    hits = [h for h in hits if h is not None]
    return sum(h["within"] for h in hits), len(hits)


def _ratio_text(ours, published) -> str:
    if published is None or ours is None or math.isnan(ours) or published == 0:
        return "-"
    return f"{ours / published:.2f}"


def ratio_markdown(tables: list[tuple[Table, list[dict]]], fitted: tuple[str, ...] = ()) -> str:
    """Ours / published for every table x planner and metric, and the time target column;
    the hits counted apart on the ``fitted`` tables and the others (held out)."""
    out = ["| Table | Algorithm | Time | S.R. | C.C. | N.N. | Time within target |\n",
           "|---|---|---|---|---|---|---|\n"]
    for t, rows in tables:
        for r in rows:
            h = time_target(r["time"], r["paper_time"], r["paper_time_std"])
            verdict = "-" if h is None else ", ".join(
                [w for w, ok in (("±25 %", h["near"]), ("in the 95 % interval", h["inside"]))
                 if ok]) or "no"
            out.append(f"| {t.name} | {LABELS.get(r['planner'], r['planner'])} | "
                       + " | ".join(_ratio_text(r[m], r[f"paper_{m}"])
                                    for m in ("time", "success", "checks", "nn"))
                       + f" | {verdict} |\n")
    k, n = target_count(tables)
    out.append(f"\n**{k} of {n} published mean times within target** (ours within ±25 % of "
               "the published mean, or inside its 95 % interval, mean ± 1.96 std / "
               f"sqrt({PUBLISHED_TRIALS})).")
    if fitted:
        fk, fn = target_count([(t, r) for t, r in tables if t.name in fitted])
        hk, hn = target_count([(t, r) for t, r in tables if t.name not in fitted])
        out.append(f" Held out: **{hk} of {hn}**; on the fitted tables "
                   f"({', '.join(f'`{n}`' for n in fitted)}): {fk} of {fn}.")
    out.append("\n")
    return "".join(out)


def orderings(rows: list[dict]) -> dict:
    """Pairs of planners whose published time intervals do not overlap (the gap exceeds the
    two half-widths), split by whether our mean times are in the same order.

    Returns ``{matching: [...], mismatching: [...], unseparated: int, untimed: int}``; each
    pair is ``(faster, slower, published faster, published slower, ours faster, ours slower)``,
    named by the published order; ``untimed``: separated pairs where one of ours has no time
    (no successful trial). Planners without a published time and std are left out."""
    out = dict(matching=[], mismatching=[], unseparated=0, untimed=0)
    pub = [r for r in rows if r["paper_time"] is not None and r["paper_time_std"] is not None]
    for i, a in enumerate(pub):
        for b in pub[i + 1:]:
            ia = published_interval(a["paper_time"], a["paper_time_std"])
            ib = published_interval(b["paper_time"], b["paper_time_std"])
            if not (ia[1] < ib[0] or ib[1] < ia[0]):
                out["unseparated"] += 1
                continue
            if math.isnan(a["time"]) or math.isnan(b["time"]):
                out["untimed"] += 1
                continue
            fast, slow = (a, b) if a["paper_time"] < b["paper_time"] else (b, a)
            pair = (fast["planner"], slow["planner"], fast["paper_time"], slow["paper_time"],
                    fast["time"], slow["time"])
            out["matching" if fast["time"] < slow["time"] else "mismatching"].append(pair)
    return out


def orderings_markdown(tables: list[tuple[Table, list[dict]]]) -> str:
    out = []
    for t, rows in tables:
        o = orderings(rows)
        n = len(o["matching"]) + len(o["mismatching"])
        untimed = (f"; {o['untimed']} separated pairs without a time of ours"
                   if o["untimed"] else "")
        out.append(f"- **{t.name}**: {len(o['matching'])} of {n} separated pairs in the "
                   f"published order ({o['unseparated']} pairs not separated in the paper"
                   f"{untimed})\n")
        for what in ("matching", "mismatching"):
            for f, s, pf, ps, of, os_ in o[what]:
                out.append(f"  - {what}: {LABELS.get(f, f)} < {LABELS.get(s, s)}: published "
                           f"{pf:.2f} vs {ps:.2f} s, ours {of:.2f} vs {os_:.2f} s\n")
    return "".join(out)


def sweep_comparison(exp: Experiment, summaries: dict[int, dict[str, dict]]) -> list[dict]:
    """Our sweep figures beside the published ones stated in text (``sweep.published``):
    one row per figure and mover count."""
    out = []
    if not exp.sweep:
        return out
    for f in exp.sweep.published:
        for m in f.movers:
            s = summaries.get(m, {}).get(f.planner)
            if s is None:
                continue
            if f.metric == "time":
                ours, lo, hi = (s["time_s"][k] for k in ("mean", "lo", "hi"))
            else:
                ours, lo, hi = (100 * s["success_rate"][k] for k in ("mean", "lo", "hi"))
            mid = (f.low + f.high) / 2
            overlap = (not math.isnan(lo) and not math.isnan(hi)
                       and lo <= f.high and f.low <= hi)
            out.append(dict(planner=f.planner, metric=f.metric, movers=m, ours=ours,
                            ours_lo=lo, ours_hi=hi, low=f.low, high=f.high,
                            ratio=ours / mid if mid else math.nan, overlap=bool(overlap)))
    return out


def sweep_comparison_markdown(rows: list[dict]) -> str:
    if not rows:
        return ""
    out = ["| Algorithm | Metric | Moving obstacles | Ours (95 % CI) | Published (text) "
           "| Ours / published | Published inside our 95 % CI |\n",
           "|---|---|---|---|---|---|---|\n"]
    for r in rows:
        unit, d = (" s", 2) if r["metric"] == "time" else (" %", 0)
        pub = (f"about {r['low']:g}" if r["low"] == r["high"]
               else f"{r['low']:g}-{r['high']:g}") + unit
        out.append(f"| {LABELS.get(r['planner'], r['planner'])} | {r['metric']} | {r['movers']} "
                   f"| {_f(r['ours'], d)} ({_f(r['ours_lo'], d)}-{_f(r['ours_hi'], d)}){unit} "
                   f"| {pub} | {_f(r['ratio'], 2)} | {'yes' if r['overlap'] else 'no'} |\n")
    return "".join(out)


def calibration_markdown(exp: Experiment) -> str:
    """The ``[calibration]`` table as a section body (empty without one)."""
    c = exp.calibration
    if c is None:
        return ""

    def stated(v):
        return "not stated" if v is None else v

    titles = {t.name: t.title for t in exp.tables}
    fitted = f"`{c.table}` ({titles[c.table]})" if c.table else "not stated"
    out = [f"- fitted on: {fitted}\n"]
    if c.price_table:
        out.append(f"- the check price per known obstacle (`check_price_per_box`) fitted on: "
                   f"`{c.price_table}` ({titles[c.price_table]}), the others held\n")
    out += [f"- seed: {stated(c.seed)} (the reported trials use seed {exp.seed})\n",
            f"- trials per planner at the fit: {stated(c.trials)}\n",
            f"- command: {'`' + c.command + '`' if c.command else 'not stated'}\n\n"]
    if c.parameters:
        out += ["| Parameter | Fitted value |\n|---|---|\n"]
        out += [f"| `{k}` | {v:.6g} |\n" for k, v in c.parameters]
        out.append("\n")
    for table, res in ((c.table, c.residuals), (c.price_table, c.price_residuals)):
        if res:
            out += [f"| Algorithm | Residual log(ours / published mean time), `{table}` "
                    "| ours / published |\n", "|---|---|---|\n"]
            out += [f"| {LABELS.get(k, k)} | {v:+.3f} | {math.exp(v):.3f} |\n" for k, v in res]
            out.append("\n")
    others = [t.name for t in exp.tables if t.name not in c.fitted_tables]
    sweep = f" and the sweep (`{exp.sweep.name}`)" if exp.sweep else ""
    if c.table:
        named = " and ".join(f"`{n}`" for n in c.fitted_tables)
        out.append(f"Only {named} {'was' if len(c.fitted_tables) == 1 else 'were'} fitted, on "
                   f"seeds other than the reported ones. The other tables "
                   f"({', '.join(f'`{n}`' for n in others) or 'none'}){sweep} are "
                   "validation: nothing was fitted on them.\n")
    else:
        out.append("The calibration does not name the table it was fitted on.\n")
    return "".join(out)


# ---------------------------------------------------------------------------------------------
# Claims


def _times(recs):
    return np.array([r["time_s"] for r in recs if r["success"]])


def _vals(recs, key):
    return np.array([r[key] for r in recs], float)


def matched(a_recs: list[dict], b_recs: list[dict], key: str) -> tuple[np.ndarray, np.ndarray]:
    """Values of ``key`` on the trials both cells ran, matched by the record's ``trial``; for
    ``time_s`` only the trials both planners completed (sorted by trial)."""
    a, b = {r["trial"]: r for r in a_recs}, {r["trial"]: r for r in b_recs}
    trials = sorted(set(a) & set(b))
    if key == "time_s":
        trials = [i for i in trials if a[i]["success"] and b[i]["success"]]
    return (np.array([a[i][key] for i in trials], float),
            np.array([b[i][key] for i in trials], float))


def _less(a, b):
    """One-sided Mann-Whitney p-value that ``a`` tends to be smaller than ``b``."""
    if len(a) < 2 or len(b) < 2:
        return math.nan
    return float(st.mannwhitneyu(a, b, alternative="less").pvalue)


def _paired_less(a, b):
    """One-sided Wilcoxon signed-rank p-value that ``a - b`` tends to be negative (matched
    pairs); 1 when every difference is zero, NaN with fewer than two pairs."""
    if len(a) < 2:
        return math.nan
    if np.all(a == b):
        return 1.0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return float(st.wilcoxon(a, b, alternative="less").pvalue)


def _ratio(a, b):
    return float(np.mean(b) / np.mean(a)) if len(a) and len(b) and np.mean(a) > 0 else math.nan


def _std(a):
    return float(np.std(a, ddof=1)) if len(a) > 1 else math.nan


def _word(ok: bool) -> str:
    return "holds" if ok else "fails"


def compare(a_recs: list[dict], b_recs: list[dict], key: str, far: float | None) -> dict:
    """Is ``a`` (multi-stage) smaller than ``b`` in ``key``, unpaired and paired?

    ``time_s`` uses the successful trials (paired: those both completed). With ``far``, the
    ratio of means must also reach it, else exceed 1."""
    if key == "time_s":
        a, b = _times(a_recs), _times(b_recs)
    else:
        a, b = _vals(a_recs, key), _vals(b_recs, key)
    pa, pb = matched(a_recs, b_recs, key)
    r, p = _ratio(a, b), _less(a, b)
    rp, pp = _ratio(pa, pb), _paired_less(pa, pb)

    def good(ratio, pval):
        return bool(pval < ALPHA and (ratio >= far if far else ratio > 1))

    return dict(ratio=r, p=p, holds=good(r, p), n_paired=len(pa), ratio_paired=rp,
                p_paired=pp, holds_paired=good(rp, pp))


def spread(a_recs: list[dict], b_recs: list[dict]) -> dict:
    """Are ``a``'s times less spread than ``b``'s? Unpaired: smaller std and a Brown-Forsythe
    test; paired (trials both completed): smaller std and a one-sided Wilcoxon signed-rank
    test on the matched absolute deviations from each planner's median time."""
    a, b = _times(a_recs), _times(b_recs)
    p = float(st.levene(a, b, center="median").pvalue) if len(a) > 1 and len(b) > 1 \
        else math.nan
    pa, pb = matched(a_recs, b_recs, "time_s")
    da = np.abs(pa - np.median(pa)) if len(pa) else pa
    db = np.abs(pb - np.median(pb)) if len(pb) else pb
    pp = _paired_less(da, db)
    return dict(std=_std(a), std_other=_std(b), p=p,
                holds=bool(_std(a) < _std(b) and p < ALPHA), n_paired=len(pa),
                std_paired=_std(pa), std_other_paired=_std(pb), p_paired=pp,
                holds_paired=bool(_std(pa) < _std(pb) and pp < ALPHA))


def _line(name: str, c: dict) -> str:
    return (f"{name}: {c['ratio']:.2f}x, Mann-Whitney p = {c['p']:.1e} ({_word(c['holds'])}); "
            f"paired on {c['n_paired']} trials: {c['ratio_paired']:.2f}x, Wilcoxon p = "
            f"{c['p_paired']:.1e} ({_word(c['holds_paired'])})")


PAIRED = ("paired: the same on trials matched by their `trial` number (times: trials both "
          "planners completed), one-sided Wilcoxon signed-rank test, ratio of the matched "
          "means")


PAPER_BASELINES = ("drrt-noadv", "drrt-adv", "mprrt-noadv", "mprrt-adv")


def claims(exp: Experiment, results: dict[str, dict[str, list[dict]]]) -> list[dict]:
    """The four claims of RESULTS.md (multi-stage against the paper's baselines), and the
    thesis's statement on RRT-EP/N when the experiment runs it; each ``{claim, holds,
    holds_paired, criterion, evidence: [str]}`` (``holds``: the unpaired verdict)."""
    base = [p for p in exp.planners if p in PAPER_BASELINES]
    if "multistage" not in exp.planners or not base:
        return []
    by_env: dict[str, list[Table]] = {}
    for t in exp.tables:
        by_env.setdefault(t.environment, []).append(t)

    def tests(env, key, far):
        out = []
        for t in by_env.get(env, []):
            ms = results[t.name]["multistage"]
            for b in base:
                out.append((f"{t.name} vs {b}", compare(ms, results[t.name][b], key, far)))
        return out

    def verdict(cs, which):
        return bool(cs) and all(c[which] for _, c in cs)

    out = []
    tt = tests("dynamic", "time_s", None)
    cc = tests("dynamic", "collision_checks", FAR)
    out.append(dict(
        claim="1. Dynamic: considerably faster than DRRT and MP-RRT, with far fewer collision "
        "checks", holds=verdict(tt, "holds") and verdict(cc, "holds"),
        holds_paired=verdict(tt, "holds_paired") and verdict(cc, "holds_paired"),
        criterion=f"every baseline: times (successful trials) and checks smaller by a "
        f"one-sided Mann-Whitney test at p < {ALPHA}; checks at least {FAR:g}x fewer; {PAIRED}",
        evidence=["time " + _line(n, c) for n, c in tt] + ["checks " + _line(n, c)
                                                            for n, c in cc]))
    nn = tests("dynamic", "nn_lookups", FAR)
    out.append(dict(
        claim="2. Dynamic: far fewer nearest-neighbour lookups", holds=verdict(nn, "holds"),
        holds_paired=verdict(nn, "holds_paired"),
        criterion=f"every baseline: at least {FAR:g}x fewer, Mann-Whitney p < {ALPHA}; {PAIRED}",
        evidence=[_line(n, c) for n, c in nn]))
    pt = tests("partial", "time_s", None)
    dyn = tt
    margin = {w: {env: float(np.mean([c[r] for _, c in cs])) if cs else math.nan
                  for env, cs in (("dynamic", dyn), ("partial", pt))}
              for w, r in (("unpaired", "ratio"), ("paired", "ratio_paired"))}
    smaller = {w: bool(m["partial"] < m["dynamic"]) for w, m in margin.items()}
    out.append(dict(
        claim="3. Partially known: also faster, by a smaller margin",
        holds=verdict(pt, "holds") and smaller["unpaired"],
        holds_paired=verdict(pt, "holds_paired") and smaller["paired"],
        criterion=f"every baseline slower by Mann-Whitney p < {ALPHA} in the partially known "
        "tables, and the mean time ratio there below the dynamic tables' one; " + PAIRED,
        evidence=[_line(n, c) for n, c in pt] + [
            f"mean time ratio: dynamic {m['dynamic']:.2f}x, partial {m['partial']:.2f}x "
            f"({w})" for w, m in margin.items()]))
    sp = []
    for t in by_env.get("dynamic", []) + by_env.get("partial", []):
        for b in base:
            sp.append((f"{t.name} vs {b}", spread(results[t.name]["multistage"],
                                                  results[t.name][b])))
    out.append(dict(
        claim="4. More consistent times (smaller spread)", holds=verdict(sp, "holds"),
        holds_paired=verdict(sp, "holds_paired"),
        criterion=f"every baseline, dynamic and partial tables: smaller std of the time, "
        f"Brown-Forsythe test p < {ALPHA}; paired: on the trials both planners completed "
        "(matched by `trial`), smaller std and a one-sided Wilcoxon signed-rank test on the "
        f"matched absolute deviations from each planner's median time, p < {ALPHA}",
        evidence=[f"{n}: std {c['std']:.2f} vs {c['std_other']:.2f} s, Brown-Forsythe p = "
                  f"{c['p']:.1e} ({_word(c['holds'])}); paired on {c['n_paired']} trials: std "
                  f"{c['std_paired']:.2f} vs {c['std_other_paired']:.2f} s, Wilcoxon on "
                  f"|t - median| p = {c['p_paired']:.1e} ({_word(c['holds_paired'])})"
                  for n, c in sp]))
    if "rrt-epn" in exp.planners:
        out.append(_epn_claim(exp, by_env, results, base))
    return out


def _epn_claim(exp, by_env, results, base) -> dict:
    """RRT-EP/N (shared/paper/RRT-EPN.md, "published behaviour"): far more checks than
    multi-stage, and in the dynamic tables second in time, behind multi-stage only."""
    cc = [(f"{t.name}: multistage vs rrt-epn", compare(results[t.name]["multistage"],
                                                       results[t.name]["rrt-epn"],
                                                       "collision_checks", FAR))
          for t in exp.tables]
    tt = [(f"{t.name}: rrt-epn vs {b}", compare(results[t.name]["rrt-epn"],
                                                results[t.name][b], "time_s", None))
          for t in by_env.get("dynamic", []) for b in base]

    def verdict(cs, which):
        return bool(cs) and all(c[which] for _, c in cs)

    return dict(
        claim="5. (thesis) RRT-EP/N: far more collision checks than multi-stage; in the "
        "dynamic tables faster than DRRT and MP-RRT",
        holds=verdict(cc, "holds") and verdict(tt, "holds"),
        holds_paired=verdict(cc, "holds_paired") and verdict(tt, "holds_paired"),
        criterion=f"every table: multi-stage's checks at least {FAR:g}x fewer, Mann-Whitney "
        f"p < {ALPHA}; dynamic tables: RRT-EP/N's times smaller than every baseline's, "
        f"Mann-Whitney p < {ALPHA}; {PAIRED}",
        evidence=["checks " + _line(n, c) for n, c in cc] + ["time " + _line(n, c)
                                                             for n, c in tt])


# ---------------------------------------------------------------------------------------------
# Plots (matplotlib, the `plot` extra)


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def sweep_summaries(exp: Experiment, sweep: dict[int, dict[str, list[dict]]]
                    ) -> dict[int, dict[str, dict]]:
    """:func:`summarize` of every sweep cell, once."""
    return {m: {p: summarize(sweep[m][p]) for p in exp.planners} for m in sorted(sweep)}


def sweep_plots(exp: Experiment, summaries: dict[int, dict[str, dict]], folder) -> list[str]:
    """Time and success rate against the number of moving obstacles (the thesis's figures);
    ``summaries`` from :func:`sweep_summaries`."""
    plt = pyplot()
    movers = sorted(summaries)
    names = []
    for what in ("time", "success"):
        fig, ax = plt.subplots(figsize=(6, 4), dpi=100)
        for p in exp.planners:
            s = [summaries[m][p] for m in movers]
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
        save_figure(fig, folder, name)
        names.append(name)
    return names


def table_plot(table: Table, rows: list[dict], folder) -> str:
    """Bars of time, checks and NN per planner with 95 % CIs; the paper's figures as marks."""
    plt = pyplot()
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
    save_figure(fig, folder, name)
    return name


def save_figure(fig, folder, name: str) -> None:
    """Write a figure as PNG atomically (a failed write is one line, no partial file)."""
    from pathlib import Path

    from jaxplan import outputs

    try:
        with outputs.atomic_path(Path(folder) / name) as tmp:
            fig.savefig(tmp, format="png", metadata={"Software": None})
    finally:
        pyplot().close(fig)


COST_FIELDS = ("cost_units", "validation_checks", "collision_checks", "busy_ticks",
               "waited_ticks", "path_length", "time_s")


def cost_rows(exp: Experiment, tables: dict[str, dict[str, list[dict]]]) -> list[dict]:
    """Where each cell's compute went (the records' cost breakdown, :mod:`jaxplan.cost`):
    time units spent per simulated second, the share of checks spent validating, ticks busy,
    seconds waited, path length. Cells whose records predate the breakdown are left out."""
    dt = {t.name: load_scenario(t.scenario).clock.dt for t in exp.tables}
    rows = []
    for t in exp.tables:
        for planner, recs in tables[t.name].items():
            if not recs or any(f not in r for r in recs for f in COST_FIELDS):
                continue
            col = {f: np.array([r[f] for r in recs], float) for f in COST_FIELDS}
            checks = col["collision_checks"].sum()
            rows.append(dict(
                table=t.name, planner=planner,
                units_per_s=float(np.mean(col["cost_units"] / col["time_s"])),
                validation=float(col["validation_checks"].sum() / checks) if checks else 0.0,
                busy_s=float(np.mean(col["busy_ticks"]) * dt[t.name]),
                waited_s=float(np.mean(col["waited_ticks"]) * dt[t.name]),
                path=float(np.mean(col["path_length"]))))
    return rows


def cost_markdown(rows: list[dict], budget: float | None) -> str:
    if not rows:
        return ""
    head = f"Budget: {budget:,.0f} time units per simulated second.\n" if budget else ""
    lines = [head, "| Table | Algorithm | units spent / s | checks validating | busy s | "
             "waited s | path length |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['table']} | {LABELS.get(r['planner'], r['planner'])} | "
                     f"{r['units_per_s']:,.0f} | {100 * r['validation']:.0f} % | "
                     f"{r['busy_s']:.2f} | {r['waited_s']:.2f} | {r['path']:,.0f} |")
    return "\n".join(lines) + "\n"
