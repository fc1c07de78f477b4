"""A smooth relaxation of the multi-stage planner's local search, differentiable in the vicinity.

The planner (``jaxplan.planners.multistage``, arc fail mode ``"discard"``) repairs a blocked
path by rounds of ``arc`` then ``mutate`` on the first collision. A failed arc and a failed
mutation both leave the path unchanged, so the rounds on one blocked path are independent
attempts until the first success. This module evaluates each attempt with

* reparameterised offsets: the arc's ``dev = v * u[0]`` (axis x iff ``u[1] < 0``), the
  mutation's ``delta = v * w`` (``u, w ~ U(-1, 1)^2`` drawn once: common random numbers);
* soft feasibility: a segment is free with "probability" ``sigmoid(clearance / T)`` (the
  signed distance of :func:`jaxplan.collision.segment_clearance`, temperature ``T``); ``T = 0``
  gives the planner's hard test (clearance > 0, touching is a hit), the unrelaxed objective;
* the expected cost of a problem in seconds: time the blocked robot waits while ticks fail,
  a restart after ``restart_ticks`` failed ticks, plus the detour the repair adds / speed.

Everything here is for one problem, vmapped over attempts and problems; nothing is jitted.
See ``docs/vicinity.md`` for the model and its constants.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from jaxplan import collision
from jaxplan.collision.distance import safe_norm
from jaxplan.tuning.types import CostModel, Noise, RepairSet


def soft_free(clearance: chex.Array, temperature: chex.Array) -> chex.Array:
    """``sigmoid(clearance / T)``; for ``T == 0`` the hard test ``clearance > 0`` (as float)."""
    t = jnp.asarray(temperature, clearance.dtype)
    hot = t > 0
    soft = jax.nn.sigmoid(clearance / jnp.where(hot, t, 1.0))
    return jnp.where(hot, soft, (clearance > 0).astype(clearance.dtype))


def _clear(a: chex.Array, b: chex.Array, boxes: chex.Array, mask: chex.Array) -> chex.Array:
    """Clearances ``(S,)`` of segments ``a[s] -> b[s]`` (``(S, 2)``) to the box set."""
    return jax.vmap(collision.segment_clearance, in_axes=(0, 0, None, None))(a, b, boxes, mask)


def _in_map(p: chex.Array, bounds: chex.Array, temperature) -> chex.Array:
    """Soft version of the operators' "new point inside ``[0, W] x [0, H]``" condition."""
    margin = jnp.min(jnp.minimum(p, bounds - p))
    return soft_free(margin + jnp.asarray(1e-6, p.dtype), temperature)


def _arc_geometry(points: chex.Array, first: chex.Array, u: chex.Array, vicinity: chex.Array):
    """The arc's new points and the 5 segments it tests ``(a (5, 2), b (5, 2), aux)``."""
    p = points.shape[0]
    chex.assert_shape(u, (2,))
    dtype = points.dtype
    dev = vicinity * u[0]
    offset = dev * jnp.where(u[1] < 0, jnp.array([1.0, 0.0], dtype), jnp.array([0.0, 1.0], dtype))
    i = jnp.clip(first, 0, p - 2)
    p1, p2 = points[i], points[i + 1]
    n1, n2 = p1 + offset, p2 + offset
    before, after = points[jnp.maximum(i - 1, 0)], points[jnp.minimum(i + 2, p - 1)]
    return (jnp.stack([p1, n1, n2, before, n2]), jnp.stack([n1, n2, p2, n1, after]),
            (i, p1, p2, n1, n2, before, after))


