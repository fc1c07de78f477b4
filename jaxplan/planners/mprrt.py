"""MP-RRT: Zucker, Kuffner & Branicky, "Multipartite RRTs for rapid replanning in dynamic
environments" (ICRA 2007), as the paper ran it.

On the paper's two trees (robot and goal): at every tick the edges a changed obstacle now cuts
are removed; the subtrees cut off from a root with at least 5 nodes go into a forest of at most
25 subtrees (the oldest replaced when full), smaller ones are deleted. The robot tree is
re-rooted at the robot as it moves. Samples: the goal (the RRT stage's goal bias), the root of
a random forest subtree with probability 0.1 (reaching it re-attaches the whole subtree), or
uniform; a forest root is CONNECTed (EXTEND repeated while it advances). Every tick
PruneAndPrepend validates every node and edge of both trees and the forest, and is charged
for it. A newly found solution is smoothed greedily, as Zucker et al. do, inside the tree.
"""

from __future__ import annotations

import dataclasses

from jaxplan import cost
from jaxplan.planners.replan import ReplanConfig, ReplanParams, make_replan

DEFAULT = ReplanParams(goal_bias=0.05, waypoint_bias=0.0, waypoint_radius=0.0, forest_bias=0.1,
                       validate_unchanged=1.0,
                       checks_per_second=cost.DEFAULT_CHECKS_PER_SECOND,
                       nn_weight=cost.DEFAULT_NN_WEIGHT)
# CONNECT toward a forest root: with the blocked-midpoint EXTEND each step halves the gap to
# the obstacle, so 32 steps are far more than a connection ever takes (log2(800 / 1) < 10).
CONNECT_STEPS = 32


def mprrt_config(advance: bool = False, **kw) -> ReplanConfig:
    name = "mprrt-adv" if advance else "mprrt-noadv"
    return dataclasses.replace(
        ReplanConfig(name=name, advance=advance, forest_size=25, forest_min_nodes=5,
                     validation="tree", connect_steps=CONNECT_STEPS, smooth=True), **kw)


def make_mprrt(advance: bool = False, **kw):
    """MP-RRT-adv (``advance=True``) or MP-RRT-noadv as a planner bundle."""
    return make_replan(mprrt_config(advance, **kw), DEFAULT)
