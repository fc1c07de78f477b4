"""The ``jaxplan`` command line.

Every input error (unknown scenario, bad field, unreadable file) is reported as one line on
stderr, ``file: field: problem``, with exit code 2 and no traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import re
import sys
from pathlib import Path

from jaxplan import limits, outputs
from jaxplan.errors import ConfigError

DEFAULT_SCENARIO = "office-dynamic"
DEFAULT_VICINITY_GRID = "2:60:15"
SEED_HELP = "random seed, 0 <= seed < 2**32 (default 0)"


PLANNER_HELP = ("multistage, rrt-epn, drrt-noadv, drrt-adv, mprrt-noadv, mprrt-adv or "
                "multistage-grad (default multistage; see docs/planners.md)")


def _scenario_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default=DEFAULT_SCENARIO,
                   help="built-in scenario name or path to a scenario TOML "
                        f"(default: {DEFAULT_SCENARIO})")


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage block): ``jaxplan: error: ...``, exit 2."""

    def error(self, message: str):
        flag = re.match(r"argument (--[\w-]+)(?:/-\w)?: expected one argument$", message)
        if flag:  # most often a negative value, which argparse reads as an option
            message += (f" (a value that starts with '-' is written {flag[1]}=VALUE"
                        + (", e.g. --values=-10,30)" if flag[1] == "--values" else ")"))
        self.exit(2, f"jaxplan: error: {self.prog}: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="jaxplan", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    r = sub.add_parser("render", help="draw a scenario (map, start, goal, robot, obstacles)")
    _scenario_arg(r)
    r.add_argument("-o", "--out", type=Path, default=None,
                   help="output PNG (default: <scenario>.png)")
    r.add_argument("--steps", type=int, default=0,
                   help="simulate N ticks and draw the movers' traces (default 0)")
    r.add_argument("--seed", type=int, default=0, help=SEED_HELP)
    r.add_argument("--trial", type=int, default=0, help="trial index within the seed")

    run = sub.add_parser("run", help="run N trials of a planner on a scenario, print a table")
    _scenario_arg(run)
    run.add_argument("--planner", default="multistage", help=PLANNER_HELP)
    run.add_argument("--trials", type=int, default=100, help="number of trials (default 100)")
    run.add_argument("--seed", type=int, default=0, help=SEED_HELP)
    run.add_argument("--batch", type=int, default=None,
                     help="trials per vmapped program (default: the fastest measured for "
                          "the planner and trial count, docs/benchmarks.md; one trial per "
                          "program unless thousands of multistage trials); results do not "
                          "depend on it")
    run.add_argument("--workers", type=int, default=None,
                     help="threads running trials (default: one per core with --batch 1, "
                          "else 1); with --batch N each runs an N-slot program over its share")
    run.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                     help="a planner parameter (repeatable), e.g. --set vicinity=30: any "
                          "parameter jaxplan sweep --param takes (a wrong NAME lists them)")
    run.add_argument("--checks-per-second", type=float, default=None,
                     help="planner compute budget in time units (segment checks) per simulated "
                          "second (default 4500; jaxplan.cost)")
    run.add_argument("--nn-weight", type=float, default=None,
                     help="time units per node a nearest-neighbour lookup scans (default 0)")
    run.add_argument("--calibration", default=None, metavar="EXPERIMENT",
                     help="apply an experiment's [calibration] (robot speed, budget, lookup "
                          "price), e.g. 'paper' for the reproduction's; explicit "
                          "--checks-per-second / --nn-weight win")
    run.add_argument("--out", type=Path, default=None, help="write summary and trials as JSON")

    an = sub.add_parser("animate", help="draw one trial as an animated GIF")
    _scenario_arg(an)
    an.add_argument("--planner", default="multistage", help=PLANNER_HELP)
    an.add_argument("--seed", type=int, default=0)
    an.add_argument("--trial", type=int, default=0)
    an.add_argument("--calibration", default=None, metavar="EXPERIMENT",
                    help="apply an experiment's [calibration] (robot speed, budget, lookup "
                         "price), e.g. 'paper' to watch what the reproduction runs")
    an.set_defaults(checks_per_second=None, nn_weight=None)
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
    rp.add_argument("--overwrite", action="store_true",
                    help="replace the finished cells in --out (without it, or --resume, a "
                         "folder holding finished cells is refused)")
    rp.add_argument("--shard", default=None, metavar="I/N",
                    help="run only cells i with i %% N == I (several hosts sharing --out)")
    rp.add_argument("--distributed", action="store_true",
                    help="jax.distributed.initialize() and take the shard from the process "
                         "index and count (then each process runs its cells on its own); in "
                         "a cluster JAX detects (SLURM, Open MPI, Cloud TPU) nothing else is "
                         "needed, elsewhere give the next three options")
    rp.add_argument("--coordinator", default=None, metavar="HOST:PORT",
                    help="with --distributed: process 0's address and a free port, the same "
                         "for every process (default $JAX_COORDINATOR_ADDRESS)")
    rp.add_argument("--num-processes", type=int, default=None, metavar="N",
                    help="with --distributed: how many processes share the cells")
    rp.add_argument("--process-id", type=int, default=None, metavar="I",
                    help="with --distributed: this process, 0 <= I < N (0 hosts the "
                         "coordinator)")
    rp.add_argument("--docs", type=Path, default=None,
                    help="also write reproduction.md and its figures into this folder")

    rb = sub.add_parser("robustness", help="the paper's claims at every level of the "
                                           "quantities it leaves unstated (docs/robustness.md)")
    rb.add_argument("--experiment", default="paper",
                    help="built-in experiment name or path (default paper; it must have a "
                         "[calibration])")
    rb.add_argument("--trials", type=int, default=50, help="trials per cell (default 50)")
    rb.add_argument("--out", type=Path, default=Path("results/robustness"),
                    help="output folder, resumed where it stopped (default results/robustness)")
    rb.add_argument("--docs", type=Path, default=None,
                    help="also write robustness.md into this folder")
    rb.add_argument("--no-factorial", action="store_true",
                    help="only the one-at-a-time levels")
    rb.add_argument("--levels", nargs="*", default=(),
                    help="only these levels (names as in robustness.md; the base level always)")

    sw = sub.add_parser("sweep", help="one planner parameter over a grid of values x trials: "
                                      "table and plot with 95 %% CIs")
    _scenario_arg(sw)
    sw.add_argument("--planner", default="multistage", help=PLANNER_HELP)
    sw.add_argument("--param", default="vicinity",
                    help="a traced planner parameter (multistage: vicinity, restart_after; "
                         "rrt-epn: offspring, vicinity, small_step, large_step, restart_after, "
                         "clearance, w_length, w_smooth, w_clear; "
                         "baselines: goal_bias, waypoint_bias, waypoint_radius, forest_bias; "
                         "every planner: the cost model's checks_per_second, nn_weight; "
                         "default vicinity)")
    sw.add_argument("--values", default=None,
                    help="start:stop:num (evenly spaced, ends included) or a comma list "
                         f"(default for vicinity: {DEFAULT_VICINITY_GRID})")
    sw.add_argument("--trials", type=int, default=100, help="trials per value (default 100)")
    sw.add_argument("--seed", type=int, default=0, help=SEED_HELP)
    sw.add_argument("--batch", type=int, default=None,
                    help="slots of the vmapped program over (value, trial) pairs (default 1: "
                         "one-trial programs on threads); results do not depend on it")
    sw.add_argument("--workers", type=int, default=None,
                    help="threads when --batch is 1 (default: one per core)")
    sw.add_argument("--out", type=Path, default=None,
                    help="results JSON (default results/sweep-<scenario>-<planner>-<param>"
                         ".json); every item is appended to <out>.items.jsonl (fsynced) as "
                         "it finishes")
    sw.add_argument("--plot", type=Path, default=None,
                    help="PNG (default: --out with .png)")
    sw.add_argument("--resume", action="store_true",
                    help="keep the items finished in --out and run only the rest")
    sw.add_argument("--overwrite", action="store_true",
                    help="replace a sweep's finished items in --out (without it, or --resume, "
                         "an --out holding them is refused)")
    sw.add_argument("--calibration", default=None, metavar="EXPERIMENT",
                    help="apply an experiment's [calibration] (robot speed, budget, lookup "
                         "price) to every item, as `run --calibration`; a swept cost field "
                         "wins; part of the sweep's fingerprint")

    tv = sub.add_parser("tune-vicinity", help="tune the vicinity by gradient descent on a "
                                              "smooth relaxation of the local search (optax)")
    from jaxplan.tuning import command as tune_command  # light: no jax until it runs

    tune_command.add_arguments(tv)

    ex = sub.add_parser("export", help="results as one row per trial: csv, sqlite (OMPL's "
                        "benchmark database, for Planner Arena) or parquet")
    ex.add_argument("results", type=Path,
                    help="a `jaxplan run --out` or `jaxplan sweep --out` file, or a `jaxplan "
                         "reproduce --out` folder")
    ex.add_argument("--format", choices=("csv", "sqlite", "parquet"), default="csv")
    ex.add_argument("-o", "--out", type=Path, required=True, help="the file to write")
    ex.add_argument("--overwrite", action="store_true", help="replace an existing --out")

    p = sub.add_parser("queries", help="a Moving AI benchmark: every query of a .scen file "
                       "on its .map, as batched static queries; a table per bucket")
    p.add_argument("--map", type=Path, required=True, help="a Moving AI octile .map file")
    p.add_argument("--scen", type=Path, required=True, help="its .scen query list (version 1)")
    p.add_argument("--algorithm", choices=("connect", "paper"), default="connect",
                   help="RRT-Connect (default) or the paper's bidirectional RRT")
    p.add_argument("--shorten", choices=("taut", "converge", "greedy"), default="taut",
                   help="path shortening (default taut: shortcuts, then pulled taut)")
    p.add_argument("--max-checks", type=int, default=None,
                   help="collision-check budget of each query's RRT (default: "
                        "jaxplan.query.QueryConfig's)")
    p.add_argument("--robot-size", type=float, default=0.0,
                   help="side of the robot's square in cells (default 0: a point)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--limit", type=int, default=None, help="only the first N queries")
    p.add_argument("--no-shortest", action="store_true",
                   help="skip the exact shortest paths (a visibility graph; slow on big maps)")
    p.add_argument("--out", type=Path, default=None, help="CSV file, one row per query")
    p.add_argument("--plot", type=Path, default=None,
                   help="PNG of the map and the paths (needs the plot extra)")

    i = sub.add_parser("info", help="list the built-in maps and scenarios with box counts")
    i.add_argument("--scenario", default=None, help="only this scenario")
    return parser


