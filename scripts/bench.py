"""jaxplan's benchmarks: every figure beside a baseline measured in the same run.

    python scripts/bench.py collision [--repeats 3] [--big]   # kernel vs NumPy slab, shapely
    python scripts/bench.py episodes [--scenario S] [--planner P] [--batches 16 64] [--single 8]
    python scripts/bench.py engine [--baseline-src DIR] [--planners P:N ...] [--batch 64]
    python scripts/bench.py memory [--trials 1000]            # peak RSS of a 1,000-trial batch
    python scripts/bench.py profile [--planners ...] [--batch 16] [--baseline-src DIR]
    python scripts/bench.py thunks [--planners ...] [--ticks 200]   # XLA thunks per tick
    python scripts/bench.py floors [--planners ...] [--repeats 3]  # the no-planner program
    python scripts/bench.py all [--write-docs] [--rrt-json FILE] [--reproduce-json FILE]

``--write-docs`` writes ``docs/benchmarks.md``: the machine (CPU model, cores, jax/jaxlib,
commit), every figure with its baseline and ratio, and the command that produced it.
``--rrt-json FILE`` adds a section rendered from ``scripts/bench_rrt.py --json`` output (a
list of row dicts, or a dict with ``rows`` and optional ``title``/``command``/``notes``);
``--reproduce-json FILE`` one from a cold ``jaxplan reproduce`` run's ``timing.json`` (its wall
time, compilation and peak memory against the targets, time per planner).

``profile`` times the pieces of one closed-loop tick (world step, each planner stage, the
motion rule, the whole tick) on episode states captured after 20-120 ticks, run one trial per
program (as ``jaxplan run`` does by default) and vmapped over a batch. With ``--baseline-src
DIR`` (a copy of an older ``jaxplan`` package's parent folder) it runs the same profile on
both source trees in alternating subprocesses and prints after/before ratios: the before/after
figures of an optimisation, on the same machine in the same run.

The benchmarks live in ``scripts/benchmarks/`` (one module per subject); this file parses the
command line and dispatches. Run as a script, its folder is first on ``sys.path``, so the
package imports as ``benchmarks``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from benchmarks.collision import bench_collision
from benchmarks.common import DOCS, ROOT, machine, machine_line, print_section
from benchmarks.engine import engine_runs, engine_section
from benchmarks.episodes import bench_episodes
from benchmarks.floors import PLANNERS as FLOOR_PLANNERS
from benchmarks.floors import bench_floors, compare_section, floor_compare
from benchmarks.memory import bench_memory, memory_child
from benchmarks.page import lengths_section, reproduce_section, rrt_section, write_docs
from benchmarks.profile import (
    ALL_MODES,
    ALL_STAGES,
    BRIEF_STAGES,
    profile,
    profile_compare,
    profile_section,
)
from benchmarks.thunks import count_thunks, thunks_section


def parser() -> argparse.ArgumentParser:
    """The command line: one subcommand per benchmark, ``all`` and the hidden
    ``_memory-child`` that ``memory`` runs in a subprocess."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("collision", help="kernel throughput vs NumPy and shapely")
    c.add_argument("--repeats", type=int, default=3)
    c.add_argument("--big", action="store_true", help="also 1M x 64 and 100k x 400")
    e = sub.add_parser("episodes", help="batched vs one-at-a-time episodes")
    e.add_argument("--scenario", default="office-dynamic")
    e.add_argument("--planners", nargs="+", default=None, help="default: all but -grad")
    e.add_argument("--trials", type=int, default=None,
                   help="trials per mode (default: 64 multistage, 32 rrt-epn, 16 the others)")
    e.add_argument("--batch", type=int, default=32, help="slots per thread, batched mode")
    e.add_argument("--repeats", type=int, default=3)
    g = sub.add_parser("engine", help="default mode and batches vs a baseline tree")
    g.add_argument("--baseline-src", help="folder holding an older jaxplan package (for "
                   "example a `git worktree` of 02ec810)")
    g.add_argument("--scenarios", nargs="+", default=["office-dynamic", "800-dynamic"])
    g.add_argument("--planners", nargs="+", default=ENGINE_PLANNERS,
                   help="NAME:TRIALS pairs (default: %(default)s)")
    g.add_argument("--batch", type=int, default=64,
                   help="slots per core, batched mode (0: the default mode only)")
    g.add_argument("--rounds", type=int, default=2)
    m = sub.add_parser("memory", help="peak RSS of a large batch (subprocess)")
    m.add_argument("--trials", type=int, default=1000)
    m.add_argument("--ticks", type=int, default=20)
    m.add_argument("--planners", nargs="+", default=["multistage", "mprrt-adv"])
    p = sub.add_parser("profile", help="per-stage timings of one tick")
    p.add_argument("--scenario", default="office-dynamic")
    p.add_argument("--planners", nargs="+", default=["multistage", "mprrt-adv"])
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--detail", action="store_true", help="every planner stage")
    p.add_argument("--stages", nargs="+", default=list(BRIEF_STAGES))
    p.add_argument("--modes", nargs="+", default=list(ALL_MODES), choices=ALL_MODES)
    p.add_argument("--episodes", type=int, default=0,
                   help="also time this many whole episodes one at a time, and a batch")
    p.add_argument("--baseline-src", help="folder holding an older jaxplan package: "
                   "print before -> after for each cell")
    p.add_argument("--src", help="with --baseline-src: the folder of the jaxplan package to "
                   "compare (default: the one this Python imports)")
    p.add_argument("--rounds", type=int, default=2, help="with --baseline-src: alternations")
    p.add_argument("--json", action="store_true", help="print the result as one JSON line")
    t = sub.add_parser("thunks", help="XLA thunks per tick by stage and function")
    t.add_argument("--scenario", default="office-dynamic")
    t.add_argument("--planners", nargs="+", default=["multistage", "mprrt-noadv"])
    t.add_argument("--ticks", type=int, default=200)
    t.add_argument("--top", type=int, default=15, help="rows per planner")
    f = sub.add_parser("floors", help="compile time and batched tick with no planner")
    f.add_argument("--scenarios", nargs="+", default=["office-dynamic", "800-dynamic"])
    f.add_argument("--planners", nargs="+", default=list(FLOOR_PLANNERS))
    f.add_argument("--repeats", type=int, default=3)
    f.add_argument("--baseline-src", default=None, metavar="DIR",
                   help="also the null planner's batched tick of an older checkout (e.g. a git "
                        "worktree of 02ec810), alternating with this tree's")
    a = sub.add_parser("all", help="every benchmark (26 min at load 10 on 2 cores)")
    a.add_argument("--write-docs", action="store_true", help=f"write {DOCS.relative_to(ROOT)}")
    a.add_argument("--rrt-json", help="add scripts/bench_rrt.py --json output as a section")
    a.add_argument("--lengths-json",
                   help="add scripts/bench_rrt.py --lengths N --json output as a section")
    a.add_argument("--reproduce-json",
                   help="add a `jaxplan reproduce` run's timing.json as a section")
    a.add_argument("--big", action="store_true", help="bigger collision sizes")
    ch = sub.add_parser("_memory-child")
    ch.add_argument("scenario")
    ch.add_argument("planner")
    ch.add_argument("trials", type=int)
    ch.add_argument("ticks", type=int)
    return ap


