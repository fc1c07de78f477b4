"""The ``jaxplan`` command line.

Every input error (unknown scenario, bad field, unreadable file) is reported as one line on
stderr, ``file: field: problem``, with exit code 2 and no traceback.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from jaxplan.errors import ConfigError

DEFAULT_SCENARIO = "office-dynamic"
DEFAULT_VICINITY_GRID = "2:60:15"


PLANNER_HELP = ("multistage, drrt-noadv, drrt-adv, mprrt-noadv or mprrt-adv (default multistage; "
                "see docs/planners.md)")


def _scenario_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default=DEFAULT_SCENARIO,
                   help="built-in scenario name or path to a scenario TOML "
                        f"(default: {DEFAULT_SCENARIO})")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="jaxplan", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    r = sub.add_parser("render", help="draw a scenario (map, start, goal, robot, obstacles)")
    _scenario_arg(r)
    r.add_argument("-o", "--out", type=Path, default=None,
                   help="output PNG (default: <scenario>.png)")
    r.add_argument("--steps", type=int, default=0,
                   help="simulate N ticks and draw the movers' traces (default 0)")
    r.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    r.add_argument("--trial", type=int, default=0, help="trial index within the seed")

    run = sub.add_parser("run", help="run N trials of a planner on a scenario, print a table")
    _scenario_arg(run)
    run.add_argument("--planner", default="multistage", help=PLANNER_HELP)
    run.add_argument("--trials", type=int, default=100, help="number of trials (default 100)")
    run.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    run.add_argument("--batch", type=int, default=None,
                     help="trials per vmapped program (default 1: one trial per program; "
                          "for many multistage trials --batch 128 --workers 2 is ~2x "
                          "faster per episode, docs/benchmarks.md); results do not depend "
                          "on it")
    run.add_argument("--workers", type=int, default=None,
                     help="threads running trials (default: one per core with --batch 1, "
                          "else 1); with --batch N each runs an N-slot program over its share")
    run.add_argument("--checks-per-second", type=float, default=None,
                     help="planner compute budget in time units (segment checks) per simulated "
                          "second (default 4500; jaxplan.cost)")
    run.add_argument("--nn-weight", type=float, default=None,
                     help="time units per node a nearest-neighbour lookup scans (default 0)")
    run.add_argument("--out", type=Path, default=None, help="write summary and trials as JSON")

    an = sub.add_parser("animate", help="draw one trial as an animated GIF")
    _scenario_arg(an)
    an.add_argument("--planner", default="multistage", help=PLANNER_HELP)
    an.add_argument("--seed", type=int, default=0)
    an.add_argument("--trial", type=int, default=0)
    an.add_argument("-o", "--out", type=Path, default=Path("run.gif"))
    an.add_argument("--fps", type=int, default=20)

    rp = sub.add_parser("reproduce", help="every table of the paper and the obstacle sweep")
    rp.add_argument("--experiment", default="paper",
                    help="built-in experiment name or path to an experiment TOML (default paper)")
    rp.add_argument("--trials", type=int, default=None,
                    help="trials per cell (default: the experiment's, 100)")
    rp.add_argument("--out", type=Path, default=Path("results/paper"),
                    help="output folder (default results/paper)")
    rp.add_argument("--resume", action="store_true",
                    help="keep finished cells in --out and run only the missing ones")
    rp.add_argument("--shard", default=None, metavar="I/N",
                    help="run only cells i with i %% N == I (several hosts sharing --out)")
    rp.add_argument("--distributed", action="store_true",
                    help="jax.distributed.initialize() and take the shard from the process "
                         "index and count")
    rp.add_argument("--docs", type=Path, default=None,
                    help="also write reproduction.md and its figures into this folder")

    sw = sub.add_parser("sweep", help="one planner parameter over a grid of values x trials: "
                                      "table and plot with 95 %% CIs")
    _scenario_arg(sw)
    sw.add_argument("--planner", default="multistage", help=PLANNER_HELP)
    sw.add_argument("--param", default="vicinity",
                    help="a traced planner parameter (multistage: vicinity, restart_after; "
                         "baselines: goal_bias, waypoint_bias, waypoint_radius, forest_bias; "
                         "every planner: the cost model's checks_per_second, nn_weight; "
                         "default vicinity)")
    sw.add_argument("--values", default=None,
                    help="start:stop:num (evenly spaced, ends included) or a comma list "
                         f"(default for vicinity: {DEFAULT_VICINITY_GRID})")
    sw.add_argument("--trials", type=int, default=100, help="trials per value (default 100)")
    sw.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    sw.add_argument("--batch", type=int, default=None,
                    help="slots of the vmapped program over (value, trial) pairs (default 1: "
                         "one-trial programs on threads); results do not depend on it")
    sw.add_argument("--workers", type=int, default=None,
                    help="threads when --batch is 1 (default: one per core)")
    sw.add_argument("--out", type=Path, default=None,
                    help="results JSON (default results/sweep-<scenario>-<planner>-<param>"
                         ".json); written as items finish")
    sw.add_argument("--plot", type=Path, default=None,
                    help="PNG (default: --out with .png)")
    sw.add_argument("--resume", action="store_true",
                    help="keep the items finished in --out and run only the rest")

    tv = sub.add_parser("tune-vicinity", help="tune the vicinity by gradient descent on a "
                                              "smooth relaxation of the local search (optax)")
    from jaxplan.tuning import command as tune_command  # light: no jax until it runs

    tune_command.add_arguments(tv)

    i = sub.add_parser("info", help="list the built-in maps and scenarios with box counts")
    i.add_argument("--scenario", default=None, help="only this scenario")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.command == "render":
            return _render(args)
        if args.command == "info":
            return _info(args)
        if args.command == "run":
            return _run(args)
        if args.command == "animate":
            return _animate(args)
        if args.command == "reproduce":
            return _reproduce(args)
        if args.command == "sweep":
            return _sweep(args)
        if args.command == "tune-vicinity":
            from jaxplan.tuning import command as tune_command

            return tune_command.run(args)
    except ConfigError as e:
        print(f"jaxplan: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("jaxplan: interrupted", file=sys.stderr)
        return 130
    return 0


def _render(args) -> int:
    from jaxplan.scenario import load_scenario

    if args.steps < 0:
        raise ConfigError("--steps", "", f"must be >= 0, got {args.steps}")
    scenario = load_scenario(args.scenario)
    from jaxplan import render  # import matplotlib only once the input is valid

    render.require_matplotlib()
    print(scenario.summary())
    from jaxplan.simulate import simulate_world

    frames = simulate_world(scenario, seed=args.seed, trial=args.trial, steps=args.steps)
    out = args.out or Path(f"{scenario.name}.png")
    fig, ax = render.figure_for(scenario)
    title = f"{scenario.name}" + (f" after {args.steps} ticks "
                                  f"({args.steps * scenario.clock.dt:g} s)" if args.steps else "")
    render.draw_scene(ax, scenario, robot=frames.robot[-1], movers=frames.mover_pos[-1],
                      sensed=frames.sensed[-1],
                      traces=frames.mover_pos if args.steps else None, title=title)
    _save(fig, out)
    print(f"wrote {out}")
    return 0


def _positive(name: str, value, allow_none: bool = False) -> None:
    if value is None and allow_none:
        return
    if value is None or value <= 0:
        raise ConfigError(name, "", f"must be > 0, got {value}")


def _run(args) -> int:
    import time

    from jaxplan import report
    from jaxplan.experiment import Interrupted, run_trials
    from jaxplan.planners import get_planner
    from jaxplan.scenario import load_scenario

    _positive("--trials", args.trials)
    _positive("--batch", args.batch, allow_none=True)
    _positive("--workers", args.workers, allow_none=True)
    _positive("--checks-per-second", args.checks_per_second, allow_none=True)
    if args.nn_weight is not None and not args.nn_weight >= 0:
        raise ConfigError("--nn-weight", "", f"must be >= 0, got {args.nn_weight}")
    scenario = load_scenario(args.scenario)
    get_planner(args.planner)  # validate the name before compiling anything
    _enable_compilation_cache()
    t0 = time.perf_counter()
    meta = dict(scenario=scenario.name, planner=args.planner, seed=args.seed)
    try:
        with report.progress_bar(args.trials, f"{args.planner} on {scenario.name}") as advance:
            records = run_trials(scenario, args.planner, args.trials, seed=args.seed,
                                 batch=args.batch, workers=args.workers,
                                 checks_per_second=args.checks_per_second,
                                 nn_weight=args.nn_weight, progress=advance)
    except Interrupted as e:  # keep what finished
        if args.out:
            report.write_json(args.out, dict(meta, complete=False, trials=e.records))
            print(f"interrupted: wrote the {len(e.records)} finished trials to {args.out}",
                  file=sys.stderr)
        raise KeyboardInterrupt from None
    wall = time.perf_counter() - t0
    summary = report.summary_row(args.planner, records)
    report.print_table(f"{scenario.name}, {args.trials} trials, seed {args.seed}", [summary])
    print(f"wall time {wall:.1f} s")
    if args.out:
        report.write_json(args.out, dict(meta, complete=True, wall_s=wall, summary=summary,
                                         trials=records))
        print(f"wrote {args.out}")
    return 0


def _animate(args) -> int:
    from jaxplan import animate
    from jaxplan.planners import get_planner
    from jaxplan.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    get_planner(args.planner)
    from jaxplan import render

    render.require_matplotlib()
    _enable_compilation_cache()
    frames = animate.record(scenario, args.planner, args.seed, args.trial)
    n = animate.write_gif(scenario, frames, args.out, fps=args.fps,
                          title=f"{args.planner} on {scenario.name}, trial {args.trial}")
    t = float(frames["time"][-1])
    ok = bool(frames["done"][-1]) and t < scenario.clock.cutoff
    print(f"trial {args.trial}: {'reached the goal' if ok else 'did not reach the goal'} "
          f"at t = {t:.2f} s; wrote {args.out} ({n} frames)")
    return 0


def _enable_compilation_cache() -> None:
    import os

    import jax

    path = os.environ.get("JAXPLAN_CACHE_DIR",
                          os.path.join(os.path.expanduser("~"), ".cache", "jaxplan", "xla"))
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


def _save(fig, out: Path) -> None:
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out)
    except OSError as e:
        raise ConfigError(str(out), "", f"cannot write: {e.strerror or e}") from None


def _shard(args) -> tuple[int, int]:
    if args.distributed:
        import jax

        jax.distributed.initialize()
        return jax.process_index(), jax.process_count()
    if args.shard is None:
        return (0, 1)
    try:
        i, n = (int(x) for x in args.shard.split("/"))
    except ValueError:
        raise ConfigError("--shard", "", f"expected I/N, got {args.shard!r}") from None
    if not 0 <= i < n:
        raise ConfigError("--shard", "", f"need 0 <= I < N, got {args.shard!r}")
    return i, n


def _reproduce(args) -> int:
    from jaxplan import experiment, reproduce

    _positive("--trials", args.trials, allow_none=True)
    exp = reproduce.load_experiment(args.experiment, args.trials)
    shard = _shard(args)
    _enable_compilation_cache()
    try:
        timing = reproduce.reproduce(exp, args.out, resume=args.resume, shard=shard)
    except experiment.Interrupted:
        print(f"jaxplan: interrupted; finished cells are in {args.out}, "
              "continue with --resume", file=sys.stderr)
        return 130
    if shard[1] > 1:
        print(f"shard {shard[0]}/{shard[1]} done: {timing['cells_run']} cells in "
              f"{timing['wall_s']:.1f} s; once every shard is done, `jaxplan reproduce "
              f"--resume --out {args.out}` writes the tables")
        return 0
    try:
        written = reproduce.write_outputs(exp, args.out, args.docs)
    except FileNotFoundError as e:
        print(f"jaxplan: {e}", file=sys.stderr)
        return 3
    reproduce.write_timing(args.out, timing)
    print(f"wall time {timing['wall_s']:.1f} s, of which compilation "
          f"{timing['compile_s']:.1f} s ({timing['cells_run']} cells run)")
    print(f"wrote {len(written)} files under {args.out}"
          + (f" and {args.docs}" if args.docs else ""))
    return 0


def _sweep(args) -> int:
    import time

    from jaxplan import report, sweep
    from jaxplan.scenario import load_scenario
    from jaxplan.sweep import report as sweep_report

    _positive("--trials", args.trials)
    _positive("--batch", args.batch, allow_none=True)
    _positive("--workers", args.workers, allow_none=True)
    scenario = load_scenario(args.scenario)
    if args.param not in sweep.param_names(args.planner):
        sweep.stacked_params(args.planner, args.param, (0.0,), 1)  # one-line error
    if args.values is None and args.param != "vicinity":
        raise ConfigError("command line", "--values", f"give the values of {args.param}")
    values = sweep.parse_values(args.values or DEFAULT_VICINITY_GRID)
    spec = sweep.SweepSpec(scenario.name, args.planner, args.param, values, args.trials,
                           args.seed)
    out = args.out or Path(f"results/sweep-{scenario.name}-{args.planner}-{args.param}.json")
    png = args.plot or out.with_suffix(".png")
    done = sweep_report.load_done(out, spec) if args.resume and out.exists() else {}
    if args.resume and done:
        print(f"resuming: {len(done)} of {len(spec.items())} items already in {out}")
    _enable_compilation_cache()
    t0, last = time.perf_counter(), [time.perf_counter()]
    total = len(spec.items())
    try:
        with report.progress_bar(total, f"{args.param} sweep, {len(values)} values") as bar:
            def progress(n):
                bar(n, 0.0)
                if time.perf_counter() - last[0] > 30:  # checkpoint: lose little on a kill
                    sweep_report.write(out, spec, done, complete=False)
                    last[0] = time.perf_counter()

            sweep.run_sweep(spec, scenario, batch=args.batch or 1, workers=args.workers,
                            done=done, progress=progress)
    except KeyboardInterrupt:
        sweep_report.write(out, spec, done, complete=False)
        print(f"interrupted: {len(done)} of {total} items are in {out}; continue with "
              "--resume", file=sys.stderr)
        raise
    wall = time.perf_counter() - t0
    recs = sweep.records_by_value(spec, done)
    rows = sweep.summarize(spec, recs)
    best = sweep.best_value(spec, recs)
    sweep_report.print_table(spec, rows, best)
    sweep_report.write(out, spec, done, complete=True,
                       extra=dict(wall_s=wall, summary=rows, best=best))
    print(f"wall time {wall:.1f} s; wrote {out}")
    try:
        sweep_report.plot(spec, rows, best, png)
        print(f"wrote {png}")
    except ConfigError as e:  # no matplotlib: the table and the file are still there
        print(f"jaxplan: no plot: {e}", file=sys.stderr)
    return 0


def _info(args) -> int:
    from jaxplan import configs
    from jaxplan.planners import PLANNERS
    from jaxplan.scenario import load_scenario

    names = [args.scenario] if args.scenario else configs.available("scenarios")
    for n in names:
        print(load_scenario(n).summary())
    if not args.scenario:
        print(f"planners: {', '.join(PLANNERS)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