def entry() -> None:
    """The ``jaxplan`` console script: :func:`main` under a Ctrl-C watchdog
    (:func:`jaxplan.runtime.interrupt.watchdog`: any command ends within seconds of a Ctrl-C,
    exit code 130). An interrupted command leaves without the interpreter's teardown, which
    could crash while XLA still runs a compile."""
    from jaxplan.runtime import interrupt

    with interrupt.watchdog():
        rc = main()
    if rc == interrupt.EXIT_INTERRUPTED:
        interrupt.hard_exit("")
    sys.exit(rc)


def main(argv: list[str] | None = None) -> int:
    from jaxplan.runtime import threads

    threads.clear_cancel()  # a stop asked of an earlier command (in-process) is over
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as e:  # --help, or a one-line argparse error (already printed)
        return e.code if isinstance(e.code, int) else 2
    try:
        if args.command == "render":
            return _render(args)
        if args.command == "info":
            return _info(args)
        if args.command == "export":
            return _export(args)
        if args.command == "queries":
            from jaxplan.query import command as query_command

            return query_command.run(args)
        if args.command == "run":
            return _run(args)
        if args.command == "animate":
            return _animate(args)
        if args.command == "reproduce":
            return _reproduce(args)
        if args.command == "sweep":
            return _sweep(args)
        if args.command == "robustness":
            return _robustness(args)
        if args.command == "tune-vicinity":
            from jaxplan.tuning import command as tune_command

            limits.seed("--seed", args.seed)
            if args.out is not None:
                outputs.check_file(args.out)
                with outputs.lock_file(args.out):
                    if args.out.exists() and not args.overwrite:
                        raise ConfigError(str(args.out), "", "holds a tuning result; replace "
                                          "it with --overwrite, or choose another --out")
                    return tune_command.run(args)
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

    limits.integer("--steps", args.steps, 0, limits.MAX_RENDER_STEPS)
    _seed_trial(args)
    scenario = load_scenario(args.scenario)
    states = (args.steps + 1) * max(1, scenario.movers.count)
    if args.steps and states > limits.MAX_RENDER_STATES:
        raise ConfigError("command line", "--steps", f"{args.steps} ticks x "
                          f"{scenario.movers.count} movers keeps {states} positions for the "
                          f"traces; the limit is {limits.MAX_RENDER_STATES}")
    out = outputs.check_file(args.out or Path(f"{scenario.name}.png"), "--out")
    from jaxplan import render  # import matplotlib only once the input is valid

    render.require_matplotlib()
    print(scenario.summary())
    from jaxplan.simulate import simulate_world

    frames = simulate_world(scenario, seed=args.seed, trial=args.trial, steps=args.steps)
    fig, ax = render.figure_for(scenario)
    title = f"{scenario.name}" + (f" after {args.steps} ticks "
                                  f"({args.steps * scenario.clock.dt:g} s)" if args.steps else "")
    render.draw_scene(ax, scenario, robot=frames.robot[-1], movers=frames.mover_pos[-1],
                      sensed=frames.sensed[-1],
                      traces=frames.mover_pos if args.steps else None, title=title)
    with outputs.lock_file(out):
        _save(fig, out)
    print(f"wrote {out}")
    return 0


