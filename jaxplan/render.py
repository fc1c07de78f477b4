"""Pictures of scenarios in the paper's colours (matplotlib, from the ``plot`` extra)."""

from __future__ import annotations

import numpy as np

from jaxplan.errors import ConfigError
from jaxplan.scenario import Scenario

# The paper's render colours.
BACKGROUND = (248 / 255, 252 / 255, 248 / 255)
OBSTACLE = (0.0, 0.0, 0.0)
ROBOT = (0.0, 192 / 255, 0.0)
MOVER = (152 / 255, 152 / 255, 248 / 255)
GOAL = MOVER
HIDDEN = (248 / 255, 252 / 255, 0.0)
UNKNOWN = (0.55, 0.55, 0.55)
PATH = (0.85, 0.1, 0.1)


def require_matplotlib():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise ConfigError("matplotlib", "", "pictures need the plot extra: "
                          "pip install 'jaxplan[plot]'") from None
    return plt


def _box_corners(boxes) -> np.ndarray:
    """``(B, 4, 2)`` corners (counter-clockwise from the low one) of boxes ``(B, 4)``
    (``lo_x, lo_y, hi_x, hi_y``)."""
    b = np.asarray(boxes, float).reshape(-1, 4)
    w, h = b[:, 2] - b[:, 0], b[:, 3] - b[:, 1]
    ux, uy = np.array([0.0, 1.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0, 1.0])
    # as a Rectangle patch puts them: the unit square scaled, then moved (the same pixels)
    return np.stack([b[:, :1] + ux * w[:, None], b[:, 1:2] + uy * h[:, None]], axis=-1)


def _boxes(ax, boxes, color, zorder, **kw):
    """One closed ``PolyCollection`` of the boxes ``(B, 4)`` on ``ax``; ``set_verts`` with
    :func:`_box_corners` moves them."""
    from matplotlib.collections import PolyCollection

    coll = PolyCollection(_box_corners(boxes), closed=True, facecolor=color, edgecolor=color,
                          zorder=zorder, **kw)
    ax.add_collection(coll, autolim=False)
    return coll


# Drawing order (matplotlib's zorder; patches below lines, each group in this order).
Z_STATIC, Z_UNKNOWN, Z_HIDDEN_SEEN, Z_HIDDEN_UNSEEN, Z_MOVERS, Z_ROBOT = (
    1.0, 1.01, 1.02, 1.03, 1.04, 1.05)
Z_OVERLAY = 2.0  # trees, forest, population (see jaxplan.animate): above the boxes
Z_TRACES, Z_PATH, Z_GOAL = 2.1, 2.11, 2.12


