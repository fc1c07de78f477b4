"""Do the paper's claims survive the quantities it leaves unstated? (``jaxplan robustness``)

Each *level* changes one unstated quantity of the frozen model (the experiment's calibration,
its scenarios or a planner's configuration) and re-runs the cells that change; a
two-level fractional factorial 2^(5-1) (``E = ABCD``, resolution V) varies five of them at once.
Every level runs the same trials (``fold_in(key(seed), i)``: common random numbers), so the
claims are tested on matched pairs: for each claim, one paired one-sided Wilcoxon signed-rank
test per (table, baseline) pair, Holm-corrected over the claim's pairs at :data:`ALPHA`, with
the claim's effect thresholds. The worst pair (largest corrected p) is reported with its
effect, the ratio of matched means baseline / multi-stage, and a paired bootstrap 95 %
interval of it.

Cells are written one file each (``<out>/<level>/<cell>.jsonl``, atomically, with a closing
line holding the level's fingerprint), so an interrupted run resumes where it stopped.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from collections.abc import Callable
from pathlib import Path

import jax
import numpy as np
from scipy import stats as st

from jaxplan import experiment, outputs, runtime, world
from jaxplan.planners.drrt import make_drrt
from jaxplan.planners.mprrt import make_mprrt
from jaxplan.planners.params import set_param
from jaxplan.planners.registry import configured
from jaxplan.reproduce.analysis import FAR, PAPER_BASELINES, matched
from jaxplan.reproduce.cells import capacities, cell_params
from jaxplan.reproduce.config import Cell, Experiment
from jaxplan.scenario import Scenario, load_scenario
from jaxplan.trees import rrt

ALPHA = 0.05  # family-wise level of each claim (Holm over its pairs)
PLANNERS = ("multistage", *PAPER_BASELINES)
FIELDS = ("trial", "success", "time_s", "collision_checks", "nn_lookups")


@dataclasses.dataclass(frozen=True)
class Level:
    """One setting of the unstated quantities: what it changes, and which cells it re-runs."""

    name: str  # file-name safe
    quantity: str  # what is varied, in words
    value: str  # the level, in words
    calibration: tuple[tuple[str, float], ...] = ()  # factors on fitted values (name, x)
    absolute: tuple[tuple[str, float], ...] = ()  # fitted values replaced (name, value)
    scenario: tuple[tuple[str, object], ...] = ()  # ("clock.dt", 0.02), ("movers.model", ...)
    variant: str = ""  # a planner configuration: "nosmooth", "lazy", "capacity1024"
    params: tuple[tuple[str, str, float], ...] = ()  # (planner, name, value)
    planners: tuple[str, ...] = PLANNERS  # the planners it re-runs (others: the base level's)
    tables: tuple[str, ...] | None = None  # the tables it re-runs (None: every table)
    sweep: bool = True  # whether it re-runs the mover sweep

    def fingerprint(self, exp: Experiment, trials: int) -> str:
        d = dict(dataclasses.asdict(self), experiment=exp.fingerprint(), trials=trials)
        return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()
                              ).hexdigest()[:16]


def _movers(**kw):
    return tuple((f"movers.{k}", v) for k, v in kw.items())


def levels() -> list[Level]:
    """The one-at-a-time levels of issue 31's item 5 (the base level first)."""
    dyn = ("dynamic-office", "dynamic-800")
    part = ("partial-office", "partial-800", "unknown-office")
    out = [Level("base", "the frozen model", "as fitted")]
    out += [Level(f"budget-x{f:g}", "compute budget (checks_per_second)", f"{f:g}x fitted",
                  calibration=(("checks_per_second", f),)) for f in (0.5, 2.0)]
    out += [Level(f"speed-{v:g}", "robot speed", f"{v:g} units/s",
                  absolute=(("robot_speed", v),)) for v in (170.0, 300.0)]
    out += [Level("nn-0", "lookup price (nn_weight)", "0", absolute=(("nn_weight", 0.0),)),
            Level("nn-x4", "lookup price (nn_weight)", "4x fitted",
                  calibration=(("nn_weight", 4.0),))]
    out += [Level("beta-0", "check price per known obstacle (beta)", "0",
                  absolute=(("check_price_per_box", 0.0),)),
            Level("beta-x2.5", "check price per known obstacle (beta)", "2.5x fitted",
                  calibration=(("check_price_per_box", 2.5),))]
    out += [Level(f"dt-{v:g}", "planner period dt", f"{v:g} s", scenario=(("clock.dt", v),))
            for v in (0.02, 0.1)]
    out += [Level(f"turns-{v:g}", "movers' heading changes", f"every {v:g} s on average",
                  scenario=_movers(turn_interval=v), tables=dyn) for v in (0.25, 5.0)]
    out += [Level("brownian", "movers' motion", "Brownian heading (1 rad/sqrt s)",
                  scenario=_movers(model="brownian", heading_noise=1.0), tables=dyn),
            Level("billiard", "movers' motion", "billiard (straight, bouncing)",
                  scenario=_movers(turn_interval=1e6), tables=dyn)]
    out += [Level(f"sensing-{v:g}", "sensing radius", f"{v:g} units",
                  scenario=(("sensing.radius", v),), tables=part, sweep=False)
            for v in (30.0, 120.0)]
    out += [Level("nosmooth", "baselines' smoothing", "off", variant="nosmooth",
                  planners=PAPER_BASELINES),
            Level("lazy-forest", "MP-RRT's forest validation", "lazy (main trees only)",
                  variant="lazy", planners=("mprrt-noadv", "mprrt-adv")),
            Level("capacity-1024", "baselines' tree capacity", "1,024 nodes per tree",
                  variant="capacity1024", planners=PAPER_BASELINES)]
    out += [Level(f"vicinity-{v:g}", "multi-stage vicinity", f"{v:g} units",
                  params=(("multistage", "vicinity", v),), planners=("multistage",))
            for v in (20.0, 80.0)]
    return out


