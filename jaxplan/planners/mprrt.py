"""MP-RRT: Zucker, Kuffner & Branicky, "Multipartite RRTs for rapid replanning in dynamic
environments" (ICRA 2007), as the paper ran it.

On the paper's two trees (robot and goal): at every tick the edges a changed obstacle now cuts
are removed; the subtrees cut off from a root with at least 5 nodes go into a forest of at most
25 subtrees (the oldest replaced when full), smaller ones are deleted. The robot tree is
re-rooted at the robot as it moves. Samples: the goal (the RRT stage's goal bias), the root of
a random forest subtree with probability 0.1 (reaching it re-attaches the whole subtree), or
uniform. No path smoothing: the paper does not say it smoothed the baselines' paths, and a
smoothed path would no longer be a path in the tree the algorithm repairs.
"""

from __future__ import annotations

import dataclasses

from jaxplan.planners.replan import ReplanConfig, ReplanParams, make_replan

DEFAULT = ReplanParams(goal_bias=0.05, waypoint_bias=0.0, waypoint_radius=0.0, forest_bias=0.1)


def mprrt_config(advance: bool = False, **kw) -> ReplanConfig:
    name = "mprrt-adv" if advance else "mprrt-noadv"
    return dataclasses.replace(
        ReplanConfig(name=name, advance=advance, forest_size=25, forest_min_nodes=5), **kw)


def make_mprrt(advance: bool = False, **kw):
    """MP-RRT-adv (``advance=True``) or MP-RRT-noadv as a planner bundle."""
    return make_replan(mprrt_config(advance, **kw), DEFAULT)