class SceneArtists:
    """A scene's artists on ``ax``, made once; :meth:`update` moves only what changes.

    The constructor sets up the axes (background, limits, spines) and the goal cross;
    ``update`` sets the robot ``(2,)``, movers ``(M, 2)``, sensed flags ``(B + H,)`` (static
    boxes, then hidden), the path ``(P, 2)`` (``None``: none), mover traces ``(T, M, 2)`` and
    the title. The box groups are built by the first update and rebuilt only when the sensed
    flags change (``boxes_drawn`` counts the builds).
    """

    def __init__(self, ax, scenario: Scenario):
        from matplotlib.patches import Rectangle

        self.ax, self.scenario = ax, scenario
        m = scenario.map
        ax.set_facecolor(BACKGROUND)
        ax.set_xlim(0, m.width)
        ax.set_ylim(0, m.height)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
        for s in ax.spines.values():
            s.set_color(OBSTACLE)
        gx, gy = scenario.goal
        self._goal = [ax.plot([gx - 5, gx + 5], [gy, gy], color=GOAL, linewidth=1.2,
                              zorder=Z_GOAL)[0],
                      ax.plot([gx, gx], [gy - 5, gy + 5], color=GOAL, linewidth=1.2,
                              zorder=Z_GOAL)[0]]
        self.boxes_drawn = 0  # how often the box groups were (re)built
        self._groups: list = []  # the box collections, as the last sensed flags show them
        self._sensed: np.ndarray | None = None
        self._fresh = True  # no update yet
        self._traces: list = []  # the mover traces of the last update
        self._movers = _boxes(ax, np.zeros((0, 4)), MOVER, Z_MOVERS, linewidth=0)
        (self._path,) = ax.plot([], [], color=PATH, linewidth=1.2, marker="o", markersize=2,
                                zorder=Z_PATH, visible=False)
        h = scenario.robot.size
        self._robot = Rectangle((0, 0), h, h, facecolor=ROBOT, edgecolor=ROBOT, zorder=Z_ROBOT)
        ax.add_patch(self._robot)
        self._title = None

    def _draw_boxes(self, sensed) -> None:
        """The static and hidden boxes as ``sensed`` (``None``: nothing sensed) shows them."""
        sc, ax = self.scenario, self.ax
        for g in self._groups:
            g.remove()
        n_static, unknown = sc.map.num_boxes, sc.sensing.unknown
        static_seen = np.full(n_static, not unknown)
        hidden_seen = np.zeros(len(sc.hidden), bool)
        if sensed is not None:
            static_seen = sensed[:n_static] if unknown else static_seen
            hidden_seen = sensed[n_static:n_static + len(sc.hidden)]
        boxes = sc.map.boxes
        groups = [(boxes[static_seen], OBSTACLE, Z_STATIC, dict(linewidth=0.3))]
        if unknown:
            groups.append((boxes[~static_seen], UNKNOWN, Z_UNKNOWN,
                           dict(linewidth=0.3, alpha=0.5)))
        if len(sc.hidden):  # seen: solid; unseen: translucent
            groups.append((sc.hidden[hidden_seen], HIDDEN, Z_HIDDEN_SEEN, dict(linewidth=0.5)))
            groups.append((sc.hidden[~hidden_seen], HIDDEN, Z_HIDDEN_UNSEEN,
                           dict(linewidth=1.0, alpha=0.45, joinstyle="miter")))
        self._groups = [_boxes(ax, b, c, z, **kw) for b, c, z, kw in groups if len(b)]
        self.boxes_drawn += 1

    def foreground(self) -> list:
        """The artists above the box groups (what :meth:`update` changes, the goal, the frame
        and the title), in drawing order: redrawn over a saved background they give the
        same picture as a full draw."""
        title = [] if self._title is None else [self._title]
        arts = [self._movers, *self._traces, self._path, self._robot, *self._goal,
                *self.ax.spines.values(), *title]
        return sorted(arts, key=lambda a: a.get_zorder())

    def update(self, robot=None, movers=None, sensed=None, *, path=None, traces=None,
               title: str | None = None) -> None:
        sc, ax = self.scenario, self.ax
        key = None if sensed is None else np.asarray(sensed, bool)
        if self._fresh or not np.array_equal(key, self._sensed):
            self._draw_boxes(key)
            self._sensed, self._fresh = key, False
        for line in self._traces:
            line.remove()
        self._traces = []
        if traces is not None:
            tr = np.asarray(traces)
            self._traces = [ax.plot(tr[:, j, 0], tr[:, j, 1], color=MOVER, linewidth=0.8,
                                    alpha=0.8, zorder=Z_TRACES)[0] for j in range(tr.shape[1])]
        h = sc.movers.size / 2
        mv = np.zeros((0, 2)) if movers is None else np.asarray(movers).reshape(-1, 2)
        self._movers.set_verts(_box_corners(np.concatenate([mv - h, mv + h], 1)))
        if path is None:
            self._path.set_visible(False)
        else:
            pth = np.asarray(path)
            self._path.set_data(pth[:, 0], pth[:, 1])
            self._path.set_visible(True)
        rx, ry = sc.start if robot is None else np.asarray(robot)
        h = sc.robot.size / 2
        self._robot.set_xy((rx - h, ry - h))
        if title and self._title is None:
            self._title = ax.set_title(title, fontsize=9)
        elif self._title is not None:
            self._title.set_text(title or "")


def draw_scene(ax, scenario: Scenario, robot=None, *, movers=None, sensed=None, traces=None,
               path=None, title: str | None = None) -> SceneArtists:
    """Draw one frame: map, hidden obstacles, movers, robot, goal, optional path and traces.

    ``movers`` are mover centres ``(M, 2)``; ``sensed`` flags the hidden obstacles already
    seen (drawn solid, unseen ones translucent); ``traces`` is ``(T, M, 2)``. Returns the
    :class:`SceneArtists`, whose ``update`` redraws only what changed.
    """
    scene = SceneArtists(ax, scenario)
    scene.update(robot=robot, movers=movers, sensed=sensed, path=path, traces=traces,
                 title=title)
    return scene


def figure_for(scenario: Scenario, scale: float = 0.01):
    plt = require_matplotlib()
    w, h = scenario.map.width * scale, scenario.map.height * scale
    fig, ax = plt.subplots(figsize=(w, h), dpi=100)
    fig.subplots_adjust(0.01, 0.01, 0.99, 0.95)
    return fig, ax
