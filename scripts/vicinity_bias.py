"""The relaxation's bias against large vicinities (issue 16): frozen movers against moving ones.

    python scripts/vicinity_bias.py --scenario office-dynamic --seed 1000 --calibration paper \
        [--horizons 0,0.5,1,2] [--grid 5,10,20,35,50,80] [--out FILE.json]

Harvests the scenario once (at the longest horizon; a shorter horizon masks the later
windows, so every row has the same problems and draws) and prints, on the grid and on the
same local-search draws, the relaxed (temperature 0.2) and unrelaxed (hard test) objective
``J(v)`` and the mean probability that a repair is blocked again by a mover before the robot
has passed it (``reblocked``). Horizon 0 is the model before the fix (movers frozen: a repair
is final). Then it tunes the vicinity (``jaxplan.tuning.tune_scenario``, the command's
defaults) per horizon. docs/vicinity.md, "Movers move on", quotes its output.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxplan.reproduce.config import load_calibration
from jaxplan.scenario import load_scenario
from jaxplan.tuning.config import HarvestConfig, TuneConfig
from jaxplan.tuning.harvest import harvest
from jaxplan.tuning.pipeline import NOISE_STREAM, cost_model, tune_scenario
from jaxplan.tuning.relax import draw_noise, problem_costs


def _floats(text: str) -> tuple[float, ...]:
    return tuple(float(x) for x in text.split(",") if x.strip())


_costs = jax.jit(problem_costs, static_argnames=("restart_ticks",))


def grid_rows(rs, info, seed: int, attempts: int, grid, temperature: float) -> list[dict]:
    """Relaxed and unrelaxed J, mean cost and mean reblocked at each grid value."""
    noise = draw_noise(jax.random.fold_in(jax.random.key(seed), NOISE_STREAM),
                       rs.points.shape[0], attempts, rs.points.dtype)
    rows = []
    for v in grid:
        row = dict(vicinity=v)
        for name, t in (("relaxed", temperature), ("unrelaxed", 0.0)):
            model = cost_model(info, t, rs.points.dtype)
            c, b = jax.device_get(_costs(jnp.asarray(v, rs.points.dtype), rs, noise, model,
                                         info.restart_ticks))
            row[name] = float(np.mean(c) / max(1.0 - np.mean(b), 1e-3))
            row[f"{name}_cost"], row[f"{name}_reblocked"] = float(np.mean(c)), float(np.mean(b))
        rows.append(row)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="office-dynamic")
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--calibration", default="paper")
    ap.add_argument("--horizons", type=_floats, default=(0.0, 0.5, 1.0, 2.0))
    ap.add_argument("--grid", type=_floats, default=(5.0, 10.0, 20.0, 35.0, 50.0, 80.0))
    ap.add_argument("--attempts", type=int, default=HarvestConfig.attempts)
    ap.add_argument("--stride", type=int, default=HarvestConfig.stride)
    ap.add_argument("--movers", type=int, default=HarvestConfig.mover_capacity)
    ap.add_argument("--no-tune", action="store_true", help="only the grid")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    cal = load_calibration(args.calibration) if args.calibration else None
    scenario = load_scenario(args.scenario)
    if cal is not None:
        scenario = cal.scenario(scenario)
    out = dict(scenario=args.scenario, seed=args.seed, calibration=args.calibration, runs=[])
    # One harvest at the longest horizon; a shorter one masks the later windows (the same
    # problems and draws for every row), horizon 0 drops the movers' future altogether.
    hc = HarvestConfig(horizon=max(args.horizons), stride=args.stride,
                       mover_capacity=args.movers, **(cal.cost() if cal else {}))
    t0 = time.perf_counter()
    full, info = harvest(scenario, args.seed, hc)
    print(f"{args.scenario} seed {args.seed}: {info.problems} problems of "
          f"{info.blocked_ticks} blocked ticks, {info.mean_rounds:.1f} rounds per tick "
          f"(budget: {info.budget_rounds:.1f}, K {info.attempts}), restart cost "
          f"{info.restart_cost:.3f} s; harvest {time.perf_counter() - t0:.0f} s", flush=True)
    window_s = hc.stride * info.dt
    for h in args.horizons:
        t0 = time.perf_counter()
        if h > 0:
            live = jnp.arange(full.movers.shape[1]) * window_s < h - 1e-9
            rs = full._replace(mover_mask=full.mover_mask & live[None, :, None])
        else:
            rs = full._replace(movers=None, mover_mask=None)
        rows = grid_rows(rs, info, args.seed, info.attempts, args.grid, TuneConfig.temperature)
        run = dict(horizon=h, grid=rows)
        print(f"horizon {h:g} s")
        print("  v      relaxed J (cost, reblocked)    unrelaxed J (cost, reblocked)")
        for r in rows:
            print(f"  {r['vicinity']:<5g}  {r['relaxed']:.4f} ({r['relaxed_cost']:.4f}, "
                  f"{r['relaxed_reblocked']:.3f})      {r['unrelaxed']:.4f} "
                  f"({r['unrelaxed_cost']:.4f}, {r['unrelaxed_reblocked']:.3f})")
        if not args.no_tune:
            res = tune_scenario(scenario, args.seed, TuneConfig(harvest=hc), data=(rs, info))
            run["final"], run["init"], run["es"] = res["final"], res["init"], res["es"]
            print(f"  tuned: {res['init']:g} -> {res['final']:.2f} (ES unrelaxed dJ/dv "
                  f"{res['es']['grad']:+.2e} ± {res['es']['stderr']:.1e})")
        run["wall_s"] = time.perf_counter() - t0
        print(f"  wall {run['wall_s']:.0f} s", flush=True)
        out["runs"].append(run)
    out["harvest"] = info._asdict()
    if args.out:
        with open(args.out, "w") as f:
            json.dump(out, f, indent=1, default=lambda o: dataclasses.asdict(o))


if __name__ == "__main__":
    main()
