"""EP/N's evaluation and its eight operators (Xiao, Michalewicz, Zhang & Trojanowski 1997), for
one individual at a time: the machinery of :mod:`jaxplan.planners.rrt_epn`.

An individual is a :class:`jaxplan.path.Path` of fixed capacity ``C`` from the robot
(``points[0]``) to the goal (``points[length - 1]``); every node and segment carries its
feasibility (:class:`Evaluation`). Everything here is a pure function of one individual (the
planner vmaps over the population); all geometry goes through :mod:`jaxplan.validity`, and every
function that queries it returns the checks a sequential implementation makes.

Evaluation (the thesis's, after Xiao et al.): a feasible path costs
``w_length * length + w_smooth * turning + w_clear * shortfall``, where ``turning`` is the sum of
the turning angles (radians) at its interior nodes and ``shortfall`` the sum over segments of
``max(0, clearance - d)``, ``d`` a segment's distance to the nearest known obstacle. An
infeasible path ranks by ``INFEASIBLE + mu + eta`` (``mu`` the intersections of the whole path
with obstacles, ``eta`` the mean intersections per infeasible segment), so any feasible path
beats any infeasible one. Charged: one check per segment and one per interior node (feasibility
flags), and one gap query (``Counters.gap``, :data:`jaxplan.cost.GAP_UNITS`) per segment for
the clearance of a feasible path.
"""

from __future__ import annotations

from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp

from jaxplan import validity
from jaxplan.collision.distance import safe_norm
from jaxplan.path import Path, as_int32, delete_point, insert_points, segment_ends

INFEASIBLE = 1e6  # offset of an infeasible path's score: above any feasible path's cost
OPERATORS = ("crossover", "mutate_1", "mutate_2", "insert_delete", "delete", "swap", "smooth",
             "repair")


class Weights(NamedTuple):
    """The feasible-path cost's traced weights."""

    length: chex.Array  # () per world unit of length
    smooth: chex.Array  # () per radian of turning
    clear: chex.Array  # () per world unit of clearance shortfall
    clearance: chex.Array  # () wanted clearance, world units


class Evaluation(NamedTuple):
    score: chex.Array  # () float32, lower is better
    feasible: chex.Array  # () bool
    hits: chex.Array  # (C-1,) int32 obstacles each valid segment crosses (0 past the path)
    blocked: chex.Array  # (C,) bool interior node inside an obstacle
    checks: chex.Array  # () int32 segment and point checks
    gaps: chex.Array  # () int32 gap queries (the clearance of a feasible path)


def turning(path: Path) -> tuple[chex.Array, chex.Array]:
    """``(angles (C,), interior (C,) bool)``: the turning angle (radians, in ``[0, pi]``) at
    each interior node ``1 <= i <= length - 2`` (0 elsewhere)."""
    c = path.points.shape[0]
    i = jnp.arange(c)
    interior = _interior(path)
    prev = path.points[jnp.clip(i - 1, 0, c - 1)]
    nxt = path.points[jnp.clip(i + 1, 0, c - 1)]
    u, v = path.points - prev, nxt - path.points
    cross = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
    dot = u[:, 0] * v[:, 0] + u[:, 1] * v[:, 1]
    angle = jnp.abs(jnp.arctan2(cross, dot))
    return jnp.where(interior, angle, 0.0), interior


def evaluate(path: Path, view: validity.View, w: Weights) -> Evaluation:
    """The individual's feasibility flags and score against the known obstacles."""
    a, b, valid = segment_ends(path)
    hits = jnp.where(valid, validity.segments_hit_counts(view, a, b), 0)
    angles, interior = turning(path)
    blocked = validity.points_blocked(view, path.points) & interior
    feasible = ~jnp.any(hits > 0) & ~jnp.any(blocked)
    seg_len = jnp.where(valid, safe_norm(b - a), 0.0)
    clear = validity.segments_gap(view, a, b)
    shortfall = jnp.sum(jnp.where(valid, jnp.maximum(w.clearance - clear, 0.0), 0.0))
    good = w.length * jnp.sum(seg_len) + w.smooth * jnp.sum(angles) + w.clear * shortfall
    mu = jnp.sum(hits) + jnp.sum(blocked)
    eta = jnp.sum(hits) / jnp.maximum(jnp.sum(hits > 0), 1)
    score = jnp.where(feasible, good, INFEASIBLE + mu + eta).astype(jnp.float32)
    return Evaluation(score, feasible, hits.astype(jnp.int32), blocked,
                      *evaluate_cost(path.length, feasible))