THUNK_PLANNERS = ("multistage", "rrt-epn", "drrt-noadv", "mprrt-noadv")


def run_all(args) -> list[dict]:
    """The sections of ``all``: every benchmark, then the ``--rrt-json`` and
    ``--lengths-json`` sections where given; each printed as soon as it is made."""
    makers = [lambda: bench_collision(3, args.big),
              lambda: bench_episodes("office-dynamic"),
              lambda: bench_memory(1000, 20, ("multistage", "mprrt-adv")),
              lambda: profile_section(
                  profile("office-dynamic", ("multistage", "mprrt-adv"), 16, 3,
                          modes=("vmap(1)", "vmap(B)"), stages=ALL_STAGES),
                  None, "python scripts/bench.py profile --planners multistage "
                  "mprrt-adv --repeats 3 --modes 'vmap(1)' 'vmap(B)' --stages "
                  "'planner.step (whole)' 'whole tick'"),
              lambda: thunks_section(
                  [count_thunks("office-dynamic", p, 200) for p in THUNK_PLANNERS], 10,
                  "python scripts/bench.py thunks --planners " + " ".join(THUNK_PLANNERS)
                  + " --top 10"),
              lambda: bench_floors()]
    if args.rrt_json:
        makers.append(lambda: rrt_section(args.rrt_json))
    if args.lengths_json:
        makers.append(lambda: lengths_section(args.lengths_json))
    if args.reproduce_json:
        makers.append(lambda: reproduce_section(args.reproduce_json))
    sections = []
    for make in makers:
        s = make()
        print_section(s)
        sections.append(s)
    return sections


