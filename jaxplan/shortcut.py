"""Path shortening that converges, in the style of OMPL's ``PathSimplifier::simplify``.

:func:`converge` shortens one fixed-capacity :class:`jaxplan.path.Path` in three phases:

1. **Greedy pass**: the paper's Algorithm 5 (:func:`jaxplan.path.post_process`), once: it
   drops most of a raw RRT path's vertices for ``length - 2`` checks, and makes the result
   never longer than the greedy one (every later change is strictly shorter).
2. **Random shortcuts** (one attempt per loop iteration, alternating):

   * even attempts, OMPL's ``shortcutPath``: a point ``t0 ~ U(0, L)`` along the path (``L``
     its length), a second ``t1 ~ U(max(0, t0 - r L), min(t0 + r L, L))`` (``r =
     range_ratio``, OMPL's 0.33); each snaps to the path vertex at its segment's end or start
     if it lies within ``snap x L`` of it (OMPL's ``snapToVertex`` 0.005), else it is a new
     point on the segment. The sub-path between the two points is replaced by the straight
     segment joining them;
   * odd attempts, OMPL's ``reduceVertices``: vertices ``p1 ~ U{0..n-1}`` and ``p2`` within
     ``1 + floor(0.5 + n r)`` of it (moved two away when closer than two, as OMPL does); the
     vertices between are dropped.

   An attempt that removes no vertex, would not shorten the path by more than the tolerance
   ``min_gain x`` the greedy pass's length (computed before any check, as OMPL's
   ``findBetterGoal`` does) or would not fit the capacity makes no check. Otherwise the
   shortcut segment is checked (1 check), then, where an end is a new point on a segment, the
   piece of that segment kept (1 check each, in path order, stopping at the first that fails):
   every segment of the result is checked free through :mod:`jaxplan.validity`, none is assumed
   free because it lies on a free one. The phase ends after ``patience`` consecutive attempts
   without a change (OMPL's ``maxEmptySteps``; its ``simplify`` loops "until no gain") or when
   the next attempt could overrun ``max_checks``.
3. **Final vertex pass**: for ``i = 0, 1, ...``, the farthest vertex ``j >= i + 2`` (scanned
   from the goal down, 1 check each) whose segment from ``i`` is free and shortens the path by
   more than the tolerance; the vertices between are dropped. Vertices are only ever
   removed in this pass, so when it completes **no two non-adjacent vertices of the result can
   be joined by a free segment that shortens it by more than the tolerance** (the
   convergence property tested in ``tests/test_shortcut.py``). It stops early, the property
   then not guaranteed, if the budget runs out.

Guarantees (``tests/test_shortcut.py``): the result is never longer than the greedy pass's
(so never longer than the input), its end points are the input's, every segment it has that
the input did not was checked free, and the checks returned (all phases) never exceed
``max_checks`` once the greedy pass (at most ``length - 2`` checks) is paid.

What is not OMPL's: ``collapseCloseVertices`` (a deterministic closest-pair variant of
vertex reduction, covered here by the final pass) and the B-spline smoothing and
``checkAndRepair`` of its metric-space branch are left out; OMPL accepts any free shortcut
(the triangle inequality makes it no longer), this accepts only strictly shorter ones, so
that float rounding can never lengthen a path and the loop cannot cycle.

Everything is a pure function of one path (vmap at the edge); attempt ``n`` draws from
``fold_in(key, n)`` (:mod:`jaxplan.fastrng`, bit-identical to ``jax.random``).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp

from jaxplan import fastrng, taut, validity
from jaxplan import path as path_ops
from jaxplan.collision.distance import safe_norm
from jaxplan.path import Path, as_int32

MODES = ("greedy", "converge", "taut")
# Callers that draw their RRT's iterations from ``fold_in(key, i)`` give the shortcutter
# ``fold_in(key, KEY_TAG)``: no RRT runs 2**32 - 1 iterations.
KEY_TAG = 0xFFFFFFFF


@dataclasses.dataclass(frozen=True)
class ShortcutConfig:
    """Static configuration of :func:`converge` (hashable)."""

    max_checks: int = 1024  # collision checks after the greedy pass (budget of phases 2-3)
    patience: int = 64  # consecutive attempts without a change that end phase 2
    range_ratio: float = 0.33  # OMPL's rangeRatio (shortcutPath and reduceVertices)
    snap: float = 0.005  # OMPL's snapToVertex, a fraction of the path's length
    # A change must shorten the path by more than min_gain x the greedy pass's length. Chosen
    # on 64 random queries per map, seed 1000 (disjoint from the benchmark's seed 0), patience
    # 64, length / shortest median, mean, shortcut checks: office 1e-5 -> 1.023, 1.098, 167;
    # 1e-3 -> 1.021, 1.096, 125; map 800 1e-5 -> 1.121, 1.300, 281; 1e-3 -> 1.136, 1.298, 164
    # (patience 32 at 1e-3: office 1.031, 1.113, 83; 800 1.151, 1.323, 101).
    min_gain: float = 1e-3
    # Phases 2-3 run on the first ``work_capacity`` points of the greedy pass's result (its
    # end point fixed; the rest appended unchanged): a smaller working array is cheaper.
    work_capacity: int = 32

    def __post_init__(self):
        if self.max_checks < 0 or self.patience < 1 or self.work_capacity < 3:
            raise ValueError("ShortcutConfig: need max_checks >= 0, patience >= 1, "
                             "work_capacity >= 3")
        if not (0 < self.range_ratio <= 1 and 0 <= self.snap < 0.5 and self.min_gain >= 0):
            raise ValueError("ShortcutConfig: need 0 < range_ratio <= 1, 0 <= snap < 0.5, "
                             "min_gain >= 0")


class _Loc(NamedTuple):
    """A point on the path: vertex ``v`` (``after = v + 1, before = v - 1``, not ``inner``) or
    a new point inside segment ``s`` (``after = s + 1, before = s``, ``inner``)."""

    after: chex.Array  # () int32 first vertex after the point
    before: chex.Array  # () int32 last vertex before it
    inner: chex.Array  # () bool: a new point, not a vertex
    point: chex.Array  # (2,)


def _vertex(path: Path, v) -> _Loc:
    v = as_int32(v)
    return _Loc(v + 1, v - 1, jnp.zeros((), bool), path.points[v])


def cumulative(path: Path) -> chex.Array:
    """``(P,)`` length of the path from ``points[0]`` to each vertex (padding: the total)."""
    a, b, valid = path_ops.segment_ends(path)
    seg = jnp.where(valid, safe_norm(b - a), 0.0)
    p = path.points.shape[0]
    tri = jnp.arange(p)[:, None] > jnp.arange(p - 1)[None, :]  # (P, P-1): cheaper than cumsum
    return jnp.sum(jnp.where(tri, seg[None, :], 0.0), axis=1)


def _locate(path: Path, cum: chex.Array, t: chex.Array, thr: chex.Array) -> _Loc:
    """The points at arc lengths ``t (n,)``, each snapped to a vertex within ``thr`` (OMPL's
    rule); fields with a leading axis ``n``. Rows are picked by one-hot sums, not gathers
    (faster to compile under ``vmap``)."""
    p = path.points.shape[0]
    rows = jnp.arange(p)
    below = (cum[None, :] < t[:, None]) & (rows < path.length)[None, :]
    nxt = jnp.minimum(jnp.sum(below, axis=1), path.length - 1).astype(jnp.int32)
    prv = jnp.maximum(nxt - 1, 0)
    at_n, at_p = rows[None, :] == nxt[:, None], rows[None, :] == prv[:, None]  # (n, P)
    c_n, c_p = jnp.sum(jnp.where(at_n, cum, 0.0), 1), jnp.sum(jnp.where(at_p, cum, 0.0), 1)
    x_n = jnp.sum(jnp.where(at_n[..., None], path.points, 0.0), 1)  # (n, 2)
    x_p = jnp.sum(jnp.where(at_p[..., None], path.points, 0.0), 1)
    snap_next = (nxt == 0) | (c_n - t < thr)
    snap_prev = ~snap_next & (t - c_p < thr)
    seg = jnp.maximum(c_n - c_p, jnp.finfo(cum.dtype).tiny)
    frac = jnp.clip((t - c_p) / seg, 0.0, 1.0)[:, None]
    inner = ~snap_next & ~snap_prev
    v = jnp.where(snap_next, nxt, prv)
    point = jnp.where(inner[:, None], x_p + frac * (x_n - x_p),
                      jnp.where(snap_next[:, None], x_n, x_p))
    return _Loc(jnp.where(inner, nxt, v + 1), jnp.where(inner, prv, v - 1), inner, point)


def splice(path: Path, a, new: chex.Array, k, b) -> Path:
    """``points[:a+1] + new[:k] + points[b:length]`` (``new (2, 2)``, ``k`` in 0..2).

    The caller ensures ``0 <= a < b <= length - 1`` and that the result fits the capacity.
    """
    p = path.points.shape[0]
    chex.assert_shape(new, (2, 2))
    a, k, b = as_int32(a), as_int32(k), as_int32(b)
    length = a + 1 + k + path.length - b
    j = jnp.minimum(jnp.arange(p), length - 1)
    src = jnp.where(j <= a, j, jnp.where(j <= a + k, p + j - a - 1, j - a - 1 - k + b))
    pool = jnp.concatenate([path.points, new.astype(path.points.dtype)], axis=0)
    return Path(jnp.take(pool, jnp.clip(src, 0, p + 1), axis=0), length)


def _attempt(path: Path, view: validity.View, l0: _Loc, l1: _Loc, tol
             ) -> tuple[Path, chex.Array, chex.Array]:
    """Replace the sub-path between ``l0`` and ``l1`` (either order) by a segment, if it
    removes a vertex, fits, shortens the path by more than ``tol`` (absolute) and every
    new segment is checked free. ``(path, accepted, checks)``."""
    p = path.points.shape[0]
    swap = (l0.after > l1.after) | ((l0.after == l1.after) & (l0.before > l1.before))
    l0, l1 = jax.tree.map(lambda x, y: jnp.where(swap, y, x), l0, l1), \
        jax.tree.map(lambda x, y: jnp.where(swap, x, y), l0, l1)
    a, b = l0.after - 1, l1.before + 1  # last vertex kept before, first kept after
    k = l0.inner.astype(jnp.int32) + l1.inner.astype(jnp.int32)
    new = jnp.where(l0.inner, jnp.stack([l0.point, l1.point]), jnp.stack([l1.point, l1.point]))
    possible = (l0.after <= l1.before) & (a >= 0) & (b <= path.length - 1)
    possible &= a + 1 + k + path.length - b <= p
    cand = splice(path, jnp.clip(a, 0, p - 1), new, k, jnp.clip(b, 0, p - 1))
    possible &= path_ops.path_cost(cand) < path_ops.path_cost(path) - tol
    free = validity.segments_free(
        view, jnp.stack([l0.point, path.points[jnp.clip(a, 0, p - 1)], l1.point]),
        jnp.stack([l1.point, l0.point, path.points[jnp.clip(b, 0, p - 1)]]))
    ok0 = free[0] & (free[1] | ~l0.inner)
    accepted = possible & ok0 & (free[2] | ~l1.inner)
    i0, i1, f0, k0 = (x.astype(jnp.int32) for x in (l0.inner, l1.inner, free[0], ok0))
    checks = 1 + f0 * (i0 + k0 * i1)
    out = jax.tree.map(lambda x, y: jnp.where(accepted, x, y), cand, path)
    return out, accepted, jnp.where(possible, checks, 0).astype(jnp.int32)


def _random_locs(path: Path, key: chex.Array, n, cfg: ShortcutConfig
                 ) -> tuple[_Loc, _Loc]:
    """Attempt ``n``'s two points: shortcutPath's (even ``n``) or reduceVertices' (odd)."""
    dtype = path.points.dtype
    u = fastrng.uniform(fastrng.fold_in(key, n), (2,), dtype)
    cum = cumulative(path)
    total = cum[-1]
    t0 = u[0] * total
    rd = cfg.range_ratio * total
    lo, hi = jnp.maximum(t0 - rd, 0.0), jnp.minimum(t0 + rd, total)
    seg = _locate(path, cum, jnp.stack([t0, lo + u[1] * (hi - lo)]), cfg.snap * total)
    count = path.length
    top = count - 1
    rng = 1 + jnp.floor(0.5 + count * cfg.range_ratio).astype(jnp.int32)
    p1 = jnp.minimum(jnp.floor(u[0] * count).astype(jnp.int32), top)
    lo2, hi2 = jnp.maximum(p1 - rng, 0), jnp.minimum(top, p1 + rng)
    p2 = jnp.minimum(lo2 + jnp.floor(u[1] * (hi2 - lo2 + 1)).astype(jnp.int32), hi2)
    near = jnp.abs(p1 - p2) < 2
    p2 = jnp.where(near, jnp.where(p1 < top - 1, p1 + 2, jnp.where(p1 > 1, p1 - 2, p1)), p2)
    odd = (as_int32(n) % 2) == 1
    v = jnp.stack([p1, p2])
    vert = _Loc(v + 1, v - 1, jnp.zeros((2,), bool), path.points[v])
    locs = jax.tree.map(lambda x, y: jnp.where(odd, x, y), vert, seg)
    return jax.tree.map(lambda x: x[0], locs), jax.tree.map(lambda x: x[1], locs)


