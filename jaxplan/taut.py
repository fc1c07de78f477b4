"""Pulling a path taut in its homotopy class: every bend at an obstacle corner.

The shortest path homotopic to a given one bends only at convex obstacle corners; a shortcut
path (:mod:`jaxplan.shortcut`) bends wherever the RRT put its nodes. One **move** on an
interior vertex ``v`` between ``p`` and ``q`` (the reasoning in docs/planners.md):

* no obstacle corner strictly inside the triangle ``(p, v, q)``: ``v`` is dropped when
  ``p -> q`` checks free;
* else, ``r`` the candidate farthest from ``pq``, the parallel to ``pq`` through ``r`` cuts
  ``pv`` at ``a`` and ``vq`` at ``b``, and ``v`` becomes ``a, c, b`` (``c``: ``r`` pushed off
  its box by ``margin``) when the four segments check free and the path has room; when ``v``
  lies within twice the margin of ``c``'s level, nothing changes (so rounding never makes a
  move out of nothing: a vertex may stay that close to its corner).

That is QuickHull on the obstacles inside the triangle; a path bending only at the corners it
wraps is the fixed point. Moves run in rounds, even interior vertices at once, then odd ones
(each reads only its two neighbours), until a round changes nothing or ``max_rounds`` ran.
Corners are pushed diagonally off their box by ``margin x max(width, height)`` (above the
collision kernel's float32 bound) and kept only inside the map and in no box: a corner on or
inside another box (a concave junction) is never a bend. Every segment the result has that
the input did not was checked free (counted in the checks returned).
"""

from __future__ import annotations

import dataclasses
from functools import partial
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np

from jaxplan import compact, validity
from jaxplan import path as path_ops
from jaxplan.path import Path, as_int32


@dataclasses.dataclass(frozen=True)
class TautConfig:
    """Static configuration of :func:`pull` (hashable)."""

    max_rounds: int = 64  # rounds (both parities) at most
    margin: float = 1e-4  # bends sit this fraction of the map's size off the corner
    # The moves run on the first ``work_capacity`` points (the rest appended unchanged), as
    # jaxplan.shortcut.converge's phases do: a smaller working array is cheaper.
    work_capacity: int = 32
    # Under vmap the lanes are sorted by their candidate corners into groups of this many
    # (jaxplan.compact.by_size; the results do not depend on it).
    lane_group: int = 64

    def __post_init__(self):
        if self.max_rounds < 1 or not 0 < self.margin < 0.01 or self.work_capacity < 3 \
                or self.lane_group < 1:
            raise ValueError("TautConfig: need max_rounds >= 1, 0 < margin < 0.01, "
                             "work_capacity >= 3, lane_group >= 1")


class Corners(NamedTuple):
    """The obstacle corners of a view that a taut path may bend at."""

    real: chex.Array  # (C, 2) the box corners
    bend: chex.Array  # (C, 2) each pushed off its box by the margin
    valid: chex.Array  # (C,) bool: a convex corner of the obstacles, inside the map


def corners(view: validity.View, cfg: TautConfig = TautConfig()) -> Corners:
    """The ``C = 4K`` corners of the view's ``K`` boxes (see the module docstring)."""
    bs = view.boxes
    e = jnp.asarray(cfg.margin, bs.lox.dtype) * jnp.max(view.bounds)
    xs = (bs.lox, bs.lox, bs.hix, bs.hix)
    ys = (bs.loy, bs.hiy, bs.loy, bs.hiy)
    sx, sy = (-1, -1, 1, 1), (-1, 1, -1, 1)
    real = jnp.concatenate([jnp.stack([x, y], -1) for x, y in zip(xs, ys, strict=True)])
    push = jnp.concatenate([jnp.broadcast_to(jnp.asarray([dx, dy], real.dtype), bs.lox.shape + (2,))
                            for dx, dy in zip(sx, sy, strict=True)])
    bend = real + e * push
    inside = jnp.all((bend >= 0) & (bend <= view.bounds), axis=-1)
    valid = inside & ~validity.points_blocked(view, bend)
    return Corners(real, bend, valid)


