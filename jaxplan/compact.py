"""Run a per-trial stage only on the trials that need it, also inside a vmapped batch.

Under ``vmap`` a ``lax.cond`` runs both branches for every lane and a ``while_loop`` runs
until its slowest lane is done, so a stage that a few trials need per tick (the multi-stage
planner's RRT growth after a restart, its local search on a blocked path) costs the whole
batch that stage's longest loop. :func:`on_active` wraps such a stage. Called on one trial it
is ``lax.cond(active, fn, identity)``. Called under ``vmap`` (a custom batching rule,
:func:`jax.custom_batching.custom_vmap`) it sorts the active lanes to the front and runs ``fn``
on groups of ``group`` of them (``vmap(fn)`` over gathered rows, written back by index) until
every active lane is done: a batch with no active lane skips the stage, and a loop inside
``fn`` runs to the slowest lane of its group rather than of the batch.

Contract: ``fn(carry, consts) -> carry`` is a pure per-trial function whose output has the
structure, shapes and dtypes of ``carry``, and an inactive trial must not need it: its carry is
returned unchanged (callers pass an ``active`` under which ``fn`` would be the identity, so
the results are the same bit for bit with or without compaction; tests check it). Lanes are
independent, so the group a lane runs in does not change its result.

Not differentiable (``custom_vmap`` has no autodiff rule); nothing differentiates through the
planners' stages.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp

Carry = Any
Consts = Any


def on_active(fn: Callable[[Carry, Consts], Carry], group: int
              ) -> Callable[[jax.Array, Carry, Consts], Carry]:
    """``f(active, carry, consts)``: ``fn(carry, consts)`` if ``active`` (``()`` bool) else
    ``carry``; under ``vmap``, active lanes run in compacted groups of ``group`` lanes."""
    if group < 1:
        raise ValueError(f"on_active: group must be >= 1, got {group}")

    def call(active, carry, consts):
        # Fresh closures per call: jax caches traces by function identity, and a stage must be
        # retraced when jaxplan.audit observers come or go (their notes are made while tracing).
        @jax.custom_batching.custom_vmap
        def apply(active, carry, consts):
            return jax.lax.cond(active, lambda c, k: fn(c, k), lambda c, _: c, carry, consts)

        @apply.def_vmap
        def rule(axis_size, in_batched, active, carry, consts):
            active_b, carry_b, consts_b = in_batched
            if not active_b:
                active = jnp.broadcast_to(active, (axis_size,))
            carry = jax.tree.map(
                lambda x, b: x if b else jnp.broadcast_to(x, (axis_size, *x.shape)),
                carry, carry_b)
            out = _grouped(lambda c, k: fn(c, k), min(group, axis_size), active, carry,
                           consts, consts_b)
            return out, jax.tree.map(lambda _: True, out)

        return apply(active, carry, consts)

    return call


def _grouped(fn, k: int, active, carry, consts, consts_b):
    """Batched ``carry`` (leading axis B): ``vmap(fn)`` on the active rows, ``k`` at a time."""
    b = active.shape[0]
    order = jnp.argsort(~active, stable=True)  # active lanes first, in lane order
    n = jnp.sum(active.astype(jnp.int32))
    axes = jax.tree.map(lambda bt: 0 if bt else None, consts_b)
    run = jax.vmap(fn, in_axes=(0, axes))

    def body(g, carry):
        start = jnp.minimum(g * k, b - k)  # the last group may overlap the one before
        pos = start + jnp.arange(k)
        lanes = order[pos]
        write = (pos >= g * k) & (pos < n)
        rows = lambda x: jnp.take(x, lanes, axis=0)  # noqa: E731
        sub = jax.tree.map(rows, carry)
        sub_consts = jax.tree.map(lambda x, bt: rows(x) if bt else x, consts, consts_b)
        new = run(sub, sub_consts)

        def put(x, y):
            keep = write.reshape((k,) + (1,) * (y.ndim - 1))
            return x.at[lanes].set(jnp.where(keep, y, rows(x)), unique_indices=True)

        return jax.tree.map(put, carry, new)

    return jax.lax.fori_loop(0, (n + k - 1) // k, body, carry)
