"""Decomposition of obstacle shapes into axis-aligned boxes ``[xmin, ymin, xmax, ymax]``.

Every decomposition here gives two guarantees for a tolerance ``tol >= 0``:

* **cover**: every point of the shape (inside the clip rectangle) lies in the union of the
  boxes, so a collision check against the boxes never misses the shape;
* **bounded overshoot**: every point of every box lies within Euclidean distance ``tol`` of
  the shape, so the boxes never block more than a ``tol``-wide rim around it.

With ``tol = 0`` (boxes, rectilinear polygons, bitmaps) the union equals the shape exactly.

The machinery is a *chain* sweep. A shape is cut by horizontal lines into pieces whose left
and right boundaries are linear in ``y`` (trapezoids for polygons, pixel-row runs for
bitmaps); pieces of consecutive slabs that connect are linked into chains, a chain being a
vertical stack of pieces with boundaries ``l(y) <= x <= r(y)``. Each chain is then covered
bottom-up by boxes, each box ``[min l, max r] x [y0, y1]`` grown upward as far as an exact
overshoot certificate allows (galloping over the chain's breakpoints, then bisection). The
same sweep runs on the transposed shape, and the orientation with fewer boxes wins; last,
boxes whose union is exactly a rectangle are merged.

A chain segment is the tuple ``(ylo, yhi, l(ylo), l(yhi), r(ylo), r(yhi))``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

Bounds = tuple[float, float, float, float]
Seg = tuple[float, float, float, float, float, float]
Chain = list[Seg]
# A slab: (ylo, yhi, pieces), each piece (key, l(ylo), l(yhi), r(ylo), r(yhi)), sorted by x.
Piece = tuple[Any, float, float, float, float]
Slab = tuple[float, float, list[Piece]]

MAX_BOXES = 20_000
"""Default limit on the boxes of one shape (a tolerance far too small for the shape)."""


# --------------------------------------------------------------------------- generic parts


def empty_boxes() -> np.ndarray:
    """A ``(0, 4)`` float64 array."""
    return np.zeros((0, 4), dtype=np.float64)


def swap_xy(boxes: np.ndarray) -> np.ndarray:
    """``(B, 4)`` boxes of the transposed plane ``(y, x)`` back to ``(x, y)``: ``(B, 4)``."""
    return np.asarray(boxes, dtype=np.float64).reshape(-1, 4)[:, [1, 0, 3, 2]]


def clip_boxes(boxes: np.ndarray, bounds: Bounds | None) -> np.ndarray:
    """Intersect ``(B, 4)`` boxes with ``bounds``; boxes left without area are dropped."""
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    if bounds is None:
        return b
    lo = np.maximum(b[:, :2], np.array(bounds[:2], dtype=np.float64))
    hi = np.minimum(b[:, 2:], np.array(bounds[2:], dtype=np.float64))
    keep = np.all(hi > lo, axis=1)
    return np.concatenate([lo, hi], axis=1)[keep]


def merge_exact(boxes: np.ndarray) -> np.ndarray:
    """Merge boxes whose union is exactly a rectangle, until no pair is left.

    Two boxes merge when they have the same x-extent and touching or overlapping y-ranges,
    or the same y-extent and touching or overlapping x-ranges. ``(B, 4)`` -> ``(B', 4)``,
    ``B' <= B``, same union.
    """
    bs = [tuple(float(v) for v in row) for row in np.asarray(boxes, dtype=np.float64)]
    while True:
        n = len(bs)
        for lo_i, hi_i, k0, k1 in ((1, 3, 0, 2), (0, 2, 1, 3)):
            groups: dict[tuple[float, float], list[tuple[float, ...]]] = {}
            for b in bs:
                groups.setdefault((b[k0], b[k1]), []).append(b)
            merged: list[tuple[float, ...]] = []
            for group in groups.values():
                group.sort(key=lambda b, i=lo_i: b[i])
                cur = list(group[0])
                for b in group[1:]:
                    if b[lo_i] <= cur[hi_i]:
                        cur[hi_i] = max(cur[hi_i], b[hi_i])
                    else:
                        merged.append(tuple(cur))
                        cur = list(b)
                merged.append(tuple(cur))
            bs = merged
        if len(bs) == n:
            break
    return np.array(bs, dtype=np.float64).reshape(-1, 4)


def _lerp(y0: float, y1: float, v0: float, v1: float, y: float) -> float:
    """Linear interpolation on ``[y0, y1]``, exact at the two ends."""
    if y == y0:
        return v0
    if y == y1:
        return v1
    return v0 + (v1 - v0) * (y - y0) / (y1 - y0)


def _point_segment_distance(p: tuple[float, float], a: tuple[float, float],
                            b: tuple[float, float]) -> float:
    """Euclidean distance from point ``p`` to the closed segment ``a``-``b`` (``(x, y)``)."""
    (px, py), (ax, ay), (bx, by) = p, a, b
    dx, dy = bx - ax, by - ay
    l2 = dx * dx + dy * dy
    t = 0.0 if l2 == 0.0 else min(1.0, max(0.0, ((px - ax) * dx + (py - ay) * dy) / l2))
    return math.hypot(px - (ax + t * dx), py - (ay + t * dy))


def link_chains(slabs: Sequence[Slab]) -> list[Chain]:
    """Link the pieces of consecutive slabs into chains.

    A piece continues the chain of a piece in the slab just below when both have the same
    key (same boundary edges: the segments merge) or, failing that, when the top interval
    of the lower piece and the bottom interval of the upper one overlap (largest overlaps
    first, each piece linked at most once above and once below).
    """
    chains: list[list[list[float]]] = []
    prev: list[tuple[Any, int, float, float]] = []  # key, chain id, top l, top r
    prev_top: float | None = None
    for ylo, yhi, pieces in slabs:
        if prev_top is None or ylo != prev_top:
            prev = []
        by_key = {p[0]: i for i, p in enumerate(prev)}
        used: set[int] = set()
        owner: list[int | None] = [None] * len(pieces)
        for j, (key, _, lhi, _, rhi) in enumerate(pieces):
            i = by_key.get(key)
            if i is not None and i not in used:
                seg = chains[prev[i][1]][-1]
                seg[1], seg[3], seg[5] = yhi, lhi, rhi
                used.add(i)
                owner[j] = prev[i][1]
        free_a = [i for i in range(len(prev)) if i not in used]
        free_b = [j for j in range(len(pieces)) if owner[j] is None]
        pairs = []
        ia = ib = 0
        while ia < len(free_a) and ib < len(free_b):
            _, _, al, ar = prev[free_a[ia]]
            _, bl, _, br, _ = pieces[free_b[ib]]
            overlap = min(ar, br) - max(al, bl)
            if overlap > 0:
                pairs.append((-overlap, free_a[ia], free_b[ib]))
            if ar < br:
                ia += 1
            else:
                ib += 1
        for _, i, j in sorted(pairs):
            if i in used or owner[j] is not None:
                continue
            _, llo, lhi, rlo, rhi = pieces[j]
            chains[prev[i][1]].append([ylo, yhi, llo, lhi, rlo, rhi])
            used.add(i)
            owner[j] = prev[i][1]
        for j, (_, llo, lhi, rlo, rhi) in enumerate(pieces):
            if owner[j] is None:
                owner[j] = len(chains)
                chains.append([[ylo, yhi, llo, lhi, rlo, rhi]])
        prev = [(p[0], owner[j], p[2], p[4]) for j, p in enumerate(pieces)]  # type: ignore[misc]
        prev_top = yhi
    return [[tuple(s) for s in c] for c in chains]  # type: ignore[misc]


def clip_chain(chain: Chain, ylo: float, yhi: float) -> Chain:
    """The part of ``chain`` with ``ylo <= y <= yhi`` (possibly empty)."""
    out: Chain = []
    for s in chain:
        a, b = max(s[0], ylo), min(s[1], yhi)
        if b > a:
            out.append((a, b, _lerp(s[0], s[1], s[2], s[3], a), _lerp(s[0], s[1], s[2], s[3], b),
                        _lerp(s[0], s[1], s[4], s[5], a), _lerp(s[0], s[1], s[4], s[5], b)))
    return out


def strip_box(chain: Chain, i: int, y0: float, y1: float, tol: float) -> tuple[bool, float, float]:
    """Cover ``chain`` over ``[y0, y1]`` (starting the scan at segment ``i``) by one box.

    Returns ``(ok, a, b)``: the box is ``[a, b] x [y0, y1]`` with ``a = min l``,
    ``b = max r`` over the strip, and ``ok`` certifies that every point of the box is within
    ``tol`` of the chain's region. The certificate is exact per sub-strip: where ``l`` is
    linear on ``[ys, ye]`` the uncovered part ``a <= x < l(y)`` is a convex quadrilateral
    whose distance to the boundary segment is largest at the corners ``(a, ys)``,
    ``(a, ye)`` (likewise on the right).
    """
    subs = []
    a, b = math.inf, -math.inf
    for k in range(i, len(chain)):
        s = chain[k]
        if s[0] >= y1:
            break
        ys, ye = max(s[0], y0), min(s[1], y1)
        if ye <= ys:
            continue
        ls, le = _lerp(s[0], s[1], s[2], s[3], ys), _lerp(s[0], s[1], s[2], s[3], ye)
        rs, re = _lerp(s[0], s[1], s[4], s[5], ys), _lerp(s[0], s[1], s[4], s[5], ye)
        subs.append((ys, ye, ls, le, rs, re))
        a, b = min(a, ls, le), max(b, rs, re)
    for ys, ye, ls, le, rs, re in subs:
        corners = ((a, ys, ls, ls, le), (a, ye, le, ls, le),
                   (b, ys, rs, rs, re), (b, ye, re, rs, re))
        for px, py, on_boundary, x0, x1 in corners:
            if px != on_boundary and _point_segment_distance((px, py), (x0, ys), (x1, ye)) > tol:
                return False, a, b
    return True, a, b


def _bisect(ok: Callable[[float], bool], y0: float, lo: float, hi: float) -> float:
    """A ``y`` in ``[lo, hi)`` with ``ok(y)``, given ``ok(lo)`` (or ``lo == y0``) and not
    ``ok(hi)``, within ``1e-5 (hi - y0)`` of the largest such ``y``."""
    eps = 1e-5 * (hi - y0)
    while hi - lo > eps:
        mid = 0.5 * (lo + hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo


def _grow(ok: Callable[[float], bool], y0: float, hi: float, guess: float) -> float:
    """The largest ``y1`` in ``(y0, hi]`` with ``ok(y1)`` (monotone), starting from a guess:
    gallop up or down from ``guess``, then bisect."""
    if ok(hi):
        return hi
    lo, guess = y0, min(guess, hi)
    while guess < hi and ok(guess):
        lo, guess = guess, min(hi, y0 + 2.0 * (guess - y0))
    return _bisect(ok, y0, lo, guess)


def _single_segment_height(seg: Seg, tol: float) -> float:
    """Tallest strip inside one linear segment whose overshoot is ``<= tol``: a boundary of
    slope ``s = dx/dy`` leaves a right triangle whose far corner is ``h |s| / sqrt(1 + s^2)``
    from the boundary."""
    h = math.inf
    for dx in (seg[3] - seg[2], seg[5] - seg[4]):
        if dx != 0.0:
            s = abs(dx) / (seg[1] - seg[0])
            h = min(h, tol * math.sqrt(1.0 + s * s) / s)
    return h


def _analytic_top(ok: Callable[[float], bool], y0: float, seg: Seg, tol: float) -> float:
    """Top of the tallest certified strip from ``y0`` inside the single segment ``seg``."""
    h = _single_segment_height(seg, tol)
    for k in range(4):  # guard against rounding in the certificate
        y1 = y0 + h * (1.0 - 1e-12 * 10**k)
        if y0 < y1 < seg[1] and ok(y1):
            return y1
    return _bisect(ok, y0, y0, seg[1])


def chain_boxes(chain: Chain, tol: float, limit: int = MAX_BOXES) -> list[tuple[float, ...]]:
    """Greedy bottom-up cover of one chain by boxes ``(xmin, ymin, xmax, ymax)``.

    Each box starts where the previous one ended and is grown upward as far as
    :func:`strip_box` certifies an overshoot ``<= tol``: first galloping over the chain's
    segment ends, then bisecting inside the first segment that fails.
    """
    out: list[tuple[float, ...]] = []
    n = len(chain)
    if n == 0:
        return out
    if tol == 0:  # exact: only constant pieces, one box each (merge_exact joins equal ones)
        if any(s[2] != s[3] or s[4] != s[5] for s in chain):
            raise ValueError("tolerance 0 needs a shape with axis-aligned edges")
        if n > limit:
            raise ValueError(f"needs more than {limit} boxes")
        return [(s[2], s[0], s[4], s[1]) for s in chain]
    y0, y_end = chain[0][0], chain[-1][1]
    i = 0
    while y0 < y_end:
        while chain[i][1] <= y0:
            i += 1

        def ok(y1: float, i: int = i, y0: float = y0) -> bool:
            return strip_box(chain, i, y0, y1, tol)[0]

        good, bad, step = i - 1, n, 1
        while good < n - 1:
            j = min(good + step, n - 1)
            if ok(chain[j][1]):
                good, step = j, step * 2
            else:
                bad = j
                break
        while bad - good > 1:
            mid = (good + bad) // 2
            if ok(chain[mid][1]):
                good = mid
            else:
                bad = mid
        if good == n - 1:
            y1 = y_end
        else:
            f = chain[good + 1]
            lo = y0 if good < i else chain[good][1]
            if f[2] == f[3] and f[4] == f[5]:
                y1 = lo  # a constant piece's overshoot jumps right at its start
            elif good < i:  # the strip lies inside one linear segment: analytic height
                y1 = _analytic_top(ok, y0, f, tol)
            else:
                y1 = _bisect(ok, y0, lo, f[1])
        if y1 <= y0:
            raise ValueError(f"tolerance {tol:g} is too small to cover the shape with boxes")
        _, a, b = strip_box(chain, i, y0, y1, tol)
        out.append((a, y0, b, y1))
        if len(out) > limit:
            raise ValueError(f"needs more than {limit} boxes at tolerance {tol:g}"
                             " (raise the tolerance)")
        y0 = y1
    return out


def chains_to_boxes(chains: Sequence[Chain], tol: float, bounds: Bounds | None,
                    limit: int = MAX_BOXES) -> np.ndarray:
    """Boxes ``(B, 4)`` covering all ``chains`` (clipped to ``bounds``), before merging."""
    if bounds is not None:
        chains = [clip_chain(c, bounds[1], bounds[3]) for c in chains]
    boxes: list[tuple[float, ...]] = []
    for c in chains:
        boxes.extend(chain_boxes(c, tol, limit - len(boxes)))
    return clip_boxes(np.array(boxes, dtype=np.float64).reshape(-1, 4), bounds)


def _fewest(make: Callable[[bool], np.ndarray]) -> np.ndarray:
    """Run a decomposition in both orientations (``make(transposed)``), keep the fewer boxes."""
    direct = merge_exact(make(False))
    other = merge_exact(swap_xy(make(True)))
    return other if len(other) < len(direct) else direct


def _swap_bounds(bounds: Bounds | None) -> Bounds | None:
    return None if bounds is None else (bounds[1], bounds[0], bounds[3], bounds[2])


# --------------------------------------------------------------------------- boxes


def decompose_box(lo: Sequence[float], hi: Sequence[float],
                  bounds: Bounds | None = None) -> np.ndarray:
    """One box ``[lo, hi]`` clipped to ``bounds``: ``(1, 4)``, or ``(0, 4)`` if outside."""
    return clip_boxes(np.array([[lo[0], lo[1], hi[0], hi[1]]], dtype=np.float64), bounds)


def box_overlaps(lo: Sequence[float], hi: Sequence[float], bounds: Bounds) -> bool:
    """Whether the box ``[lo, hi]`` and ``bounds`` share a region of positive area."""
    return (min(hi[0], bounds[2]) > max(lo[0], bounds[0])
            and min(hi[1], bounds[3]) > max(lo[1], bounds[1]))


# --------------------------------------------------------------------------- polygons


def polygon_area(points: np.ndarray) -> float:
    """Signed shoelace area of an ``(N, 2)`` ring (positive when counter-clockwise)."""
    p = np.asarray(points, dtype=np.float64)
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _orient(a, b, c):
    """Twice the signed area of the triangle ``a, b, c`` (each ``(x, y)``)."""
    (ax, ay), (bx, by), (cx, cy) = a, b, c
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


def _first_crossing(p: np.ndarray) -> tuple[int, int] | None:
    """First pair ``(i, j)`` of edges (edge ``i`` runs from ``p[i]`` to ``p[i+1]``) that touch
    although they are not neighbours, or neighbours that fold back onto each other."""
    n = len(p)
    a, b = p, np.roll(p, -1, axis=0)
    for i0 in range(0, n, 256):
        i = np.arange(i0, min(n, i0 + 256))[:, None]
        j = np.arange(n)[None, :]
        ax, ay, bx, by = (v[i] for v in (a[:, 0], a[:, 1], b[:, 0], b[:, 1]))
        cx, cy, dx, dy = (v[j] for v in (a[:, 0], a[:, 1], b[:, 0], b[:, 1]))
        pa, pb, pc, pd = (ax, ay), (bx, by), (cx, cy), (dx, dy)
        o1, o2 = np.sign(_orient(pa, pb, pc)), np.sign(_orient(pa, pb, pd))
        o3, o4 = np.sign(_orient(pc, pd, pa)), np.sign(_orient(pc, pd, pb))

        def on(p, q, r):  # r on the segment p-q, given collinear
            (px, py), (qx, qy), (rx, ry) = p, q, r
            return ((np.minimum(px, qx) <= rx) & (rx <= np.maximum(px, qx))
                    & (np.minimum(py, qy) <= ry) & (ry <= np.maximum(py, qy)))

        touch = (((o1 * o2) < 0) & ((o3 * o4) < 0)
                 | (o1 == 0) & on(pa, pb, pc) | (o2 == 0) & on(pa, pb, pd)
                 | (o3 == 0) & on(pc, pd, pa) | (o4 == 0) & on(pc, pd, pb))
        nxt, prv = (i + 1) % n, (i - 1) % n
        neighbour = (j == nxt) | (j == prv)
        # neighbours share a vertex; they only fold back when collinear and pointing apart
        fold = ((o2 == 0) & (j == nxt)
                & (((bx - ax) * (dx - cx) + (by - ay) * (dy - cy)) < 0))
        bad = np.where(neighbour, fold, touch) & (j != i)
        hits = np.argwhere(bad)
        if len(hits):
            return int(i[hits[0, 0], 0]), int(hits[0, 1])
    return None


def polygon_problem(points: np.ndarray) -> tuple[int | None, str] | None:
    """Why ``(N, 2)`` points do not form a valid simple polygon, or ``None``.

    Returns ``(vertex index or None, problem)``. Checks: at least 3 points, finite,
    no repeated consecutive point, non-zero area, no two edges touching except neighbours
    at their shared vertex.
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2 or len(p) < 3:
        return None, f"needs at least 3 points, got {len(p)}"
    bad = np.flatnonzero(~np.isfinite(p).all(axis=1))
    if len(bad):
        return int(bad[0]), "must be finite"
    same = np.flatnonzero(np.all(p == np.roll(p, 1, axis=0), axis=1))
    if len(same):
        return int(same[0]), "repeats the previous point"
    extent = np.ptp(p, axis=0)  # relative to the bounding box: a long thin sliver is fine
    if abs(polygon_area(p)) <= 1e-12 * float(extent[0]) * float(extent[1]):
        return None, "polygon has zero area"
    hit = _first_crossing(p)
    if hit is not None:
        i, j = hit
        n = len(p)
        return i, (f"edge points[{i}]-points[{(i + 1) % n}] touches edge "
                   f"points[{j}]-points[{(j + 1) % n}] (the polygon must be simple)")
    return None


def drop_closing_point(points: np.ndarray) -> np.ndarray:
    """``(N, 2)`` -> ``(N-1, 2)`` when the ring repeats its first point at the end."""
    p = np.asarray(points, dtype=np.float64)
    return p[:-1] if len(p) > 3 and np.array_equal(p[0], p[-1]) else p


def polygon_slabs(points: np.ndarray) -> list[Slab]:
    """Exact trapezoidal slabs of a simple polygon ``(N, 2)``.

    The polygon is cut at every vertex ``y``; inside a slab the non-horizontal edges that
    span it, sorted by x, pair up (even-odd) into trapezoids keyed by their edge pair.
    """
    p = np.asarray(points, dtype=np.float64)
    q = np.roll(p, -1, axis=0)
    ex0, ey0, ex1, ey1 = (v.tolist() for v in (p[:, 0], p[:, 1], q[:, 0], q[:, 1]))
    lo = np.minimum(p[:, 1], q[:, 1])
    hi = np.maximum(p[:, 1], q[:, 1])
    edges = [e for e in np.argsort(lo, kind="stable").tolist() if ey0[e] != ey1[e]]
    ys = np.unique(p[:, 1]).tolist()

    def x_at(e: int, y: float) -> float:
        return _lerp(ey0[e], ey1[e], ex0[e], ex1[e], y)

    slabs: list[Slab] = []
    active: list[int] = []
    ptr = 0
    for k in range(len(ys) - 1):
        y0, y1 = ys[k], ys[k + 1]
        while ptr < len(edges) and lo[edges[ptr]] <= y0:
            active.append(edges[ptr])
            ptr += 1
        active = [e for e in active if hi[e] > y0]
        ym = 0.5 * (y0 + y1)
        order = sorted(active, key=lambda e: x_at(e, ym))
        if len(order) % 2:
            raise ValueError("polygon is not simple (odd crossing count)")
        pieces = [((el, er), x_at(el, y0), x_at(el, y1), x_at(er, y0), x_at(er, y1))
                  for el, er in zip(order[::2], order[1::2], strict=True)]
        slabs.append((y0, y1, pieces))
    return slabs


def _polygon_box_estimate(p: np.ndarray, tol: float) -> float:
    """About how many boxes a polygon needs: a slanted edge of extents ``dx, dy`` and length
    ``L`` costs ``|dx dy| / (L tol)`` strips (strip height ``tol * L / |dx|``)."""
    d = np.roll(p, -1, axis=0) - p
    length = np.hypot(d[:, 0], d[:, 1])
    slant = np.abs(d[:, 0] * d[:, 1]) / length
    if tol == 0:
        return math.inf if np.any(slant > 0) else float(len(p))
    return float(np.sum(slant) / tol + len(p))


def decompose_polygon(points: Sequence[Sequence[float]] | np.ndarray, tolerance: float,
                      bounds: Bounds | None = None, max_boxes: int = MAX_BOXES) -> np.ndarray:
    """Boxes ``(B, 4)`` covering a simple polygon ``(N, 2)`` (either orientation, convex or not).

    Cover and overshoot ``<= tolerance`` as in the module docstring; ``tolerance = 0`` is
    allowed only for rectilinear polygons (then the union is exact). Raises ``ValueError``
    for an invalid polygon or when more than ``max_boxes`` boxes would be needed.
    """
    p = drop_closing_point(np.asarray(points, dtype=np.float64).reshape(-1, 2))
    problem = polygon_problem(p)
    if problem is not None:
        idx, msg = problem
        raise ValueError(msg if idx is None else f"points[{idx}]: {msg}")
    if tolerance < 0 or not math.isfinite(tolerance):
        raise ValueError(f"tolerance must be finite and >= 0, got {tolerance}")
    est = _polygon_box_estimate(p, tolerance)
    if est == math.inf:
        raise ValueError("a polygon with slanted edges needs tolerance > 0")
    if est > max_boxes:
        raise ValueError(f"needs about {est:.0f} boxes at tolerance {tolerance:g}"
                         f" (limit {max_boxes}; raise the tolerance)")

    def make(transposed: bool) -> np.ndarray:
        q = p[:, ::-1] if transposed else p
        b = _swap_bounds(bounds) if transposed else bounds
        return chains_to_boxes(link_chains(polygon_slabs(q)), tolerance, b, max_boxes)

    return _fewest(make)


def clip_polygon(points: np.ndarray, bounds: Bounds) -> np.ndarray:
    """Sutherland-Hodgman clip of a ring ``(N, 2)`` to a rectangle: ``(M, 2)``.

    For a non-convex polygon the result may contain zero-width bridges along the rectangle's
    sides; its shoelace area is still the exact area of the intersection.
    """
    pts = [tuple(v) for v in np.asarray(points, dtype=np.float64)]
    for axis, value, keep_above in ((0, bounds[0], True), (0, bounds[2], False),
                                    (1, bounds[1], True), (1, bounds[3], False)):
        if not pts:
            break

        def inside(v, axis=axis, value=value, keep_above=keep_above):
            return v[axis] >= value if keep_above else v[axis] <= value

        out = []
        for k in range(len(pts)):
            cur, nxt = pts[k], pts[(k + 1) % len(pts)]
            if inside(cur):
                out.append(cur)
            if inside(cur) != inside(nxt):
                t = (value - cur[axis]) / (nxt[axis] - cur[axis])
                out.append(tuple(cur[m] + t * (nxt[m] - cur[m]) if m != axis else value
                                 for m in range(2)))
        pts = out
    return np.array(pts, dtype=np.float64).reshape(-1, 2)


def polygon_overlaps(points: np.ndarray, bounds: Bounds) -> bool:
    """Whether the polygon ``(N, 2)`` and the rectangle ``bounds`` share positive area."""
    p = np.asarray(points, dtype=np.float64)
    clipped = clip_polygon(p, bounds)
    box_area = (bounds[2] - bounds[0]) * (bounds[3] - bounds[1])
    scale = min(abs(polygon_area(p)), box_area)  # a polygon far larger than the map counts
    return len(clipped) >= 3 and abs(polygon_area(clipped)) > 1e-9 * scale


# --------------------------------------------------------------------------- ellipses


@dataclasses.dataclass(frozen=True)
class Ellipse:
    """A rotated ellipse: centre ``(cx, cy)``, semi-axes ``rx`` (along ``angle``) and ``ry``.

    In centred coordinates ``(dx, dy)`` it is ``A dx^2 + B dx dy + C dy^2 <= 1``.
    """

    cx: float
    cy: float
    rx: float
    ry: float
    angle: float  # radians, counter-clockwise

    @property
    def quadratic(self) -> tuple[float, float, float]:
        c, s = math.cos(self.angle), math.sin(self.angle)
        ix, iy = 1.0 / self.rx**2, 1.0 / self.ry**2
        return c * c * ix + s * s * iy, 2.0 * c * s * (ix - iy), s * s * ix + c * c * iy

    @property
    def half_extents(self) -> tuple[float, float]:
        """Half-width and half-height of the bounding box."""
        c, s = math.cos(self.angle), math.sin(self.angle)
        return (math.hypot(self.rx * c, self.ry * s), math.hypot(self.rx * s, self.ry * c))

    def transposed(self) -> Ellipse:
        """The mirror image in the line ``y = x``."""
        return Ellipse(self.cy, self.cx, self.rx, self.ry, 0.5 * math.pi - self.angle)

    def row(self, dy: float) -> tuple[float, float]:
        """Exact x-interval ``(l, r)`` (centred) of the chord at centred height ``dy``."""
        a, b, c = self.quadratic
        disc = max(0.0, b * b * dy * dy - 4.0 * a * (c * dy * dy - 1.0))
        sq = math.sqrt(disc)
        return (-b * dy - sq) / (2.0 * a), (-b * dy + sq) / (2.0 * a)

    def strip_extent(self, d0: float, d1: float) -> tuple[float, float]:
        """Exact x-extent (centred) of the ellipse inside the strip ``d0 <= dy <= d1``.

        ``l(dy)`` is convex and ``r(dy)`` concave, so the extremes are at the strip's ends
        or at the ellipse's leftmost/rightmost point when that lies inside the strip.
        """
        a, b, c = self.quadratic
        hx, _ = self.half_extents
        dy_left = b * hx / (2.0 * c)
        l0, r0 = self.row(d0)
        l1, r1 = self.row(d1)
        lo = -hx if d0 <= dy_left <= d1 else min(l0, l1)
        hi = hx if d0 <= -dy_left <= d1 else max(r0, r1)
        return lo, hi

    def distance(self, dx: float, dy: float) -> float:
        """Distance from the centred point ``(dx, dy)`` to the ellipse (0 inside).

        Newton's method on Eberly's monotone root function, started below the root so it
        converges monotonically; the returned value is the distance to an actual point of
        the ellipse, so it is never an underestimate.
        """
        c, s = math.cos(self.angle), math.sin(self.angle)
        u, v = abs(dx * c + dy * s), abs(-dx * s + dy * c)
        rx, ry = self.rx, self.ry
        if (u / rx) ** 2 + (v / ry) ** 2 <= 1.0:
            return 0.0
        rx2, ry2 = rx * rx, ry * ry
        t = max(0.0, rx * u - rx2, ry * v - ry2)
        for _ in range(100):
            pu, pv = rx * u / (t + rx2), ry * v / (t + ry2)
            f = pu * pu + pv * pv - 1.0
            if f <= 1e-15:
                break
            df = -2.0 * (pu * pu / (t + rx2) + pv * pv / (t + ry2))
            t_new = t - f / df
            if t_new <= t:
                break
            t = t_new
        eu, ev = rx2 * u / (t + rx2), ry2 * v / (t + ry2)
        scale = math.hypot(eu / rx, ev / ry)
        if scale > 1.0:
            eu, ev = eu / scale, ev / scale
        return math.hypot(u - eu, v - ev)

    def overlaps(self, bounds: Bounds) -> bool:
        """Whether the ellipse and the rectangle ``bounds`` share positive area."""
        _, hy = self.half_extents
        d0, d1 = max(-hy, bounds[1] - self.cy), min(hy, bounds[3] - self.cy)
        if d1 <= d0:
            return False
        lo, hi = self.strip_extent(d0, d1)
        return self.cx + hi > bounds[0] and self.cx + lo < bounds[2]


def ellipse_strip_boxes(e: Ellipse, tol: float, bounds: Bounds | None,
                        limit: int = MAX_BOXES) -> np.ndarray:
    """Greedy horizontal strips covering ``e``: ``(B, 4)``, before merging.

    A strip's box is the exact x-extent of the ellipse in the strip; distance to a convex
    set is convex, so the box's overshoot is the largest distance of its four corners.
    """
    _, hy = e.half_extents
    d_lo, d_hi = -hy, hy
    if bounds is not None:
        d_lo, d_hi = max(d_lo, bounds[1] - e.cy), min(d_hi, bounds[3] - e.cy)

    def box_ok(d0: float, d1: float) -> bool:
        lo, hi = e.strip_extent(d0, d1)
        if bounds is not None:  # only the part inside the bounds is kept (and must be near)
            lo, hi = max(lo, bounds[0] - e.cx), min(hi, bounds[2] - e.cx)
            if hi <= lo:
                return True
        return all(e.distance(x, y) <= tol for x in (lo, hi) for y in (d0, d1))

    out: list[tuple[float, ...]] = []
    y0, height = d_lo, min(tol, d_hi - d_lo)
    while y0 < d_hi:
        y1 = _grow(lambda y, y0=y0: box_ok(y0, y), y0, d_hi, y0 + height)
        if y1 <= y0:
            raise ValueError(f"tolerance {tol:g} is too small to cover the ellipse with boxes")
        lo, hi = e.strip_extent(y0, y1)
        out.append((e.cx + lo, e.cy + y0, e.cx + hi, e.cy + y1))
        height = y1 - y0
        if len(out) > limit:
            raise ValueError(f"needs more than {limit} boxes at tolerance {tol:g}"
                             " (raise the tolerance)")
        y0 = y1
    return clip_boxes(np.array(out, dtype=np.float64).reshape(-1, 4), bounds)


def decompose_ellipse(center: Sequence[float], radii: Sequence[float], angle_deg: float,
                      *, tolerance: float, bounds: Bounds | None = None,
                      max_boxes: int = MAX_BOXES) -> np.ndarray:
    """Boxes ``(B, 4)`` covering an ellipse with overshoot ``<= tolerance`` (which must be > 0).

    ``radii = (rx, ry)`` are the semi-axes, ``rx`` along the direction ``angle_deg``
    (degrees counter-clockwise from +x).
    """
    rx, ry = float(radii[0]), float(radii[1])
    if not (rx > 0 and ry > 0 and math.isfinite(rx) and math.isfinite(ry)):
        raise ValueError(f"radii must be finite and > 0, got {rx}, {ry}")
    if not tolerance > 0:
        raise ValueError("an ellipse needs tolerance > 0 (a curve has no exact box cover)")
    # A quick estimate (the strips' own count is checked too); only the part inside the
    # bounds is covered, so an ellipse far larger than the map is estimated by the map.
    span = rx + ry if bounds is None else min(rx + ry, bounds[2] - bounds[0] + bounds[3]
                                              - bounds[1])
    est = 2.0 * span / tolerance
    if est > max_boxes:
        raise ValueError(f"needs about {est:.0f} boxes at tolerance {tolerance:g}"
                         f" (limit {max_boxes}; raise the tolerance)")
    e = Ellipse(float(center[0]), float(center[1]), rx, ry, math.radians(angle_deg))

    def make(transposed: bool) -> np.ndarray:
        if transposed:
            return ellipse_strip_boxes(e.transposed(), tolerance, _swap_bounds(bounds), max_boxes)
        return ellipse_strip_boxes(e, tolerance, bounds, max_boxes)

    return _fewest(make)
