"""Record one trial tick by tick and draw it as an animated GIF."""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from jaxplan import episode, world
from jaxplan.experiment import episode_config, trial_keys, with_cost
from jaxplan.planners import get_planner
from jaxplan.scenario import Scenario

TREE_COLOR = (0.6, 0.75, 0.6)  # the planner's trees
FOREST_COLOR = (0.95, 0.6, 0.2)  # MP-RRT's forest (subtrees cut off from the trees)
POPULATION_COLOR = (0.45, 0.35, 0.8)  # RRT-EP/N's population (drawn faintly; the plan boldly)
_NO_POPULATION = (jnp.zeros((0, 2, 2)), jnp.zeros((0,), jnp.int32))


def _frame(planner, s: episode.EpisodeState) -> dict:
    path, has = planner.plan(s.planner)
    vis = planner.visual(s.planner)
    return dict(robot=s.world.robot, movers=s.world.mover_pos, sensed=s.world.sensed,
                path=path.points, path_len=jnp.where(has, path.length, 0), done=s.done,
                time=s.world.time, trees=vis["trees"], forest=vis.get("forest", []),
                population=vis.get("population", _NO_POPULATION))


def record(scenario: Scenario, planner_name: str, seed: int, trial: int,
           chunk: int = 200, checks_per_second: float | None = None,
           nn_weight: float | None = None) -> dict:
    """Per-tick frames (NumPy, leading axis = tick) of one trial until it ends, with the
    planner's default parameters (and the cost model's, unless given)."""
    planner = get_planner(planner_name)
    cfg = episode_config(scenario)
    wp = world.make_params(scenario)
    params = with_cost(planner.default_params(), checks_per_second, nn_weight)
    key = trial_keys(seed, [trial])[0]

    @partial(jax.jit, static_argnames="n")
    def run_chunk(state, n):
        def body(s, _):
            s = episode.tick(planner, cfg, wp, params, s, key)
            return s, _frame(planner, s)
        return jax.lax.scan(body, state, None, length=n)

    state = jax.jit(lambda k: episode.init(planner, wp, params, k))(key)
    frames = [jax.tree.map(lambda a: np.asarray(a)[None], _frame(planner, state))]
    while not bool(state.done):
        state, f = run_chunk(state, chunk)
        frames.append(jax.tree.map(np.asarray, f))
    out = jax.tree.map(lambda *a: np.concatenate(a), *frames)
    last = int(np.argmax(out["done"])) if out["done"].any() else len(out["done"]) - 1
    return jax.tree.map(lambda a: a[: last + 1], out)


def write_gif(scenario: Scenario, frames: dict, out, fps: int = 20, max_frames: int = 300,
              title: str = "") -> int:
    """Draw the frames (map, movers, robot, path, trees) into a GIF; returns frames drawn."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    from jaxplan import render

    render.require_matplotlib()
    n = len(frames["time"])
    stride = max(1, -(-n // max_frames))
    idx = list(range(0, n, stride))
    if idx[-1] != n - 1:
        idx.append(n - 1)
    fig, ax = render.figure_for(scenario)

    def draw(i):
        ax.clear()
        f = jax.tree.map(lambda a: a[i], frames)
        for key, color in (("trees", TREE_COLOR), ("forest", FOREST_COLOR)):
            for nodes, parent, count in f[key]:
                c = int(count)
                seg = [(nodes[j], nodes[parent[j]]) for j in range(c) if parent[j] >= 0]
                for a, b in seg:
                    ax.plot([a[0], b[0]], [a[1], b[1]], color=color, linewidth=0.5)
        points, lengths = f.get("population", _NO_POPULATION)
        for pts, n in zip(points, lengths, strict=True):
            if int(n) >= 2:
                ax.plot(pts[: int(n), 0], pts[: int(n), 1], color=POPULATION_COLOR,
                        linewidth=0.6, alpha=0.35)
        k = int(f["path_len"])
        render.draw_scene(ax, scenario, robot=f["robot"], movers=f["movers"],
                          sensed=f["sensed"], path=f["path"][:k] if k else None,
                          title=f"{title} t = {float(f['time']):.2f} s")

    anim = FuncAnimation(fig, draw, frames=idx)
    anim.save(str(out), writer=PillowWriter(fps=fps))
    return len(idx)