def command_line(argv) -> str:
    """The command as typed, for a section's or the page's ``command``."""
    return "python scripts/bench.py " + " ".join(sys.argv[1:] if argv is None else argv)


ENGINE_PLANNERS = ["multistage:64", "rrt-epn:32", "drrt-noadv:16", "drrt-adv:16",
                   "mprrt-noadv:16", "mprrt-adv:16"]


def _planner_trials(text: str) -> tuple[str, int]:
    name, _, n = text.partition(":")
    if not n.isdigit() or int(n) < 1:
        raise SystemExit(f"bench.py: error: --planners: {text!r}: expected NAME:TRIALS")
    return name, int(n)


def main(argv=None) -> None:
    args = parser().parse_args(argv)
    if args.cmd == "_memory-child":
        memory_child(args.scenario, args.planner, args.trials, args.ticks)
        return
    t0 = time.perf_counter()
    mach = machine()
    if not getattr(args, "json", False):
        print(machine_line(mach))
    if args.cmd == "collision":
        print_section(bench_collision(args.repeats, args.big))
    elif args.cmd == "episodes":
        print_section(bench_episodes(args.scenario, args.planners, args.trials, args.batch,
                                     args.repeats))
    elif args.cmd == "engine":
        planners = [_planner_trials(x) for x in args.planners]
        runs = engine_runs(args.baseline_src, args.scenarios, planners, args.batch,
                           args.rounds)
        print_section(engine_section(runs, args.baseline_src, args.batch,
                                     command_line(argv)))
    elif args.cmd == "memory":
        print_section(bench_memory(args.trials, args.ticks, args.planners))
    elif args.cmd == "profile":
        cmd = command_line(argv)
        kw = dict(detail=args.detail, modes=args.modes, episodes=args.episodes,
                  stages=args.stages)
        if args.json:
            print(json.dumps(profile(args.scenario, args.planners, args.batch, args.repeats,
                                     **kw)))
        elif args.baseline_src:
            after, before = profile_compare(args, args.baseline_src)
            print_section(profile_section(after, before, cmd))
        else:
            print_section(profile_section(
                profile(args.scenario, args.planners, args.batch, args.repeats, **kw), None,
                cmd))
    elif args.cmd == "thunks":
        print_section(thunks_section(
            [count_thunks(args.scenario, p, args.ticks) for p in args.planners], args.top,
            command_line(argv)))
    elif args.cmd == "floors":
        s = bench_floors(tuple(args.scenarios), tuple(args.planners), repeats=args.repeats)
        s["command"] = command_line(argv)
        print_section(s)
        if args.baseline_src:
            cmp = floor_compare(args.baseline_src, args.scenarios[0], rounds=args.repeats)
            print_section(compare_section(cmp, args.baseline_src, args.scenarios[0],
                                          command_line(argv)))
    elif args.cmd == "all":
        sections = run_all(args)
        wall = time.perf_counter() - t0
        print(f"\nall: {wall:.0f} s")
        if args.write_docs:
            cmd = command_line(argv)
            write_docs(sections, mach, cmd, wall)
            print(f"wrote {DOCS.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