def _cross(o: chex.Array, a: chex.Array, b: chex.Array) -> chex.Array:
    """z of ``(a - o) x (b - o)`` over the leading axes."""
    return (a[..., 0] - o[..., 0]) * (b[..., 1] - o[..., 1]) - \
        (a[..., 1] - o[..., 1]) * (b[..., 0] - o[..., 0])


class _Move(NamedTuple):
    kind: chex.Array  # () int32: 0 keep, 1 drop, 2 split
    a: chex.Array  # (2,)
    c: chex.Array  # (2,)
    b: chex.Array  # (2,)


def _propose(p, v, q, cs: Corners, near) -> _Move:
    """The move on ``v`` (module docstring) before its checks.

    Corners within ``near`` of ``p`` or ``q`` are theirs (the bends already made there), not
    candidates. A split is made only when its corner lies more than ``near`` closer to ``pq``
    than ``v`` does, so float32 rounding never makes a move out of nothing: a vertex may stay
    within ``near`` of its corner's level.
    """
    hv = _cross(p, q, v)  # 2 x the triangle's signed area; |hv| / |pq|: v's distance to pq
    s = jnp.sign(hv)
    r = cs.real
    inside = (s * _cross(p, q, r) > 0) & (s * _cross(q, v, r) > 0) & (s * _cross(v, p, r) > 0)
    own = (jnp.max(jnp.abs(cs.bend - p), axis=-1) <= near) | \
        (jnp.max(jnp.abs(cs.bend - q), axis=-1) <= near)
    inside = inside & cs.valid & ~own & (s != 0)
    height = jnp.where(inside, s * _cross(p, q, r), -jnp.inf)
    k = jnp.argmax(height)
    any_in = inside[k]
    c = cs.bend[k]
    hc = s * _cross(p, q, c)
    t = jnp.clip(hc / jnp.where(s != 0, jnp.abs(hv), 1.0), 0.0, 1.0)
    close = jnp.abs(hv) - hc <= near * jnp.hypot(*(q - p))  # v next to the corner's level
    kind = jnp.where(~any_in, 1, jnp.where(close, 0, 2))
    return _Move(as_int32(kind), p + t * (v - p), c, q + t * (v - q))


def _round(path: Path, view: validity.View, cs: Corners, parity: int, cfg: TautConfig
           ) -> tuple[Path, chex.Array, chex.Array]:
    """One half-round on the interior vertices of ``parity`` (static): ``(path, checks,
    changed)``. Only those ``M ~ P / 2`` vertices are proposed and checked."""
    pts, n = path.points, path.length
    cap = pts.shape[0]
    sel = np.arange(2 - parity, cap - 1, 2)  # 2, 4, ... or 1, 3, ...: never an end
    p, v, q = pts[sel - 1], pts[sel], pts[sel + 1]
    mine = jnp.asarray(sel) < n - 1
    near = 2 * cfg.margin * jnp.max(view.bounds)
    mv = jax.vmap(lambda p, v, q: _propose(p, v, q, cs, near))(p, v, q)
    m = len(sel)
    free = validity.segments_free(view, jnp.concatenate([p, p, mv.a, mv.c, mv.b]),
                                  jnp.concatenate([q, mv.a, mv.c, mv.b, q])).reshape(5, m)
    drop = mine & (mv.kind == 1)
    split = mine & (mv.kind == 2)
    checks = jnp.sum(drop) + 4 * jnp.sum(split)
    drop = drop & free[0]
    split = split & jnp.all(free[1:], axis=0)
    idx = jnp.arange(cap)
    live = idx < n
    # Splits are made in path order while the whole path still fits its capacity.
    split = split & (n - jnp.sum(drop) + 2 * jnp.cumsum(split) <= cap)
    drop_all = jnp.zeros(cap, bool).at[sel].set(drop)
    split_all = jnp.zeros(cap, bool).at[sel].set(split)
    count = live.astype(jnp.int32) - drop_all + 2 * split_all
    start = jnp.cumsum(count) - count
    slot0 = pts.at[sel].set(jnp.where(split[:, None], mv.a, v))
    out = jnp.zeros_like(pts)
    out = out.at[jnp.where(live & ~drop_all, start, cap)].set(slot0, mode="drop")
    at = jnp.where(split, start[sel], cap)
    out = out.at[at + 1].set(mv.c, mode="drop").at[at + 2].set(mv.b, mode="drop")
    length = as_int32(jnp.sum(count))
    out = jnp.where((idx < length)[:, None], out, out[length - 1])
    return Path(out, length), as_int32(checks), jnp.any(drop | split)


