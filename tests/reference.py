"""Independent reference implementations used by the tests (plain Python / NumPy)."""

from __future__ import annotations

from fractions import Fraction

import numpy as np


def seg_box_exact(p0, p1, box) -> bool:
    """Exact segment-vs-closed-box test in rational arithmetic (parametric clipping)."""
    p0 = [Fraction(float(v)) for v in p0]
    p1 = [Fraction(float(v)) for v in p1]
    lo = [Fraction(float(box[0])), Fraction(float(box[1]))]
    hi = [Fraction(float(box[2])), Fraction(float(box[3]))]
    t0, t1 = Fraction(0), Fraction(1)
    for k in range(2):
        d = p1[k] - p0[k]
        if d == 0:
            if p0[k] < lo[k] or p0[k] > hi[k]:
                return False
            continue
        a, b = (lo[k] - p0[k]) / d, (hi[k] - p0[k]) / d
        if a > b:
            a, b = b, a
        t0, t1 = max(t0, a), min(t1, b)
        if t0 > t1:
            return False
    return True


def first_contact_exact(p0, p1, box) -> Fraction | None:
    """Exact entry parameter of the segment into the box, or None."""
    p0 = [Fraction(float(v)) for v in p0]
    p1 = [Fraction(float(v)) for v in p1]
    lo = [Fraction(float(box[0])), Fraction(float(box[1]))]
    hi = [Fraction(float(box[2])), Fraction(float(box[3]))]
    t0, t1 = Fraction(0), Fraction(1)
    for k in range(2):
        d = p1[k] - p0[k]
        if d == 0:
            if p0[k] < lo[k] or p0[k] > hi[k]:
                return None
            continue
        a, b = (lo[k] - p0[k]) / d, (hi[k] - p0[k]) / d
        if a > b:
            a, b = b, a
        t0, t1 = max(t0, a), min(t1, b)
        if t0 > t1:
            return None
    return t0


def seg_box_f64(p0, p1, boxes) -> np.ndarray:
    """Slab test in float64 on float32-representable inputs, ``(S, B)`` bool.

    For inputs that are float32 values of moderate range (here: multiples of 2**-10 below
    2**12), every difference and quotient sign decided below is exact in float64, so this
    matches the rational reference; the tests check that on a sample.
    """
    p0 = np.asarray(p0, np.float64)[:, None, :]
    p1 = np.asarray(p1, np.float64)[:, None, :]
    lo = np.asarray(boxes, np.float64)[None, :, :2]
    hi = np.asarray(boxes, np.float64)[None, :, 2:]
    d = p1 - p0
    # Cross-multiplied slab test: t in [0, 1] with d t in [lo - p0, hi - p0], no division.
    # For d > 0: t in [(lo-p0)/d, (hi-p0)/d]; intersect the axes and [0, 1] by comparing
    # numerators scaled by the other axis's |d| (all products exact: < 2**53).
    a = np.where(d >= 0, lo - p0, p0 - hi)  # lower numerators
    b = np.where(d >= 0, hi - p0, p0 - lo)  # upper numerators
    ad = np.abs(d)
    zero = ad == 0
    # Axis with d == 0: inside slab required.
    ok_zero = np.where(zero, (a <= 0) & (b >= 0), True).all(-1)
    # Each axis gives t in [a_k/ad_k, b_k/ad_k] (when ad_k > 0); need max lower <= min upper
    # and max lower <= 1 and min upper >= 0.
    ok = ok_zero.copy()
    for k in range(2):
        nz = ~zero[..., k]
        ok &= np.where(nz, (a[..., k] <= ad[..., k]) & (b[..., k] >= 0), True)
    both = ~zero[..., 0] & ~zero[..., 1]
    cross = (a[..., 0] * ad[..., 1] <= b[..., 1] * ad[..., 0]) & (
        a[..., 1] * ad[..., 0] <= b[..., 0] * ad[..., 1])
    ok &= np.where(both, cross, True)
    return ok


def point_box_sdf(p, box) -> float:
    """Signed distance of a point to a box, float64."""
    c = np.array([(box[0] + box[2]) / 2, (box[1] + box[3]) / 2])
    h = np.array([(box[2] - box[0]) / 2, (box[3] - box[1]) / 2])
    q = np.abs(np.asarray(p, float) - c) - h
    return float(np.linalg.norm(np.maximum(q, 0)) + min(q.max(), 0.0))


def segment_box_sdf_dense(p0, p1, box, n: int = 20001) -> float:
    """Minimum of the point SDF along the segment by dense sampling plus local refinement."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    t = np.linspace(0, 1, n)
    vals = [point_box_sdf(p0 + ti * (p1 - p0), box) for ti in t]
    i = int(np.argmin(vals))
    lo, hi = t[max(i - 1, 0)], t[min(i + 1, n - 1)]
    for _ in range(60):  # ternary search on the convex function
        m1, m2 = lo + (hi - lo) / 3, hi - (hi - lo) / 3
        if point_box_sdf(p0 + m1 * (p1 - p0), box) < point_box_sdf(p0 + m2 * (p1 - p0), box):
            hi = m2
        else:
            lo = m1
    return min(min(vals), point_box_sdf(p0 + lo * (p1 - p0), box))
