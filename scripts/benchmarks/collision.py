"""The collision kernel's throughput against a NumPy slab test and shapely
(``python scripts/bench.py collision``)."""

from __future__ import annotations

from .common import TARGETS, md_table, median_spread, median_time, met, round_times, section

COLLISION_SIZES = [(4096, 64), (100_000, 64), (4096, 1500)]
COLLISION_BIG = [(1_000_000, 64), (100_000, 400)]


def make_problem(n_seg: int, n_box: int, seed: int = 0):
    """Random segments (length ~ N(0, 40) per axis) and boxes (1-60 units) in an 800 x 600 map,
    float32: ``p0, p1 (S, 2)``, ``boxes (B, 4)``."""
    import numpy as np

    rng = np.random.default_rng(seed)
    scale = np.array([800.0, 600.0])
    p0 = rng.uniform(0, 1, (n_seg, 2)) * scale
    p1 = np.clip(p0 + rng.normal(0, 40, (n_seg, 2)), 0, scale)
    lo = rng.uniform(0, 1, (n_box, 2)) * scale
    boxes = np.concatenate([lo, lo + rng.uniform(1, 60, (n_box, 2))], 1)
    return p0.astype(np.float32), p1.astype(np.float32), boxes.astype(np.float32)


def numpy_slab(p0, p1, boxes, chunk: int = 2048):
    """Branchless float32 slab test (reciprocal direction, NaN-ignoring fmin/fmax), chunked
    over segments to stay in cache. Misses some exact touches; it is the speed baseline."""
    import numpy as np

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


def bench_collision(repeats: int = 3, big: bool = False) -> dict:
    """Tests/s (one segment against one box) of the jitted any-hit kernel, NumPy and shapely."""
    import jax
    import jax.numpy as jnp
    import numpy as np
    import shapely

    from jaxplan import collision, compile_options

    f = jax.jit(collision.segments_hit_any, compiler_options=compile_options.cpu())
    plain = jax.jit(collision.segments_hit_any)  # the default compile, for comparison
    data, rows = [], []
    for n_seg, n_box in COLLISION_SIZES + (COLLISION_BIG if big else []):
        p0, p1, boxes = make_problem(n_seg, n_box)
        jp0, jp1, jb = jnp.asarray(p0), jnp.asarray(p1), jnp.asarray(boxes)
        mask = jnp.ones(n_box, bool)
        r_jax = round_times(lambda: f(jp0, jp1, jb, mask).block_until_ready(),  # noqa: B023
                            repeats)
        t_jax, lo_jax, hi_jax = median_spread(r_jax)
        t_plain = median_time(lambda: plain(jp0, jp1, jb, mask).block_until_ready(),  # noqa: B023
                            repeats)
        t_np = median_time(lambda: numpy_slab(p0, p1, boxes), max(1, repeats // 2))  # noqa: B023
        k = max(1, min(n_seg, 1_000_000 // n_box))  # shapely subsample: ~1 M tests
        lines = shapely.linestrings(np.stack([p0[:k], p1[:k]], 1))
        polys = shapely.box(boxes[:, 0], boxes[:, 1], boxes[:, 2], boxes[:, 3])
        t_sh = median_time(lambda: shapely.intersects(lines[:, None], polys[None, :]).any(1),  # noqa: B023
                         1, min_time=0.0)
        got = np.asarray(f(jp0, jp1, jb, mask))
        same = bool(np.array_equal(got, np.asarray(plain(jp0, jp1, jb, mask))))
        agree = float(np.mean(got == numpy_slab(p0, p1, boxes)))
        sh = shapely.intersects(lines[:, None], polys[None, :]).any(1)
        missed = int(np.sum(sh & ~got[:k]))  # shapely hits jaxplan calls free: must be 0
        tests = n_seg * n_box
        d = dict(size=f"{n_seg} x {n_box}", jax=tests / t_jax, jax_default=tests / t_plain,
                 jax_spread=(tests / hi_jax, tests / lo_jax),
                 numpy=tests / t_np, shapely=k * n_box / t_sh, agree=agree, missed=missed,
                 same_flags=same)
        data.append(d)
        rows.append([d["size"], f"{d['jax'] / 1e9:.2f} G ({tests / hi_jax / 1e9:.2f}-"
                     f"{tests / lo_jax / 1e9:.2f})",
                     f"{d['jax_default'] / 1e9:.2f} G ({'same' if same else 'DIFFERENT'} "
                     "flags)", f"{d['numpy'] / 1e6:.0f} M",
                     f"{d['shapely'] / 1e6:.1f} M", f"{d['jax'] / d['numpy']:.1f}x",
                     f"{d['jax'] / d['shapely']:.0f}x", f"{agree:.5f}", missed])
    table = md_table(["segments x boxes", "jaxplan (tests/s): median (min-max)",
                      "default compile", "NumPy slab",
                      "shapely",
                      "jaxplan / NumPy", "jaxplan / shapely", "agreement with NumPy",
                      "shapely hits jaxplan missed"], rows)
    main = next(d for d in data if d["size"] == "100000 x 64")
    ok_rate = main["jax"] >= TARGETS["collision_rate"]
    ok_sh = main["jax"] / main["shapely"] >= TARGETS["collision_vs_shapely"]
    notes = (f"Medians over {repeats} rounds (the jaxplan column with its spread). "
             f"One test = one segment against one box (`collision.segments_hit_any`, jitted "
             f"with `compile_options.cpu()`, float32; *default compile*: plain `jax.jit`, its "
             f"flags compared with the first). Targets at 100k x 64: >= 4 G tests/s "
             f"({met(ok_rate)}: "
             f"{main['jax'] / 1e9:.2f} G) and >= 40x shapely ({met(ok_sh)}: "
             f"{main['jax'] / main['shapely']:.0f}x). shapely (`shapely.intersects` on geometry "
             f"arrays) runs on a subsample of ~1 M tests; the NumPy slab test is branchless "
             f"float32 and misses some exact touches (hence agreement < 1).")
    cmd = f"python scripts/bench.py collision --repeats {repeats}" + (" --big" if big else "")
    return section("Collision kernel", cmd, table, notes, data)