class _State(NamedTuple):
    path: Path
    checks: chex.Array  # () int32 checks of phases 2-3
    final: chex.Array  # () bool: phase 3 (the final vertex pass) has begun
    n: chex.Array  # () int32 attempts made (phase 2) / vertex i (phase 3)
    m: chex.Array  # () int32 failed attempts in a row (phase 2) / vertex j (phase 3)


def _phases(path: Path, view: validity.View, key: chex.Array, tol, cfg: ShortcutConfig
            ) -> tuple[Path, chex.Array]:
    """Phases 2 and 3 as one loop (one attempt per iteration: one compiled attempt)."""
    def random_on(st: _State):
        return ((st.m < cfg.patience) & (st.checks + 3 <= cfg.max_checks)
                & (st.path.length >= 3))

    def final_on(st: _State):
        return (st.n <= st.path.length - 3) & (st.checks + 1 <= cfg.max_checks)

    def enter_final(st: _State) -> _State:
        go = ~st.final & ~random_on(st)
        w = lambda a, b: jnp.where(go, a, b).astype(jnp.int32)  # noqa: E731
        return _State(st.path, st.checks, st.final | go, w(0, st.n),
                      w(st.path.length - 1, st.m))

    def body(st: _State) -> _State:
        r0, r1 = _random_locs(st.path, key, st.n, cfg)
        v0, v1 = _vertex(st.path, st.n), _vertex(st.path, st.m)
        pick = lambda a, b: jax.tree.map(lambda x, y: jnp.where(st.final, x, y), a, b)  # noqa
        pth, ok, c = _attempt(st.path, view, pick(v0, r0), pick(v1, r1), tol)
        # phase 2: count the failures in a row; phase 3: i's farthest shortcut found, or none
        # left to try, moves on to i + 1
        move_on = ok | (st.m <= st.n + 2)
        n = jnp.where(st.final, jnp.where(move_on, st.n + 1, st.n), st.n + 1)
        m = jnp.where(st.final, jnp.where(move_on, pth.length - 1, st.m - 1),
                      jnp.where(ok, 0, st.m + 1))
        return enter_final(_State(pth, st.checks + c, st.final, n, m))

    def cond(st: _State):
        return jnp.where(st.final, final_on(st), True)

    z = as_int32(0)
    st = jax.lax.while_loop(cond, body, enter_final(_State(path, z, jnp.zeros((), bool), z, z)))
    return st.path, st.checks


