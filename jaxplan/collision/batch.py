"""Batched forms of the single-instance kernels (``vmap`` at the edge).

Shapes: ``p0, p1: (S, 2)`` segments, ``points: (P, 2)``, ``boxes: (B, 4)``,
``mask: (B,)`` bool or None. None of these are jitted here: wrap them in ``jax.jit`` at your
outer boundary (they are pure and trace once per shape).
"""

from __future__ import annotations

import chex
import jax

from jaxplan.collision import distance, segment


def segments_hit_any(p0: chex.Array, p1: chex.Array, boxes: chex.Array,
                     mask: chex.Array | None = None) -> chex.Array:
    """``(S,)`` bool: segment ``s`` touches any unmasked box."""
    chex.assert_equal_shape([p0, p1])
    bs = segment.prepare_boxes(boxes, mask)
    return jax.vmap(segment.segment_hits_any_set, in_axes=(0, 0, None))(p0, p1, bs)


def segments_hit_matrix(p0: chex.Array, p1: chex.Array, boxes: chex.Array,
                        mask: chex.Array | None = None) -> chex.Array:
    """``(S, B)`` bool: segment ``s`` touches box ``b``."""
    chex.assert_equal_shape([p0, p1])
    bs = segment.prepare_boxes(boxes, mask)
    return jax.vmap(segment.segment_hits_set, in_axes=(0, 0, None))(p0, p1, bs)


def segments_first_contact(p0: chex.Array, p1: chex.Array, boxes: chex.Array,
                           mask: chex.Array | None = None) -> tuple[chex.Array, chex.Array]:
    """``((S,) float, (S,) int32)``: first-contact fraction and box index per segment."""
    chex.assert_equal_shape([p0, p1])
    bs = segment.prepare_boxes(boxes, mask)
    return jax.vmap(segment.segment_first_contact_set, in_axes=(0, 0, None))(p0, p1, bs)


def points_in_any(points: chex.Array, boxes: chex.Array,
                  mask: chex.Array | None = None) -> chex.Array:
    """``(P,)`` bool: point ``p`` lies in (or on) any unmasked box."""
    return jax.vmap(lambda p: segment.point_in_boxes(p, boxes, mask).any())(points)


def boxes_overlap_matrix(a: chex.Array, b: chex.Array,
                         mask: chex.Array | None = None) -> chex.Array:
    """``(A, B)`` bool: box ``a_i`` overlaps (or touches) box ``b_j``."""
    return jax.vmap(segment.box_overlaps_boxes, in_axes=(0, None, None))(a, b, mask)


def points_clearance(points: chex.Array, boxes: chex.Array,
                     mask: chex.Array | None = None) -> chex.Array:
    """``(P,)`` signed distance of each point to the nearest unmasked box."""
    return jax.vmap(distance.point_clearance, in_axes=(0, None, None))(points, boxes, mask)


def segments_clearance(p0: chex.Array, p1: chex.Array, boxes: chex.Array,
                       mask: chex.Array | None = None) -> chex.Array:
    """``(S,)`` signed distance of each segment to the nearest unmasked box."""
    return jax.vmap(distance.segment_clearance, in_axes=(0, 0, None, None))(p0, p1, boxes, mask)
