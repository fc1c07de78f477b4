"""Segment-vs-box throughput: jaxplan against a NumPy slab test and shapely, same run.

    python scripts/bench_collision.py [--repeats 5] [--quick]

For each size (segments x boxes) it reports tests per second (one test = one segment against
one box) for jaxplan's jitted any-hit kernel, a NumPy float32 slab implementation and
``shapely.intersects`` on geometry arrays, and the ratios against jaxplan. shapely runs on a
subsample of the segments (it is the slow one; its rate does not depend on the batch size).
Target on the project's 2-core machine: >= 1.5 G tests/s and >= 30x shapely at 100k x 64.
"""

from __future__ import annotations

import argparse
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxplan import collision

SIZES = [(4096, 64), (100_000, 64), (4096, 1500)]


def make_problem(n_seg: int, n_box: int, seed: int = 0):
    """Random segments (length ~ N(0, 40) per axis) and boxes (1-60 units) in an 800 x 600 map."""
    rng = np.random.default_rng(seed)
    scale = np.array([800.0, 600.0])
    p0 = rng.uniform(0, 1, (n_seg, 2)) * scale
    p1 = np.clip(p0 + rng.normal(0, 40, (n_seg, 2)), 0, scale)
    lo = rng.uniform(0, 1, (n_box, 2)) * scale
    boxes = np.concatenate([lo, lo + rng.uniform(1, 60, (n_box, 2))], 1)
    return p0.astype(np.float32), p1.astype(np.float32), boxes.astype(np.float32)


def best_time(fn, repeats: int, min_time: float = 0.2) -> float:
    """Best wall time of one call, over ``repeats`` rounds of enough calls to fill min_time."""
    fn()
    t = time.perf_counter()
    fn()
    once = max(time.perf_counter() - t, 1e-6)
    n = max(1, int(min_time / once))
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t) / n)
    return best


def numpy_slab(p0, p1, boxes, chunk: int = 2048):
    """Branchless float32 slab test (reciprocal direction, NaN-ignoring fmin/fmax), chunked
    over segments to stay in cache. Misses some exact touches; it is the speed baseline."""
    out = np.empty(len(p0), bool)
    lox, loy, hix, hiy = (boxes[None, :, k] for k in range(4))
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = (np.float32(1.0) / (p1 - p0)).astype(np.float32)
        for s in range(0, len(p0), chunk):
            ax, ay = p0[s:s + chunk, 0, None], p0[s:s + chunk, 1, None]
            rx, ry = inv[s:s + chunk, 0, None], inv[s:s + chunk, 1, None]
            x1, x2 = (lox - ax) * rx, (hix - ax) * rx
            y1, y2 = (loy - ay) * ry, (hiy - ay) * ry
            tmin = np.fmax(np.fmax(np.fmin(x1, x2), np.fmin(y1, y2)), np.float32(0))
            tmax = np.fmin(np.fmin(np.fmax(x1, x2), np.fmax(y1, y2)), np.float32(1))
            out[s:s + chunk] = (tmin <= tmax).any(-1)
    return out


def run(repeats: int, sizes) -> list[dict]:
    import shapely

    f = jax.jit(collision.segments_hit_any)
    rows = []
    for n_seg, n_box in sizes:
        p0, p1, boxes = make_problem(n_seg, n_box)
        jp0, jp1, jb = jnp.asarray(p0), jnp.asarray(p1), jnp.asarray(boxes)
        mask = jnp.ones(n_box, bool)
        t_jax = best_time(lambda: f(jp0, jp1, jb, mask).block_until_ready(), repeats)  # noqa: B023
        t_np = best_time(lambda: numpy_slab(p0, p1, boxes), max(1, repeats // 2))  # noqa: B023
        k = max(1, min(n_seg, 2_000_000 // n_box))  # shapely subsample: ~2 M tests
        lines = shapely.linestrings(np.stack([p0[:k], p1[:k]], 1))
        polys = shapely.box(boxes[:, 0], boxes[:, 1], boxes[:, 2], boxes[:, 3])
        t_sh = best_time(lambda: shapely.intersects(lines[:, None], polys[None, :]).any(1),  # noqa: B023
                         1, min_time=0.0)
        agree = np.mean(np.asarray(f(jp0, jp1, jb, mask)) == numpy_slab(p0, p1, boxes))
        tests = n_seg * n_box
        rows.append(dict(size=f"{n_seg} x {n_box}", jax=tests / t_jax, numpy=tests / t_np,
                         shapely=k * n_box / t_sh, agree=agree))
    return rows


def table(rows) -> str:
    head = ("| segments x boxes | jaxplan (tests/s) | NumPy slab | shapely | jaxplan / NumPy "
            "| jaxplan / shapely | agreement with NumPy |")
    lines = [head, "|" + "---|" * 7]
    for r in rows:
        lines.append(f"| {r['size']} | {r['jax'] / 1e9:.2f} G | {r['numpy'] / 1e6:.0f} M | "
                     f"{r['shapely'] / 1e6:.1f} M | {r['jax'] / r['numpy']:.1f}x | "
                     f"{r['jax'] / r['shapely']:.0f}x | {r['agree']:.5f} |")
    return "\n".join(lines)


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            names = [ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")]
        cpu = names[0] if names else cpu
    except OSError:
        pass
    import os

    return (f"{cpu}, {os.cpu_count()} cores, jax {jax.__version__}, "
            f"backend {jax.default_backend()}, numpy {np.__version__}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="only 4096 x 64, one repeat")
    args = ap.parse_args()
    sizes = SIZES[:1] if args.quick else SIZES
    rows = run(1 if args.quick else args.repeats, sizes)
    print(machine())
    print(table(rows))


if __name__ == "__main__":
    main()