def _arc_score(f: chex.Array, aux, points, *, length, first, bounds, temperature):
    i, p1, p2, n1, n2, before, after = aux
    free = f[0] * f[1] * f[2]
    inside = _in_map(n1, bounds, temperature) * _in_map(n2, bounds, temperature)
    possible = (first >= 0) & (first <= length - 2) & (length + 2 <= points.shape[0])
    added = safe_norm(n1 - p1) + safe_norm(n2 - n1) + safe_norm(p2 - n2) - safe_norm(p2 - p1)
    # postProcess's first pass over the new corners: before -> n1 (drops p1) and n2 -> after
    # (drops p2), each taken with its soft free probability.
    cut1 = jnp.where(i >= 1, f[3], 0.0) * (safe_norm(n1 - before) - safe_norm(p1 - before)
                                           - safe_norm(n1 - p1))
    cut2 = jnp.where(i + 2 <= length - 1, f[4], 0.0) * (safe_norm(after - n2) - safe_norm(p2 - n2)
                                                        - safe_norm(after - p2))
    return jnp.where(possible, free * inside, 0.0), added + cut1 + cut2


def _mutate_geometry(points: chex.Array, first: chex.Array, w: chex.Array,
                     vicinity: chex.Array):
    """The moved point and the 2 segments the mutation tests ``(a (2, 2), b (2, 2), aux)``."""
    p = points.shape[0]
    chex.assert_shape(w, (2,))
    idx = jnp.where(first == 0, 1, first)
    j = jnp.clip(idx, 1, p - 2)
    prev, old, nxt = points[j - 1], points[j], points[j + 1]
    moved = old + vicinity * w
    return jnp.stack([prev, moved]), jnp.stack([moved, nxt]), (idx, prev, old, nxt, moved)


def _mutate_score(f: chex.Array, aux, length, *, first, bounds, temperature):
    idx, prev, old, nxt, moved = aux
    possible = (first >= 0) & (first <= length - 2) & (idx <= length - 2)
    free = f[0] * f[1] * _in_map(moved, bounds, temperature)
    added = (safe_norm(moved - prev) + safe_norm(nxt - moved) - safe_norm(old - prev)
             - safe_norm(nxt - old))
    return jnp.where(possible, free, 0.0), added


def arc_attempt(points: chex.Array, length: chex.Array, first: chex.Array, *, boxes: chex.Array,
                mask: chex.Array, bounds: chex.Array, u: chex.Array, vicinity: chex.Array,
                temperature: chex.Array) -> tuple[chex.Array, chex.Array]:
    """One relaxed arc (Algorithm 3) on segment ``first`` of ``points (P, 2)``.

    ``u (2,)`` is the attempt's uniform draw, read as in :func:`jaxplan.path.arc`. Returns
    ``(accept, added)``: the soft probability that all three new segments are free and the
    new points are in the map (0 when the capacity cannot take two points), and the length
    the inserted square arc adds (``2 |dev|``) less what postProcess's shortcuts past its two
    corners save (each weighted by its soft free probability).
    """
    a, b, aux = _arc_geometry(points, first, u, vicinity)
    f = soft_free(_clear(a, b, boxes, mask), temperature)
    return _arc_score(f, aux, points, length=length, first=first, bounds=bounds,
                      temperature=temperature)


def mutate_attempt(points: chex.Array, length: chex.Array, first: chex.Array, *, boxes: chex.Array,
                   mask: chex.Array, bounds: chex.Array, w: chex.Array, vicinity: chex.Array,
                   temperature: chex.Array) -> tuple[chex.Array, chex.Array]:
    """One relaxed mutation (Algorithm 4) around segment ``first`` of ``points (P, 2)``.

    The moved point is ``points[first]`` (``points[1]`` when ``first == 0``: the robot does not
    move), by ``vicinity * w`` (``w (2,)``), as in :func:`jaxplan.path.mutate`. Returns
    ``(accept, added)``: the soft probability that both adjacent segments are free and the
    point is in the map (0 when the candidate is the goal), and the change of path length.
    """
    a, b, aux = _mutate_geometry(points, first, w, vicinity)
    f = soft_free(_clear(a, b, boxes, mask), temperature)
    return _mutate_score(f, aux, length, first=first, bounds=bounds, temperature=temperature)


