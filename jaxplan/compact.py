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

:func:`while_lanes` is the same idea for a loop: a ``while_loop`` whose carry holds trees
(1,024-node RRTs). Under ``vmap``, JAX runs a loop with a batched condition as one loop over
the batch that *selects the whole carry* between the old and the new value in every
iteration, for every lane; :func:`while_lanes` instead runs one batch-level loop while any
lane's condition holds and gives the body each lane's condition as ``live``, so a body that
writes by index (rows dropped when not ``live``) costs a lane that is done nothing but its
masked arithmetic. :func:`when` is a ``cond`` for one trial and, under ``vmap``, the branch
run on every lane with its predicate as a mask (again no select of the carry).

':func:`by_size` runs a function written for a static working size (the used prefix of a
1,024-node tree, the live vertices of a path) at the smallest of a few sizes that holds the
data: one trial switches on its own size, a vmapped batch on its largest lane's, so every lane
gets the result it would get alone as long as ``fn`` gives the same answer at every size
that holds the data.

:func:`per_trial` gives a function two bodies with the same results: one for a trial alone
(one-row writes in a loop, which XLA:CPU compiles into a single kernel with the loop around
it, :func:`jaxplan.compile_options.enable_loop_kernels`) and one for a vmapped batch
(scatters, which batch into one operation, where the loop would select its carry every
iteration).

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
            active, carry = _batched(axis_size, (active, carry), (active_b, carry_b))
            out = _grouped(lambda c, k: fn(c, k), min(group, axis_size), active, carry,
                           consts, consts_b=consts_b)
            return out, jax.tree.map(lambda _: True, out)

        return apply(active, carry, consts)

    return call


def _batched(axis_size: int, tree, batched):
    """``tree`` with every leaf batched: the unbatched ones (``batched`` False, the
    custom_vmap rule's ``in_batched`` for them) broadcast to ``axis_size`` rows."""
    return jax.tree.map(
        lambda x, b: x if b else jnp.broadcast_to(x, (axis_size, *jnp.shape(x))), tree, batched)


def _grouped(fn, k: int, active, carry, consts, *, consts_b):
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


def while_lanes(cond: Callable[[Carry, Consts], jax.Array],
                body: Callable[[Carry, Consts, jax.Array], Carry],
                carry: Carry, consts: Consts) -> Carry:
    """``while cond(carry, consts): carry = body(carry, consts, True)`` for one trial.

    Under ``vmap`` (a custom batching rule): one loop while *any* lane's ``cond`` holds, whose
    iteration is ``vmap(body)(carry, consts, live)`` with ``live`` (per lane) that lane's
    ``cond``. Contract: ``body(carry, consts, False)`` returns ``carry`` unchanged, bit for bit
    (write rows by index with ``mode="drop"``, add masked counts), and ``body(c, k, True)``
    is the loop's body. A lane whose condition fails stays failed (its carry no longer
    changes), so each lane runs exactly its own iterations: its result is the one-trial loop's,
    and no iteration selects the whole carry (what ``vmap(lax.while_loop)`` does).
    """
    @jax.custom_batching.custom_vmap
    def loop(carry, consts):
        true = jnp.ones((), bool)
        return jax.lax.while_loop(lambda c: cond(c, consts),
                                  lambda c: body(c, consts, true), carry)

    @loop.def_vmap
    def rule(axis_size, in_batched, carry, consts):
        carry_b, consts_b = in_batched
        carry = _batched(axis_size, carry, carry_b)
        axes = jax.tree.map(lambda bt: 0 if bt else None, consts_b)
        lanes = jax.vmap(cond, in_axes=(0, axes))
        step = jax.vmap(body, in_axes=(0, axes, 0))

        def body_b(c):
            return step(c, consts, lanes(c, consts))

        out = jax.lax.while_loop(lambda c: jnp.any(lanes(c, consts)), body_b, carry)
        return out, jax.tree.map(lambda _: True, out)

    return loop(carry, consts)


def when(pred: jax.Array, fn: Callable[[Carry, Consts, jax.Array], Carry], carry: Carry,
         consts: Consts) -> Carry:
    """``fn(carry, consts, True)`` if ``pred`` (``()`` bool) else ``carry``.

    One trial: a ``lax.cond`` (skips ``fn``). Under ``vmap`` (a custom batching rule):
    ``vmap(fn)(carry, consts, pred)``, no ``cond``, whose batching would compute both branches
    and select every leaf of the carry (whole trees). Contract: ``fn(c, k, False)`` returns
    ``c`` unchanged, bit for bit (writes by index, dropped when not ``pred``).
    """
    @jax.custom_batching.custom_vmap
    def apply(pred, carry, consts):
        true = jnp.ones((), bool)
        return jax.lax.cond(pred, lambda c, k: fn(c, k, true), lambda c, _: c, carry, consts)

    @apply.def_vmap
    def rule(axis_size, in_batched, pred, carry, consts):
        pred_b, carry_b, consts_b = in_batched
        pred, carry = _batched(axis_size, (pred, carry), (pred_b, carry_b))
        axes = jax.tree.map(lambda bt: 0 if bt else None, consts_b)
        out = jax.vmap(fn, in_axes=(0, axes, 0))(carry, consts, pred)
        return out, jax.tree.map(lambda _: True, out)

    return apply(pred, carry, consts)


def size_class(size: jax.Array, sizes: tuple[int, ...]) -> jax.Array:
    """``() int32``: the index of the smallest of ``sizes`` (ascending, static) that is at
    least ``size``; the last index when none is."""
    bounds = jnp.asarray(sizes[:-1], jnp.int32)
    return jnp.sum((jnp.asarray(size, jnp.int32) > bounds).astype(jnp.int32))