def _corner_sizes(k: int) -> tuple[int, ...]:
    """The working sizes of a pull's candidate corners out of ``k``: 128 and 512 below it,
    and ``k``. (Each size is a copy of the pull in the program; sizes of the path too, 8 and
    16 of 32 points, made office queries 1.1x faster again but doubled the compile.)"""
    return tuple(s for s in (128, 512) if s < k) + (k,)


def candidates(cs: Corners, path: Path, view: validity.View) -> chex.Array:
    """``(C,) bool``: the valid corners a pull of ``path`` can bend at, those inside the
    bounding box of its points (padded by 0.1 % of the map's size against rounding).

    Every triangle a move reads has its corners on the path or inside an earlier triangle,
    so all of them lie in the input's convex hull: a corner outside its bounding box is never
    strictly inside one (on the dense 800 map a path's box holds a fraction of the 1,600)."""
    pts = path.points
    live = (jnp.arange(pts.shape[0]) < path.length)[:, None]
    lo = jnp.min(jnp.where(live, pts, jnp.inf), axis=0)
    hi = jnp.max(jnp.where(live, pts, -jnp.inf), axis=0)
    pad = 1e-3 * jnp.max(view.bounds)
    return cs.valid & jnp.all((cs.real >= lo - pad) & (cs.real <= hi + pad), axis=-1)


def pull(path: Path, view: validity.View, cfg: TautConfig = TautConfig()
         ) -> tuple[Path, chex.Array]:
    """``path`` (``(P, 2)`` points, its ends fixed) pulled taut among the view's boxes;
    ``(path, checks)``. Never longer than the input; the capacity is kept.

    The moves read only the :func:`candidates` corners, compacted to the smallest working
    size that holds them (:func:`jaxplan.compact.by_size`; a batch sorts its lanes by their
    count into groups of ``cfg.lane_group``): the result is the one over every corner, for
    less work.
    """
    chex.assert_rank(path.points, 2)
    cs = corners(view, cfg)
    head = path_ops.window(path, cfg.work_capacity)
    cand = candidates(cs, head, view)
    n_cand = jnp.sum(cand.astype(jnp.int32))
    k = cand.shape[0]
    # Old index of each compacted candidate, in corner order (so ties break as over all).
    order = jnp.zeros((k,), jnp.int32).at[jnp.where(cand, jnp.cumsum(cand) - 1, k)].set(
        jnp.arange(k, dtype=jnp.int32), mode="drop")
    return compact.by_size(n_cand, _corner_sizes(k), partial(_pull_at, cfg=cfg),
                           (head, path, order, cand, n_cand), (view, cs),
                           group=cfg.lane_group)


def _pull_at(carry, consts, size: int, *, cfg: TautConfig) -> tuple[Path, chex.Array]:
    """:func:`pull` over the first ``size`` (static) compacted candidate corners."""
    head, path, order, cand, n_cand = carry
    view, cs = consts
    if size < cs.real.shape[0]:
        idx = order[:size]
        cs = Corners(cs.real[idx], cs.bend[idx], cand[idx] & (jnp.arange(size) < n_cand))
    else:
        cs = cs._replace(valid=cand)

    def cond(c):
        _, _, changed, r = c
        return changed & (r < cfg.max_rounds)

    def body(c):
        p, checks, _, r = c
        p, c0, ch0 = _round(p, view, cs, 0, cfg)
        p, c1, ch1 = _round(p, view, cs, 1, cfg)
        return p, checks + c0 + c1, ch0 | ch1, r + 1

    init = (head, as_int32(0), jnp.asarray(True), as_int32(0))
    head, checks, _, _ = jax.lax.while_loop(cond, body, init)
    return path_ops.rejoin(head, path), checks
