"""RRTX on a static map: the robot's path length as the graph grows, against the exact
shortest path (the visibility graph), over a few seeds.

    python scripts/rrtx_convergence.py --map office --nodes 256 1024 4096 --seeds 0 1 2

Prints, per seed and graph size, the length of the robot's path (its segment to the node it
links to, then that node's cost-to-goal) over the shortest one. The planner's defaults
(``jaxplan.planners.rrtx``) apply; ``--capacity`` is the graph's (at least the largest size).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--map", default="office")
    ap.add_argument("--nodes", type=int, nargs="+", default=[256, 1024, 4096])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--capacity", type=int, default=None)
    a = ap.parse_args(argv)
    if any(n < 2 for n in a.nodes) or sorted(a.nodes) != a.nodes:
        print("--nodes: increasing sizes of at least 2", file=sys.stderr)
        return 2

    import jax
    import jax.numpy as jnp
    import numpy as np

    from jaxplan import validity
    from jaxplan.configs import resolve
    from jaxplan.maps import load_map
    from jaxplan.planners import rrtx as R
    from jaxplan.query import visibility

    m = load_map(resolve(a.map, "maps"))
    boxes = m.walled_boxes(5.0).astype(np.float32)  # the robot's half size, as the scenarios
    view = validity.make_view(jnp.asarray(boxes), jnp.ones(len(boxes), bool),
                              jnp.asarray([m.width, m.height], jnp.float32))
    start, goal = jnp.asarray(m.start, jnp.float32), jnp.asarray(m.goal, jnp.float32)
    best = visibility.Visibility(boxes.astype(np.float64), m.width, m.height).shortest(
        np.asarray(start, np.float64), np.asarray(goal, np.float64))
    cfg = R.RRTXConfig(capacity=max(a.capacity or 0, a.nodes[-1]))
    planner = R.make_rrtx(cfg)
    params = planner.default_params()

    @jax.jit
    def grow_to(st, size, key):
        st = R.grow_until(cfg, params, st, view=view, nodes=size, key=key)
        return st, R.robot_path_length(cfg, params, st, view)[0]

    print(f"map {a.map}: shortest path {best:.2f}; length / shortest by graph size")
    print("seed " + " ".join(f"{n:>8d}" for n in a.nodes))
    for seed in a.seeds:
        st = planner.init(params, None, start, goal, view)
        row = []
        for n in a.nodes:
            st, length = grow_to(st, n, jax.random.fold_in(jax.random.key(seed), n))
            row.append(float(length) / best)
        print(f"{seed:4d} " + " ".join(f"{x:8.4f}" for x in row), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
