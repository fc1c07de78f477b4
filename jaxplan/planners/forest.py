"""MP-RRT's forest: the subtrees cut off from the trees' roots, kept for reuse.

The subtrees stay in the arrays of the tree they were cut from (two trees: the robot's and
the goal's), as components whose root has parent -1; :class:`Forest` is the table of at most
``F`` saved subtrees. :func:`select` decides, after a prune, which components are kept:
the ``F`` newest of those with at least ``min_nodes`` nodes (Zucker et al.'s forest with the
paper's replacement rule: "replacing the oldest tree in it if the forest had reached the
maximum size allowed"; subtrees cut in the same tick are ordered by tree, then node index).
"""

from __future__ import annotations

from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp


class Forest(NamedTuple):
    tree: chex.Array  # (F,) int32 which tree holds the subtree (0 robot, 1 goal), -1 empty
    root: chex.Array  # (F,) int32 the subtree root's index in that tree
    age: chex.Array  # (F,) int32 planner step at which the subtree was cut off (larger newer)


def empty(size: int) -> Forest:
    z = jnp.full((size,), -1, jnp.int32)
    return Forest(z, z, z)


def select(forest: Forest, up: chex.Array, in_use: chex.Array, now: chex.Array,
           min_nodes: int) -> tuple[Forest, chex.Array]:
    """Choose the components to keep after cutting edges.

    ``up (T, N)`` is every node's component root per tree (:func:`treeops.component_roots`),
    ``in_use (T, N)`` the used rows, ``now ()`` the current step. The main trees (root 0) are
    always kept; every other component is a candidate: the saved subtrees keep their age, new
    ones (and the pieces a saved subtree was cut into) are ``now``. Returns the new table and
    ``keep (T, N)``.
    """
    t, n = up.shape
    f = forest.tree.shape[0]
    if f == 0:  # DRRT: every cut-off component is trimmed
        return forest, in_use & (up == 0)
    idx = jnp.arange(n)
    size = jax.vmap(lambda u, m: jax.ops.segment_sum(m.astype(jnp.int32), u, n))(up, in_use)
    is_root = in_use & (up == idx[None]) & (idx[None] > 0)
    eligible = is_root & (size >= min_nodes)
    saved = (forest.tree[None, None, :] == jnp.arange(t)[:, None, None]) & (
        forest.root[None, None, :] == idx[None, :, None])  # (T, N, F)
    age = jnp.where(jnp.any(saved, -1), jnp.max(jnp.where(saved, forest.age, -1), -1), now)
    flat = jnp.arange(t * n).reshape(t, n)
    key = jnp.where(eligible, age * (t * n) + (t * n - 1 - flat), -1).reshape(-1)
    val, pos = jax.lax.top_k(key, f)
    ok = val >= 0
    table = Forest(jnp.where(ok, pos // n, -1).astype(jnp.int32),
                   jnp.where(ok, pos % n, -1).astype(jnp.int32),
                   jnp.where(ok, val // (t * n), -1).astype(jnp.int32))
    chosen = jnp.any((table.tree[None, None, :] == jnp.arange(t)[:, None, None])
                     & (table.root[None, None, :] == idx[None, :, None]), -1)  # (T, N)
    keep = in_use & ((up == 0) | jnp.take_along_axis(chosen, up, axis=1))
    return table, keep


def remap(forest: Forest, remaps: chex.Array) -> Forest:
    """The table after the trees were compacted (``remaps (T, N)`` from ``treeops.compact``)."""
    t = jnp.clip(forest.tree, 0)
    root = remaps[t, jnp.clip(forest.root, 0)]
    ok = (forest.tree >= 0) & (root >= 0)
    return Forest(jnp.where(ok, forest.tree, -1), jnp.where(ok, root, -1),
                  jnp.where(ok, forest.age, -1))
