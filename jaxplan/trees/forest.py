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

from jaxplan import compact, compile_options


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
    size = _two_forms(_sizes_alone, _sizes_batched)(up, in_use)
    is_root = in_use & (up == idx[None]) & (idx[None] > 0)
    eligible = is_root & (size >= min_nodes)
    # The saved subtrees' ages at their roots (the F rows written, empty rows dropped).
    saved, saved_age = _two_forms(_saved_alone, _saved_batched)(forest, up)
    age = jnp.where(saved, saved_age, now)
    flat = jnp.arange(t * n).reshape(t, n)
    key = jnp.where(eligible, age * (t * n) + (t * n - 1 - flat), -1).reshape(-1)
    val = largest_keys(key, f)
    pos = jnp.where(val >= 0, t * n - 1 - val % (t * n), 0)  # the flat index is in the key
    ok = val >= 0
    table = Forest(jnp.where(ok, pos // n, -1).astype(jnp.int32),
                   jnp.where(ok, pos % n, -1).astype(jnp.int32),
                   jnp.where(ok, val // (t * n), -1).astype(jnp.int32))
    chosen = _two_forms(_marked_alone, _marked_batched)(table, up)  # (T, N)
    keep = in_use & ((up == 0) | jnp.take_along_axis(chosen, up, axis=1))
    return table, keep


SMALL_KEYS = 64  # largest_keys' gathered buffer (more candidates take the full rounds)


def largest_keys(key: chex.Array, k: int, small: int = SMALL_KEYS) -> chex.Array:
    """``(k,)``: the ``k`` largest of the distinct-or-negative int32 ``key (M,)``, descending
    (-1 where fewer than ``k`` are >= 0): ``lax.top_k``'s values (XLA's CPU top_k sorts all
    ``M``: 0.5 ms at M = 2048, k = 25).

    The keys >= 0 (a prune's candidate subtrees) are gathered into ``small`` slots when they
    fit (a ``cond``) and those are sorted; otherwise ``k`` rounds of a max reduction run over
    all ``M``. The answer is the same either way.
    """
    m = key.shape[0]
    if m <= small or k > small:
        return _max_rounds(key, k)
    pos = key >= 0

    def scattered(key):  # the keys >= 0 compacted into the slots by a scatter, then sorted
        at = jnp.where(pos, jnp.cumsum(pos.astype(jnp.int32)) - 1, small)
        buf = jnp.full((small,), -1, key.dtype).at[at].set(key, mode="drop")
        return jnp.sort(buf)[::-1][:k]

    def searched(key):
        # Slot s holds the s-th key >= 0, found by a binary search of their running count,
        # then k rounds of a max over the slots (the sort of the slots, descending: the keys
        # are distinct). Neither a scatter nor a sort, so the loop around it can be one kernel.
        csum = jnp.cumsum(pos.astype(jnp.int32))
        s = jnp.arange(small)
        at = jnp.searchsorted(csum, s, side="right")
        buf = jnp.where(s < csum[-1], key[jnp.clip(at, 0, m - 1)], -1).astype(key.dtype)
        return _max_rounds(buf, k)

    gathered = compile_options.for_loop_kernels(searched, scattered)
    return jax.lax.cond(jnp.sum(pos.astype(jnp.int32)) <= small, gathered,
                        lambda key: _max_rounds(key, k), key)


def _max_rounds(key: chex.Array, k: int) -> chex.Array:
    def body(i, c):
        key, out = c
        m = jnp.max(key)
        return jnp.where(key == m, -1, key), out.at[i].set(m)

    return jax.lax.fori_loop(0, k, body, (key, jnp.full((k,), -1, key.dtype)), unroll=True)[1]


def _two_forms(alone, batched):
    """With loop kernels, ``alone`` for one trial and ``batched`` under vmap
    (:func:`jaxplan.compact.per_trial`); else ``batched`` (scatters) everywhere."""
    return compile_options.for_loop_kernels(compact.per_trial(alone, batched), batched)


def _sizes_batched(up: chex.Array, in_use: chex.Array) -> chex.Array:
    """``(T, N) int32``: each component root's node count (0 elsewhere), a scatter-add."""
    n = up.shape[1]
    return jax.vmap(lambda u, m: jax.ops.segment_sum(m.astype(jnp.int32), u, n))(up, in_use)


def _sizes_alone(up: chex.Array, in_use: chex.Array) -> chex.Array:
    """:func:`_sizes_batched` as a loop of one-row adds over the used rows."""
    t, n = up.shape
    last = jnp.max(jnp.where(in_use, jnp.arange(n)[None] + 1, 0))

    def body(i, size):
        for j in range(t):
            size = size.at[j, up[j, i]].add(in_use[j, i].astype(jnp.int32))
        return size

    return jax.lax.fori_loop(0, last, body, jnp.zeros((t, n), jnp.int32))


def _saved_batched(forest: Forest, up: chex.Array) -> tuple[chex.Array, chex.Array]:
    """``(saved (T, N) bool, age (T, N))``: the table's rows marked at their roots, their ages
    there (-1 elsewhere)."""
    t, n = up.shape
    at_t, at_r = _rows(forest, t)
    saved = jnp.zeros((t, n), bool).at[at_t, at_r].set(True, mode="drop")
    age = jnp.full((t, n), -1, forest.age.dtype).at[at_t, at_r].max(forest.age, mode="drop")
    return saved, age


def _saved_alone(forest: Forest, up: chex.Array) -> tuple[chex.Array, chex.Array]:
    """:func:`_saved_batched` as a loop of one-row writes over the table's rows."""
    t, n = up.shape
    at_t, at_r = _rows(forest, t)

    def body(i, c):
        saved, age = c
        ok = at_t[i] < t
        row, col = jnp.minimum(at_t[i], t - 1), at_r[i]
        saved = saved.at[row, col].set(saved[row, col] | ok)
        age = age.at[row, col].set(jnp.where(ok, jnp.maximum(age[row, col], forest.age[i]),
                                             age[row, col]))
        return saved, age

    init = (jnp.zeros((t, n), bool), jnp.full((t, n), -1, forest.age.dtype))
    return jax.lax.fori_loop(0, at_t.shape[0], body, init)


def _marked_batched(table: Forest, up: chex.Array) -> chex.Array:
    """``(T, N) bool``: the table's roots."""
    return _saved_batched(table, up)[0]


def _marked_alone(table: Forest, up: chex.Array) -> chex.Array:
    return _saved_alone(table, up)[0]


def _rows(forest: Forest, t: int) -> tuple[chex.Array, chex.Array]:
    """``(tree, root)`` scatter indices of the table's rows; empty rows point past the trees
    (row ``t``), so ``mode="drop"`` scatters skip them."""
    ok = forest.tree >= 0
    return jnp.where(ok, forest.tree, t), jnp.where(ok, forest.root, 0)


def remap(forest: Forest, remaps: chex.Array) -> Forest:
    """The table after the trees were compacted (``remaps (T, N)`` from ``treeops.compact``)."""
    t = jnp.clip(forest.tree, 0)
    root = remaps[t, jnp.clip(forest.root, 0)]
    ok = (forest.tree >= 0) & (root >= 0)
    return Forest(jnp.where(ok, forest.tree, -1), jnp.where(ok, root, -1),
                  jnp.where(ok, forest.age, -1))