# The fractional factorial's factors: (name, low level, high level).
FACTORS = (
    ("budget", dict(calibration=(("checks_per_second", 0.5),)),
     dict(calibration=(("checks_per_second", 2.0),))),
    ("speed", dict(absolute=(("robot_speed", 170.0),)), dict(absolute=(("robot_speed", 300.0),))),
    ("beta", dict(absolute=(("check_price_per_box", 0.0),)),
     dict(calibration=(("check_price_per_box", 2.5),))),
    ("dt", dict(scenario=(("clock.dt", 0.02),)), dict(scenario=(("clock.dt", 0.1),))),
    ("movers", dict(scenario=_movers(turn_interval=0.25)),
     dict(scenario=_movers(turn_interval=5.0))),
)


def design() -> list[tuple[int, ...]]:
    """The 16 runs of the 2^(5-1) design in standard order: signs of A..D, ``E = ABCD``."""
    runs = []
    for i in range(16):
        s = [1 if (i >> k) & 1 else -1 for k in range(4)]
        runs.append((*s, s[0] * s[1] * s[2] * s[3]))
    return runs


def factorial_levels(tables: tuple[str, ...]) -> list[Level]:
    out = []
    for i, signs in enumerate(design()):
        kw: dict = dict(calibration=(), absolute=(), scenario=())
        for (_, lo, hi), sgn in zip(FACTORS, signs, strict=True):
            for k, v in (hi if sgn > 0 else lo).items():
                kw[k] = kw[k] + v
        words = " ".join(f"{n}{'+' if s > 0 else '-'}" for (n, _, _), s in
                         zip(FACTORS, signs, strict=True))
        out.append(Level(f"factorial-{i:02d}", "fractional factorial 2^(5-1)", words,
                         tables=tables, sweep=False, **kw))
    return out


def _replace_path(sc: Scenario, path: str, value) -> Scenario:
    part, field = path.split(".")
    return dataclasses.replace(sc, **{part: dataclasses.replace(getattr(sc, part),
                                                                **{field: value})})