def evaluate_cost(length: chex.Array, feasible: chex.Array) -> tuple[chex.Array, chex.Array]:
    """``(checks, gaps)`` :func:`evaluate` charges a path of ``length`` points: a check per
    segment and per interior node, and a gap query per segment of a feasible path."""
    n_seg = jnp.maximum(length - 1, 0)
    return (as_int32(n_seg + jnp.maximum(length - 2, 0)),
            as_int32(jnp.where(feasible, n_seg, 0)))


# ---------------------------------------------------------------------------------------------
# Operators: ``op(key, parent, evaluation, mate, view, params) -> (child, checks)``. An operator
# that does not apply (too few nodes, a feasible parent for a repair) returns the parent.


def pick(key: chex.Array, mask: chex.Array, logits: chex.Array | None = None) -> chex.Array:
    """``() int32``: a random index where ``mask`` holds (weighted by ``exp(logits)``), -1 if
    none. Gumbel-max over a masked row: no argsort, one pass."""
    g = jax.random.gumbel(key, mask.shape)
    if logits is not None:
        g = g + logits
    i = jnp.argmax(jnp.where(mask, g, -jnp.inf)).astype(jnp.int32)
    return jnp.where(jnp.any(mask), i, -1)


def _interior(path: Path) -> chex.Array:
    i = jnp.arange(path.points.shape[0])
    return (i >= 1) & (i <= path.length - 2)


def _clip(view, p):
    return jnp.clip(p, 0.0, view.bounds.astype(p.dtype))


def _set(path: Path, i, p) -> Path:
    """``points[i] = p`` when ``i >= 0``."""
    rows = jnp.arange(path.points.shape[0]) == i
    return path._replace(points=jnp.where(rows[:, None], p, path.points))


def crossover(key, parent, ev, *, mate, view, prm):
    """Cut both parents at random nodes and join the parent's head to the mate's tail:
    ``parent[:a+1] + mate[b:]`` with ``0 <= a <= len - 2`` and ``1 <= b <= len' - 1``."""
    del ev, view, prm
    c = parent.points.shape[0]
    ka, kb = jax.random.split(key)
    i = jnp.arange(c)
    a = pick(ka, i <= parent.length - 2)
    b = pick(kb, (i >= 1) & (i <= mate.length - 1))
    length = a + 1 + mate.length - b
    ok = (a >= 0) & (b >= 1) & (length <= c)
    j = jnp.minimum(i, length - 1)
    pts = jnp.where((j <= a)[:, None], parent.points[jnp.clip(j, 0, c - 1)],
                    mate.points[jnp.clip(j - a - 1 + b, 0, c - 1)])
    child = Path(pts, as_int32(length))
    return jax.tree.map(lambda x, y: jnp.where(ok, x, y), child, parent), as_int32(0)


def mutate_1(key, parent, ev, *, mate, view, prm):
    """A small Gaussian move (``small_step`` std) of one random interior node."""
    del ev, mate
    ki, kd = jax.random.split(key)
    i = pick(ki, _interior(parent))
    p = parent.points[jnp.maximum(i, 0)] + prm.small_step * jax.random.normal(kd, (2,))
    return _set(parent, i, _clip(view, p)), as_int32(0)


def mutate_2(key, parent, ev, *, mate, view, prm):
    """A large uniform move (within ``large_step`` per axis) of one random interior node."""
    del ev, mate
    ki, kd = jax.random.split(key)
    i = pick(ki, _interior(parent))
    d = jax.random.uniform(kd, (2,), minval=-1.0, maxval=1.0) * prm.large_step
    return _set(parent, i, _clip(view, parent.points[jnp.maximum(i, 0)] + d)), as_int32(0)


def insert_delete(key, parent, ev, *, mate, view, prm):
    """Delete an interior node that lies in an obstacle; else insert a random node (within
    ``vicinity`` of its midpoint per axis) into a random infeasible segment."""
    del mate
    kd, ks, kp = jax.random.split(key, 3)
    gone = delete_point(parent, pick(kd, ev.blocked))
    s = pick(ks, ev.hits > 0)
    mid = 0.5 * (parent.points[jnp.maximum(s, 0)] + parent.points[jnp.maximum(s, 0) + 1])
    q = _clip(view, mid + jax.random.uniform(kp, (2,), minval=-1.0, maxval=1.0) * prm.vicinity)
    grown = insert_points(parent, jnp.where(s >= 0, s, -1), jnp.stack([q, q]), 1)
    return jax.tree.map(lambda x, y: jnp.where(jnp.any(ev.blocked), x, y), gone, grown), as_int32(0)


