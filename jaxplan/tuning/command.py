"""``jaxplan tune-vicinity``: tune the multi-stage planner's vicinity by gradient descent.

The lead's ``jaxplan/cli.py`` registers it with ``add_arguments(subparser)`` and dispatches
to ``run(args)``; bad input raises :class:`jaxplan.errors.ConfigError` (one line, exit 2).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from jaxplan import limits
from jaxplan.errors import ConfigError
from jaxplan.tuning.config import HarvestConfig, TuneConfig

DEFAULT_SCENARIO = "office-dynamic"


def _grid(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}"
                                         ) from None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``tune-vicinity`` (added to ``parser``, e.g. a subparser)."""
    c, h = TuneConfig(), HarvestConfig()
    parser.add_argument("--scenario", default=DEFAULT_SCENARIO,
                        help="built-in scenario name or scenario TOML "
                             f"(default {DEFAULT_SCENARIO})")
    parser.add_argument("--steps", type=int, default=c.steps,
                        help=f"Adam steps (default {c.steps})")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the harvested episodes and the local-search draws "
                             "(default 0)")
    parser.add_argument("--lr", type=float, default=c.lr,
                        help=f"Adam learning rate on log(vicinity), cosine-decayed "
                             f"(default {c.lr:g})")
    parser.add_argument("--init", type=float, default=None,
                        help="initial vicinity (default: the vicinity of "
                             f"{', '.join(f'{v:g}' for v in c.starts)} with the lowest relaxed J)")
    parser.add_argument("--lo", type=float, default=c.lo,
                        help=f"smallest vicinity (default {c.lo:g})")
    parser.add_argument("--hi", type=float, default=c.hi,
                        help=f"largest vicinity (default {c.hi:g})")
    parser.add_argument("--temperature", type=float, default=c.temperature,
                        help="world units: soft free = sigmoid(clearance / temperature) "
                             f"(default {c.temperature:g})")
    parser.add_argument("--trials", type=int, default=h.trials,
                        help=f"episodes harvested for repair problems (default {h.trials})")
    parser.add_argument("--ticks", type=int, default=h.ticks,
                        help=f"ticks recorded per episode (default {h.ticks})")
    parser.add_argument("--problems", type=int, default=h.max_problems,
                        help=f"repair problems kept (default {h.max_problems})")
    parser.add_argument("--attempts", type=int, default=h.attempts,
                        help="cap K on the arc+mutate rounds per tick the model counts "
                             "(default: what the tick's budget allows)")
    parser.add_argument("--horizon", type=float, default=h.horizon,
                        help="seconds of the movers' recorded future a repair must stay free "
                             "of until the robot has passed it (0: movers frozen, a repair is "
                             f"final; default {h.horizon:g})")
    parser.add_argument("--calibration", default=None, metavar="EXPERIMENT",
                        help="harvest under an experiment's [calibration] (robot speed, "
                             "budget, lookup price), as `jaxplan run --calibration`, e.g. "
                             "paper")
    parser.add_argument("--es-pairs", type=int, default=c.es_pairs,
                        help="antithetic pairs of the ES estimate of the unrelaxed gradient at "
                             f"the final value (default {c.es_pairs}; 0: skip)")
    parser.add_argument("--grid", type=_grid, default=(),
                        help="comma-separated vicinities at which to also print the relaxed "
                             "and unrelaxed objective, e.g. 20,35,50,80")
    parser.add_argument("--out", type=Path, default=None,
                        help="write the trajectory and the final value as JSON")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace an existing --out (without it an existing one is "
                             "refused)")


def config_from_args(args: argparse.Namespace, calibration=None):
    """A :class:`~jaxplan.tuning.config.TuneConfig` or :class:`ConfigError` (one line);
    ``calibration`` (a :class:`~jaxplan.reproduce.config.Calibration`) sets the harvest's
    cost model."""
    from jaxplan.tuning.pipeline import check_config

    check_bounds(args)
    cfg = TuneConfig(
        steps=args.steps, lr=args.lr, init=args.init, lo=args.lo, hi=args.hi,
        temperature=args.temperature, es_pairs=args.es_pairs, grid=tuple(args.grid),
        harvest=HarvestConfig(trials=args.trials, ticks=args.ticks,
                              max_problems=args.problems, attempts=args.attempts,
                              horizon=args.horizon,
                              **(calibration.cost() if calibration is not None else {})))
    try:
        check_config(cfg)
    except ValueError as e:
        raise ConfigError("tune-vicinity", "", str(e)) from None
    return cfg