def scenario_for(level: Level, exp: Experiment, name: str, movers: int | None) -> Scenario:
    sc = load_scenario(name)
    values = dict(exp.calibration.parameters) if exp.calibration else {}
    for k, f in level.calibration:
        values[k] = values.get(k, 0.0) * f
    values.update(dict(level.absolute))
    sc = sc.with_robot_speed(values.get("robot_speed")).with_check_price(
        values.get("check_price_per_box"))
    for path, value in level.scenario:
        sc = _replace_path(sc, path, value)
    if movers is not None:
        sc = dataclasses.replace(sc, name=f"{sc.name}-{movers}-movers",
                                 movers=dataclasses.replace(sc.movers, count=movers))
    return sc


def cost_for(level: Level, exp: Experiment) -> dict[str, float]:
    """The budget and lookup price of ``level``: the fitted ones, scaled or replaced. A
    change of beta keeps the office's fit (``r = r_o (1 + n_o beta)``,
    :mod:`scripts.calibrate`), so the office's trials stay as fitted."""
    cal = exp.calibration
    base = dict(cal.parameters) if cal else {}
    cps, w = base.get("checks_per_second"), base.get("nn_weight")
    beta0 = base.get("check_price_per_box", 0.0)
    beta = dict(level.absolute).get("check_price_per_box",
                                    beta0 * dict(level.calibration).get("check_price_per_box",
                                                                        1.0))
    if beta != beta0 and cps is not None:
        n_o = fitted_table_known(exp)
        scale = (1 + n_o * beta) / (1 + n_o * beta0)
        cps, w = cps * scale, (w or 0.0) * scale
    for k, f in level.calibration:
        if k == "checks_per_second":
            cps = cps * f
        if k == "nn_weight":
            w = w * f
    ab = dict(level.absolute)
    cps, w = ab.get("checks_per_second", cps), ab.get("nn_weight", w)
    return {k: v for k, v in (("checks_per_second", cps), ("nn_weight", w)) if v is not None}


def known_at_start(sc: Scenario) -> int:
    """How many obstacles the scenario's planners know at the start (the check price's ``n``;
    the dynamic office's 66 stay known throughout: boxes, movers, walls)."""
    wp = world.make_params(sc)
    ws = world.reset(jax.random.key(0), wp)
    return int(np.sum(np.asarray(world.known_obstacles(wp, ws)[1])))


def fitted_table_known(exp: Experiment) -> int:
    """``n_o``: the known obstacles of the table the budget was fit on (scripts/calibrate.py)."""
    table = next(t for t in exp.tables if t.name == exp.calibration.table)
    return known_at_start(load_scenario(table.scenario))


def planner_for(level: Level, name: str, exp: Experiment):
    """The planner of ``name`` at ``level``: the experiment's (its static settings), or the
    level's variant of it."""
    static = exp.static_of(name)
    if not level.variant or name not in level.planners:
        return configured(name, static)
    if level.variant == "capacity1024":
        return configured(name, (("tree_capacity", 1024),))
    adv = name.endswith("-adv")
    make = make_drrt if name.startswith("drrt") else make_mprrt
    cap = dict(static).get("tree_capacity", rrt.PLANNER_RRT.capacity)
    tree = dataclasses.replace(rrt.PLANNER_RRT, capacity=int(cap))
    if level.variant == "nosmooth":
        return make(adv, smooth=False, rrt=tree)
    if level.variant == "lazy":
        return make(adv, validation="tree-lazy", rrt=tree)
    raise ValueError(f"unknown variant {level.variant!r}")


def same_as_table(exp: Experiment, movers: int) -> str | None:
    """The table whose cells a sweep point is (its scenario at its own mover count), if any."""
    sw = exp.sweep
    if load_scenario(sw.scenario).movers.count != movers:
        return None
    return next((t.name for t in exp.tables if t.scenario == sw.scenario), None)


