"""Fit the reproduction's free quantities, each on one named published table only.

The paper leaves the robot's speed and the computer's speed unstated, and our units of work
are not the paper's. Four quantities are therefore fit (docs/planners.md, "The fidelity
model"), on seeds disjoint from the reported ones (``--seed 1000``; the tables use seed 0):

The loss, on one table: over the multi-stage planner and the four baselines, the squared log
ratio ours / published of the mean time (over successful trials, as published) plus the
squared success-rate miss in units of 10 points.

1. On the dynamic office table (``--table``), where 66 obstacles are always known, so that a
   check's price ``c_o`` is a constant there and its trials depend on ``r / c_o`` and
   ``nn_weight / c_o`` only: ``robot_speed`` (the movers' speeds are fractions of it),
   ``r_o`` (checks per second at the office's price) and ``w_o`` (time units per node a
   lookup scans, at that price), by coordinate descent on the loss: the speed on a 1-D grid,
   then (r_o, w_o) on a 2-D grid, each widened until its minimum is inside it (``w_o = 0`` is
   a bound) and narrowed halfway to its neighbours, rounds until the loss stops falling.

2. On the dynamic 800 table (``--price-table``): ``check_price_per_box`` (beta; a check costs
   ``1 + beta x n`` units with ``n`` obstacles known) on a 1-D grid widened and narrowed the
   same way, with ``checks_per_second = r_o (1 + n_o beta)`` and ``nn_weight = w_o (1 + n_o
   beta)``, which keep the office's trials as fitted; the same loss on the 800 table.

The fit's residuals (log ours / published mean time) on both tables and its loss surfaces
(``--plot``, into the docs) are written beside the parameters into the ``[calibration]``
table of the experiment file. The other tables and the mover sweep are the validation: nothing
is fit on them. Run::

    python scripts/calibrate.py --plot docs/figures/calibration-loss.png \\
        --write configs/experiments/paper.toml
"""

from __future__ import annotations

import argparse
import math
import re
import sys
import time
from pathlib import Path

import numpy as np

from jaxplan import experiment, runtime
from jaxplan.planners.registry import configured
from jaxplan.reproduce.config import load_experiment
from jaxplan.reproduce.robustness import known_at_start
from jaxplan.scenario import load_scenario

BASELINES = ("drrt-noadv", "drrt-adv", "mprrt-noadv", "mprrt-adv")
# One loss for every fitted quantity: the multi-stage planner and the four baselines (RRT-EP/N
# is rebuilt from the thesis's words and fitted on nothing; RRTX is not in the paper).
FITTED_PLANNERS = ("multistage", *BASELINES)

# A 10-point miss of the success rate weighs as much as a factor e in the mean time.
SUCCESS_SCALE = 0.10
GROW = 1.5  # a grid widened past its edge adds the next value at this ratio (budgets, betas)


def summary(records) -> tuple[float, float]:
    """``(mean time over the successful trials, success rate)``: the published statistics."""
    ok = [r["time_s"] for r in records if r["success"]]
    return (float(np.mean(ok)) if ok else math.inf), len(ok) / len(records)


class TableFit:
    """Runs of one table's planners on the fit's seeds, and the loss against the table."""

    def __init__(self, exp, table: str, trials: int, seed: int, planners=None):
        self.table = next(t for t in exp.tables if t.name == table)
        self.published = dict(self.table.published)
        self.scenario = load_scenario(self.table.scenario)
        self.trials, self.seed = trials, seed
        # The planners with published figures on the table (RRTX, not in the paper, is not).
        self.planners = tuple(p for p in (planners or exp.planners) if p in self.published)
        cfg = experiment.episode_config(self.scenario)
        self.runners = {p: runtime.Runner(configured(p, exp.static_of(p)), cfg)
                        for p in self.planners}

    def run(self, planner, speed, cps, w, beta=0.0) -> tuple[float, float]:
        sc = self.scenario.with_robot_speed(speed).with_check_price(beta)
        t = time.perf_counter()
        recs = experiment.run_trials(sc, planner, self.trials, seed=self.seed,
                                     runner=self.runners[planner], checks_per_second=cps,
                                     nn_weight=w)
        m, sr = summary(recs)
        pub = self.published[planner]
        print(f"{self.table.name:14s} {planner:12s} speed {speed:7.2f} cps {cps:8.1f} "
              f"w {w:.4f} beta {beta:.5f}: {m:7.2f} s, S.R. {100 * sr:3.0f} % (published "
              f"{pub.time} s, {pub.success} %) [{time.perf_counter() - t:.0f} s]", flush=True)
        return m, sr

    def residual(self, planner, m) -> float:
        return math.log(m / self.published[planner].time)

    def loss(self, planner, m, sr) -> float:
        miss = (sr - self.published[planner].success / 100) / SUCCESS_SCALE
        return self.residual(planner, m) ** 2 + miss ** 2

    def objective(self, speed, cps, w, beta=0.0) -> float:
        """The loss over :data:`FITTED_PLANNERS` (those the table publishes)."""
        total = sum(self.loss(p, *self.run(p, speed, cps, w, beta)) for p in FITTED_PLANNERS
                    if p in self.published)
        print(f"  loss {total:.4f}", flush=True)
        return total


