"""The gradient navigator: a local-search operator driven by the differentiable clearance.

The paper's Future Work names "a potential field navigator" and "more sophisticated
operators" for the local search. :func:`grad_insert` is one: where arc and mutate draw random
offsets, it inserts a point on the colliding segment and pushes it up the gradient of the
clearance (:func:`jaxplan.collision.segment_clearance`, a signed distance: negative inside a
box) of the two segments it creates, against the known (inflated) obstacles. Like arc with
``fail_mode="discard"`` it is an accept/reject move: the result is kept only when both new
segments are checked free through :mod:`jaxplan.validity`; otherwise the path is unchanged.

Pure functions of ONE path (the caller vmaps); nothing is jitted here. See docs/planners.md,
"Gradient navigator".
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from jaxplan import collision, cost, validity
from jaxplan import path as P


def known_boxes(view: validity.View) -> tuple[chex.Array, chex.Array]:
    """``(boxes (K, 4), mask (K,))`` of ``view``'s prepared set. Padding rows (empty boxes in
    the :class:`~jaxplan.collision.BoxSet`) are masked and replaced by a unit box, so neither
    the clearance nor its gradient ever sees the set's ``1e30`` sentinels."""
    b = view.boxes
    boxes = jnp.stack([b.lox, b.loy, b.hix, b.hiy], axis=-1)
    mask = (b.lox <= b.hix) & (b.loy <= b.hiy)
    unit = jnp.asarray([0.0, 0.0, 1.0, 1.0], boxes.dtype)
    return jnp.where(mask[:, None], boxes, unit), mask


def split_clearance(m: chex.Array, a: chex.Array, b: chex.Array, boxes: chex.Array,
                    mask: chex.Array) -> chex.Array:
    """``()``: the clearance of the polyline ``a -> m -> b``, the smaller of its two segments'
    (two clearance evaluations). Differentiable in ``m (2,)``."""
    return jnp.minimum(collision.segment_clearance(a, m, boxes, mask),
                       collision.segment_clearance(m, b, boxes, mask))


def grad_bound(steps: int) -> float:
    """The most one :func:`grad_insert` costs, in time units: ``2 * steps`` clearance
    evaluations (``cost.CLEARANCE_UNITS`` each) and 2 checks."""
    return 2.0 + 2 * steps * cost.CLEARANCE_UNITS


def grad_insert(path: P.Path, first_col, view: validity.View, vicinity, steps: int,
                step_frac: float) -> tuple[P.Path, chex.Array, chex.Array, chex.Array]:
    """Repair the colliding segment ``first_col`` by a point pushed up the clearance gradient.

    With ``a, b`` the ends of segment ``first_col``, ``m`` starts at their midpoint. Up to
    ``steps`` (static) times: evaluate ``f(m) = min(clear(a, m), clear(m, b))`` and its
    gradient ``g`` (2 clearance evaluations); stop if ``f > 0`` (both pieces clear of every
    known box); else move ``m <- clip(m + step_frac * vicinity * g / |g|, 0, bounds)`` (a
    normalised ascent step of a fixed fraction of the vicinity, kept inside the map). A zero
    gradient (no direction) also stops. Then ``a -> m`` and ``m -> b`` are tested in this order
    (1 or 2 checks, as mutate counts them); if both are free ``m`` is inserted after
    ``first_col`` (the path grows by one; robot, goal and every other point are untouched),
    else the path is unchanged.

    Nothing is evaluated or checked (0 and 0) when ``first_col`` is not a segment or the path
    is full. Returns ``(path, accepted, checks, evals)``, the last three int32/bool scalars;
    ``evals`` is the number of clearance evaluations (each with its gradient).
    """
    p = path.points.shape[0]
    dtype = path.points.dtype
    first_col = P._i32(first_col)
    i = jnp.clip(first_col, 0, p - 2)
    a, b = path.points[i], path.points[i + 1]
    possible = (first_col >= 0) & (first_col <= path.length - 2) & (path.length + 1 <= p)
    boxes, mask = known_boxes(view)
    value_grad = jax.value_and_grad(split_clearance)
    eta = jnp.asarray(step_frac, dtype) * jnp.asarray(vicinity, dtype)

    def cond(st):
        _, k, done = st
        return possible & (k < steps) & ~done

    def body(st):
        m, k, _ = st
        f, g = value_grad(m, a, b, boxes, mask)
        norm = P._safe_norm(g)
        stop = (f > 0) | (norm <= 0)
        step = eta * g / jnp.where(norm > 0, norm, 1.0)
        m = jnp.where(stop, m, jnp.clip(m + step, 0.0, view.bounds))
        return m, k + 1, stop

    m0 = 0.5 * (a + b)
    m, k, _ = jax.lax.while_loop(cond, body, (m0, P._i32(0), jnp.zeros((), bool)))
    free = validity.segments_free(view, jnp.stack([a, m]), jnp.stack([m, b]))
    accepted = possible & free[0] & free[1]
    checks = jnp.where(possible, 1 + free[0].astype(jnp.int32), 0)
    out = P.insert_points(path, i, jnp.stack([m, m]).astype(dtype), jnp.where(accepted, 1, 0))
    return out, accepted, P._i32(checks), P._i32(2 * k)


def hits_after_insert(hits: chex.Array, first_col, accepted) -> chex.Array:
    """``hits (P-1,)`` after an accepted :func:`grad_insert`: segment ``first_col`` becomes two
    free segments, the later ones shift by one."""
    chex.assert_rank(hits, 1)
    s = jnp.arange(hits.shape[0])
    i = P._i32(first_col)
    shifted = jnp.where(s < i, hits, jnp.where(s <= i + 1, False,
                                               jnp.take(hits, jnp.maximum(s - 1, 0))))
    return jnp.where(accepted, shifted, hits)