def cells_of(level: Level, exp: Experiment) -> list[tuple[str, str, int | None, str]]:
    """``(key, scenario, movers, planner)`` of every cell ``level`` re-runs (a sweep point
    that is a table's cell is that cell: not run twice)."""
    out = []
    runs = [t.name for t in exp.tables if level.tables is None or t.name in level.tables]
    for t in exp.tables:
        if t.name in runs:
            out += [(f"{t.name}/{p}", t.scenario, None, p) for p in level.planners
                    if p in exp.planners]
    if level.sweep and exp.sweep:
        for m in exp.sweep.movers:
            twin = same_as_table(exp, m)
            if twin is not None and twin in runs:
                continue
            out += [(f"{exp.sweep.name}-{m}/{p}", exp.sweep.scenario, m, p)
                    for p in level.planners if p in exp.planners]
    return out


def run_level(level: Level, exp: Experiment, out: Path, trials: int, *,
              log: Callable = print, runners: dict | None = None) -> int:
    """Run the cells of ``level`` that have no complete file yet; returns how many ran."""
    fp = level.fingerprint(exp, trials)
    runners = {} if runners is None else runners
    caps = capacities(exp.cells())  # one padded shape per map: one program per planner
    ran = 0
    for key, scenario, movers, p in cells_of(level, exp):
        path = out / level.name / f"{key.replace('/', '__')}.jsonl"
        if read_cell(path, fp) is not None:
            continue
        sc = scenario_for(level, exp, scenario, movers)
        planner = planner_for(level, p, exp)
        rk = (level.variant if p in level.planners else "", p, sc.map.name, sc.clock.dt)
        if rk not in runners:
            runners[rk] = runtime.Runner(planner, experiment.episode_config(sc))
        params = cell_params(exp, Cell(key, scenario, p, movers, exp.settings(p)), planner)
        params = experiment.with_cost(params, **cost_for(level, exp))
        for q, name, value in level.params:
            if q == p:
                params = set_param(params, name, value, f"level {level.name}", "robustness")
        recs = experiment.run_trials(sc, p, trials, seed=exp.seed, runner=runners[rk],
                                     params=params, capacity=caps[sc.map.name])
        lines = [json.dumps({k: r[k] for k in FIELDS}) for r in recs]
        outputs.write_text(path, "\n".join([*lines, json.dumps({"end": fp})]) + "\n")
        ran += 1
        log(f"{level.name}: {key} done")
    return ran


def read_cell(path: Path, fp: str) -> list[dict] | None:
    """A complete cell file's records, or None (missing, incomplete, other fingerprint)."""
    try:
        lines = path.read_text().splitlines()
        if not lines or json.loads(lines[-1]).get("end") != fp:
            return None
        return [json.loads(x) for x in lines[:-1]]
    except (OSError, ValueError, AttributeError):
        return None


def results_of(level: Level, base: Level, exp: Experiment, out: Path, trials: int
               ) -> tuple[dict, dict]:
    """``(tables, sweep)`` records of ``level``, the base level's where it re-runs nothing."""
    tables: dict = {}
    sweep: dict = {}
    fps = {level.name: level.fingerprint(exp, trials), base.name: base.fingerprint(exp, trials)}
    mine = {k for k, *_ in cells_of(level, exp)}

    def load(key):
        src = level if key in mine else base
        recs = read_cell(out / src.name / f"{key.replace('/', '__')}.jsonl", fps[src.name])
        if recs is None:
            raise FileNotFoundError(f"{src.name}/{key}: no complete result")
        return recs

    for t in exp.tables:
        tables[t.name] = {p: load(f"{t.name}/{p}") for p in PLANNERS if p in exp.planners}
    if exp.sweep:
        for m in exp.sweep.movers:
            twin = same_as_table(exp, m)
            sweep[m] = ({p: tables[twin][p] for p in tables[twin]} if twin else
                        {p: load(f"{exp.sweep.name}-{m}/{p}") for p in PLANNERS
                         if p in exp.planners})
    return tables, sweep


