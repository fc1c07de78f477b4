"""jaxplan.taut: paths pulled taut keep their ends, stay free (float64 recheck), never grow
longer, bend only at obstacle corners, and on maps where the homotopy class is forced reach the
exact shortest path (jaxplan.query.visibility)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplan import taut, validity
from jaxplan.path import Path
from jaxplan.query import visibility

K = 16  # boxes per view (padded): one program for every case
P = 16  # path capacity
CFG = taut.TautConfig(work_capacity=P)


def _view(boxes, size=10.0):
    b = np.zeros((K, 4))
    b[:len(boxes)] = boxes
    return validity.make_view(jnp.asarray(b, jnp.float32), jnp.arange(K) < len(boxes),
                              jnp.asarray([size, size], jnp.float32))


def _path(points):
    pts = np.zeros((P, 2), np.float32)
    pts[:len(points)] = points
    pts[len(points):] = points[-1]
    return Path(jnp.asarray(pts), jnp.int32(len(points)))


_pull = jax.jit(lambda p, v: taut.pull(p, v, CFG))


def _points(path):
    return np.asarray(path.points[:int(path.length)], np.float64)


def _length(pts):
    return float(np.sum(np.hypot(*np.diff(pts, axis=0).T)))


def _free64(pts, boxes):
    """No segment meets a box's open interior (float64)."""
    return not visibility.open_hits(pts[:-1], pts[1:], np.asarray(boxes, np.float64)).any()


def test_one_box_goes_over_its_top_corners():
    boxes = [[4.0, 4.0, 6.0, 6.0]]
    out, checks = _pull(_path([[0, 0], [5, 10], [10, 0]]), _view(boxes))
    pts = _points(out)
    np.testing.assert_allclose(pts, [[0, 0], [4, 6], [6, 6], [10, 0]], atol=3e-3)
    assert int(checks) > 0
    assert _length(pts) == pytest.approx(2 * np.hypot(4, 6) + 2, rel=1e-3)  # its class's shortest


def test_a_bend_the_path_does_not_wrap_is_dropped():
    out, _ = _pull(_path([[0, 10], [3.999, 6.001], [0, 0]]), _view([[4.0, 4.0, 6.0, 6.0]]))
    np.testing.assert_array_equal(_points(out), [[0, 10], [0, 0]])


def test_the_other_side_of_the_box_is_kept():
    """Under the box instead of over it: pulled taut underneath, never across."""
    boxes = [[4.0, 4.0, 6.0, 6.0]]
    out, _ = _pull(_path([[0, 5], [5, 1], [10, 5]]), _view(boxes))
    pts = _points(out)
    np.testing.assert_allclose(pts, [[0, 5], [4, 4], [6, 4], [10, 5]], atol=3e-3)


@pytest.mark.parametrize("cap", [3, 4, 8])
def test_a_full_path_keeps_its_ends(cap):
    """A split is made only when the whole path still fits its capacity (a regression: the goal
    was once pushed out of a full window): capacity 3 or 4 leaves the path as it is (the split
    needs 5 points), 8 lets it reach the taut path (its second split runs beside the first's
    middle point, dropped as collinear: 6 points at once)."""
    view = _view([[4.0, 4.0, 6.0, 6.0]])
    pts = np.array([[0, 0], [5, 10], [10, 0]] + [[10, 0]] * (cap - 3), np.float32)
    out, _ = taut.pull(Path(jnp.asarray(pts), jnp.int32(3)), view,
                       taut.TautConfig(work_capacity=cap))
    got = _points(out)
    np.testing.assert_array_equal(got[[0, -1]], [[0, 0], [10, 0]])
    if cap < 8:
        np.testing.assert_array_equal(got, pts[:3])
    else:
        np.testing.assert_allclose(got, [[0, 0], [4, 6], [6, 6], [10, 0]], atol=3e-3)


def _zigzag_boxes(rng):
    """Walls with one gap each: every path from left to right crosses them in order."""
    xs = np.sort(rng.uniform(1.5, 8.5, 3))
    boxes = []
    for x in xs:
        gap = rng.uniform(1.0, 8.0)
        boxes += [[x, 0.0, x + 0.3, gap], [x, gap + 0.8, x + 0.3, 10.0]]
    return np.array(boxes), xs