def round_attempt(points, length, first, boxes, mask, bounds, u, w, vicinity, temperature):
    """``(a, la, m, lm)`` of one round: :func:`arc_attempt` and :func:`mutate_attempt` with
    one clearance call for their 7 segments (one copy of the distance kernel to compile)."""
    a1, b1, aux_a = _arc_geometry(points, first, u, vicinity)
    a2, b2, aux_m = _mutate_geometry(points, first, w, vicinity)
    f = soft_free(_clear(jnp.concatenate([a1, a2]), jnp.concatenate([b1, b2]), boxes, mask),
                  temperature)
    a, la = _arc_score(f[:5], aux_a, points, length=length, first=first, bounds=bounds,
                       temperature=temperature)
    m, lm = _mutate_score(f[5:], aux_m, length, first=first, bounds=bounds, temperature=temperature)
    return a, la, m, lm


def repair_survival(points, first, u, w, vicinity, movers, mover_mask, temperature
                    ) -> tuple[chex.Array, chex.Array]:
    """``(survive_arc, survive_mutate)``: the soft probability that the new segments of the
    round's arc (``point1-new1-new2-point2``) and of its mutation (``prev-moved-next``) stay
    free of every mover over every window of ``movers (W, M, 4)`` (``mover_mask (W, M)``),
    i.e. that the repair is not blocked again before the robot has passed it."""
    a1, b1, _ = _arc_geometry(points, first, u, vicinity)
    a2, b2, _ = _mutate_geometry(points, first, w, vicinity)
    a = jnp.concatenate([a1[:3], a2])  # (5, 2): the arc's 3 new segments, the mutation's 2
    b = jnp.concatenate([b1[:3], b2])
    c = jax.vmap(_clear, in_axes=(None, None, 0, 0))(a, b, movers, mover_mask)  # (W, 5)
    f = jnp.prod(soft_free(c, temperature), axis=0)
    return f[0] * f[1] * f[2], f[3] * f[4]


def problem_terms(vicinity: chex.Array, points: chex.Array, length: chex.Array,
                  first: chex.Array, boxes: chex.Array, mask: chex.Array, rounds: chex.Array,
                  bounds: chex.Array, u_arc: chex.Array, u_mut: chex.Array, model: CostModel,
                  restart_ticks: int, movers: chex.Array | None = None,
                  mover_mask: chex.Array | None = None) -> tuple[chex.Array, chex.Array]:
    """``(cost, reblocked)`` of one repair problem; ``u_arc, u_mut (K, 2)``.

    ``cost`` (seconds): round ``k`` succeeds with ``s_k = a_k + (1 - a_k) m_k`` (the arc,
    else the mutation on the unchanged path) and adds ``g_k = a_k La_k + (1 - a_k) m_k Lm_k``;
    a tick runs ``rounds`` rounds and fails with ``q = prod_k (1 - s_k)``, the detour of its
    first success being ``G = sum_k prod_{j<k} (1 - s_j) g_k``. Every tick retries the same
    problem with the same ``q`` (independent rounds), so the repair waits
    ``sum_{t=1}^{R} q^t`` ticks of ``dt``, restarts with probability ``q^R`` at
    ``restart_cost``, and otherwise pays the detour:
    ``cost = dt sum_{t=1}^{R} q^t + q^R restart_cost + sum_{t<R} q^t G / speed``.

    ``reblocked``: the probability that the problem ends in a repair that a mover blocks
    again before the robot has passed it (``movers (W, M, 4)``, :func:`repair_survival`):
    ``(1 - q^R) - sum_{t<R} q^t H`` with ``H = sum_k prod_{j<k} (1 - s_j) (a_k S^a_k +
    (1 - a_k) m_k S^m_k)`` the probability of a tick's first success surviving. 0 without
    movers.
    """
    k = u_arc.shape[0]
    chex.assert_shape([u_arc, u_mut], (k, 2))
    v = jnp.asarray(vicinity, points.dtype)
    a, la, m, lm = jax.vmap(round_attempt, in_axes=(None,) * 6 + (0, 0, None, None))(
        points, length, first, boxes, mask, bounds, u_arc, u_mut, v, model.temperature)
    active = jnp.arange(k) < rounds
    s = jnp.where(active, a + (1.0 - a) * m, 0.0)
    g = jnp.where(active, a * la + (1.0 - a) * m * lm, 0.0)
    survive = jnp.cumprod(1.0 - s)
    before = jnp.concatenate([jnp.ones((1,), s.dtype), survive[:-1]])
    q = survive[-1]
    detour = jnp.sum(before * g)
    powers = [jnp.ones_like(q)]  # q^0 .. q^R by products (q ** 0 has a NaN gradient at 0)
    for _ in range(restart_ticks):
        powers.append(powers[-1] * q)
    waited = sum(powers[1:])
    tries = sum(powers[:-1])
    cost = (model.dt * waited + powers[-1] * model.restart_cost
            + tries * detour / model.speed)
    if movers is None:
        return cost, jnp.zeros_like(cost)
    sa, sm = jax.vmap(repair_survival, in_axes=(None, None, 0, 0, None, None, None, None))(
        points, first, u_arc, u_mut, v, movers, mover_mask, model.temperature)
    kept = jnp.sum(before * jnp.where(active, a * sa + (1.0 - a) * m * sm, 0.0))
    return cost, jnp.clip((1.0 - powers[-1]) - tries * kept, 0.0, 1.0)


