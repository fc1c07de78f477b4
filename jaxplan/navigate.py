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
from jaxplan.collision.distance import safe_norm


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


DIRECTION_GRID = 8
""":func:`direction` rounds the unit gradient's components to multiples of ``1 / 8``."""
MIN_GRADIENT = 1e-3
"""A gradient shorter than this has no direction. Where the clearance is differentiable its
gradient in ``m`` is the point SDF's (unit length) times the candidate's parameter or its
complement, so real directions are far longer; shorter ones are rounding noise (measured:
``(0, -6e-8)`` for one trial and ``(0, 0)`` in a vmapped batch, at the same point)."""


def direction(g: chex.Array) -> chex.Array:
    """``(2,)`` the direction of ``g (2,)`` on a grid: ``g / |g|`` rounded to multiples of
    ``1 / DIRECTION_GRID`` per component (length within ``sqrt(2) / 16`` of 1; zero when
    ``|g|`` is below :data:`MIN_GRADIENT`).

    Why a grid: the gradient's last bits depend on how XLA compiles the clearance (one trial,
    or a vmapped batch), and so do multiply-adds (fused or not); the search would carry those
    bits into the path, so results would depend on the batch. Rounded, both compilations give
    the same direction (unless a component lies within those bits of a rounding boundary), and
    with :func:`step_length` the step ``length * direction`` is exact in float32, so
    ``m + step`` rounds once whether it is fused or not.
    """
    chex.assert_shape(g, (2,))
    n = safe_norm(g)
    big = n > MIN_GRADIENT
    q = jnp.round(g / jnp.where(big, n, 1.0) * DIRECTION_GRID) / DIRECTION_GRID
    return jnp.where(big, q, 0.0)


def step_length(eta: chex.Array) -> chex.Array:
    """``eta`` rounded to a multiple of ``1/16`` unit: below 32,768 units it then has at most
    20 significant bits, so its product with a :func:`direction` component (``k / 8``,
    ``|k| <= 8``) is exact."""
    return jnp.round(eta * 16.0) / 16.0


def grad_bound(steps: int) -> float:
    """The most one :func:`grad_insert` costs, in time units: ``2 * steps`` clearance
    evaluations (``cost.CLEARANCE_UNITS`` each) and 2 checks."""
    return 2.0 + 2 * steps * cost.CLEARANCE_UNITS


def grad_insert(path: P.Path, first_col, view: validity.View, *, vicinity, steps: int,
                step_frac: float) -> tuple[P.Path, chex.Array, chex.Array, chex.Array]:
    """Repair the colliding segment ``first_col`` by a point pushed up the clearance gradient.

    With ``a, b`` the ends of segment ``first_col``, ``m`` starts at their midpoint. Up to
    ``steps`` (static) times: evaluate ``f(m) = min(clear(a, m), clear(m, b))`` and its
    gradient ``g`` (2 clearance evaluations); stop if ``f > 0`` (both pieces clear of every
    known box); else move ``m <- clip(m + eta * direction(g), 0, bounds)`` with ``eta =
    step_length(step_frac * vicinity)`` (a normalised ascent step of a fixed fraction of the
    vicinity along the gradient's direction on a grid of directions, :func:`direction`; kept
    inside the map). A gradient without direction also stops. Then ``a -> m`` and ``m -> b``
    are tested in this order (1 or 2 checks, as mutate counts them); if both are free ``m``
    is inserted after ``first_col`` (the path grows by one; robot, goal and every other point
    are untouched), else the path is unchanged.

    Nothing is evaluated or checked (0 and 0) when ``first_col`` is not a segment or the path
    is full. Returns ``(path, accepted, checks, evals)``, the last three int32/bool scalars;
    ``evals`` is the number of clearance evaluations (each with its gradient).
    """
    p = path.points.shape[0]
    dtype = path.points.dtype
    first_col = P.as_int32(first_col)
    i = jnp.clip(first_col, 0, p - 2)
    a, b = path.points[i], path.points[i + 1]
    possible = (first_col >= 0) & (first_col <= path.length - 2) & (path.length + 1 <= p)
    boxes, mask = known_boxes(view)
    value_grad = jax.value_and_grad(split_clearance)
    eta = step_length(jnp.asarray(step_frac, dtype) * jnp.asarray(vicinity, dtype))

    def cond(st):
        _, k, done = st
        return possible & (k < steps) & ~done

    def body(st):
        m, k, _ = st
        f, g = value_grad(m, a, b, boxes, mask)
        u = direction(g)
        stop = (f > 0) | ~jnp.any(u != 0)
        m = jnp.where(stop, m, jnp.clip(m + eta * u, 0.0, view.bounds))
        return m, k + 1, stop

    m0 = 0.5 * (a + b)
    m, k, _ = jax.lax.while_loop(cond, body, (m0, P.as_int32(0), jnp.zeros((), bool)))
    free = validity.segments_free(view, jnp.stack([a, m]), jnp.stack([m, b]))
    accepted = possible & free[0] & free[1]
    checks = jnp.where(possible, 1 + free[0].astype(jnp.int32), 0)
    out = P.insert_points(path, i, jnp.stack([m, m]).astype(dtype), jnp.where(accepted, 1, 0))
    return out, accepted, P.as_int32(checks), P.as_int32(2 * k)


def hits_after_insert(hits: chex.Array, first_col, accepted) -> chex.Array:
    """``hits (P-1,)`` after an accepted :func:`grad_insert`: segment ``first_col`` becomes two
    free segments, the later ones shift by one."""
    chex.assert_rank(hits, 1)
    s = jnp.arange(hits.shape[0])
    i = P.as_int32(first_col)
    shifted = jnp.where(s < i, hits, jnp.where(s <= i + 1, False,
                                               jnp.take(hits, jnp.maximum(s - 1, 0))))
    return jnp.where(accepted, shifted, hits)
