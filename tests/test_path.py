"""Path operators (``jaxplan.path``) against plain NumPy / shapely / Python references.

Random cases use integer coordinates (boxes and path points on a 64 x 64 map): there the
collision kernels are exact (see ``docs/collision.md``), so reference and kernel must agree
bit for bit on every segment between grid points. Segments to points drawn by arc / mutate are
off the grid; there the kernel may report a hit within its documented false-positive band, so
cases where a reference-free segment passes within 1e-3 of a box are left out of the exact
comparisons (the soundness checks, "accepted implies free", still cover them).

Every function under test is vmapped over a few hundred cases and jitted once at the test
boundary.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import shapely

from jaxplan import path as P
from jaxplan import validity
from tests import reference as ref

CAP = 12  # path capacity
NBOX = 8  # box rows per case (some masked out)
GRID = 64  # map is [0, GRID] x [0, GRID]
BOUNDS = np.array([GRID, GRID], np.float32)
NEAR = 1e-3  # distance below which a reference-free off-grid segment is "ambiguous"


# ------------------------------------------------------------------------------ references


def grid_cases(seed, n, lmin=2, lmax=CAP, pmask=0.8, max_size=14):
    """``n`` random cases on the integer grid: ``boxes (n, NBOX, 4)``, ``mask (n, NBOX)``,
    ``points (n, CAP, 2)``, ``lengths (n,)`` (shared with tests/test_navigate.py)."""
    rng = np.random.default_rng(seed)
    lo = rng.integers(0, GRID - 2, (n, NBOX, 2))
    hi = np.minimum(lo + rng.integers(1, max_size, (n, NBOX, 2)), GRID)
    boxes = np.concatenate([lo, hi], -1).astype(np.float32)
    mask = rng.random((n, NBOX)) < pmask
    pts = rng.integers(0, GRID + 1, (n, CAP, 2)).astype(np.float32)
    lengths = rng.integers(lmin, lmax + 1, n).astype(np.int32)
    return boxes, mask, pts, lengths


def padded(pts, length, cap=CAP):
    """``pts[:length]`` padded to ``cap`` rows with the last valid point."""
    pts = np.asarray(pts)
    idx = np.minimum(np.arange(cap), length - 1)
    return pts[idx]


def _geom(a, b):
    a, b = tuple(map(float, a)), tuple(map(float, b))
    return shapely.Point(a) if a == b else shapely.LineString([a, b])


def ref_free(a, b, boxes) -> bool:
    """Exact on float32 grid data (float64 slab test), else float64-accurate."""
    if len(boxes) == 0:
        return True
    return not ref.seg_box_f64(np.asarray([a]), np.asarray([b]), boxes).any()


def ref_clearance(a, b, boxes) -> float:
    if len(boxes) == 0:
        return np.inf
    polys = shapely.box(boxes[:, 0], boxes[:, 1], boxes[:, 2], boxes[:, 3])
    return float(shapely.distance(_geom(a, b), polys).min())


def ref_free_sure(a, b, boxes) -> tuple[bool, bool]:
    """``(free, ambiguous)``: ambiguous when free but closer than NEAR to a box."""
    free = ref_free(a, b, boxes)
    return free, bool(free and ref_clearance(a, b, boxes) < NEAR)


def ref_post_process(pts, boxes):
    """Algorithm 5, literally."""
    pts = [np.asarray(p) for p in pts]
    i = checks = 0
    while i < len(pts) - 2:
        checks += 1
        if ref_free(pts[i], pts[i + 2], boxes):
            del pts[i + 1]
        else:
            i += 1
    return np.array(pts), checks


def ref_advance(pts, boxes, distance, max_segments):
    pts = [np.asarray(p, np.float64) for p in pts]
    left, moved, checks = max(float(distance), 0.0), 0.0, 0
    for _ in range(max_segments):
        if len(pts) < 2 or left <= 0:
            break
        checks += 1
        if not ref_free(pts[0], pts[1], boxes):
            break
        seg = float(np.linalg.norm(pts[1] - pts[0]))
        if left >= seg:
            pts.pop(0)
            left -= seg
            moved += seg
        else:
            pts[0] = pts[0] + left / seg * (pts[1] - pts[0])
            moved += left
            break
    return np.array(pts), moved, checks


def _cost(pts):
    pts = np.asarray(pts, np.float64)
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())


# --------------------------------------------------------------------------- jitted batches


def _view(boxes, mask):
    return validity.make_view(boxes, mask, jnp.asarray(BOUNDS))


@jax.jit
@jax.vmap
def _first_collision(boxes, mask, pts, length):
    return P.first_collision(P.make_path(pts, length, CAP), _view(boxes, mask))


@jax.jit
@jax.vmap
def _insert(pts, length, after, new, n):
    return P.insert_points(P.make_path(pts, length, CAP), after, new, n)


@jax.jit
@jax.vmap
def _delete(pts, length, index):
    return P.delete_point(P.make_path(pts, length, CAP), index)


@jax.jit
@jax.vmap
def _repairs(boxes, mask, pts, length, key, vicinity):
    """``fc, {mode: arc(...)}, mutate(...), u``, all from the same path: one compile."""
    view = _view(boxes, mask)
    path = P.make_path(pts, length, CAP)
    fc, _, _ = P.first_collision(path, view)
    arcs = {m: P.arc(path, fc, view, key=key, vicinity=vicinity, fail_mode=m) for m in P.FAIL_MODES}
    mutated = P.mutate(path, fc, view, key, vicinity)
    # The draws, by the documented key convention (arc and mutate: one uniform pair each).
    return fc, arcs, mutated, jax.random.uniform(key, (2,), jnp.float32, -1.0, 1.0)


@jax.jit
@jax.vmap
def _post_process(boxes, mask, pts, length):
    path = P.make_path(pts, length, CAP)
    out, checks = P.post_process(path, _view(boxes, mask))
    return out, checks, P.path_cost(path), P.path_cost(out)


@jax.jit
@jax.vmap
def _advance(boxes, mask, pts, length, distance):
    return P.advance(P.make_path(pts, length, CAP), _view(boxes, mask), distance, 4)


# ------------------------------------------------------------------------------------ tests


def test_make_path_segment_ends_and_cost():
    pts = jnp.array([[0.0, 0.0], [3.0, 4.0], [3.0, 8.0]])

    @jax.jit
    def run(pts):
        path, short = P.make_path(pts, 3, 6), P.make_path(pts, 2, 4)
        grad = jax.grad(lambda p: P.path_cost(P.make_path(p, 3, 6)))(pts)
        return (path, P.segment_ends(path), P.path_cost(path), short, P.path_cost(short), grad,
                P.make_path(pts, 7, 4).length, P.make_path(pts, 0, 4).length)

    path, (a, b, valid), cost, short, short_cost, grad, clip_hi, clip_lo = run(pts)
    np.testing.assert_array_equal(path.points[3:], np.tile([3.0, 8.0], (3, 1)))
    assert int(path.length) == 3
    assert a.shape == b.shape == (5, 2) and valid.tolist() == [True, True, False, False, False]
    assert float(cost) == pytest.approx(9.0)
    np.testing.assert_array_equal(short.points[1:], np.tile([3.0, 4.0], (3, 1)))
    assert float(short_cost) == pytest.approx(5.0)
    # Length is clipped to [1, K]; K > capacity is rejected at trace time.
    assert int(clip_hi) == 3 and int(clip_lo) == 1
    with pytest.raises(ValueError):
        jax.eval_shape(lambda p: P.make_path(p, 3, 2), pts)
    # Zero-length padding segments give a finite gradient.
    assert np.isfinite(np.asarray(grad)).all()


# Hand-made first_collision cases: (points, expected (index, obstacle, checks)).
_FC_BOXES = [[4.0, -1.0, 6.0, 1.0], [4.5, 3.0, 5.5, 12.0], [0.0, 20.0, 1.0, 21.0]]
_FC_CASES = [
    # Segment 0 free (above box 0), segment 1 crosses box 1, segment 2 crosses box 0.
    ([[0.0, 2.0], [10.0, 2.0], [0.0, 10.0], [10.0, 0.0]], [1, 1, 2]),
    ([[0.0, 2.0], [10.0, 2.0], [10.0, 20.0]], [-1, -1, 2]),
    # The obstacle reported is the one entered first along the segment, not the lowest row.
    ([[5.0, 15.0], [5.0, -5.0]], [0, 1, 1]),
    ([[5.0, 15.0]], [-1, -1, 0]),  # robot at the goal: nothing to check
]


def test_first_collision_matches_reference():
    boxes, mask, pts, lengths = grid_cases(0, 400)
    for c, (p, _) in enumerate(_FC_CASES):  # the hand-made cases ride in the same batch
        boxes[c, :3], mask[c] = _FC_BOXES, np.arange(NBOX) < 3
        pts[c], lengths[c] = padded(np.array(p, np.float32), len(p)), len(p)
    index, obstacle, checks = map(np.asarray, _first_collision(boxes, mask, pts, lengths))
    got = np.stack([index, obstacle, checks], 1)[:len(_FC_CASES)]
    np.testing.assert_array_equal(got, [want for _, want in _FC_CASES])
    n_hit = 0
    for c in range(len(lengths)):
        bx, L = boxes[c][mask[c]], lengths[c]
        rows = np.flatnonzero(mask[c])
        polys = shapely.box(bx[:, 0], bx[:, 1], bx[:, 2], bx[:, 3])
        want_idx, want_obs = -1, None
        for s in range(L - 1):
            hits = shapely.intersects(_geom(pts[c, s], pts[c, s + 1]), polys)
            assert hits.any() == (not ref_free(pts[c, s], pts[c, s + 1], bx))
            if hits.any():
                t = {int(rows[k]): ref.first_contact_exact(pts[c, s], pts[c, s + 1], bx[k])
                     for k in np.flatnonzero(hits)}
                tmin = min(t.values())
                want_idx, want_obs = s, {k for k, v in t.items() if v == tmin}
                break
        assert index[c] == want_idx, c
        if want_idx < 0:
            assert obstacle[c] == -1 and checks[c] == L - 1
        else:
            n_hit += 1
            assert obstacle[c] in want_obs, (c, obstacle[c], want_obs)
            assert checks[c] == want_idx + 1
    assert 100 < n_hit < 390  # both outcomes well represented


def test_insert_and_delete_keep_order_and_are_noops_at_capacity():
    rng = np.random.default_rng(1)
    n = 300
    pts = rng.integers(0, GRID, (n, CAP, 2)).astype(np.float32)
    lengths = rng.integers(1, CAP + 1, n).astype(np.int32)
    after = rng.integers(-1, CAP + 1, n).astype(np.int32)
    new = rng.integers(100, 200, (n, 2, 2)).astype(np.float32)
    k = rng.integers(0, 3, n).astype(np.int32)
    # Explicit edge cases: full (two, one point), one short of full (two), after the goal.
    lengths[:4], after[:4], k[:4] = [CAP, CAP, CAP - 1, 5], [3, 0, 2, 4], [2, 1, 2, 1]
    out = _insert(pts, lengths, after, new, k)
    index = rng.integers(-1, CAP + 1, n).astype(np.int32)
    dout = _delete(pts, lengths, index)
    out, dout = jax.tree.map(np.asarray, (out, dout))
    noops = at_cap = 0
    for c in range(n):
        L, a = int(lengths[c]), int(after[c])
        base = list(map(tuple, pts[c, :L]))
        if L + k[c] <= CAP and 0 <= a < L:
            want = base[:a + 1] + list(map(tuple, new[c, :k[c]])) + base[a + 1:]
        else:
            want, noops, at_cap = base, noops + 1, at_cap + (L + k[c] > CAP and 0 <= a < L)
        assert int(out.length[c]) == len(want)
        np.testing.assert_array_equal(out.points[c], padded(np.array(want), len(want)))
        i = int(index[c])
        dwant = base[:i] + base[i + 1:] if (0 <= i < L and L >= 2) else base
        assert int(dout.length[c]) == len(dwant)
        np.testing.assert_array_equal(dout.points[c], padded(np.array(dwant), len(dwant)))
    assert noops > 30
    assert at_cap > 5


# Hand-made arc case: a wall across segment 0; an arc along +y by more than 3 clears it.
_WALL = np.array([9.0, -1.0, 11.0, 5.0], np.float32)
_WALL_PATH = np.array([[0.0, 2.0], [20.0, 2.0], [30.0, 30.0]], np.float32)
N_WALL, N_WALL_FULL = 64, 4  # rows of the arc batch: the wall case, then at capacity


def _arc_inputs(seed, n=1000):
    boxes, mask, pts, lengths = grid_cases(seed, n, pmask=0.5, max_size=8)
    rng = np.random.default_rng(seed + 100)
    vic = rng.uniform(0.5, 12.0, n).astype(np.float32)
    keys = jax.random.split(jax.random.PRNGKey(seed), n)
    if seed == 2:  # the arc batch carries the hand-made rows
        w = N_WALL + N_WALL_FULL
        boxes[:w, 0], mask[:w] = _WALL, np.arange(NBOX) == 0
        pts[:w], vic[:w] = padded(_WALL_PATH, 3), 12.0
        lengths[:N_WALL], lengths[N_WALL:w] = 3, CAP - 1  # no room for two more points
    return boxes, mask, pts, lengths, keys, vic


@functools.cache
def _repair_results():
    inputs = _arc_inputs(2)
    return inputs, jax.tree.map(np.asarray, _repairs(*inputs))


@pytest.mark.parametrize("fail_mode", P.FAIL_MODES)
def test_arc_accepts_only_feasible_changes(fail_mode):
    (boxes, mask, pts, lengths, keys, vic), (fc, arcs, _, uu) = _repair_results()
    (out_pts, out_len), acc, checks = arcs[fail_mode]
    u, along_x = uu[:, 0], uu[:, 1] < 0
    assert np.all(np.abs(u) <= 1.0)
    counts = dict(full=0, one=0, none=0, skipped=0)
    for c in range(len(lengths)):
        bx, L, f = boxes[c][mask[c]], int(lengths[c]), int(fc[c])
        base = padded(pts[c], L)[:L]
        if f < 0:  # nothing to repair
            assert not acc[c] and checks[c] == 0 and out_len[c] == L
            np.testing.assert_array_equal(out_pts[c][:L], base)
            counts["none"] += 1
            continue
        dev = np.float32(vic[c]) * np.float32(u[c])
        assert abs(dev) <= vic[c]
        e = np.array([1, 0] if along_x[c] else [0, 1], np.float32)
        p1, p2 = base[f], base[f + 1]
        n1, n2 = p1 + dev * e, p2 + dev * e
        inside = all((q >= 0).all() and (q <= BOUNDS).all() for q in (n1, n2))
        possible = inside and L + 2 <= CAP
        segs = [(p1, n1), (n1, n2), (n2, p2)]
        free, amb = zip(*(ref_free_sure(a, b, bx) for a, b in segs), strict=True)
        got = out_pts[c][:out_len[c]]
        # Soundness, whatever the case: an accepted arc inserted n1, n2 (offset along one axis
        # by the same amount) after p1, and the three segments it created are free.
        if acc[c]:
            assert out_len[c] == L + 2
            np.testing.assert_array_equal(got[:f + 1], base[:f + 1])
            np.testing.assert_array_equal(got[f + 3:], base[f + 1:])
            d1, d2 = got[f + 1] - p1, got[f + 2] - p2  # offsets, up to coordinate rounding
            np.testing.assert_allclose(d1, d2, rtol=0, atol=1e-5)
            assert np.count_nonzero(d1) <= 1 and np.count_nonzero(d2) <= 1
            assert (d1 == 0).tolist() == (d2 == 0).tolist()
            assert np.abs(d1).max() <= vic[c] + 1e-5
            for a, b in [(p1, got[f + 1]), (got[f + 1], got[f + 2]), (got[f + 2], p2)]:
                assert ref_free(a, b, bx)
        elif out_len[c] == L + 1:  # a partial arc: only n1 inserted
            assert fail_mode != "discard"
            np.testing.assert_array_equal(got[:f + 1], base[:f + 1])
            np.testing.assert_array_equal(got[f + 2:], base[f + 1:])
            if fail_mode == "keep-first-if-free":
                assert ref_free(p1, got[f + 1], bx)
        else:
            assert out_len[c] == L
            np.testing.assert_array_equal(got, base)
        # Exact prediction from the drawn values, unless a segment grazes a box.
        if possible and any(amb):
            counts["skipped"] += 1
            continue
        full = possible and all(free)
        want_checks = 0 if not possible else 1 + free[0] + (free[0] and free[1])
        if full:
            want = 2
        elif not possible or fail_mode == "discard":
            want = 0
        else:
            want = 1 if (fail_mode == "keep-first" or free[0]) else 0
        assert bool(acc[c]) == full, c
        assert checks[c] == want_checks, c
        assert out_len[c] == L + want, c
        if want:
            np.testing.assert_allclose(got[f + 1], n1, rtol=1e-6, atol=1e-5)
        counts[{2: "full", 1: "one", 0: "none"}[want]] += 1
    assert counts["full"] > 20 and counts["none"] > 20, counts
    assert counts["skipped"] < 20, counts
    if fail_mode != "discard":
        assert counts["one"] > 20, counts


@pytest.mark.parametrize("fail_mode", P.FAIL_MODES)
def test_arc_hand_made(fail_mode):
    (_, _, pts, _, _, _), (fc, arcs, _, uu) = _repair_results()
    (out_pts, out_len), acc, checks = arcs[fail_mode]
    u, along_x = uu[:, 0], uu[:, 1] < 0
    w = slice(0, N_WALL)
    assert (fc[w] == 0).all()
    over = ~along_x[w] & (np.float32(12.0) * u[w] > 3.0)  # the arc clears the wall's top
    assert over.any() and not over.all()
    np.testing.assert_array_equal(acc[w], over)
    for c in np.flatnonzero(over):
        n1, n2 = out_pts[c, 1], out_pts[c, 2]
        assert n1[1] == n2[1] > 5.0 and n1[0] == 0.0 and n2[0] == 20.0
        assert checks[c] == 3 and out_len[c] == 5
        np.testing.assert_array_equal(out_pts[c, [0, 3, 4]], _WALL_PATH)
    # At capacity: unchanged and no checks, whatever the mode.
    full = slice(N_WALL, N_WALL + N_WALL_FULL)
    assert not acc[full].any() and not checks[full].any()
    assert (out_len[full] == CAP - 1).all()
    np.testing.assert_array_equal(out_pts[full], pts[full])


def test_arc_rejects_unknown_fail_mode():
    path = P.Path(np.zeros((4, 2), np.float32), np.int32(2))
    with pytest.raises(ValueError, match="fail_mode"):  # raised at trace time, before any work
        P.arc(path, 0, None, key=None, vicinity=1.0, fail_mode="drop-second")


def test_mutate_accepts_only_feasible_moves():
    (boxes, mask, pts, lengths, keys, vic), (fc, _, mutated, u) = _repair_results()
    (out_pts, out_len), acc, checks = mutated
    counts = dict(acc=0, rej=0, idle=0, skipped=0, robot=0)
    for c in range(len(lengths)):
        bx, L, f = boxes[c][mask[c]], int(lengths[c]), int(fc[c])
        base = padded(pts[c], L)[:L]
        got = out_pts[c][:L]
        assert out_len[c] == L
        np.testing.assert_array_equal(got[0], base[0])  # never the robot
        np.testing.assert_array_equal(got[-1], base[-1])  # never the goal
        changed = np.flatnonzero((got != base).any(1))
        assert len(changed) <= 1 and (len(changed) == 1) <= bool(acc[c])
        idx = 1 if f == 0 else f
        if acc[c]:
            assert len(changed) == 1 and changed[0] == idx
            delta = got[idx] - base[idx]
            assert np.abs(delta).max() <= vic[c] + 1e-5  # up to coordinate rounding
            assert ref_free(base[idx - 1], got[idx], bx) and ref_free(got[idx], base[idx + 1], bx)
            assert ((got[idx] >= 0) & (got[idx] <= BOUNDS)).all()
        possible = f >= 0 and idx <= L - 2
        if not possible:
            assert not acc[c] and checks[c] == 0
            counts["idle"] += 1
            continue
        moved = base[idx] + np.float32(vic[c]) * u[c].astype(np.float32)
        if not ((moved >= 0) & (moved <= BOUNDS)).all():
            assert not acc[c] and checks[c] == 0
            counts["rej"] += 1
            continue
        (s1, a1), (s2, a2) = (ref_free_sure(base[idx - 1], moved, bx),
                              ref_free_sure(moved, base[idx + 1], bx))
        if a1 or (s1 and a2):
            counts["skipped"] += 1
            continue
        assert bool(acc[c]) == (s1 and s2), c
        assert checks[c] == 1 + s1, c
        if acc[c]:
            np.testing.assert_allclose(got[idx], moved, rtol=1e-6, atol=1e-5)
        counts["acc" if acc[c] else "rej"] += 1
        counts["robot"] += f == 0
    assert counts["acc"] > 20 and counts["rej"] > 20 and counts["idle"] > 20, counts
    assert counts["robot"] > 10 and counts["skipped"] < 20, counts


@jax.jit
@jax.vmap
def _tracked_rounds(boxes, mask, pts, length, key, vicinity):
    """Five local-search rounds (arc with "discard", then mutate, on the first collision),
    the segment hits kept up to date by the operators' flags; per round, the tracked
    ``(hits, first, checks)`` beside a full re-test of the repaired path."""
    view = _view(boxes, mask)
    path = P.make_path(pts, length, CAP)
    hits = P.segment_hits(path, view)
    first, _, _ = P.first_collision(path, view)
    out = []
    for r in range(5):
        k_arc, k_mut = jax.random.split(jax.random.fold_in(key, r))
        path, ok_arc, _ = P.arc(path, first, view, key=k_arc, vicinity=vicinity,
                                fail_mode="discard")
        path, ok_mut, _ = P.mutate(path, first, view, k_mut, vicinity)
        hits = P.hits_after_mutate(P.hits_after_arc(hits, first, ok_arc), first, ok_mut)
        first, checks = P.first_hit(hits, path.length)
        full_first, _, full_checks = P.first_collision(path, view)
        out.append((hits, P.segment_hits(path, view), first, full_first, checks, full_checks,
                    ok_arc, ok_mut))
    return jax.tree.map(lambda *x: jnp.stack(x), *out)


def test_tracked_hits_equal_a_full_retest():
    """An accepted operator only creates segments it tested free and leaves the others' end
    points alone, so the local search re-checks without geometry; bit for bit the same."""
    boxes, mask, pts, lengths, keys, vic = _arc_inputs(5)
    hits, full, first, full_first, checks, full_checks, ok_arc, ok_mut = map(
        np.asarray, _tracked_rounds(boxes, mask, pts, lengths, keys, vic))
    np.testing.assert_array_equal(hits, full)
    np.testing.assert_array_equal(first, full_first)
    np.testing.assert_array_equal(checks, full_checks)
    # The rounds repaired paths (both operators accepted often) and some stay blocked.
    assert ok_arc.sum() > 100 and ok_mut.sum() > 100, (ok_arc.sum(), ok_mut.sum())
    assert (first[:, -1] >= 0).sum() > 100 and (first[:, -1] < 0).sum() > 100


def test_post_process_matches_algorithm_5_and_never_lengthens():
    boxes, mask, pts, lengths = grid_cases(5, 400, lmin=1)
    # Make half of the cases feasible by dropping every box the path touches.
    for c in range(0, len(lengths), 2):
        L = lengths[c]
        hit = ref.seg_box_f64(pts[c, :L - 1], pts[c, 1:L], boxes[c]).any(0)
        mask[c] &= ~hit
    out, checks, before, after = _post_process(boxes, mask, pts, lengths)
    out_pts, out_len, checks = map(np.asarray, (out.points, out.length, checks))
    assert np.all(np.asarray(after) <= np.asarray(before) * (1 + 1e-6) + 1e-5)
    n_feasible = n_short = 0
    for c in range(len(lengths)):
        bx, L = boxes[c][mask[c]], int(lengths[c])
        base = pts[c, :L]
        want, want_checks = ref_post_process(base, bx)
        got = out_pts[c][:out_len[c]]
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(out_pts[c], padded(want, len(want)))  # padding
        assert checks[c] == want_checks
        np.testing.assert_array_equal(got[0], base[0])
        np.testing.assert_array_equal(got[-1], base[-1])
        assert _cost(got) <= _cost(base) + 1e-9
        old = {(tuple(a), tuple(b)) for a, b in zip(base[:-1], base[1:], strict=True)}
        new = [(a, b) for a, b in zip(got[:-1], got[1:], strict=True)
               if (tuple(a), tuple(b)) not in old]
        assert all(ref_free(a, b, bx) for a, b in new)
        if all(ref_free(a, b, bx) for a, b in zip(base[:-1], base[1:], strict=True)):
            n_feasible += 1
            assert all(ref_free(a, b, bx) for a, b in zip(got[:-1], got[1:], strict=True))
        n_short += len(got) < L
    assert n_feasible > 150 and n_short > 150


def test_advance_matches_reference():
    boxes, mask, pts, lengths = grid_cases(6, 400, lmin=1, pmask=0.4, max_size=8)
    rng = np.random.default_rng(7)
    costs = np.array([_cost(pts[c, :lengths[c]]) for c in range(len(lengths))])
    dist = (rng.uniform(-0.1, 1.2, len(lengths)) * costs).astype(np.float32)
    dist[::7] = costs[::7] + 1e-3  # enough to reach the goal if nothing is in the way
    out, moved, checks = _advance(boxes, mask, pts, lengths, dist)
    out_pts, out_len, moved, checks = map(np.asarray, (out.points, out.length, moved, checks))
    seen = dict(goal=0, blocked=0, partial=0)
    for c in range(len(lengths)):
        bx, L = boxes[c][mask[c]], int(lengths[c])
        base = pts[c, :L]
        want, want_moved, want_checks = ref_advance(base, bx, dist[c], 4)
        assert out_len[c] == len(want), c
        got = out_pts[c][:out_len[c]]
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-4)
        np.testing.assert_array_equal(got[1:], want[1:])  # untouched points stay exact
        np.testing.assert_array_equal(out_pts[c], padded(out_pts[c], out_len[c]))
        assert checks[c] == want_checks
        assert moved[c] == pytest.approx(want_moved, rel=1e-5, abs=1e-4)
        # The robot only moved along free segments, and by at most `distance`.
        assert moved[c] <= max(dist[c], 0) * (1 + 1e-6) + 1e-5
        k = L - len(want)  # segments fully traversed
        for s in range(k + (len(want) > 1 and not np.array_equal(want[0], base[k]))):
            assert ref_free(base[s], base[s + 1], bx)
        if len(want) == 1:
            np.testing.assert_array_equal(got[0], base[-1])
            seen["goal"] += L > 1
        elif want_checks and not ref_free(want[0], want[1], bx):
            seen["blocked"] += 1
        elif want_moved > 0:
            seen["partial"] += 1
    # Goal reached exactly when the free path within 4 segments is short enough.
    for c in range(0, len(lengths), 7):
        L = int(lengths[c])
        base = pts[c, :L]
        free = all(ref_free(a, b, boxes[c][mask[c]]) for a, b in zip(base[:-1], base[1:],
                                                                   strict=True))
        if free and L - 1 <= 4:
            assert out_len[c] == 1 and moved[c] == pytest.approx(costs[c], rel=1e-5, abs=1e-4)
    assert all(v > 20 for v in seen.values()), seen


def test_gradients_wrt_vicinity_are_the_reparameterised_draws():
    view = validity.make_view(jnp.zeros((1, 4)), jnp.array([False]), jnp.array([100.0, 100.0]))
    pts = jnp.array([[10.0, 10.0], [50.0, 60.0], [90.0, 90.0]])
    keys = jax.random.split(jax.random.PRNGKey(8), 32)

    @jax.jit
    @jax.vmap
    def run(key):
        path = P.make_path(pts, 3, 5)

        def arc_point(vic):  # newPoint1, inserted after path[1]
            out, acc, _ = P.arc(path, 1, view, key=key, vicinity=vic)
            return out.points[2], acc

        vic = jnp.float32(5.0)
        # Rows of the reverse-mode Jacobian: jax.grad of newPoint1's x and of its y.
        (grad_x, grad_y), acc = jax.jacrev(arc_point, has_aux=True)(vic)
        grad_mut = jax.jacrev(lambda v: P.mutate(path, 1, view, key, v)[0].points[1])(vic)
        # The draws, by the documented key convention (arc and mutate: one uniform pair).
        u = jax.random.uniform(key, (2,), jnp.float32, -1.0, 1.0)
        return acc, grad_x, grad_y, grad_mut, u

    acc, gx, gy, g_mut, u = jax.tree.map(np.asarray, run(keys))
    along_x = u[:, 1] < 0
    assert acc.all() and along_x.any() and not along_x.all()
    assert np.isfinite(gx).all() and np.isfinite(gy).all()
    np.testing.assert_allclose(gx, np.where(along_x, u[:, 0], 0.0), rtol=1e-6)
    np.testing.assert_allclose(gy, np.where(along_x, 0.0, u[:, 0]), rtol=1e-6)
    # Mutate: d(moved point)/d(vicinity) is the pair of uniforms drawn from the key.
    np.testing.assert_allclose(g_mut, u, rtol=1e-6)


def test_reverse_mode_through_post_process_and_advance():
    # Path (0,0) -> (10,v) -> (20,0) with the shortcut blocked: post_process keeps it, and
    # advancing 15 passes the first segment (length L = sqrt(100 + v^2)) and stops on the
    # second at (150 / L, v (2 - 15 / L)), leaving 2L - 15 to go.
    view = validity.make_view(jnp.array([[9.0, -1.0, 11.0, 1.0]]), jnp.array([True]),
                              jnp.array([64.0, 64.0]))

    def f(v):
        path = P.make_path(jnp.stack([jnp.zeros(2), jnp.stack([10.0, v]),
                                      jnp.array([20.0, 0.0])]), 3, 4)
        path, _ = P.post_process(path, view, differentiable=True)
        moved_path, moved, _ = P.advance(path, view, 15.0)
        return jnp.stack([P.path_cost(path), *moved_path.points[0], P.path_cost(moved_path),
                          moved])

    v = 5.0
    val, jac = jax.jit(lambda v: (f(v), jax.jacrev(f)(v)))(jnp.float32(v))
    L = np.sqrt(100 + v * v)
    np.testing.assert_allclose(val, [2 * L, 150 / L, v * (2 - 15 / L), 2 * L - 15, 15.0],
                               rtol=1e-5)
    want = [2 * v / L, -150 * v / L**3, 2 - 15 / L + 15 * v * v / L**3, 2 * v / L, 0.0]
    np.testing.assert_allclose(jac, want, rtol=1e-4, atol=1e-6)