def delete(key, parent, ev, *, mate, view, prm):
    """Delete a node: a random one from an infeasible path; from a feasible path a random one
    whose neighbours see each other (one check), so the child stays feasible."""
    del mate, prm
    i = pick(key, _interior(parent))
    k = jnp.maximum(i, 1)
    free = validity.segment_free(view, parent.points[k - 1], parent.points[k + 1])
    ok = (i >= 1) & (~ev.feasible | free)
    checks = jnp.where((i >= 1) & ev.feasible, 1, 0)
    return delete_point(parent, jnp.where(ok, i, -1)), as_int32(checks)


def swap(key, parent, ev, *, mate, view, prm):
    """Exchange the coordinates of two adjacent interior nodes."""
    del ev, mate, view, prm
    i = pick(key, _interior(parent) & (jnp.arange(parent.points.shape[0]) <= parent.length - 3))
    k = jnp.maximum(i, 1)
    a, b = parent.points[k], parent.points[k + 1]
    swapped = _set(_set(parent, jnp.where(i >= 1, k, -1), b), jnp.where(i >= 1, k + 1, -1), a)
    return swapped, as_int32(0)


def smooth(key, parent, ev, *, mate, view, prm):
    """Cut a corner: node ``i`` (sharper turns chosen more often, weight = angle) is replaced by
    two nodes on its two segments, at uniform fractions in ``[0.1, 0.5]`` of each from it."""
    del ev, mate, view, prm
    ki, ku = jax.random.split(key)
    angles, interior = turning(parent)
    i = pick(ki, interior & (angles > 1e-3), jnp.log(jnp.maximum(angles, 1e-6)))
    k = jnp.maximum(i, 1)
    u = jax.random.uniform(ku, (2,), minval=0.1, maxval=0.5)
    p = parent.points[k]
    q1 = p + u[0] * (parent.points[k - 1] - p)
    q2 = p + u[1] * (parent.points[k + 1] - p)
    fits = parent.length < parent.points.shape[0]
    cut = insert_points(_set(parent, k, q1), k, jnp.stack([q2, q2]), 1)
    return jax.tree.map(lambda x, y: jnp.where((i >= 1) & fits, x, y), cut, parent), as_int32(0)


def repair(key, parent, ev, *, mate, view, prm):
    """Pull a random infeasible segment around the first obstacle it crosses (one check): a
    node is inserted at the box corner that makes the shortest detour, 1 unit outside it."""
    del mate, prm
    s = pick(key, ev.hits > 0)
    k = jnp.maximum(s, 0)
    a, b = parent.points[k], parent.points[k + 1]
    _, box_i = validity.segment_contact(view, a, b)
    box = validity.box_of(view, jnp.maximum(box_i, 0))
    xs = jnp.stack([box[0] - 1.0, box[2] + 1.0, box[0] - 1.0, box[2] + 1.0])
    ys = jnp.stack([box[1] - 1.0, box[1] - 1.0, box[3] + 1.0, box[3] + 1.0])
    corners = _clip(view, jnp.stack([xs, ys], axis=-1))
    detour = safe_norm(corners - a) + safe_norm(b - corners)
    q = corners[jnp.argmin(detour)]
    ok = (s >= 0) & (box_i >= 0)
    child = insert_points(parent, jnp.where(ok, k, -1), jnp.stack([q, q]), 1)
    return child, as_int32(jnp.where(s >= 0, 1, 0))


BRANCHES = (crossover, mutate_1, mutate_2, insert_delete, delete, swap, smooth, repair)
NEEDS_INFEASIBLE = (False, False, False, True, False, False, False, True)


def apply(op: chex.Array, key, parent: Path, ev: Evaluation, *, mate: Path, view, prm
          ) -> tuple[Path, chex.Array]:
    """Operator ``op`` (index into :data:`OPERATORS`) on ``parent`` (and ``mate``)."""
    def branch(f):
        return lambda a: f(a[0], a[1], a[2], mate=a[3], view=a[4], prm=a[5])

    return jax.lax.switch(op, [branch(f) for f in BRANCHES], (key, parent, ev, mate, view, prm))