def widen(values: list[float], best: float, lower_bound: float | None, most: int) -> float | None:
    """The value to add so that ``best`` is no longer on the grid's edge (None when it is
    inside, on ``lower_bound``, or the grid already has ``most`` values)."""
    if len(values) >= most:
        return None
    lo, hi = min(values), max(values)
    if best == hi:
        return hi * GROW if hi > 0 else 1.0
    if best == lo and (lower_bound is None or lo > lower_bound):
        return lo / GROW if lower_bound is None or lo / GROW > lower_bound else lower_bound
    return None


def bracket_2d(f, xs, ys, *, y_bound=0.0, most=8) -> dict[tuple[float, float], float]:
    """``f(x, y)`` on the grid ``xs x ys``, widened (a row or column at a time) until the
    minimum is inside it in both directions (``y_bound`` is a bound, not an edge)."""
    xs, ys, scores = sorted(xs), sorted(ys), {}

    def fill():
        for x in xs:
            for y in ys:
                if (x, y) not in scores:
                    scores[(x, y)] = f(x, y)

    fill()
    while True:
        bx, by = min(scores, key=scores.get)
        nx, ny = widen(xs, bx, None, most), widen(ys, by, y_bound, most)
        if nx is None and ny is None:
            return scores
        if nx is not None:
            xs = sorted([*xs, nx])
        if ny is not None:
            ys = sorted([*ys, ny])
        fill()


def bracket_1d(f, xs, *, bound=0.0, most=8) -> dict[float, float]:
    """``f(x)`` on ``xs``, widened until the minimum is inside it (``bound`` is a bound)."""
    xs, scores = sorted(xs), {}
    while True:
        for x in xs:
            if x not in scores:
                scores[x] = f(x)
        nx = widen(xs, min(scores, key=scores.get), bound, most)
        if nx is None:
            return scores
        xs = sorted([*xs, nx])


def refine(f, scores: dict, *, coord, make, geometric: bool, rounds: int = 2) -> None:
    """Narrow a bracketed minimum along one axis: ``rounds`` times, evaluate ``f`` halfway
    between the best point and each neighbour on its line (``coord(point)`` its value on the
    axis, ``make(best, value)`` the point of ``best``'s line at ``value``); halfway is the
    geometric mean for ``geometric`` axes (budgets)."""
    for _ in range(rounds):
        best = min(scores, key=scores.get)
        line = sorted({coord(p) for p in scores})  # the axis's values, on any line
        i = line.index(coord(best))
        for j in (i - 1, i + 1):
            if 0 <= j < len(line):
                a, b = line[i], line[j]
                mid = math.sqrt(a * b) if geometric and a > 0 and b > 0 else (a + b) / 2
                point = make(best, mid)
                if point not in scores:
                    scores[point] = f(point)