# ---------------------------------------------------------------------------------------------
# The claims, paired and Holm-corrected


def holm(pvalues: list[float]) -> list[float]:
    """Holm's step-down adjusted p-values (in the input's order)."""
    order = np.argsort(pvalues)
    m, out, run = len(pvalues), [math.nan] * len(pvalues), 0.0
    for rank, i in enumerate(order):
        run = max(run, min(1.0, (m - rank) * pvalues[i]))
        out[i] = run
    return out


def _wilcoxon_less(a, b) -> float:
    if len(a) < 2 or np.all(a == b):
        return 1.0
    return float(st.wilcoxon(a, b, alternative="less").pvalue)


def ratio_ci(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float]:
    """Ratio of matched means ``mean(b) / mean(a)`` and its paired bootstrap 95 % interval
    (percentile, fixed seed)."""
    if len(a) < 2 or np.mean(a) <= 0:
        return math.nan, math.nan, math.nan
    r = float(np.mean(b) / np.mean(a))
    ci = st.bootstrap((a, b), lambda x, y, axis=-1: np.mean(y, axis=axis) / np.mean(x, axis=axis),
                      paired=True, vectorized=True, n_resamples=2000, method="percentile",
                      random_state=np.random.default_rng(0)).confidence_interval
    return r, float(ci.low), float(ci.high)


def _pairs(tables, names, key, *, deviation=False):
    out = []
    for t in names:
        if t not in tables:
            continue
        ms = tables[t]["multistage"]
        for b in PAPER_BASELINES:
            a, c = matched(ms, tables[t][b], key)
            if deviation and len(a):
                a, c = np.abs(a - np.median(a)), np.abs(c - np.median(c))
            out.append((f"{t} vs {b}", a, c))
    return out


def _verdict(pairs, far: float | None) -> dict:
    ps = holm([_wilcoxon_less(a, b) for _, a, b in pairs])
    eff = [ratio_ci(a, b) for _, a, b in pairs]
    ok = [p < ALPHA and (e[0] >= far if far else e[0] > 1) for p, e in zip(ps, eff, strict=True)]
    worst = max(range(len(pairs)), key=lambda i: (not ok[i], ps[i], -(eff[i][0] or 0)))
    return dict(holds=all(ok), worst=pairs[worst][0], p=ps[worst], effect=eff[worst],
                passed=sum(ok), pairs=len(pairs))


CLAIMS = ("C1 time", "C1 checks", "C2 lookups", "C3 partial", "C4 spread", "S1 sweep",
          "S2 sweep growth")


def claims(exp: Experiment, tables: dict, sweep: dict) -> dict[str, dict]:
    """Each claim's verdict on one level's records (thresholds in docs/robustness.md)."""
    env = {t.name: t.environment for t in exp.tables}
    dyn = [n for n, e in env.items() if e == "dynamic"]
    part = [n for n, e in env.items() if e == "partial"]
    out = {}
    if any(t in tables for t in dyn):
        out["C1 time"] = _verdict(_pairs(tables, dyn, "time_s"), None)
        out["C1 checks"] = _verdict(_pairs(tables, dyn, "collision_checks"), FAR)
        out["C2 lookups"] = _verdict(_pairs(tables, dyn, "nn_lookups"), FAR)
    if any(t in tables for t in part) and "C1 time" in out:
        v = _verdict(_pairs(tables, part, "time_s"), None)
        dm = np.mean([ratio_ci(a, b)[0] for _, a, b in _pairs(tables, dyn, "time_s")])
        pm = np.mean([ratio_ci(a, b)[0] for _, a, b in _pairs(tables, part, "time_s")])
        v["holds"] = bool(v["holds"] and pm < dm)
        v["margins"] = (float(dm), float(pm))
        out["C3 partial"] = v
    if any(t in tables for t in dyn + part):
        out["C4 spread"] = _verdict(_pairs(tables, dyn + part, "time_s", deviation=True), None)
    if sweep:
        pairs = _pairs({f"{m} movers": sweep[m] for m in sorted(sweep)},
                       [f"{m} movers" for m in sorted(sweep)], "time_s")
        out["S1 sweep"] = _verdict(pairs, None)
        lo, hi = min(sweep), max(sweep)

        def growth(p):
            a, b = matched(sweep[lo][p], sweep[hi][p], "time_s")
            return float(np.mean(b) / np.mean(a)) if len(a) else math.nan

        g = {p: growth(p) for p in PLANNERS if p in sweep[lo]}
        worst = min((p for p in PAPER_BASELINES if p in g), key=lambda p: g[p] - g["multistage"])
        out["S2 sweep growth"] = dict(holds=all(g[p] > g["multistage"] for p in PAPER_BASELINES
                                                if p in g),
                                      worst=worst, p=math.nan,
                                      effect=(g[worst] / g["multistage"], math.nan, math.nan),
                                      passed=sum(g[p] > g["multistage"] for p in PAPER_BASELINES),
                                      pairs=len(PAPER_BASELINES), growth=g)
    return out


