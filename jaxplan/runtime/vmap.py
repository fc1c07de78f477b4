"""Batching at the edge: per-trial functions over a leading trial axis."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def vmap_trials(fn, in_axes):
    """``jax.vmap(fn, in_axes)``, except that a batch of one trial runs ``fn`` unbatched.

    A vmapped ``lax.cond`` runs both branches and selects, even for one lane; unbatched, it
    runs only the branch taken (the replanning RRTs skip their prune that way). The batch
    size is read from the shapes at trace time (axis 0 of the first batched argument), so
    each batch size still compiles once; results are identical either way.
    """
    batched = jax.vmap(fn, in_axes=in_axes)

    def call(*args):
        sizes = [jax.tree.leaves(a)[0].shape[0] for a, ax in zip(args, in_axes, strict=True)
                 if ax is not None and jax.tree.leaves(a)]
        if not sizes or sizes[0] != 1:
            return batched(*args)
        one = [a if ax is None else jax.tree.map(lambda x: x[0], a)
               for a, ax in zip(args, in_axes, strict=True)]
        return jax.tree.map(lambda x: x[None], fn(*one))

    return call


def take_rows(tree, rows: np.ndarray):
    """Rows ``rows`` of every leaf of a batched pytree."""
    return jax.tree.map(lambda a: jnp.asarray(a)[rows], tree)


def where_rows(rows: jax.Array, a, b):
    """Per-row select between two batched pytrees."""
    def sel(x, y):
        return jnp.where(rows.reshape(rows.shape + (1,) * (x.ndim - 1)), x, y)
    return jax.tree.map(sel, a, b)
