"""Differentiable signed distances (clearance) to axis-aligned boxes.

Signed distance of a point to a box: Euclidean distance when outside, minus the distance to
the boundary when inside (the standard box SDF). Signed distance of a segment to a box: the
minimum of the point SDF over the segment. The point SDF is convex, so that minimum is attained
at one of a fixed set of candidate parameters (end points, projections of the corners, crossings
of the box's edge lines, centre lines and the four lines where the inside SDF switches face);
evaluating all of them gives the exact minimum with no iteration; gradients flow through the
minimising candidate, including its dependence on the end points (needed where the minimum
sits on a kink of the SDF, such as a segment crossing the inside of a box).

All functions are safe under ``jax.grad``: no NaN from the norm at zero, no division by zero.
Masked-out boxes are at distance :data:`FAR`, a large finite number (never inf).
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

FAR = 1e30
"""Distance reported for masked-out boxes and empty box sets (finite on purpose)."""


def safe_norm(v: chex.Array) -> chex.Array:
    """Euclidean norm over the last axis with a finite gradient at zero (double ``where``):
    the one norm helper of jaxplan."""
    # Per-axis arithmetic, not a reduction: XLA may lower a small reduction with or without a
    # fused multiply-add depending on the surrounding program (batched or not), which made
    # lengths differ in the last bit between a trial run alone and in a batch.
    sq = v[..., 0] * v[..., 0]
    for i in range(1, v.shape[-1]):
        sq = sq + v[..., i] * v[..., i]
    pos = sq > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, sq, 1.0)), 0.0)


def point_box_distance(p: chex.Array, box: chex.Array) -> chex.Array:
    """Signed distance from a point ``(2,)`` to a box ``(4,)``; negative inside."""
    chex.assert_shape(p, (2,))
    chex.assert_shape(box, (4,))
    center = 0.5 * (box[:2] + box[2:])
    half = 0.5 * (box[2:] - box[:2])
    q = jnp.abs(p - center) - half
    outside = safe_norm(jnp.maximum(q, 0.0))
    inside = jnp.minimum(jnp.max(q), 0.0)
    return outside + inside


def _candidates(p0: chex.Array, p1: chex.Array, box: chex.Array) -> chex.Array:
    """Candidate parameters ``(16,)`` in [0, 1] containing the minimiser of the SDF."""
    d = p1 - p0
    dd = jnp.sum(d * d)
    safe_dd = jnp.where(dd > 0, dd, 1.0)
    corners = jnp.array([[box[0], box[1]], [box[2], box[1]], [box[0], box[3]], [box[2], box[3]]])
    proj = jnp.where(dd > 0, (corners - p0) @ d / safe_dd, 0.0)
    center = 0.5 * (box[:2] + box[2:])
    half = 0.5 * (box[2:] - box[:2])

    def crossing(coef: chex.Array, offset: chex.Array) -> chex.Array:
        # parameter where coef . (p0 + t d) == offset
        den = coef @ d
        ok = jnp.abs(den) > 0
        return jnp.where(ok, (offset - coef @ p0) / jnp.where(ok, den, 1.0), 0.0)

    ex, ey = jnp.array([1.0, 0.0], p0.dtype), jnp.array([0.0, 1.0], p0.dtype)
    lines = [crossing(ex, box[0]), crossing(ex, box[2]), crossing(ey, box[1]),
             crossing(ey, box[3]), crossing(ex, center[0]), crossing(ey, center[1])]
    # |x - cx| - hx == |y - cy| - hy  <=>  sx (x - cx) - sy (y - cy) == hx - hy
    for sx in (1.0, -1.0):
        for sy in (1.0, -1.0):
            coef = jnp.array([sx, -sy], p0.dtype)
            lines.append(crossing(coef, coef @ center + half[0] - half[1]))
    t = jnp.concatenate([jnp.array([0.0, 1.0], p0.dtype), proj, jnp.stack(lines)])
    return jnp.clip(t, 0.0, 1.0)


def segment_box_distance(p0: chex.Array, p1: chex.Array, box: chex.Array) -> chex.Array:
    """Signed distance from a segment to a box: ``min_t sdf(p0 + t (p1 - p0))``."""
    chex.assert_shape([p0, p1], (2,))
    t = _candidates(p0, p1, box)
    pts = p0[None, :] + t[:, None] * (p1 - p0)[None, :]
    return jnp.min(jax.vmap(point_box_distance, in_axes=(0, None))(pts, box))


def point_clearance(p: chex.Array, boxes: chex.Array, mask: chex.Array | None = None
                    ) -> chex.Array:
    """Signed distance from a point ``(2,)`` to the nearest of ``boxes (B, 4)``."""
    d = jax.vmap(point_box_distance, in_axes=(None, 0))(p, boxes)
    return _masked_min(d, mask)


def segment_clearance(p0: chex.Array, p1: chex.Array, boxes: chex.Array,
                      mask: chex.Array | None = None) -> chex.Array:
    """Signed distance from a segment to the nearest of ``boxes (B, 4)``."""
    d = jax.vmap(segment_box_distance, in_axes=(None, None, 0))(p0, p1, boxes)
    return _masked_min(d, mask)


def _masked_min(d: chex.Array, mask: chex.Array | None) -> chex.Array:
    if mask is not None:
        d = jnp.where(mask, d, FAR)
    return jnp.min(d, initial=FAR)


def segment_gap_set(p0: chex.Array, p1: chex.Array, bs) -> chex.Array:
    """Unsigned distance from a segment ``p0 -> p1`` (each ``(2,)``) to the nearest box of a
    prepared set (:class:`jaxplan.collision.BoxSet`; padding rows are never nearest).

    Exact for a segment that crosses none of the boxes (then the nearest points are an end
    point and a box, or a box corner and the segment), which is the only case it is meant for:
    the clearance of a path already known to be free. Cheaper than :func:`segment_clearance`
    (six distances per box instead of sixteen candidates) and written on scalar coordinates,
    so under ``vmap`` every term is an elementwise op on ``(B,)`` columns. For a segment that
    crosses a box the result is not its distance (0): callers use it on free segments only.
    """
    chex.assert_shape([p0, p1], (2,))
    x0, y0, x1, y1 = p0[0], p0[1], p1[0], p1[1]
    live = bs.lox <= bs.hix

    def point_box(x, y):
        gx = jnp.maximum(jnp.maximum(bs.lox - x, x - bs.hix), 0.0)
        gy = jnp.maximum(jnp.maximum(bs.loy - y, y - bs.hiy), 0.0)
        return gx * gx + gy * gy

    dx, dy = x1 - x0, y1 - y0
    dd = dx * dx + dy * dy
    inv = jnp.where(dd > 0, 1.0 / jnp.where(dd > 0, dd, 1.0), 0.0)

    def corner_seg(cx, cy):
        t = jnp.clip(((cx - x0) * dx + (cy - y0) * dy) * inv, 0.0, 1.0)
        ex, ey = cx - (x0 + t * dx), cy - (y0 + t * dy)
        return ex * ex + ey * ey

    d2 = jnp.minimum(point_box(x0, y0), point_box(x1, y1))
    for cx in (bs.lox, bs.hix):
        for cy in (bs.loy, bs.hiy):
            d2 = jnp.minimum(d2, corner_seg(cx, cy))
    d2 = jnp.min(jnp.where(live, d2, FAR), initial=FAR)
    pos = d2 > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, d2, 1.0)), 0.0)