def converge(path: Path, view: validity.View, key: chex.Array,
             cfg: ShortcutConfig = ShortcutConfig()) -> tuple[Path, chex.Array]:
    """Shorten ``path`` (capacity ``P``) until no gain or ``cfg.max_checks`` (module doc).

    Returns ``(path, checks)`` like :func:`jaxplan.path.post_process`: the shortened path
    (same capacity) and every check made (greedy pass included). A path of fewer than 3
    points is returned unchanged with no check.
    """
    path_ops.check_path(path)
    if path.points.shape[0] < 3:
        return path, as_int32(0)
    greedy, c_greedy = path_ops.post_process(path, view)
    tol = cfg.min_gain * path_ops.path_cost(greedy)  # one absolute tolerance for phases 2-3
    head = path_ops.window(greedy, cfg.work_capacity)
    head, c = _phases(head, view, key, tol, cfg)
    return path_ops.rejoin(head, greedy), c_greedy + c


def shorten(path: Path, view: validity.View, key: chex.Array, *, mode: str,
            cfg: ShortcutConfig = ShortcutConfig(),
            taut_cfg: taut.TautConfig = taut.TautConfig()) -> tuple[Path, chex.Array]:
    """``mode`` (static): ``"greedy"``, the paper's Algorithm 5 (``key`` unused),
    ``"converge"`` (:func:`converge`), or ``"taut"``: :func:`converge`, then pulled taut in its
    homotopy class (:func:`jaxplan.taut.pull`, ``taut_cfg``). ``(path, checks)``."""
    if mode == "greedy":
        return path_ops.post_process(path, view)
    if mode == "converge":
        return converge(path, view, key, cfg)
    if mode == "taut":
        short, c = converge(path, view, key, cfg)
        pulled, c_taut = taut.pull(short, view, taut_cfg)
        return pulled, c + c_taut
    raise ValueError(f"shorten: mode must be one of {MODES}, got {mode!r}")
