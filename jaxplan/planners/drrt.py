"""DRRT: Ferguson, Kalra & Stentz, "Replanning with RRTs" (ICRA 2006), as the paper ran it.

On the paper's two trees (robot and goal): when the known world changes, every edge a changed
obstacle now cuts is invalidated and the branches below it are trimmed (TrimRRT); the trees
are regrown only while the solution is broken, sampling with probability 0.4 in the vicinity
of a recently trimmed node (the waypoint cache), the goal with the RRT stage's goal bias, and
uniformly otherwise. The shared machinery is :mod:`jaxplan.planners.replan`.
"""

from __future__ import annotations

import dataclasses

from jaxplan import cost
from jaxplan.planners.replan import ReplanConfig, ReplanParams, make_replan

# Waypoint-cache bias 0.4 (the paper, after Ferguson et al.). The vicinity of a waypoint is a
# square of half-width 20 units (two robot sizes) around it: not stated anywhere.
DEFAULT = ReplanParams(goal_bias=0.05, waypoint_bias=0.4, waypoint_radius=20.0, forest_bias=0.0,
                       validate_unchanged=1.0,
                       checks_per_second=cost.DEFAULT_CHECKS_PER_SECOND,
                       nn_weight=cost.DEFAULT_NN_WEIGHT)


def drrt_config(advance: bool = False, **kw) -> ReplanConfig:
    """DRRT as the paper ran it: every edge validated whenever the known obstacles changed
    (Ferguson et al.'s InvalidateNodes), greedy smoothing of new solutions (docs/planners.md
    gives the published evidence for both)."""
    name = "drrt-adv" if advance else "drrt-noadv"
    return dataclasses.replace(ReplanConfig(name=name, advance=advance, waypoints=64,
                                            validation="all", smooth=True), **kw)


def make_drrt(advance: bool = False, **kw):
    """DRRT-adv (``advance=True``) or DRRT-noadv as a planner bundle."""
    return make_replan(drrt_config(advance, **kw), DEFAULT)
