"""The vicinity study of docs/vicinity.md: grid sweeps, gradient tuning and their comparison.

    python scripts/vicinity_study.py [--scenarios office-dynamic 800-dynamic] [--trials 100]
                                     [--values 2:60:15] [--calibration paper] [--horizon 1]
                                     [--out results/vicinity] [--docs docs]

For each scenario it runs (or, when ``--out`` holds a finished run of the same sweep, loads)
``jaxplan sweep --param vicinity`` over the grid, tunes the vicinity with
``jaxplan.tuning.tune_scenario`` (the relaxed objective, also evaluated on the grid), and
checks whether the tuned value lies inside the 95 % bootstrap interval of the grid's best
value. ``--calibration`` applies an experiment's calibration to the sweep and the harvest
(``jaxplan sweep/tune-vicinity --calibration``); ``--horizon`` is the tuner's movers' horizon
(0: movers frozen, the model before issue 16). Beside the tuned model it evaluates, on the same
harvest and draws, the frozen-movers model at the starts and the grid (the baseline).
``--docs`` rewrites the section "Sweep and validation" of ``docs/vicinity.md`` and the
figures under ``docs/figures/vicinity/``. An interrupted run resumes from ``--out``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxplan import report, sweep
from jaxplan.reproduce.config import load_calibration
from jaxplan.scenario import load_scenario
from jaxplan.sweep import report as sweep_report
from jaxplan.tuning.config import HarvestConfig, TuneConfig
from jaxplan.tuning.harvest import harvest
from jaxplan.tuning.pipeline import NOISE_STREAM, cost_model, tune_scenario
from jaxplan.tuning.relax import draw_noise
from jaxplan.tuning.tune import objective_at

SECTION = "## Sweep and validation"


def run_grid(name: str, values, trials: int, seed: int, out: Path, calibration: str | None):
    scenario = load_scenario(name)
    spec = sweep.SweepSpec(scenario.name, "multistage", "vicinity", values, trials, seed)
    if calibration:
        spec = sweep.calibrated_spec(spec, calibration, load_calibration(calibration))
    path = out / f"sweep-{scenario.name}.json"
    done = sweep_report.load_done(path, spec) if path.exists() else {}
    t0 = time.perf_counter()
    if len(done) < len(spec.items()):
        last = [time.perf_counter()]

        def progress(n):
            if time.perf_counter() - last[0] > 30:
                sweep_report.write(path, spec, done, complete=False)
                last[0] = time.perf_counter()
                print(f"  {name}: {n} of {len(spec.items())} items", flush=True)

        try:
            sweep.run_sweep(spec, scenario, done=done, progress=progress)
        finally:
            sweep_report.write(path, spec, done, complete=len(done) == len(spec.items()))
    recs = sweep.records_by_value(spec, done)
    wall = time.perf_counter() - t0
    if wall < 1 and path.exists():  # loaded: the wall time of the run that made the file
        wall = json.loads(path.read_text()).get("wall_s", wall)
    return spec, sweep.summarize(spec, recs), sweep.best_value(spec, recs), wall


def run_tune(name: str, values, seed: int, out: Path, calibration: str | None,
             horizon: float) -> dict:
    path = out / f"tune-{name}.json"
    cal = load_calibration(calibration) if calibration else None
    hc = HarvestConfig(horizon=horizon, **(cal.cost() if cal else {}))
    cfg = TuneConfig(grid=tuple(v for v in values if v >= TuneConfig.lo), harvest=hc)
    if path.exists():
        old = json.loads(path.read_text())
        if old.get("config") == json.loads(json.dumps(dataclasses.asdict(cfg))):
            return old
    scenario = load_scenario(name)
    scenario = cal.scenario(scenario) if cal else scenario
    t0 = time.perf_counter()
    rs, info = harvest(scenario, seed, hc)
    t_harvest = time.perf_counter() - t0
    res = tune_scenario(scenario, seed, cfg, data=(rs, info))
    res["wall_s"]["harvest"] = t_harvest
    res["wall_s"]["total"] += t_harvest
    res["calibration"] = calibration
    if rs.movers is not None:
        res["frozen"] = frozen_baseline(rs, info, seed, cfg)
    report.write_json(path, res)
    return res


def frozen_baseline(rs, info, seed: int, cfg: TuneConfig) -> list[dict]:
    """The model before issue 16 (movers frozen: a repair is final) on the same problems and
    draws: relaxed and unrelaxed J at the starts and the grid values."""
    frozen = rs._replace(movers=None, mover_mask=None)
    noise = draw_noise(jax.random.fold_in(jax.random.key(seed), NOISE_STREAM),
                       rs.points.shape[0], info.attempts, rs.points.dtype)
    vs = sorted(set(cfg.starts) | set(cfg.grid))
    v = jnp.asarray(vs, rs.points.dtype)
    soft = jax.device_get(objective_at(v, frozen, noise, cost_model(info, cfg.temperature),
                                       info.restart_ticks)[0])
    hard = jax.device_get(objective_at(v, frozen, noise, cost_model(info, 0.0),
                                       info.restart_ticks)[0])
    return [dict(vicinity=float(x), relaxed=float(a), unrelaxed=float(b))
            for x, a, b in zip(vs, soft, hard, strict=True)]


def tuning_plot(name: str, res: dict, rows: list[dict], path: Path) -> None:
    """Left: the relaxed and unrelaxed objective on the grid with the Adam trajectory; right:
    the sweep's mean time to goal (the unrelaxed planner) on the same axis."""
    from jaxplan.render import require_matplotlib

    plt = require_matplotlib()
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 3.6), dpi=100)
    g = res["grid"]
    v = [x["vicinity"] for x in g]
    a.plot(v, [x["relaxed"] for x in g], "o-", ms=3, label="relaxed J(v)")
    a.plot(v, [x["unrelaxed"] for x in g], "s--", ms=3, label="hard-feasibility J(v)")
    tr = res["trajectory"]
    a.plot([t["vicinity"] for t in tr], [t["objective"] for t in tr], "x", color="#d62728",
           ms=4, label="Adam steps")
    a.axvline(res["final"], color="#d62728", ls="--", lw=1, label=f"tuned {res['final']:.3g}")
    a.set_xlabel("vicinity")
    a.set_ylabel("expected cost per repair [s]")
    a.set_title("relaxed local-search objective", fontsize=10)
    a.grid(alpha=0.3)
    a.legend(fontsize=7)
    x = [r["value"] for r in rows]
    t = np.array([r["time_s"]["mean"] for r in rows])
    lo = np.array([r["time_s"]["lo"] for r in rows])
    hi = np.array([r["time_s"]["hi"] for r in rows])
    b.fill_between(x, lo, hi, alpha=0.25, lw=0)
    b.plot(x, t, "o-", ms=3, label="sweep: mean time to goal")
    b.axvline(res["final"], color="#d62728", ls="--", lw=1, label="tuned")
    b.set_xlabel("vicinity")
    b.set_ylabel("time to goal [s]")
    b.set_title("unrelaxed planner (sweep, 95 % CI)", fontsize=10)
    b.grid(alpha=0.3)
    b.legend(fontsize=7)
    fig.suptitle(f"multistage on {name}", fontsize=11)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, metadata={"Software": None})
    plt.close(fig)