def plot(path: Path, grid: dict, betas: dict, best: tuple, beta: float, names) -> None:
    """The two loss surfaces: the office grid (r_o x w_o) and the 800 table's beta curve."""
    from jaxplan.reproduce.analysis import pyplot, save_figure

    plt = pyplot()
    xs = sorted({x for x, _ in grid})
    ys = sorted({y for _, y in grid})
    z = np.full((len(ys), len(xs)), np.nan)
    for (x, y), v in grid.items():
        z[ys.index(y), xs.index(x)] = v
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.2))
    im = a.imshow(np.log10(z), origin="lower", cmap="viridis_r", aspect="auto")
    for i in range(len(ys)):
        for j in range(len(xs)):
            if np.isfinite(z[i, j]):
                a.text(j, i, f"{z[i, j]:.2f}", ha="center", va="center", fontsize=7,
                       color="red" if (xs[j], ys[i]) == best else "white")
    a.set_xticks(range(len(xs)), [f"{x:.4g}" for x in xs], rotation=45)
    a.set_yticks(range(len(ys)), [f"{y:.3g}" for y in ys])
    a.set_xlabel("r_o: checks per second at the office's price")
    a.set_ylabel("w_o: units per node scanned")
    a.set_title(f"{names[0]}: loss (log10 colour), minimum in red")
    fig.colorbar(im, ax=a, label="log10 loss")
    bx = sorted(betas)
    b.plot(bx, [betas[x] for x in bx], "o-")
    b.axvline(beta, color="red", lw=0.8)
    b.set_xlabel("beta: extra units per check per known obstacle")
    b.set_ylabel("loss")
    b.set_title(f"{names[1]}: loss at the office's fit")
    fig.tight_layout()
    save_figure(fig, path.parent, path.name)
    plt.close(fig)


def write_calibration(path: Path, text: str) -> None:
    """Replace (or append) the ``[calibration]`` tables of the experiment file."""
    src = path.read_text()
    src = re.sub(r"\n# Written by scripts/calibrate\.py.*?(?=\n\[(?!calibration)|\Z)", "", src,
                 flags=re.S)
    path.write_text(src.rstrip("\n") + "\n\n" + text)


