"""Where a vmapped batch's tick goes (issue 28): growth work per lane-tick and stage costs.

    python scripts/batch_anatomy.py --planner drrt-noadv --lanes 64 --ticks 600
    python scripts/batch_anatomy.py --planner drrt-noadv --stages-at 30 60 90

*Growth* (deterministic, no timing): one lockstep batch of ``--lanes`` trials for ``--ticks``
ticks; per live lane-tick, the nearest-neighbour lookups the planner made (its growth work:
two per RRT iteration, counted as iterations below; the adv planners' one lookup toward the
goal per tick and MP-RRT's CONNECT steps count in too, so for them it is an estimate) and
the robot tree's size where it grew; and the lane-iterations a
growth stage compacted into groups of G lanes runs (each group runs to its slowest lane)
against those needed, for each ``--groups`` size. That ratio bounds what per-lane clocks
can remove from the growth stage.

*Stages* (timed, wall): the batch's states after ``--stages-at`` ticks; for each, the
microseconds per lane of the tick's stage prefixes (``benchmarks.profile.stage_functions``:
world step and view, the planner's stages cumulatively, the whole tick), vmapped over the
lanes, best of ``--repeats`` calls.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE.parent), str(HERE)]


def grouped_lane_iterations(work: np.ndarray, group: int) -> int:
    """Lane-iterations run when each tick's lanes with work (``work (T, B)``: iterations per
    lane-tick) are taken in groups of ``group``, busiest first, each group running to its
    slowest lane (what ``compact.on_active`` does with a loop inside)."""
    total = 0
    for row in work:
        w = np.sort(row[row > 0])[::-1]
        total += sum(int(w[i:i + group].max()) * group for i in range(0, len(w), group))
    return total


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="office-dynamic")
    ap.add_argument("--planner", default="drrt-noadv")
    ap.add_argument("--lanes", type=int, default=64)
    ap.add_argument("--ticks", type=int, default=600)
    ap.add_argument("--groups", type=int, nargs="+", default=[8, 32, 64])
    ap.add_argument("--stages-at", type=int, nargs="*", default=[],
                    help="also time the stage prefixes on the states after these ticks")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)

    import jax
    import jax.numpy as jnp
    from benchmarks.profile import stage_functions

    from jaxplan import episode, experiment, world
    from jaxplan.planners import get_planner
    from jaxplan.reproduce.config import load_calibration
    from jaxplan.runtime import trial_keys
    from jaxplan.scenario import load_scenario

    cal = load_calibration("paper")
    sc = cal.scenario(load_scenario(args.scenario))
    planner = get_planner(args.planner)
    params = experiment.with_cost(planner.default_params(), **cal.cost())
    wp, ecfg = world.make_params(sc), experiment.episode_config(sc)
    keys = trial_keys(0, np.arange(args.lanes))
    start = jax.jit(jax.vmap(lambda k: episode.init(planner, wp, params, k)))(keys)

    def robot_tree_count(ps):
        tree = getattr(ps, "start", None)  # the replanning RRTs' robot tree
        if tree is None:
            tree = ps.tree.start  # the multi-stage planner's and RRT-EP/N's BiRRT
        return tree.count

    def run(s):
        step = jax.vmap(lambda s, k: episode.tick(planner, ecfg, wp, params=params, state=s, key=k))

        def body(s, _):
            s2 = step(s, keys)
            nn = planner.stats(s2.planner).counters.nn - planner.stats(s.planner).counters.nn
            return s2, (nn, s.done, robot_tree_count(s.planner))
        return jax.lax.scan(body, s, None, length=args.ticks)[1]

    nn, done, count = (np.asarray(a) for a in jax.jit(run)(start))
    live = ~done
    work = np.where(live, nn // 2, 0)  # RRT iterations: two lookups each
    x = nn[live]
    grew = live & (nn > 0)
    print(f"{args.planner} on {args.scenario}, {args.lanes} lanes, {args.ticks} ticks: "
          f"{int(live.sum())} live lane-ticks, {int(grew.sum())} with growth")
    p50, p90, p99 = np.percentile(x, [50, 90, 99])
    print(f"lookups per live lane-tick: mean {x.mean():.1f}, p50 {p50:.0f}, p90 {p90:.0f}, "
          f"p99 {p99:.0f}, max {x.max()}")
    if grew.any():
        q = np.percentile(count[grew], [10, 50, 90, 100])
        print("robot-tree nodes where it grew: p10 {:.0f}, p50 {:.0f}, p90 {:.0f}, max {:.0f}"
              .format(*q))
    need = int(work.sum())
    for g in args.groups:
        ran = grouped_lane_iterations(work, g)
        print(f"groups of {g}: {ran:,} lane-iterations run for {need:,} needed "
              f"({ran / max(need, 1):.2f}x)")

    if not args.stages_at:
        return
    advance = jax.jit(lambda s, n: episode.run_lockstep(planner, ecfg, wp, params=params, states=s,
                                                        keys=keys, ticks=n,
                                                        stop=jnp.int32(2 ** 30)),
                      static_argnums=1)
    snaps, t, s = [], 0, start
    for at in sorted(args.stages_at):
        s = advance(s, at - t)
        t = at
        snaps.append(s)
    print(f"wall us per lane, {args.lanes} lanes, states after ticks "
          + " / ".join(map(str, sorted(args.stages_at))) + " (live: "
          + " / ".join(str(int((~np.asarray(x.done)).sum())) for x in snaps) + ")")
    for name, fn in stage_functions(planner, ecfg, wp, params).items():
        f = jax.jit(jax.vmap(fn))
        best = []
        for snap in snaps:
            jax.block_until_ready(f(snap, keys))
            times = []
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                jax.block_until_ready(f(snap, keys))
                times.append(time.perf_counter() - t0)
            best.append(min(times) * 1e6 / args.lanes)
        print(f"  {name:28s} " + " / ".join(f"{b:.1f}" for b in best))


if __name__ == "__main__":
    main()