def verdict(best: dict, tuned: float) -> str:
    inside = best["lo"] <= tuned <= best["hi"]
    return (f"tuned {tuned:.3g} is **{'inside' if inside else 'outside'}** the 95 % bootstrap "
            f"interval [{best['lo']:.4g}, {best['hi']:.4g}] of the grid's best value "
            f"({best['value']:.4g})")


def _frozen_line(res: dict) -> list[str]:
    fr = res.get("frozen")
    if not fr:
        return []
    soft = min(fr, key=lambda x: x["relaxed"])
    hard = min(fr, key=lambda x: x["unrelaxed"])
    return ["Baseline, the same harvest and draws with the movers frozen (a repair is final, "
            "the model before issue 16): relaxed J " + ", ".join(
                f"{x['relaxed']:.3f}" for x in fr) + " and unrelaxed J " + ", ".join(
                f"{x['unrelaxed']:.3f}" for x in fr) + " at " + ", ".join(
                f"{x['vicinity']:g}" for x in fr) + f"; lowest at {soft['vicinity']:g} "
            f"(relaxed) and {hard['vicinity']:g} (unrelaxed).", ""]


def section(results: list[dict], command: str) -> str:
    lines = [SECTION, "", f"Written by `{command}`.", ""]
    for r in results:
        spec, best, res = r["spec"], r["best"], r["tune"]
        tr = res["trajectory"]
        h = res["harvest"]
        cal = f" --calibration {res['calibration']}" if res.get("calibration") else ""
        horizon = res["config"]["harvest"]["horizon"]
        lines += [f"### {spec.scenario}", "",
                  f"Sweep: {len(spec.values)} values x {spec.trials} trials (seed {spec.seed}, "
                  f"common random numbers across values), {r['wall']:.0f} s wall "
                  "(one-trial programs on 2 threads).", "",
                  sweep_report.markdown(spec, r["rows"], best),
                  sweep_report.best_line(spec, best) + ".", "",
                  f"Gradient tuning (`jaxplan tune-vicinity --scenario {spec.scenario}{cal}"
                  f" --horizon {horizon:g}`): "
                  f"{len(tr) - 1} Adam steps from {tr[0]['vicinity']:.3g}, "
                  f"{h['problems']} harvested repair problems of {h['blocked_ticks']} blocked "
                  f"ticks, up to {h['attempts']} rounds per tick ({h['mean_rounds']:.1f} on "
                  f"average), restart cost {h['restart_cost']:.3f} s, "
                  f"{res['wall_s']['total']:.0f} s: final vicinity **{res['final']:.3g}** "
                  f"(dJ/dv there {tr[-1]['grad']:.2e} s per unit"
                  + (f"; ES estimate of the hard-feasibility gradient {res['es']['grad']:.2e}"
                     f" ± {res['es']['stderr']:.1e}" if res.get("es") else "") + ").", "",
                  "Grid of the tuned model (relaxed / unrelaxed J, s per blocked path): "
                  + ", ".join(f"{g['vicinity']:.4g}: {g['relaxed']:.3f} / {g['unrelaxed']:.3f}"
                              for g in res["grid"]) + ".", "",
                  *_frozen_line(res),
                  f"Verdict: {verdict(best, res['final'])}.", "",
                  f"![sweep](figures/vicinity/sweep-{spec.scenario}.png)", "",
                  f"![tuning](figures/vicinity/tune-{spec.scenario}.png)", ""]
    return "\n".join(lines)


