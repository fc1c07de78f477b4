"""The gradient navigator (``multistage-grad``) against the paper's operators (``multistage``).

Three parts, each rerunnable::

    python scripts/grad_study.py price                  # the clearance kernel's cost vs a check
    python scripts/grad_study.py choose --trials 24     # its constants, on seed 1000
    python scripts/grad_study.py study --trials 100 --write section.md
    python scripts/grad_study.py batch                  # records do not depend on --batch

``price`` times ``value_and_grad(segment_clearance)`` against the segment check
(``segment_hits_any_set``) on the same segments and boxes, in one run. ``choose`` runs
candidate ``(grad_steps, grad_step)`` pairs on office-dynamic with the experiment's
calibration, on seed 1000 (disjoint from the reported seed 0). ``study`` runs both planners on
both dynamic maps with the calibration, on the same seeds (trials matched by number), and
prints (and with ``--write`` writes) the table and the paired comparison of time to goal.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np
import scipy.stats as st

from jaxplan import collision, compile_options, experiment, runtime, stats
from jaxplan.planners import get_planner
from jaxplan.planners.multistage import MultiStageConfig, make_multistage
from jaxplan.reproduce.analysis import matched
from jaxplan.reproduce.config import load_experiment
from jaxplan.scenario import load_scenario

EXPERIMENT = "configs/experiments/paper.toml"
MAPS = ("office-dynamic", "800-dynamic")


def _median_time(f, *args, repeats: int = 15) -> float:
    jax.block_until_ready(f(*args))
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(f(*args))
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))


def _flops(f, *args) -> float:
    """XLA's operation count of ``f`` compiled for ``args`` (its cost analysis)."""
    c = jax.jit(f).lower(*args).compile().cost_analysis()
    return float((c[0] if isinstance(c, list) else c)["flops"])


def price(a) -> None:
    """Per-segment time of a check, of a clearance evaluation with its gradient and of a gap
    query (RRT-EP/N's clearance of a free segment), and XLA's operation counts of a check, a
    clearance value, a value with its gradient and a gap query."""
    opts = compile_options.cpu() if jax.default_backend() == "cpu" else None
    hit_f = jax.vmap(collision.segment_hits_any_set, in_axes=(0, 0, None))
    set_f = jax.vmap(collision.segment_hits_set, in_axes=(0, 0, None))
    val_f = jax.vmap(collision.segment_clearance, in_axes=(0, 0, None, None))
    vg_f = jax.vmap(jax.value_and_grad(collision.segment_clearance, argnums=1),
                    in_axes=(0, 0, None, None))
    gap_f = jax.vmap(collision.segment_gap_set, in_axes=(0, 0, None))
    hit, vg = jax.jit(hit_f, compiler_options=opts), jax.jit(vg_f, compiler_options=opts)
    gap = jax.jit(gap_f, compiler_options=opts)
    print(f"backend {jax.default_backend()}, {a.segments} segments (length ~40) in an 800 map")
    print("| boxes | check us/segment | clearance+grad us/segment | gap us/segment | time "
          "ratios: clearance+grad, gap | flops/box: check, value, value+grad, gap | flops "
          "ratios: value, value+grad, gap |")
    print("|---|---|---|---|---|---|---|")
    for b in (int(x) for x in a.boxes.split(",")):
        k1, k2, k3 = jax.random.split(jax.random.key(0), 3)
        lo = jax.random.uniform(k1, (b, 2)) * 800
        boxes, mask = jnp.concatenate([lo, lo + 20], 1), jnp.ones(b, bool)
        p0 = jax.random.uniform(k2, (a.segments, 2)) * 800
        p1 = p0 + 40 * jax.random.normal(k3, (a.segments, 2))
        bs = collision.prepare_boxes(boxes, mask)
        th = _median_time(hit, p0, p1, bs)
        tg = _median_time(vg, p0, p1, boxes, mask)
        tq = _median_time(gap, p0, p1, bs)
        n = a.segments * b
        # A check's operation count per box from the per-box kernel: the any-hit scan's count
        # is not credible at large box counts (XLA counts its rolled loop once).
        fh = _flops(set_f, p0, p1, bs) / n
        fv, fg, fq = (_flops(val_f, p0, p1, boxes, mask) / n,
                      _flops(vg_f, p0, p1, boxes, mask) / n, _flops(gap_f, p0, p1, bs) / n)
        print(f"| {b} | {1e6 * th / a.segments:.3f} | {1e6 * tg / a.segments:.3f} | "
              f"{1e6 * tq / a.segments:.3f} | {tg / th:.0f}, {tq / th:.1f} | "
              f"{fh:.1f}, {fv:.0f}, {fg:.0f}, {fq:.0f} | {fv / fh:.0f}, {fg / fh:.0f}, "
              f"{fq / fh:.1f} |")


def _setup(scenario: str):
    cal = load_experiment(EXPERIMENT).calibration
    return cal.scenario(load_scenario(scenario)), cal.cost()


def _run(sc, cost, planner, trials, seed):
    runner = runtime.Runner(planner, experiment.episode_config(sc))
    t = time.perf_counter()
    recs = experiment.run_trials(sc, planner.name, trials, seed=seed, runner=runner, **cost)
    return recs, time.perf_counter() - t