def floats(text: str) -> list[float]:
    return [float(x) for x in text.split(",")]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--experiment", default="configs/experiments/paper.toml")
    ap.add_argument("--table", default="dynamic-office")
    ap.add_argument("--price-table", default="dynamic-800",
                    help="the table beta is fit on ('' to leave beta at 0)")
    ap.add_argument("--trials", type=int, default=32)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--speed", type=float, default=200.0, help="starting robot speed")
    ap.add_argument("--budgets", default="4500,6750,10125", help="starting grid of r_o")
    ap.add_argument("--weights", default="0,0.04,0.08", help="starting grid of w_o")
    ap.add_argument("--betas", default="0,0.004,0.008", help="starting grid of beta")
    ap.add_argument("--most", type=int, default=7, help="most values per grid axis")
    ap.add_argument("--rounds", type=int, default=3,
                    help="most rounds of the office's coordinate descent (default 3)")
    ap.add_argument("--settle", type=float, default=0.05,
                    help="stop once a round lowers the loss by less than this")
    ap.add_argument("--refine", type=int, default=2,
                    help="rounds of narrowing the bracketed minimum, per axis (default 2)")
    ap.add_argument("--plot", type=Path, help="PNG of the loss surfaces")
    ap.add_argument("--write", help="experiment file to write the [calibration] table into")
    a = ap.parse_args(argv)
    from jaxplan.compile_options import enable_cache
    enable_cache()
    exp = load_experiment(a.experiment)
    if a.seed == exp.seed:
        print(f"--seed must differ from the reported seed {a.seed}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    office = TableFit(exp, a.table, a.trials, a.seed)
    # Coordinate descent on one loss (the five published planners): the speed (1-D), then
    # (r_o, w_o) (2-D), each bracketed (widened until the minimum is inside) and narrowed;
    # every step can only lower the loss, so the rounds settle.
    speed, xs, ys = a.speed, floats(a.budgets), floats(a.weights)
    r_o, w_o = xs[len(xs) // 2], ys[len(ys) // 2]
    history, prev = [], math.inf
    for rnd in range(a.rounds):
        speeds = bracket_1d(lambda v, r=r_o, w=w_o: office.objective(v, r, w),
                            [speed / 1.1, speed, speed * 1.1], bound=None, most=a.most)
        refine(lambda v, r=r_o, w=w_o: office.objective(v, r, w), speeds, coord=lambda v: v,
               make=lambda b, v: v, geometric=True, rounds=a.refine)
        speed = min(speeds, key=speeds.get)
        grid = bracket_2d(lambda r, w, v=speed: office.objective(v, r, w), xs, ys, most=a.most)

        def on_grid(point, v=speed):
            return office.objective(v, *point)

        refine(on_grid, grid, coord=lambda p: p[0], make=lambda b, v: (v, b[1]),
               geometric=True, rounds=a.refine)
        refine(on_grid, grid, coord=lambda p: p[1], make=lambda b, v: (b[0], v),
               geometric=False, rounds=a.refine)
        r_o, w_o = min(grid, key=grid.get)
        now = grid[(r_o, w_o)]
        history.append((rnd, dict(speeds), speed, dict(grid)))
        print(f"round {rnd}: speed {speed:.2f}, minimum ({r_o:g}, {w_o:g}), loss {now:.3f}",
              flush=True)
        if prev - now < a.settle:
            break
        prev = now
        xs = [r_o / GROW, r_o, r_o * GROW]
        ys = sorted({max(w_o - 0.1, 0.0), w_o, w_o + 0.1})
    n_o = known_at_start(office.scenario)
    beta, betas = 0.0, {0.0: math.nan}
    if a.price_table:
        price = TableFit(exp, a.price_table, a.trials, a.seed, planners=FITTED_PLANNERS)
        betas = bracket_1d(lambda b: price.objective(speed, r_o * (1 + n_o * b),
                                                     w_o * (1 + n_o * b), b),
                           floats(a.betas), most=a.most)

        def at_beta(b):
            return price.objective(speed, r_o * (1 + n_o * b), w_o * (1 + n_o * b), b)

        refine(at_beta, betas, coord=lambda b: b, make=lambda best, v: v, geometric=False,
               rounds=a.refine)
        beta = min(betas, key=betas.get)
    c_o = 1 + n_o * beta
    cps, w = r_o * c_o, w_o * c_o
    res = {p: office.residual(p, office.run(p, speed, cps, w, beta)[0]) for p in office.planners}
    res_price = ({p: price.residual(p, price.run(p, speed, cps, w, beta)[0])
                  for p in price.planners} if a.price_table else {})
    if a.plot:
        plot(a.plot, grid, betas, (r_o, w_o), beta, (a.table, a.price_table))
    cmd = "python scripts/calibrate.py " + " ".join(argv if argv is not None else sys.argv[1:])
    text = "\n".join([
        "# Written by scripts/calibrate.py: the free quantities, each fit on one table only",
        "# (seeds disjoint from the reported ones). The other tables and the sweep are",
        "# validation. The office's fit is in units at its price: r_o = checks_per_second / c_o,",
        f"# w_o = nn_weight / c_o, c_o = 1 + {n_o} x check_price_per_box ({n_o} known obstacles).",
        *(f"# Office round {rnd}: speed -> loss "
          + "; ".join(f"{v:.2f} {x:.3f}" for v, x in sorted(sp.items()))
          + f"; at speed {best:.2f}, (r_o, w_o) -> loss: "
          + "; ".join(f"({x:.6g}, {y:.4g}) {v:.3f}" for (x, y), v in sorted(g.items()))
          for rnd, sp, best, g in history),
        "# Price grid beta -> loss: "
        + "; ".join(f"{b:g} {s:.3f}" for b, s in sorted(betas.items())),
        f"# Minimum: r_o {r_o:g}, w_o {w_o:g}, beta {beta:g}; fit took "
        f"{time.perf_counter() - t0:.0f} s.",
        "[calibration]",
        f'table = "{a.table}"',
        *([f'price_table = "{a.price_table}"'] if a.price_table else []),
        f"seed = {a.seed}",
        f"trials = {a.trials}",
        f'command = "{cmd}"',
        "[calibration.parameters]",
        f"robot_speed = {speed:.2f}",
        f"checks_per_second = {cps:.6g}",
        f"nn_weight = {w:.6g}",
        f"check_price_per_box = {beta:.6g}",
        "[calibration.residuals]",
        *(f'"{p}" = {r:.4f}' for p, r in res.items()),
        *(["[calibration.price_residuals]"] if res_price else []),
        *(f'"{p}" = {r:.4f}' for p, r in res_price.items()),
        ""])
    print(text)
    if a.write:
        write_calibration(Path(a.write), text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