def write_section(doc: Path, text: str) -> None:
    old = doc.read_text() if doc.exists() else f"# The vicinity\n\n{SECTION}\n"
    if SECTION not in old:
        old = old.rstrip() + f"\n\n{SECTION}\n"
    head, rest = old.split(SECTION, 1)
    m = re.search(r"^## ", rest, flags=re.M)
    tail = rest[m.start():] if m else ""
    report.write_text(doc, head + text.rstrip() + "\n" + ("\n" + tail if tail else ""))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", nargs="+", default=["office-dynamic", "800-dynamic"])
    ap.add_argument("--trials", type=int, default=100)
    ap.add_argument("--values", default="2:60:15")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("results/vicinity"))
    ap.add_argument("--docs", type=Path, default=None)
    ap.add_argument("--calibration", default=None, help="e.g. paper")
    ap.add_argument("--horizon", type=float, default=HarvestConfig.horizon)
    args = ap.parse_args()
    values = sweep.parse_values(args.values)
    results = []
    for name in args.scenarios:
        spec, rows, best, wall = run_grid(name, values, args.trials, args.seed, args.out,
                                          args.calibration)
        sweep_report.print_table(spec, rows, best)
        res = run_tune(name, values, args.seed, args.out, args.calibration, args.horizon)
        print(f"{name}: {verdict(best, res['final'])}")
        results.append(dict(spec=spec, rows=rows, best=best, tune=res, wall=wall))
        if args.docs:
            fig = args.docs / "figures" / "vicinity"
            sweep_report.plot(spec, rows, best, fig / f"sweep-{name}.png",
                              marks={"tuned": res["final"]})
            tuning_plot(name, res, rows, fig / f"tune-{name}.png")
    if args.docs:
        cmd = ("python scripts/vicinity_study.py --trials "
               f"{args.trials} --values {args.values}"
               + (f" --calibration {args.calibration}" if args.calibration else "")
               + f" --horizon {args.horizon:g} --docs {args.docs}")
        write_section(args.docs / "vicinity.md", section(results, cmd))
        print(f"wrote {args.docs / 'vicinity.md'}")


if __name__ == "__main__":
    main()