def by_size(size: jax.Array, sizes: tuple[int, ...],
            fn: Callable[[Carry, Consts, int], Any], carry: Carry, consts: Consts,
            *, group: int | None = None) -> Any:
    """``fn(carry, consts, s)`` with ``s`` (static) the smallest of ``sizes`` holding ``size``
    (``() int32``; the largest size when none does).

    One trial: a ``lax.switch`` on the trial's own class. Under ``vmap`` (a custom batching
    rule), with ``group`` None: the class of the *largest* lane's size, computed once for the
    batch, so one branch runs (a batched ``switch`` runs them all and selects); with
    ``group``: the lanes sorted by size, in groups of ``group`` lanes, each group at its own
    largest lane's class (worth it when sizes spread: one long lane no longer sets the size
    for all). Contract: for ``s`` in ``sizes`` with ``s >= size``, ``fn(carry, consts, s)`` is
    the same bit for bit (it works on a prefix of length ``s`` of arrays whose rows past
    ``size`` it does not need), so a lane's result does not depend on its batch. Each size is
    one copy of ``fn`` in the program: keep ``sizes`` short.
    """
    sizes = tuple(int(s) for s in sizes)
    if not sizes or any(b <= a for a, b in zip(sizes[:-1], sizes[1:], strict=True)) or sizes[0] < 1:
        raise ValueError(f"by_size: sizes must be positive and ascending, got {sizes}")
    if group is not None and group < 1:
        raise ValueError(f"by_size: group must be >= 1, got {group}")
    branches = [lambda c, k, s=s: fn(c, k, s) for s in sizes]

    @jax.custom_batching.custom_vmap
    def apply(size, carry, consts):
        if len(sizes) == 1:
            return fn(carry, consts, sizes[0])
        return jax.lax.switch(size_class(size, sizes), branches, carry, consts)

    @apply.def_vmap
    def rule(axis_size, in_batched, size, carry, consts):
        size_b, carry_b, consts_b = in_batched
        carry = _batched(axis_size, carry, carry_b)
        axes = jax.tree.map(lambda bt: 0 if bt else None, consts_b)
        run = [jax.vmap(lambda c, k, s=s: fn(c, k, s), in_axes=(0, axes)) for s in sizes]

        def at_class(largest, carry, consts):
            if len(sizes) == 1:
                return run[0](carry, consts)
            return jax.lax.switch(size_class(largest, sizes), run, carry, consts)

        if group is None or group >= axis_size or not size_b:
            out = at_class(jnp.max(size) if size_b else size, carry, consts)
        else:
            out = _by_size_grouped(at_class, group, size, carry, consts, consts_b=consts_b)
        return out, jax.tree.map(lambda _: True, out)

    return apply(size, carry, consts)


def _by_size_grouped(at_class, k: int, size, carry, consts, *, consts_b):
    """:func:`by_size` on the lanes sorted by ``size (B,)``, ``k`` at a time, each group at
    its largest lane's class; outputs written back to each lane's row."""
    b = size.shape[0]
    order = jnp.argsort(size, stable=True)
    rows = lambda x, lanes: jnp.take(x, lanes, axis=0)  # noqa: E731

    def sub(g):
        start = jnp.minimum(g * k, b - k)  # the last group may overlap the one before
        lanes = order[start + jnp.arange(k)]
        sub_consts = jax.tree.map(lambda x, bt: rows(x, lanes) if bt else x, consts, consts_b)
        return start, lanes, jax.tree.map(lambda x: rows(x, lanes), carry), sub_consts

    _, lanes0, carry0, consts0 = sub(0)
    shapes = jax.eval_shape(lambda c, q: at_class(size[0], c, q), carry0, consts0)
    out = jax.tree.map(lambda s: jnp.zeros((b,) + s.shape[1:], s.dtype), shapes)

    def body(g, out):
        start, lanes, c, q = sub(g)
        new = at_class(jnp.max(size[lanes]), c, q)
        keep = start + jnp.arange(k) >= g * k

        def put(x, y):
            mask = keep.reshape((k,) + (1,) * (y.ndim - 1))
            return x.at[lanes].set(jnp.where(mask, y, rows(x, lanes)), unique_indices=True)

        return jax.tree.map(put, out, new)

    return jax.lax.fori_loop(0, (b + k - 1) // k, body, out)


def per_trial(alone: Callable[..., Any], batched: Callable[..., Any]) -> Callable[..., Any]:
    """A function that runs ``alone(*args)`` for one trial and ``vmap(batched)`` under
    ``vmap`` (a custom batching rule). Contract: both give the same result bit for bit;
    ``alone`` avoids what XLA:CPU cannot put in a loop kernel (scatters, sorts), ``batched``
    what batches badly (loops with a per-lane trip count). Differentiable: its derivatives are
    ``alone``'s (a ``custom_vmap`` function alone has no reverse mode)."""
    @jax.custom_batching.custom_vmap
    def apply(*args):
        return alone(*args)

    @apply.def_vmap
    def rule(axis_size, in_batched, *args):
        axes = tuple(jax.tree.map(lambda b: 0 if b else None, bt) for bt in in_batched)
        out = jax.vmap(batched, in_axes=axes, axis_size=axis_size)(*args)
        return out, jax.tree.map(lambda _: True, out)

    @jax.custom_jvp
    def differentiable(*args):
        return apply(*args)

    @differentiable.defjvp
    def jvp(primals, tangents):
        return jax.jvp(alone, primals, tangents)

    return differentiable
