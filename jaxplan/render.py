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


def _boxes(ax, boxes, color, **kw):
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Rectangle

    rects = [Rectangle((b[0], b[1]), b[2] - b[0], b[3] - b[1]) for b in np.asarray(boxes)]
    if rects:
        ax.add_collection(PatchCollection(rects, facecolor=color, edgecolor=color, **kw))


def draw_scene(ax, scenario: Scenario, robot=None, movers=None, sensed=None, traces=None,
               path=None, title: str | None = None):
    """Draw one frame: map, hidden obstacles, movers, robot, goal, optional path and traces.

    ``movers`` are mover centres ``(M, 2)``; ``sensed`` flags the hidden obstacles already
    seen (drawn solid, unseen ones as outlines); ``traces`` is ``(T, M, 2)``.
    """
    m = scenario.map
    ax.set_facecolor(BACKGROUND)
    unknown = scenario.sensing.unknown
    n_static = m.num_boxes
    static_seen = np.ones(n_static, bool)
    hidden_seen = np.zeros(len(scenario.hidden), bool)
    if sensed is not None:
        sensed = np.asarray(sensed)
        static_seen = sensed[:n_static] if unknown else static_seen
        hidden_seen = sensed[n_static:n_static + len(scenario.hidden)]
    elif unknown:
        static_seen = np.zeros(n_static, bool)
    _boxes(ax, m.boxes[static_seen], OBSTACLE, linewidth=0.3)
    if unknown:
        _boxes(ax, m.boxes[~static_seen], UNKNOWN, linewidth=0.3, alpha=0.5)
    if len(scenario.hidden):
        _boxes(ax, scenario.hidden[hidden_seen], HIDDEN, linewidth=0.5)
        _boxes(ax, scenario.hidden[~hidden_seen], "none", linewidth=1.0, linestyle="--")
        for b in scenario.hidden[~hidden_seen]:
            ax.add_patch(_rect(b, HIDDEN, fill=True, alpha=0.45))
    if traces is not None:
        tr = np.asarray(traces)
        for j in range(tr.shape[1]):
            ax.plot(tr[:, j, 0], tr[:, j, 1], color=MOVER, linewidth=0.8, alpha=0.8)
    if movers is not None:
        h = scenario.movers.size / 2
        mv = np.asarray(movers)
        _boxes(ax, np.concatenate([mv - h, mv + h], 1), MOVER, linewidth=0)
    if path is not None:
        pth = np.asarray(path)
        ax.plot(pth[:, 0], pth[:, 1], color=PATH, linewidth=1.2, marker="o", markersize=2)
    rx, ry = scenario.start if robot is None else np.asarray(robot)
    h = scenario.robot.size / 2
    ax.add_patch(_rect([rx - h, ry - h, rx + h, ry + h], ROBOT, fill=True))
    gx, gy = scenario.goal
    ax.plot([gx - 5, gx + 5], [gy, gy], color=GOAL, linewidth=1.2)
    ax.plot([gx, gx], [gy - 5, gy + 5], color=GOAL, linewidth=1.2)
    ax.set_xlim(0, m.width)
    ax.set_ylim(0, m.height)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    for s in ax.spines.values():
        s.set_color(OBSTACLE)
    if title:
        ax.set_title(title, fontsize=9)


def _rect(b, color, fill=False, **kw):
    from matplotlib.patches import Rectangle

    return Rectangle((b[0], b[1]), b[2] - b[0], b[3] - b[1], facecolor=color if fill else "none",
                     edgecolor=color, **kw)


def figure_for(scenario: Scenario, scale: float = 0.01):
    plt = require_matplotlib()
    w, h = scenario.map.width * scale, scenario.map.height * scale
    fig, ax = plt.subplots(figsize=(w, h), dpi=100)
    fig.subplots_adjust(0.01, 0.01, 0.99, 0.95)
    return fig, ax