def _row(name, recs) -> str:
    s = stats.summarize(recs)
    t = s["time_s"]
    mean = lambda k: np.mean([r[k] for r in recs])  # noqa: E731
    return (f"| {name} | {t['mean']:.2f} ± {t['std']:.2f} | "
            f"{100 * s['success_rate']['mean']:.0f} | {mean('collision_checks'):,.0f} | "
            f"{mean('nn_lookups'):,.0f} | {mean('clearance_evals'):,.0f} | "
            f"{mean('cost_units'):,.0f} |")


HEAD = ("| planner | time s ± std | S.R. % | C.C. | N.N. | clearance evals | cost units |\n"
        "|---|---|---|---|---|---|---|")


def choose(a) -> None:
    sc, cost = _setup(a.scenario)
    print(f"{sc.name}, calibrated, seed {a.seed}, {a.trials} trials")
    print(HEAD.replace("| planner |", "| grad_steps, grad_step |"))
    for pair in a.candidates.split(","):
        steps, frac = pair.split(":")
        cfg = dataclasses.replace(MultiStageConfig(), navigator="grad", grad_steps=int(steps),
                                  grad_step=float(frac))
        recs, wall = _run(sc, cost, make_multistage(cfg, "multistage-grad"), a.trials, a.seed)
        print(_row(f"{steps}, {frac}", recs) + f" <!-- {wall:.0f} s -->", flush=True)
    recs, wall = _run(sc, cost, get_planner("multistage"), a.trials, a.seed)
    print(_row("multistage (no navigator)", recs) + f" <!-- {wall:.0f} s -->")


def _paired(base, grad) -> str:
    a, b = matched(base, grad, "time_s")
    d = b - a
    p = float(st.wilcoxon(a, b).pvalue) if len(a) > 1 and np.any(d != 0) else 1.0
    return (f"{len(a)} pairs (both reached the goal), grad - paper: median "
            f"{np.median(d):+.2f} s, mean {np.mean(d):+.2f} s, grad faster in "
            f"{int(np.sum(d < 0))}, slower in {int(np.sum(d > 0))}, equal in "
            f"{int(np.sum(d == 0))}; Wilcoxon signed-rank two-sided p = {p:.3g}")


def study(a) -> None:
    cfg = get_planner("multistage-grad")
    ms = MultiStageConfig(navigator="grad")
    lines = [f"Seed {a.seed}, {a.trials} trials per cell, calibration of {EXPERIMENT} applied; "
             f"multistage-grad with grad_steps {ms.grad_steps}, grad_step {ms.grad_step} "
             "(`python scripts/grad_study.py study --trials "
             f"{a.trials}`). Time over successful trials; C.C., N.N., clearance evaluations "
             "and cost units are means over all trials.", ""]
    for name in MAPS:
        sc, cost = _setup(name)
        base, w0 = _run(sc, cost, get_planner("multistage"), a.trials, a.seed)
        grad, w1 = _run(sc, cost, cfg, a.trials, a.seed)
        lines += [f"**{name}** (wall {w0:.0f} s and {w1:.0f} s)", "", HEAD,
                  _row("multistage", base), _row("multistage-grad", grad), "",
                  "Paired: " + _paired(base, grad), ""]
        print("\n".join(lines[-8:]), flush=True)
    if a.write:
        with open(a.write, "w") as f:
            f.write("\n".join(lines))
        print(f"wrote {a.write}")


def batch(a) -> None:
    """``multistage-grad``'s records with one trial per program and with vmapped batches."""
    sc, cost = _setup(a.scenario)
    kw = dict(seed=a.seed, **cost)
    one = experiment.run_trials(sc, "multistage-grad", a.trials, **kw)
    vm = experiment.run_trials(sc, "multistage-grad", a.trials, batch=a.batch, workers=1, **kw)
    print(f"{sc.name}, {a.trials} trials, seed {a.seed}: records with --batch 1 and --batch "
          f"{a.batch} equal: {one == vm}; clearance evaluations "
          f"{[r['clearance_evals'] for r in one]}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("price")
    p.add_argument("--segments", type=int, default=2048)
    p.add_argument("--boxes", default="64,512")
    c = sub.add_parser("choose")
    c.add_argument("--scenario", default="office-dynamic")
    c.add_argument("--trials", type=int, default=24)
    c.add_argument("--seed", type=int, default=1000)
    c.add_argument("--candidates", default="1:0.5,2:0.5,2:1.0,4:0.25")
    s = sub.add_parser("study")
    s.add_argument("--trials", type=int, default=64)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--write", default=None, help="write the markdown section here")
    b = sub.add_parser("batch")
    b.add_argument("--scenario", default="office-dynamic")
    b.add_argument("--trials", type=int, default=6)
    b.add_argument("--batch", type=int, default=3)
    b.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    if a.cmd != "price":
        from jaxplan.compile_options import enable_cache
        enable_cache()
    {"price": price, "choose": choose, "study": study, "batch": batch}[a.cmd](a)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