# ---------------------------------------------------------------------------------------------
# The command and its report


def _cell_text(v: dict | None) -> str:
    if v is None:
        return "-"
    r, lo, hi = v["effect"]
    iv = "" if math.isnan(lo) else f" ({lo:.2f}-{hi:.2f})"
    p = "" if math.isnan(v["p"]) else f", p {v['p']:.0e}"
    return (f"{'holds' if v['holds'] else '**fails**'}: {r:.2f}x{iv}{p}, "
            f"{v['passed']}/{v['pairs']}" + ("" if v["holds"] else f"; worst {v['worst']}"))


def run(exp: Experiment, out: Path, trials: int, *, factorial: bool = True,
        only: tuple[str, ...] = (), log: Callable = print) -> dict[str, dict]:
    """Run every level (resumable) and return each level's claims."""
    out = Path(out)
    # The factorial on the dynamic tables (C1, C2, C4 there): the partially known ones run
    # one quantity at a time only (the factorial's dt = 0.02 runs cost 2.5x the ticks).
    fac_tables = tuple(t.name for t in exp.tables if t.environment == "dynamic")
    todo = levels() + (factorial_levels(fac_tables) if factorial else [])
    if only:
        todo = [lv for lv in todo if lv.name in only or lv.name == "base"]
    base = todo[0]
    runners: dict = {}
    total = sum(len(cells_of(lv, exp)) for lv in todo)
    ran = [0]

    def counted(msg):
        ran[0] += 1
        log(f"[{ran[0]} run of at most {total} cells] {msg}")

    for lv in todo:
        if run_level(lv, exp, out, trials, log=counted, runners=runners):
            # A level's programs are rarely the next one's (dt, variants): free them, so a
            # long run does not exhaust the process's mapped memory (LLVM's "Unable to allocate
            # section memory" in a long run); the persistent cache reloads the others.
            runners.clear()
            jax.clear_caches()
    verdicts = {}
    for lv in todo:
        tables, sweep = results_of(lv, base, exp, out, trials)
        if lv.name.startswith("factorial"):
            tables = {k: v for k, v in tables.items() if k in fac_tables}
            sweep = {}
        verdicts[lv.name] = dict(level=lv, claims=claims(exp, tables, sweep))
    return verdicts