@pytest.mark.parametrize("seed", range(6))
def test_random_walls_reach_the_shortest_path(seed):
    """Walls whose gaps force the homotopy class: a path through the gaps, with detours,
    comes out free, with its ends, never longer, bending only at corners, and as long as the
    exact shortest path."""
    rng = np.random.default_rng(seed)
    boxes, xs = _zigzag_boxes(rng)
    start, goal = np.array([0.5, rng.uniform(1, 9)]), np.array([9.5, rng.uniform(1, 9)])
    pts = [start]
    for k, x in enumerate(xs):
        gap_y = boxes[2 * k][3] + 0.4
        pts += [[x - 0.3, rng.uniform(0.5, 9.5)], [x - 0.1, gap_y], [x + 0.4, gap_y],
                [x + 0.6, rng.uniform(0.5, 9.5)]]
    pts.append(goal)
    pts = np.asarray(pts, np.float32).astype(np.float64)
    if not _free64(pts, boxes):
        pytest.skip("the drawn detour crosses a wall")
    out, _ = _pull(_path(pts), _view(boxes))
    got = _points(out)
    np.testing.assert_array_equal(got[0], pts[0])
    np.testing.assert_array_equal(got[-1], pts[-1])
    assert _free64(got, boxes)
    assert _length(got) <= _length(pts) + 1e-5
    corners = np.concatenate([boxes[:, [0, 1]], boxes[:, [0, 3]], boxes[:, [2, 1]],
                              boxes[:, [2, 3]]])
    near = np.min(np.max(np.abs(got[1:-1, None, :] - corners[None]), axis=-1), axis=1)
    assert np.all(near < 1e-2), near  # every bend at a corner (1e-3 of the map's size)
    ref = visibility.Visibility(boxes, 10, 10).shortest(pts[0], pts[-1])
    assert _length(got) == pytest.approx(ref, rel=1e-3)


def _everything(monkeypatch):
    """taut.pull as it was before working sizes: every valid corner."""
    monkeypatch.setattr(taut, "_corner_sizes", lambda k: (k,))
    monkeypatch.setattr(taut, "candidates", lambda cs, path, view: cs.valid)


def test_working_sizes_change_nothing(monkeypatch):
    """Candidate corners (the path's bounding box) at working sizes, one trial and batched in
    groups of 3 (lanes of every size class), give what every corner gives."""
    cfg = taut.TautConfig(work_capacity=P, lane_group=3)
    rng = np.random.default_rng(7)
    boxes = np.concatenate([rng.uniform(0, 9, (K, 2)), np.zeros((K, 2))], axis=1)
    boxes[:, 2:] = boxes[:, :2] + rng.uniform(0.2, 1.0, (K, 2))
    view = _view(boxes)
    paths = []
    for i in range(8):  # short and long paths, most of them through boxes' corners' reach
        n = int(rng.integers(2, P + 1))
        pts = rng.uniform(0, 10, (n, 2))
        if i % 2:
            pts = pts[0] + (pts - pts[0]) * 0.3  # a small box of corners
        paths.append(_path(pts))
    batch = jax.tree.map(lambda *x: jnp.stack(x), *paths)
    # Sizes small enough for these 64 corners (the built-in 128 and 512 are not).
    monkeypatch.setattr(taut, "_corner_sizes", lambda k: (8, 24, k))
    counts = jax.vmap(lambda p: jnp.sum(taut.candidates(taut.corners(view, cfg), p, view)))(
        batch)
    assert {int(c) <= 8 for c in counts} == {True, False}  # more than one size class
    run = jax.jit(jax.vmap(lambda p: taut.pull(p, view, cfg)))
    got = run(batch)
    one = [jax.jit(lambda p: taut.pull(p, view, cfg))(p) for p in paths]
    _everything(monkeypatch)
    jax.clear_caches()
    want = jax.jit(jax.vmap(lambda p: taut.pull(p, view, cfg)))(batch)
    for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    for i, o in enumerate(one):
        for a, b in zip(jax.tree.leaves(o), jax.tree.leaves(want), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b)[i])
    assert int(np.sum(np.asarray(got[1]))) > 0  # the pulls did something
