"""The RRT stage the multi-stage planner and RRT-EP/N share: a first path from a BiRRT.

Both planners find their first path as the paper's Algorithm 3 does: the bidirectional RRT
grows within what is left of the tick's budget; once its trees meet, the path through the
bridge is extracted, shortened (the paper's postProcess, Algorithm 5, or another mode of
:func:`jaxplan.shortcut.shorten`) and taken when it fits the planner's path capacity. A tree
that met but whose path cannot be used, or a full tree that has not met, starts over from
the robot (a restart). What each planner does with the path (the multi-stage planner checks
it once for the local search; RRT-EP/N seeds its population) stays in its own module.
"""

from __future__ import annotations

from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp

from jaxplan import path as P
from jaxplan import shortcut
from jaxplan.trees import rrt
from jaxplan.validity import Counters, View


class FirstPath(NamedTuple):
    """One tick of the RRT stage, for one trial."""

    tree: rrt.BiRRT  # after growth; a fresh tree at ``restart_at`` where it restarted
    path: P.Path  # (capacity,) the extracted path, shortened (meaningful where ``take``)
    need: chex.Array  # () bool: growing, and the trees met this tick
    extracted: chex.Array  # () bool: the path through the bridge fit the extraction
    take: chex.Array  # () bool: a usable first path (``need & extracted`` and it fits)
    restart: chex.Array  # () bool: the tree started over (counted as a restart)
    grown: Counters  # the growth's checks and lookups
    shorten_checks: chex.Array  # () int32 the shortening's checks (spent where need & extracted)


def grow_first_path(tree: rrt.BiRRT, view: View, *, growing: chex.Array,
                    allowance: chex.Array, grow_key: chex.Array, shorten_key: chex.Array,
                    restart_at: chex.Array, goal: chex.Array, rrt_cfg: rrt.RRTConfig,
                    capacity: int, shorten: str, shortcut_cfg: shortcut.ShortcutConfig,
                    nn_weight: chex.Array) -> FirstPath:
    """Grow ``tree`` within ``allowance`` time units (0: it grows nothing) and take its path.

    ``growing`` (``()`` bool): the planner is looking for a first path; ``restart_at (2,)``:
    where a restarted tree is rooted (the robot); ``capacity``: the planner's path capacity;
    ``shorten``: a :data:`jaxplan.shortcut.MODES` name (``shorten_key`` is used by the
    randomised modes only).
    """
    chex.assert_shape([restart_at, goal], (2,))
    tree, grown = rrt.grow(tree, view, grow_key, max_checks=allowance, cfg=rrt_cfg,
                           nn_weight=nn_weight)
    need = growing & tree.connected
    # Only trials that just connected walk their branches (others ask for none: bridge -1).
    asked = tree._replace(connected=need, bridge=jnp.where(need, tree.bridge, -1))
    raw, extracted = rrt.extract_path(asked, rrt_cfg)
    short, c_short = shortcut.shorten(raw, view, shorten_key, mode=shorten, cfg=shortcut_cfg)
    fits = short.length <= capacity
    path = P.Path(short.points[:capacity], jnp.minimum(short.length, capacity))
    take = need & extracted & fits
    full = (tree.start.count >= rrt_cfg.capacity) | (tree.goal.count >= rrt_cfg.capacity)
    restart = growing & ((need & ~take) | (~tree.connected & full))
    fresh = rrt.birrt_init(restart_at, goal, rrt_cfg)
    tree = jax.tree.map(lambda a, b: jnp.where(restart, a, b), fresh, tree)
    return FirstPath(tree, path, need, extracted, take, restart, grown, c_short)