def markdown(exp: Experiment, verdicts: dict[str, dict], trials: int, command: str) -> str:
    ofat = [v for k, v in verdicts.items() if not k.startswith("factorial")]
    fac = [v for k, v in verdicts.items() if k.startswith("factorial")]
    out = ["# Robustness: do the paper's claims survive what it leaves unstated?\n\n",
           f"Written by `{command}` (resumable). {trials} trials per cell, seed {exp.seed}, "
           "the same trials at every level (common random numbers). Each level changes one "
           "quantity of the frozen model (`configs/experiments/paper.toml`) and re-runs the "
           "cells it changes; the others are the base level's.\n\n",
           "**Claims and thresholds.** Each claim is a set of (table, baseline) pairs tested "
           "against the multi-stage planner on matched trials with a one-sided Wilcoxon "
           f"signed-rank test, Holm-corrected over the claim's pairs at {ALPHA:g}: C1 time "
           "(dynamic tables, baselines slower), C1 checks and C2 lookups (dynamic tables, at "
           f"least {FAR:g}x more for every baseline), C3 (partial tables, baselines slower, and "
           "the mean time ratio there below the dynamic tables'), C4 (dynamic and partial "
           "tables, larger absolute deviations from the median time), S1 (every mover count "
           "of the sweep, baselines slower), S2 (from the fewest to the most movers every "
           "baseline's mean time grows by a larger factor than the multi-stage planner's; no "
           "test, a comparison of ratios). Each entry: the verdict, the worst pair's effect "
           "(ratio of matched means, baseline / multi-stage; S2: growth ratio baseline / "
           "multi-stage) with its paired bootstrap 95 % interval and Holm-corrected p, and "
           "how many pairs pass.\n\n",
           "## One quantity at a time\n\n",
           "| Quantity | Level | " + " | ".join(CLAIMS) + " |\n",
           "|---|---|" + "---|" * len(CLAIMS) + "\n"]
    for v in ofat:
        lv = v["level"]
        out.append(f"| {lv.quantity} | {lv.value} | "
                   + " | ".join(_cell_text(v["claims"].get(c)) for c in CLAIMS) + " |\n")
    holds = {c: sum(1 for v in ofat if v["claims"].get(c, {}).get("holds")) for c in CLAIMS}
    have = {c: sum(1 for v in ofat if c in v["claims"]) for c in CLAIMS}
    out.append("\nLevels at which each claim holds: " + "; ".join(
        f"{c} {holds[c]} of {have[c]}" for c in CLAIMS) + ".\n\n")
    if fac:
        names = [f[0] for f in FACTORS]
        fclaims = [c for c in CLAIMS if any(c in v["claims"] for v in fac)]
        out += ["## Fractional factorial 2^(5-1)\n\n",
                f"Factors {', '.join(names)} at two levels each (budget 0.5x / 2x fitted, "
                "speed 170 / 300, beta 0 / 2.5x fitted, dt 0.02 / 0.1 s, movers turning every "
                "0.25 / 5 s), 16 runs with movers = budget x speed x beta x dt (resolution V: "
                "main effects and two-factor interactions unconfounded), on the dynamic "
                "tables.\n\n",
                "| Run | " + " | ".join(names) + " | " + " | ".join(fclaims) + " |\n",
                "|---|" + "---|" * (len(names) + len(fclaims)) + "\n"]
        for v, signs in zip(fac, design(), strict=True):
            out.append(f"| {v['level'].name[-2:]} | " + " | ".join("+" if s > 0 else "-"
                                                                  for s in signs) + " | "
                       + " | ".join(("holds" if v["claims"][c]["holds"] else "**fails**")
                                    + f" {v['claims'][c]['effect'][0]:.2f}x"
                                    for c in fclaims) + " |\n")
        out += ["\nMain effects on log(worst pair's effect): mean at + minus mean at -, per "
                "factor (positive: the factor's high level widens the claim's margin).\n\n",
                "| Claim | runs where it holds | " + " | ".join(names) + " |\n",
                "|---|---|" + "---|" * len(names) + "\n"]
        for c in fclaims:
            y = np.log([max(v["claims"][c]["effect"][0], 1e-9) for v in fac])
            eff = [float(np.mean(y[np.asarray(s) > 0]) - np.mean(y[np.asarray(s) < 0]))
                   for s in np.asarray(design()).T]
            n = sum(v["claims"][c]["holds"] for v in fac)
            out.append(f"| {c} | {n} of 16 | " + " | ".join(f"{e:+.2f}" for e in eff) + " |\n")
    return "".join(out)