def _seed_trial(args) -> None:
    limits.seed("--seed", args.seed)
    if getattr(args, "trial", None) is not None:
        limits.integer("--trial", args.trial, 0, limits.MAX_TRIAL_INDEX)


def _sizes(args) -> None:
    """--trials, --batch and --workers within their documented limits (jaxplan.limits)."""
    if getattr(args, "trials", None) is not None:
        limits.integer("--trials", args.trials, 1, limits.MAX_TRIALS)
    if getattr(args, "batch", None) is not None:
        limits.integer("--batch", args.batch, 1, limits.MAX_BATCH)
    if getattr(args, "workers", None) is not None:
        limits.integer("--workers", args.workers, 1, limits.MAX_WORKERS)


def _run(args) -> int:
    from jaxplan.planners import get_planner
    from jaxplan.scenario import load_scenario

    _sizes(args)
    limits.seed("--seed", args.seed)
    if args.checks_per_second is not None:
        limits.number("--checks-per-second", args.checks_per_second, lo=0,
                      hi=limits.MAX_CHECKS_PER_SECOND, strict_lo=True)
    if args.nn_weight is not None:
        limits.number("--nn-weight", args.nn_weight, lo=0, hi=limits.MAX_NN_WEIGHT)
    out = outputs.check_file(args.out) if args.out else None
    scenario = load_scenario(args.scenario)
    if args.calibration is not None:
        scenario = _calibrated(args, scenario)
    get_planner(args.planner)  # validate the name before compiling anything
    args.params = _set_params(args) if args.set else None
    with outputs.lock_file(out) if out else contextlib.nullcontext():
        return _run_locked(args, scenario)


