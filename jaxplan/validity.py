"""The validity checker planners use (OMPL's role split: planners never see the geometry).

A :class:`View` is what a planner may know at one tick: the known obstacles, inflated by the
robot's half-size and prepared once per tick, and the map's bounds. Every query goes through
the functions below, which also define the unit of work all planners are charged in:

* **one collision check** = one segment (or one point) tested against the whole known
  obstacle set, however many boxes it holds;
* **one nearest-neighbour lookup** = one query of one tree for its nearest node, a linear
  scan whose size (the nodes it scans) is counted too;
* **one clearance evaluation** = the signed distance of one segment to the whole known
  obstacle set, with its gradient (:mod:`jaxplan.navigate`; only the gradient navigator).

:class:`Counters` accumulates them per trial; :mod:`jaxplan.cost` prices them.
"""

from __future__ import annotations

from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp

from jaxplan import audit, collision, compile_options


class View(NamedTuple):
    """The known world at one tick."""

    boxes: collision.BoxSet  # known obstacles (inflated), K rows
    bounds: chex.Array  # (2,) map width, height


class Counters(NamedTuple):
    checks: chex.Array  # () int32 collision checks
    nn: chex.Array  # () int32 nearest-neighbour lookups
    scanned: chex.Array  # () int32 nodes scanned by those lookups (linear scans)
    clearance: chex.Array  # () int32 clearance evaluations, each with its gradient
    gap: chex.Array  # () int32 distance queries of free segments (segments_gap; RRT-EP/N)

    @staticmethod
    def zero() -> Counters:
        z = jnp.zeros((), jnp.int32)
        return Counters(z, z, z, z, z)

    def add(self, checks=0, nn=0, scanned=0, clearance=0, gap=0) -> Counters:
        return Counters(self.checks + jnp.asarray(checks, jnp.int32),
                        self.nn + jnp.asarray(nn, jnp.int32),
                        self.scanned + jnp.asarray(scanned, jnp.int32),
                        self.clearance + jnp.asarray(clearance, jnp.int32),
                        self.gap + jnp.asarray(gap, jnp.int32))

    def plus(self, other: Counters) -> Counters:
        return self.add(other.checks, other.nn, other.scanned, other.clearance, other.gap)


def make_view(boxes: chex.Array, mask: chex.Array, bounds: chex.Array) -> View:
    """``boxes (K, 4)`` already inflated, ``mask (K,)``, ``bounds (2,)``."""
    return View(collision.prepare_boxes(boxes, mask), bounds)


def segment_free(view: View, a: chex.Array, b: chex.Array) -> chex.Array:
    """One collision check: is the segment ``a -> b`` (each ``(2,)``) free? Scalar bool."""
    audit.note("segment_free", 1)
    return ~collision.segment_hits_any_set(a, b, view.boxes)


def segments_free(view: View, a: chex.Array, b: chex.Array) -> chex.Array:
    """``(S,)`` free flags of segments ``a[i] -> b[i]`` (``(S, 2)`` each): S checks."""
    audit.note("segments_free", a.shape[0])
    return ~jax.vmap(collision.segment_hits_any_set, in_axes=(0, 0, None))(a, b, view.boxes)


def segment_contact(view: View, a: chex.Array, b: chex.Array
                    ) -> tuple[chex.Array, chex.Array]:
    """One collision check returning the first contact: ``(t, box index)``.

    ``t`` in ``[0, 1]`` is the fraction of ``a -> b`` before the first contact (1 when free,
    rounded down so points before it are free); the index is -1 when free.
    """
    audit.note("segment_contact", lambda: jnp.any(a != b))  # a point is no check
    return collision.segment_first_contact_set(a, b, view.boxes)


def sample_free_space(key: chex.Array, view: View) -> chex.Array:
    """A uniform sample of the map's rectangle, ``(2,)`` (obstacles are not excluded)."""
    return jax.random.uniform(key, (2,), dtype=view.bounds.dtype) * view.bounds


def segments_hit_counts(view: View, a: chex.Array, b: chex.Array) -> chex.Array:
    """``(S,) int32`` known obstacles each segment ``a[i] -> b[i]`` intersects: S checks.

    The same test as :func:`segments_free` (a segment against the whole known set), reporting
    how many boxes it crosses rather than whether it crosses any (EP/N's infeasibility rank).
    """
    hits = jax.vmap(collision.segment_hits_set, in_axes=(0, 0, None))(a, b, view.boxes)
    return jnp.sum(hits.astype(jnp.int32), axis=-1)


def points_blocked(view: View, p: chex.Array) -> chex.Array:
    """``(S,) bool``: point ``p[i]`` (``(S, 2)``) lies in a known obstacle: S checks."""
    bs = view.boxes
    x, y = p[:, :1], p[:, 1:]
    inside = (bs.lox <= x) & (x <= bs.hix) & (bs.loy <= y) & (y <= bs.hiy)
    return jnp.any(inside, axis=-1)


def segments_gap(view: View, a: chex.Array, b: chex.Array) -> chex.Array:
    """``(S,)`` distance from each segment to the nearest known obstacle, for segments known
    to be free (:func:`jaxplan.collision.segment_gap_set`): S gap queries of the whole known
    set (``Counters.gap``, priced by :data:`jaxplan.cost.GAP_UNITS`). With loop kernels on it
    is kept out of them (:func:`jaxplan.compile_options.outside_loop_kernels`): their fused
    multiply-adds would round it differently."""
    gap = jax.vmap(collision.segment_gap_set, in_axes=(0, 0, None))(a, b, view.boxes)
    return compile_options.for_loop_kernels(compile_options.outside_loop_kernels,
                                            lambda x: x)(gap)


def box_of(view: View, index: chex.Array) -> chex.Array:
    """``(4,)`` the known obstacle ``index`` as ``(x_lo, y_lo, x_hi, y_hi)`` (not a check)."""
    bs = view.boxes
    return jnp.stack([bs.lox[index], bs.loy[index], bs.hix[index], bs.hiy[index]])