def problem_cost(vicinity, points, length, *, first, boxes, mask, rounds, bounds, u_arc, u_mut,
                 model: CostModel, restart_ticks: int) -> chex.Array:
    """The ``cost`` of :func:`problem_terms` (movers frozen)."""
    return problem_terms(vicinity, points, length, first=first, boxes=boxes, mask=mask,
                         rounds=rounds, bounds=bounds, u_arc=u_arc,
                         u_mut=u_mut, model=model, restart_ticks=restart_ticks)[0]


def problem_costs(vicinity: chex.Array, data: RepairSet, noise: Noise, model: CostModel,
                  restart_ticks: int) -> tuple[chex.Array, chex.Array]:
    """``(cost (N,) seconds, reblocked (N,))`` of every problem (:func:`problem_terms`)."""
    n = data.points.shape[0]
    chex.assert_shape([data.length, data.first, data.rounds], (n,))
    chex.assert_rank(noise.arc, 3)
    chex.assert_axis_dimension(noise.arc, 0, n)
    chex.assert_equal_shape([noise.arc, noise.mutate])
    chex.assert_shape(data.mask, data.boxes.shape[:2])
    if data.movers is not None:
        chex.assert_rank(data.movers, 4)
        chex.assert_shape(data.mover_mask, data.movers.shape[:3])
        chex.assert_axis_dimension(data.movers, 0, n)
    if restart_ticks < 1:
        raise ValueError(f"restart_ticks must be >= 1, got {restart_ticks}")
    f = jax.vmap(problem_terms, in_axes=(None, 0, 0, 0, 0, 0, 0, None, 0, 0, None, None, 0, 0))
    return f(vicinity, data.points, data.length, data.first, data.boxes, data.mask, data.rounds,
             data.bounds, noise.arc, noise.mutate, model, restart_ticks, data.movers,
             data.mover_mask)


MIN_KEPT = 1e-3  # numerical floor of 1 - mean(reblocked) (never reached on the harvests)


def objective(vicinity: chex.Array, data: RepairSet, noise: Noise, model: CostModel,
              restart_ticks: int) -> chex.Array:
    """``J(v)``, seconds per blocked path: the mean problem cost, renewed for every repair a
    mover blocks again, ``mean(cost) / (1 - mean(reblocked))`` (a re-blocked repair is a new
    repair problem drawn like the harvested ones). Differentiable. Without movers in ``data``
    it is ``mean(cost)``."""
    cost, reblocked = problem_costs(vicinity, data, noise, model, restart_ticks)
    return jnp.mean(cost) / jnp.maximum(1.0 - jnp.mean(reblocked), MIN_KEPT)


def draw_noise(key: chex.PRNGKey, problems: int, attempts: int, dtype=jnp.float32) -> Noise:
    """Common random numbers for ``problems`` x ``attempts`` rounds (``U(-1, 1)``)."""
    k_arc, k_mut = jax.random.split(key)
    shape = (problems, attempts, 2)
    return Noise(jax.random.uniform(k_arc, shape, dtype, -1.0, 1.0),
                 jax.random.uniform(k_mut, shape, dtype, -1.0, 1.0))