def check_bounds(args: argparse.Namespace) -> None:
    """Every numeric option within its documented bound (:mod:`jaxplan.limits`), or a
    one-line :class:`ConfigError` naming the option. The relations between them (``lo <
    hi``, ``init`` and ``grid`` inside ``[lo, hi]``) are checked by ``check_config``."""
    for flag, value, lo, hi in (("--steps", args.steps, 0, limits.MAX_TUNE_STEPS),
                                ("--trials", args.trials, 1, limits.MAX_TUNE_TRIALS),
                                ("--ticks", args.ticks, 1, limits.MAX_TUNE_TICKS),
                                ("--problems", args.problems, 1, limits.MAX_TUNE_PROBLEMS),
                                ("--es-pairs", args.es_pairs, 0, limits.MAX_ES_PAIRS)):
        limits.integer(flag, value, lo, hi)
    if args.attempts is not None:
        limits.integer("--attempts", args.attempts, 1, limits.MAX_TUNE_ATTEMPTS)
    if args.trials * args.ticks > limits.MAX_TUNE_TRIAL_TICKS:
        raise ConfigError("command line", "--ticks", f"{args.trials} trials x {args.ticks} "
                          f"ticks is {args.trials * args.ticks} recorded ticks; the limit is "
                          f"{limits.MAX_TUNE_TRIAL_TICKS}")
    limits.number("--lr", args.lr, lo=0, hi=limits.MAX_TUNE_LR, strict_lo=True)
    limits.number("--temperature", args.temperature, lo=0, hi=limits.MAX_TEMPERATURE)
    limits.number("--lo", args.lo, lo=0, hi=limits.MAX_COORDINATE, strict_lo=True)
    limits.number("--hi", args.hi, lo=0, hi=limits.MAX_COORDINATE, strict_lo=True)
    if args.init is not None:
        limits.number("--init", args.init, lo=0, hi=limits.MAX_COORDINATE, strict_lo=True)
    limits.number("--horizon", args.horizon, lo=0, hi=limits.MAX_TUNE_HORIZON)
    if len(args.grid) > limits.MAX_GRID_VALUES:
        raise ConfigError("command line", "--grid", f"{len(args.grid)} values; the limit is "
                          f"{limits.MAX_GRID_VALUES}")
    for v in args.grid:
        limits.number("--grid", v, lo=0, hi=limits.MAX_COORDINATE, strict_lo=True)


def run(args: argparse.Namespace) -> int:
    """Harvest, tune, print the trajectory table and the final vicinity; 0 on success."""
    from jaxplan.scenario import load_scenario

    cal = None
    if args.calibration is not None:
        from jaxplan.reproduce.config import load_calibration

        cal = load_calibration(args.calibration)  # ConfigError: unknown, or no [calibration]
    cfg = config_from_args(args, cal)
    scenario = load_scenario(args.scenario)  # ConfigError for unknown names / bad files
    if cal is not None:
        scenario = cal.scenario(scenario)
    from jaxplan import compile_options

    compile_options.enable_cache()
    from jaxplan.tuning.pipeline import tune_scenario

    print(f"tuning the vicinity on {scenario.name}: {cfg.steps} Adam steps and "
          f"{cfg.es_pairs} ES pairs, each step one compiled program's iteration (no progress "
          "display until it ends; Ctrl-C stops it)", flush=True)
    try:
        result = tune_scenario(scenario, args.seed, cfg)
        result["calibration"] = args.calibration
    except ValueError as e:  # e.g. no blocked tick to learn from
        raise ConfigError(args.scenario, "", str(e)) from None
    print_result(result)
    if args.out:
        from jaxplan import report

        report.write_json(args.out, result)
        print(f"wrote {args.out}")
    return 0


def print_result(result: dict) -> None:
    """The trajectory table, the grid (if any), the final value and the timings."""
    from rich.console import Console
    from rich.table import Table

    h = result["harvest"]
    console = Console()
    if not console.is_terminal:
        console = Console(width=120)
    t = Table(title=f"vicinity tuning on {result['scenario']} (seed {result['seed']}): "
                    f"{h['problems']} repair problems from {h['trials']} episodes")
    for col in ("step", "vicinity", "J(v) s", "dJ/dv s/unit"):
        t.add_column(col, justify="right")
    for r in result["trajectory"]:
        t.add_row(str(r["step"]), f"{r['vicinity']:.2f}", f"{r['objective']:.4f}",
                  f"{r['grad']:+.2e}")
    if result.get("starts"):
        console.print("start: relaxed J " + ", ".join(
            f"{r['relaxed']:.4f} at {r['vicinity']:g}" for r in result["starts"])
            + f" -> init {result['init']:g}")
    console.print(t)
    if result["grid"]:
        g = Table(title="objective at fixed vicinities (same problems and draws)")
        for col in ("vicinity", "relaxed J s", "dJ/dv", "unrelaxed J s"):
            g.add_column(col, justify="right")
        for r in result["grid"]:
            g.add_row(f"{r['vicinity']:g}", f"{r['relaxed']:.4f}", f"{r['grad']:+.2e}",
                      f"{r['unrelaxed']:.4f}")
        console.print(g)
    if result["es"]:
        e, last = result["es"], result["trajectory"][-1]
        console.print(f"ES estimate of the unrelaxed dJ/dv at the final value: "
                      f"{e['grad']:+.2e} ± {e['stderr']:.1e} ({e['pairs']} pairs, "
                      f"sigma {e['sigma']:g} in log v); pathwise {last['grad']:+.2e}")
    w = result["wall_s"]
    console.print(f"harvest: {h['blocked_ticks']} blocked ticks, restart cost "
                  f"{h['restart_cost']:.3f} s, {h['mean_rounds']:.1f} rounds per tick; "
                  f"wall time {w['total']:.1f} s (harvest {w['harvest']:.1f} s, "
                  f"tuning {w['tune']:.1f} s)")
    print(f"final vicinity {result['final']:.2f}")
