"""Record one trial tick by tick and draw it as an animated GIF."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from jaxplan import episode, world
from jaxplan.experiment import episode_config, with_cost
from jaxplan.planners import get_planner
from jaxplan.runtime import trial_keys
from jaxplan.scenario import Scenario

TREE_COLOR = (0.6, 0.75, 0.6)  # the planner's trees
FOREST_COLOR = (0.95, 0.6, 0.2)  # MP-RRT's forest (subtrees cut off from the trees)
POPULATION_COLOR = (0.45, 0.35, 0.8)  # RRT-EP/N's population (drawn faintly; the plan boldly)
_NO_POPULATION = (np.zeros((0, 2, 2), np.float32), np.zeros((0,), np.int32))


def _frame(planner, s: episode.EpisodeState) -> dict:
    path, has = planner.plan(s.planner)
    vis = planner.visual(s.planner)
    return dict(robot=s.world.robot, movers=s.world.mover_pos, sensed=s.world.sensed,
                path=path.points, path_len=jnp.where(has, path.length, 0), done=s.done,
                time=s.world.time, travelled=s.metrics.path_length, trees=vis["trees"],
                forest=vis.get("forest", []), population=vis.get("population", _NO_POPULATION))


def recorder(planner, cfg: episode.EpisodeConfig, wp: world.WorldParams, chunk: int = 200):
    """``(start, advance)``, the two jitted programs of :func:`record`:
    ``start(params, key) -> (state, frame)`` (the episode's start and its frame) and
    ``advance(params, state, key) -> (state, frames)`` (``chunk`` more ticks, a frame each,
    leading axis = tick). The scenario is part of the programs; the parameters and the
    trial's key are arguments, so a persistent compilation cache serves every seed, trial and
    cost setting of a scenario and planner.
    """
    def start(params, key):
        s = episode.init(planner, wp, params, key)
        return s, _frame(planner, s)

    def advance(params, state, key):
        def body(s, _):
            s = episode.tick(planner, cfg, wp, params=params, state=s, key=key)
            return s, _frame(planner, s)
        return jax.lax.scan(body, state, None, length=chunk)

    return jax.jit(start), jax.jit(advance)


def _compile_both(start, advance, params, key):
    """``start`` and ``advance`` compiled for these arguments, the first in a thread while
    the second is traced and lowered (XLA compiles without Python's lock)."""
    from concurrent.futures import ThreadPoolExecutor

    lowered = start.lower(params, key)
    with ThreadPoolExecutor(1) as pool:
        first = pool.submit(lowered.compile)
        state = lowered.out_info[0]
        second = advance.lower(params, state, key).compile()
        return first.result(), second


def record(scenario: Scenario, planner_name: str, seed: int, *, trial: int,
           chunk: int = 200, checks_per_second: float | None = None,
           nn_weight: float | None = None) -> dict:
    """Per-tick frames (NumPy, leading axis = tick) of one trial until it ends, with the
    planner's default parameters (and the cost model's, unless given): the start, then one
    frame per tick up to the one that ends the trial. Two programs (:func:`recorder`) for
    any trial length: the last chunk may run past the trial's end, and its frames after the
    end are cut."""
    planner = get_planner(planner_name)
    start, advance = recorder(planner, episode_config(scenario), world.make_params(scenario),
                              chunk)
    params = with_cost(planner.default_params(), checks_per_second, nn_weight)
    key = trial_keys(seed, [trial])[0]
    start, advance = _compile_both(start, advance, params, key)
    state, first = start(params, key)
    frames = [jax.tree.map(lambda a: np.asarray(a)[None], first)]
    while not bool(state.done):
        state, f = advance(params, state, key)
        frames.append(jax.tree.map(np.asarray, f))
    out = jax.tree.map(lambda *a: np.concatenate(a), *frames)
    last = int(np.argmax(out["done"])) if out["done"].any() else len(out["done"]) - 1
    return jax.tree.map(lambda a: a[: last + 1], out)


def _edges(trees) -> np.ndarray:
    """``(E, 2, 2)`` segments child -> parent of the used nodes of ``trees`` (a list of
    ``(nodes (N, 2), parent (N,), count ())``; a parent < 0 has no edge), tree by tree."""
    segs = [np.zeros((0, 2, 2), np.float32)]
    for nodes, parent, count in trees:
        nodes, parent = np.asarray(nodes), np.asarray(parent)
        j = np.flatnonzero(parent[: int(count)] >= 0)
        segs.append(np.stack([nodes[j], nodes[parent[j]]], axis=1))
    return np.concatenate(segs)


def _polylines(population) -> list[np.ndarray]:
    """The population's paths ``(L_i, 2)`` of at least two points (``points (P, L, 2)``,
    ``lengths (P,)``)."""
    points, lengths = population
    return [np.asarray(pts)[: int(n)] for pts, n in zip(points, lengths, strict=True)
            if int(n) >= 2]


class Overlay:
    """The planner's artists above the map: trees, forest, population (line collections).

    ``Overlay(ax)`` adds them (empty) to ``ax``; :meth:`update` sets them from one tick of a
    recording (:func:`frame_at`). :func:`draw_frames` draws them over the saved map; a full
    redraw of the figure shows the same pixels."""

    def __init__(self, ax):
        from matplotlib.collections import LineCollection

        from jaxplan import render

        def lines(color, width, **kw):
            coll = LineCollection([], colors=[color], linewidths=width, capstyle="projecting",
                                  joinstyle="round", zorder=render.Z_OVERLAY, **kw)
            ax.add_collection(coll, autolim=False)
            return coll

        self.trees = lines(TREE_COLOR, 0.5)
        self.forest = lines(FOREST_COLOR, 0.5)
        self.population = lines(POPULATION_COLOR, 0.6, alpha=0.35)

    def artists(self) -> list:
        return [self.trees, self.forest, self.population]

    def update(self, f: dict) -> None:
        self.trees.set_segments(_edges(f["trees"]))
        self.forest.set_segments(_edges(f["forest"]))
        self.population.set_segments(_polylines(f.get("population", _NO_POPULATION)))


def frame_indices(n: int, max_frames: int) -> list[int]:
    """The ticks drawn of ``n``: every ``ceil(n / max_frames)``-th, and always the last."""
    stride = max(1, -(-n // max_frames))
    idx = list(range(0, n, stride))
    if idx[-1] != n - 1:
        idx.append(n - 1)
    return idx


def frame_at(frames: dict, i: int) -> dict:
    """Tick ``i`` of a recording: every array of ``frames`` (leading axis = tick, as
    :func:`record` returns them) indexed at ``i``; the dict :meth:`Overlay.update` takes."""
    return jax.tree.map(lambda a: a[i], frames)


def draw_frames(scenario: Scenario, frames: dict, idx, title: str = ""):
    """Yield the RGB pictures (Pillow images) of the ticks ``idx`` of ``frames``.

    The map is drawn once (again only when the sensed obstacles change) and saved; each tick
    restores it and draws the robot, movers, path, trees, forest, population and title over
    it, the same pixels as drawing the whole figure.
    """
    from PIL import Image

    from jaxplan import render

    plt = render.require_matplotlib()
    fig, ax = render.figure_for(scenario)
    canvas = fig.canvas
    try:
        scene = render.SceneArtists(ax, scenario)
        overlay = Overlay(ax)
        background, drawn = None, -1
        for i in idx:
            f = frame_at(frames, i)
            overlay.update(f)
            k = int(f["path_len"])
            scene.update(robot=f["robot"], movers=f["movers"], sensed=f["sensed"],
                         path=f["path"][:k] if k else None,
                         title=f"{title} t = {float(f['time']):.2f} s")
            top = sorted(overlay.artists() + scene.foreground(), key=lambda a: a.get_zorder())
            if scene.boxes_drawn != drawn:  # the background changed: draw and save it
                for a in top:
                    a.set_animated(True)
                canvas.draw()
                background, drawn = canvas.copy_from_bbox(fig.bbox), scene.boxes_drawn
            else:
                canvas.restore_region(background)
            for a in top:
                ax.draw_artist(a)
            yield Image.frombuffer("RGBA", canvas.get_width_height(), canvas.buffer_rgba(),
                                   "raw", "RGBA", 0, 1).convert("RGB")
    finally:
        plt.close(fig)


def _palette(pictures: list, samples: int = 8, exact: int = 96):
    """A 256-colour palette image for all ``pictures`` (RGB Pillow images), from a few spread
    over them: their ``exact`` most frequent colours as they are (the background, the map,
    the robot, the lines: flat colours stay exact), the rest by fast octree quantization."""
    from PIL import Image

    pick = np.linspace(0, len(pictures) - 1, min(samples, len(pictures))).round().astype(int)
    mosaic = Image.fromarray(np.concatenate([np.asarray(pictures[i]) for i in pick], axis=0))
    counts = sorted(mosaic.getcolors(mosaic.width * mosaic.height), reverse=True)
    flat = [c for _, rgb in counts[:exact] for c in rgb]
    rest = mosaic.quantize(256 - len(flat) // 3, method=Image.Quantize.FASTOCTREE,
                           dither=Image.Dither.NONE).getpalette()
    palette = Image.new("P", (1, 1))
    palette.putpalette(flat + rest[: 3 * 256 - len(flat)])
    return palette


def write_gif(scenario: Scenario, frames: dict, out, *, fps: int = 20, max_frames: int = 300,
              title: str = "") -> int:
    """Draw the frames (map, movers, robot, path, trees) into a GIF; returns frames drawn.

    ``frames`` is :func:`record`'s output; at most ``max_frames`` ticks are drawn (evenly
    strided, the last always), all in one shared palette.
    """
    from PIL import Image

    idx = frame_indices(len(frames["time"]), max_frames)
    pictures = list(draw_frames(scenario, frames, idx, title))
    palette = _palette(pictures)
    images = []
    for i, picture in enumerate(pictures):  # each RGB picture freed once quantized
        images.append(picture.quantize(palette=palette, dither=Image.Dither.NONE))
        pictures[i] = None
    images[0].save(out, format="GIF", save_all=True, append_images=images[1:],
                   duration=int(1000 / fps), loop=0)
    return len(idx)