def _set_params(args):
    from jaxplan.planners.params import set_params

    return set_params(args.planner, args.set)


def _calibrated(args, scenario):
    """``--calibration``: the experiment's fitted robot speed on the scenario, its budget and
    lookup price into ``args`` where the command line left them unset (by their own flags or
    ``--set NAME=VALUE``: the command line wins, as a TOML ``params`` table does)."""
    cal = load_calibration(args.calibration)
    given = {s.split("=", 1)[0].strip() for s in getattr(args, "set", None) or ()}
    for name, value in cal.cost().items():
        if getattr(args, name) is None and name not in given:
            setattr(args, name, value)
    return cal.scenario(scenario)


def load_calibration(name: str):
    from jaxplan.reproduce.config import load_calibration as load

    return load(name)


def _run_locked(args, scenario) -> int:
    import time

    from jaxplan import compile_options, report
    from jaxplan.experiment import run_trials
    from jaxplan.runtime import Interrupted

    compile_options.enable_cache()
    t0 = time.perf_counter()
    from jaxplan.reproduce.run import provenance

    meta = dict(scenario=scenario.name, planner=args.planner, seed=args.seed)
    if args.set:
        meta["params"] = list(args.set)
    # What produced the records (jaxplan export carries it to every row).
    from jaxplan.scenario import contents_sha256

    meta["provenance"] = dict(provenance(), scenario_sha256=contents_sha256(scenario.source),
                              calibration=args.calibration,
                              checks_per_second=args.checks_per_second,
                              nn_weight=args.nn_weight)
    try:
        with report.progress_bar(args.trials, f"{args.planner} on {scenario.name}") as advance:
            records = run_trials(scenario, args.planner, args.trials, seed=args.seed,
                                 batch=args.batch, workers=args.workers, params=args.params,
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

    _seed_trial(args)
    limits.integer("--fps", args.fps, 1, limits.MAX_FPS)
    out = outputs.check_file(args.out, "--out")
    scenario = load_scenario(args.scenario)
    if args.calibration is not None:
        scenario = _calibrated(args, scenario)
    get_planner(args.planner)
    from jaxplan import compile_options, render

    render.require_matplotlib()
    with outputs.lock_file(out):
        compile_options.enable_cache()
        frames = animate.record(scenario, args.planner, args.seed, trial=args.trial,
                                checks_per_second=args.checks_per_second,
                                nn_weight=args.nn_weight)
        with outputs.atomic_path(out, keep_suffix=True) as tmp:
            n = animate.write_gif(scenario, frames, tmp, fps=args.fps,
                                  title=f"{args.planner} on {scenario.name}, trial {args.trial}")
    t = float(frames["time"][-1])
    ok = bool(frames["done"][-1]) and t < scenario.clock.cutoff
    print(f"trial {args.trial}: {'reached the goal' if ok else 'did not reach the goal'} "
          f"at t = {t:.2f} s; wrote {args.out} ({n} frames)")
    return 0


def _save(fig, out: Path) -> None:
    """Save a figure atomically (the format from the suffix, default PNG)."""
    try:
        with outputs.atomic_path(out) as tmp:
            fig.savefig(tmp, format=out.suffix[1:].lower() or "png")
    except ConfigError:  # already one line (atomic_path's "cannot write: ...")
        raise
    except ValueError as e:  # an unknown image format
        raise ConfigError(str(out), "", f"cannot write: {e}") from None


def _shard(args) -> tuple[int, int]:
    """``(I, N)``: this host's shard of the cells, from ``--shard`` or ``--distributed``."""
    explicit = {"--coordinator": getattr(args, "coordinator", None),
                "--num-processes": getattr(args, "num_processes", None),
                "--process-id": getattr(args, "process_id", None)}
    if args.distributed:
        if args.shard is not None:
            raise ConfigError("command line", "--shard", "give --shard or --distributed, "
                              "not both")
        return _distributed_shard(*explicit.values())
    given = [k for k, v in explicit.items() if v is not None]
    if given:
        raise ConfigError("command line", given[0], "only goes with --distributed")
    if args.shard is None:
        return (0, 1)
    try:
        i, n = (int(x) for x in args.shard.split("/"))
    except ValueError:
        raise ConfigError("--shard", "", f"expected I/N, got {args.shard!r}") from None
    if n > limits.MAX_SHARDS:
        raise ConfigError("--shard", "", f"N must be <= {limits.MAX_SHARDS}, got {n}")
    if not 0 <= i < n:
        raise ConfigError("--shard", "", f"need 0 <= I < N, got {args.shard!r}")
    return i, n


def _distributed_shard(coordinator: str | None, num_processes: int | None,
                       process_id: int | None) -> tuple[int, int]:
    """Join the ``jax.distributed`` cluster, read this process's index and the count, and
    leave it again (``jax.distributed.shutdown``, a barrier every process reaches at once).

    The processes only agree on who runs which cells; each then runs its own alone, on its
    local devices, with no collectives. (Staying in the cluster would end every process
    together: the shutdown barrier at exit waits at most 300 s for the slowest shard, then
    aborts them all.) Nothing else may have used JAX in this process yet.
    """
    if num_processes is not None:
        limits.integer("--num-processes", num_processes, 1, limits.MAX_SHARDS)
    if process_id is not None:
        limits.integer("--process-id", process_id, 0, (num_processes or limits.MAX_SHARDS) - 1)
    import jax

    try:
        jax.distributed.initialize(coordinator_address=coordinator, num_processes=num_processes,
                                   process_id=process_id)
    except (ValueError, TypeError) as e:  # parameters neither given nor detected
        raise ConfigError("command line", "--distributed", f"{e} (outside a cluster JAX "
                          "detects, give --coordinator, --num-processes and --process-id)"
                          ) from None
    except RuntimeError as e:  # jaxlib's errors (a coordinator that never answered, ...)
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ConfigError("command line", "--distributed",
                          f"jax.distributed.initialize failed: {first}") from None
    shard = jax.process_index(), jax.process_count()
    jax.distributed.shutdown()
    return shard


def _robustness(args) -> int:
    from jaxplan import compile_options, reproduce
    from jaxplan.reproduce import robustness

    limits.integer("--trials", args.trials, lo=2, hi=limits.MAX_TRIALS)
    out = outputs.check_folder(args.out, "--out")
    docs = outputs.check_folder(args.docs, "--docs") if args.docs is not None else None
    exp = reproduce.load_experiment(args.experiment)
    if exp.calibration is None:
        raise ConfigError(exp.file, "calibration", "the experiment has no [calibration]: "
                          "robustness varies a fitted model")
    known = {lv.name for lv in robustness.levels()} | {
        lv.name for lv in robustness.factorial_levels(())}
    for name in args.levels:
        if name not in known:
            raise ConfigError("--levels", name, f"not a level (known: {', '.join(sorted(known))})")
    compile_options.enable_cache()
    with outputs.lock(out / ".jaxplan.lock", what=str(out)):
        verdicts = robustness.run(exp, out, args.trials, factorial=not args.no_factorial,
                                  only=tuple(args.levels))
    command = "jaxplan robustness " + " ".join(
        [f"--trials {args.trials}"] + (["--no-factorial"] if args.no_factorial else [])
        + ([f"--levels {' '.join(args.levels)}"] if args.levels else []))
    text = robustness.markdown(exp, verdicts, args.trials, command)
    outputs.write_text(out / "robustness.md", text)
    if docs is not None:
        outputs.write_text(docs / "robustness.md", text)
    print(f"wrote {out / 'robustness.md'}" + (f" and {docs / 'robustness.md'}" if docs else ""))
    return 0


def _reproduce(args) -> int:
    from jaxplan import reproduce

    _sizes(args)
    out = outputs.check_folder(args.out, "--out")
    docs = outputs.check_folder(args.docs, "--docs") if args.docs is not None else None
    exp = reproduce.load_experiment(args.experiment, args.trials)
    # The longest path written below --out: a cell's temporary file.
    inside = max(len(str(reproduce.cell_path(Path(), c)).encode()) for c in exp.cells())
    outputs.check_folder(out, "--out", inside=inside + outputs.TEMP_OVERHEAD)
    shard = _shard(args)
    with reproduce.lock_folder(out, shard):
        # Refused before anything compiles (reproduce() checks again, and says a replacement).
        reproduce.check_overwrite(out, args.resume, args.overwrite,
                                  reproduce.shard_of(exp.cells(), *shard) if shard[1] > 1
                                  else None, log=lambda line: None)
        return _reproduce_locked(args, exp, out, docs, shard)


def _reproduce_locked(args, exp, out: Path, docs: Path | None, shard) -> int:
    from jaxplan import compile_options, reproduce, runtime

    compile_options.enable_cache()
    try:
        timing = reproduce.reproduce(exp, out, resume=args.resume, shard=shard,
                                     overwrite=args.overwrite)
    except runtime.Interrupted:
        print(f"jaxplan: interrupted; finished cells are in {out}, "
              "continue with --resume", file=sys.stderr)
        return 130
    if shard[1] > 1:
        reproduce.write_timing(out, timing, shard)
        print(f"shard {shard[0]}/{shard[1]} done: {timing['cells_run']} cells in "
              f"{timing['wall_s']:.1f} s; once every shard is done, `jaxplan reproduce "
              f"--resume --out {out}` writes the tables")
        return 0
    try:
        written = reproduce.write_outputs(exp, out, docs)
    except FileNotFoundError as e:
        print(f"jaxplan: {e}", file=sys.stderr)
        return 3
    reproduce.write_timing(out, timing)
    rss = timing.get("peak_rss_mib")
    print(f"wall time {timing['wall_s']:.1f} s, of which compilation "
          f"{timing['compile_s']:.1f} s ({timing['cells_run']} cells run)"
          + (f"; peak RSS {rss:.0f} MiB" if rss else ""))
    print(f"wrote {len(written)} files under {out}"
          + (f" and {docs}" if docs else ""))
    return 0


def _sweep(args) -> int:
    from jaxplan import sweep
    from jaxplan.scenario import load_scenario
    from jaxplan.sweep import report as sweep_report

    _sizes(args)
    limits.seed("--seed", args.seed)
    if args.out is not None:
        outputs.check_file(args.out, sidecars=(sweep_report.JOURNAL_SUFFIX,))
    if args.plot is not None:
        outputs.check_file(args.plot, "--plot")
        from jaxplan import render

        render.require_matplotlib()  # a plot asked for: its extra, before any work
    scenario = load_scenario(args.scenario)
    if args.param not in sweep.param_names(args.planner):
        sweep.stacked_params(args.planner, args.param, (0.0,), 1)  # one-line error
    if args.values is None and args.param != "vicinity":
        raise ConfigError("command line", "--values", f"give the values of {args.param}")
    values = sweep.parse_values(DEFAULT_VICINITY_GRID if args.values is None else args.values)
    sweep.check_values(args.param, values)
    if len(values) * args.trials > limits.MAX_SWEEP_ITEMS:
        raise ConfigError("command line", "--trials", f"{len(values)} values x {args.trials} "
                          f"trials is {len(values) * args.trials} items; the limit is "
                          f"{limits.MAX_SWEEP_ITEMS}")
    spec = sweep.SweepSpec(scenario.name, args.planner, args.param, values, args.trials,
                           args.seed)
    tag = ""
    if args.calibration is not None:
        spec = sweep.calibrated_spec(spec, args.calibration, load_calibration(args.calibration))
        tag = f"-{Path(args.calibration).stem}"
    out = outputs.check_file(args.out or Path(f"results/sweep-{scenario.name}-{args.planner}-"
                                              f"{args.param}{tag}.json"),
                             sidecars=(sweep_report.JOURNAL_SUFFIX,))
    png = outputs.check_file(args.plot or out.with_suffix(".png"), "--plot")
    with outputs.lock_file(out):
        sweep_report.check_overwrite(out, args.resume, args.overwrite)
        from jaxplan.scenario import contents_sha256

        contents = contents_sha256(scenario.source)
        done = sweep_report.load_done(out, spec, log=print, contents=contents) \
            if args.resume else {}
        return _sweep_locked(args, spec, scenario, out=out, png=png, done=done, contents=contents)


def _sweep_locked(args, spec, scenario, *, out: Path, png: Path, done: dict, contents: str
                  ) -> int:
    import time

    from jaxplan import compile_options, report, sweep
    from jaxplan.sweep import report as sweep_report

    total = len(spec.items())
    if args.resume and done:
        print(f"resuming: {len(done)} of {total} items already in {out}")
    compile_options.enable_cache()
    t0 = time.perf_counter()
    from jaxplan.reproduce.run import provenance
    # once, before the run (not in the Ctrl-C path)
    prov = dict(provenance(), scenario_sha256=contents)
    journal = sweep_report.Journal(out, spec, done, contents)  # every finished item, fsynced
    try:
        with report.progress_bar(total, f"{spec.param} sweep, {len(spec.values)} values",
                                 unit="items", sim=False) as bar:
            sweep.run_sweep(spec, scenario, batch=args.batch or 1, workers=args.workers,
                            done=journal, progress=lambda n: bar(n, 0.0))
    except KeyboardInterrupt:
        journal.close()
        sweep_report.write(out, spec, dict(journal), complete=False,
                           extra=dict(provenance=prov))
        print(f"interrupted: {len(journal)} of {total} items are in {out}; continue with "
              "--resume", file=sys.stderr)
        raise
    journal.close()
    done = dict(journal)
    wall = time.perf_counter() - t0
    recs = sweep.records_by_value(spec, done)
    rows = sweep.summarize(spec, recs)
    best = sweep.best_value(spec, recs)
    sweep_report.print_table(spec, rows, best)
    # No wall time in the file: a resumed sweep's file is byte-identical to an uninterrupted one.
    sweep_report.write(out, spec, done, complete=True,
                       extra=dict(summary=rows, best=best, provenance=prov))
    journal.remove()
    print(f"wall time {wall:.1f} s; wrote {out}")
    return _write_plot(spec, rows, best, png, out)


def _write_plot(spec, rows: list[dict], best: dict, png: Path, out: Path) -> int:
    """The sweep's plot: 0 when written or not asked for (no matplotlib and no ``--plot``,
    which is checked before any work), 1 with one line when it could not be written."""
    from jaxplan import render
    from jaxplan.sweep import report as sweep_report

    try:
        render.require_matplotlib()
    except ConfigError as e:
        print(f"jaxplan: no plot: {e}", file=sys.stderr)
        return 0
    try:
        sweep_report.plot(spec, rows, best, png)
    except ConfigError as e:  # the results are written; the plot is not
        print(f"jaxplan: error: {e} (the results are in {out})", file=sys.stderr)
        return 1
    print(f"wrote {png}")
    return 0


def _export(args) -> int:
    from jaxplan import export

    out = outputs.check_file(args.out)
    with outputs.lock_file(out):
        if out.exists() and not args.overwrite:
            raise ConfigError(str(out), "", "exists; replace it with --overwrite, or choose "
                              "another --out")
        if out.resolve() == args.results.resolve():
            raise ConfigError(str(out), "", "is the results file itself")
        n = export.export(args.results, args.format, out)
    print(f"wrote {n} rows to {out}")
    return 0


def _info(args) -> int:
    from jaxplan import configs
    from jaxplan.planners import planner_names
    from jaxplan.scenario import load_scenario

    names = [args.scenario] if args.scenario else configs.available("scenarios")
    for n in names:
        print(load_scenario(n).summary())
    if not args.scenario:
        print(f"planners: {', '.join(planner_names())}")
    return 0


if __name__ == "__main__":
    entry()
