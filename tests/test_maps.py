"""Tests of jaxplan.maps: decomposition guarantees (shapely as the reference), image readers,
the map loader and its error messages."""

from __future__ import annotations

import math
import re
import sys
from pathlib import Path

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon, box

from jaxplan.errors import ConfigError
from jaxplan.maps import (
    Map,
    decompose_box,
    decompose_ellipse,
    decompose_polygon,
    load_map,
    merge_exact,
    occupancy_to_boxes,
    parse_map,
    polygon_problem,
    read_bitmap,
)

ROOT = Path(__file__).resolve().parents[1]
FAST = settings(max_examples=40, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


# --------------------------------------------------------------------------- helpers


def union_of(boxes: np.ndarray):
    return shapely.unary_union([box(*b) for b in boxes])


def sample_points(boxes: np.ndarray, k: int = 6) -> np.ndarray:
    """Corners, edge points and interior grid points of every box: (B * k * k, 2)."""
    t = np.linspace(0.0, 1.0, k)
    gx, gy = np.meshgrid(t, t)
    g = np.stack([gx.ravel(), gy.ravel()], axis=1)
    lo, hi = boxes[:, None, :2], boxes[:, None, 2:]
    return (lo + g[None] * (hi - lo)).reshape(-1, 2)


def assert_guarantees(shape, boxes: np.ndarray, tol: float, clip=None, margin: float = 0.0,
                      cover_shape=None) -> None:
    """Cover of ``cover_shape`` (default ``shape``) within ``clip``, and every box point within
    ``tol (+ margin)`` of ``shape``; boxes inside ``clip``."""
    assert boxes.ndim == 2 and boxes.shape[1] == 4
    assert np.all(boxes[:, 2] > boxes[:, 0]) and np.all(boxes[:, 3] > boxes[:, 1])
    target = shape if cover_shape is None else cover_shape
    if clip is not None:
        target = target.intersection(box(*clip))
        assert np.all(boxes[:, :2] >= np.array(clip[:2]) - 1e-12)
        assert np.all(boxes[:, 2:] <= np.array(clip[2:]) + 1e-12)
    u = union_of(boxes)
    assert target.difference(u).area <= 1e-6 * max(target.area, 1e-12)
    grown = shape.buffer(tol + margin + 1e-6, quad_segs=64)
    assert u.difference(grown).area <= 1e-6 * shape.area
    d = shapely.distance(shape, shapely.points(sample_points(boxes)))
    assert float(d.max(initial=0.0)) <= tol + margin + 1e-9 * max(1.0, math.sqrt(shape.area))


def ellipse_rings(center, radii, angle_deg, n: int = 1024):
    """Inscribed polygon of an ellipse and its sagitta bound (max gap to the true curve)."""
    t = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    a = math.radians(angle_deg)
    u, v = radii[0] * np.cos(t), radii[1] * np.sin(t)
    x = center[0] + u * math.cos(a) - v * math.sin(a)
    y = center[1] + u * math.sin(a) + v * math.cos(a)
    return Polygon(np.stack([x, y], axis=1)), max(radii) * (1 - math.cos(math.pi / n))


@st.composite
def star_polygons(draw, integer: bool = False):
    """Simple (star-shaped, usually non-convex) polygons; ``integer`` rounds the vertices,
    giving horizontal/vertical edges and vertices sharing a y."""
    n = draw(st.integers(3, 14))
    angles = np.sort(np.array(draw(st.lists(st.floats(0.0, 2 * math.pi - 1e-3), min_size=n,
                                            max_size=n, unique=True))))
    radii = np.array(draw(st.lists(st.floats(5.0, 80.0), min_size=n, max_size=n)))
    cx, cy = draw(st.floats(-20.0, 120.0)), draw(st.floats(-20.0, 120.0))
    pts = np.stack([cx + radii * np.cos(angles), cy + radii * np.sin(angles)], axis=1)
    if integer:
        pts = np.round(pts)
    poly = Polygon(pts)
    assume(poly.is_valid and poly.area > 10.0 and len(np.unique(pts, axis=0)) == n)
    assume(polygon_problem(pts) is None)
    return pts


@st.composite
def convex_polygons(draw):
    raw = np.array(draw(st.lists(st.tuples(st.floats(0.0, 100.0), st.floats(0.0, 100.0)),
                                 min_size=3, max_size=20)))
    hull = Polygon(raw).convex_hull if len(raw) >= 3 else None
    assume(hull is not None and hull.geom_type == "Polygon" and hull.area > 10.0)
    pts = np.array(hull.exterior.coords)[:-1]
    assume(polygon_problem(pts) is None)  # e.g. vertices 1e-44 apart: rejected as touching
    return pts


tolerances = st.floats(0.3, 6.0)
MAP_BOUNDS = (0.0, 0.0, 100.0, 100.0)


# --------------------------------------------------------------------------- polygons


@FAST
@given(star_polygons(), tolerances)
def test_star_polygon_guarantees(pts, tol):
    boxes = decompose_polygon(pts, tol)
    assert_guarantees(Polygon(pts), boxes, tol)


@FAST
@given(star_polygons(integer=True), tolerances)
def test_integer_polygon_guarantees(pts, tol):
    boxes = decompose_polygon(pts, tol)
    assert_guarantees(Polygon(pts), boxes, tol)


@FAST
@given(convex_polygons(), tolerances)
def test_convex_polygon_guarantees(pts, tol):
    boxes = decompose_polygon(pts, tol)
    assert_guarantees(Polygon(pts), boxes, tol)


@FAST
@given(star_polygons(), tolerances)
def test_polygon_clipped_to_map(pts, tol):
    poly = Polygon(pts)
    assume(poly.intersection(box(*MAP_BOUNDS)).area > 1.0)
    boxes = decompose_polygon(pts, tol, MAP_BOUNDS)
    assert_guarantees(poly, boxes, tol, clip=MAP_BOUNDS)


@FAST
@given(star_polygons())
def test_polygon_orientation_does_not_matter(pts):
    a = decompose_polygon(pts, 2.0)
    b = decompose_polygon(pts[::-1], 2.0)
    assert len(a) == len(b)
    assert union_of(a).symmetric_difference(union_of(b)).area < 1e-6 * Polygon(pts).area


def test_axis_aligned_rectangle_is_one_box():
    boxes = decompose_polygon([[10, 20], [60, 20], [60, 45], [10, 45]], 3.0)
    np.testing.assert_array_equal(boxes, [[10, 20, 60, 45]])


def test_rectilinear_polygon_is_exact_with_zero_tolerance():
    pts = np.array([[0, 0], [10, 0], [10, 2], [3, 2], [3, 10], [0, 10]], dtype=float)
    boxes = decompose_polygon(pts, 0.0)
    assert len(boxes) == 2
    assert union_of(boxes).symmetric_difference(Polygon(pts)).area == 0.0


@pytest.mark.parametrize("tol", [0.0, 0.9, 1.5])
def test_rectilinear_comb(tol):
    # five 2-wide teeth hanging from a bar, 2-wide gaps between them
    parts = [box(0, 8, 18, 10)] + [box(4 * k, 0, 4 * k + 2, 8) for k in range(5)]
    poly = shapely.unary_union(parts)
    pts = np.array(poly.exterior.coords)[:-1]
    boxes = decompose_polygon(pts, tol)
    assert_guarantees(poly, boxes, tol)
    if tol < 1:  # a gap's centre is 1 from the shape: it cannot be bridged
        assert union_of(boxes).symmetric_difference(poly).area < 1e-9
    if tol == 0:
        assert len(boxes) == 6
    else:
        assert len(boxes) <= 6


def test_diamond_needs_few_boxes():
    pts = [[50, 0], [100, 50], [50, 100], [0, 50]]
    boxes = decompose_polygon(pts, 3.0)
    assert_guarantees(Polygon(pts), boxes, 3.0)
    # a 45-degree edge allows strips of height 3 * sqrt(2): about 100 / 4.24 = 24 strips
    assert len(boxes) <= 26


def test_thin_slanted_bar_uses_cost_proportional_to_slope():
    # a 400-long, 4-wide bar rising at 5 degrees: strips of height ~ tol / sin(5 deg) along x
    a = math.radians(5.0)
    d, n = np.array([math.cos(a), math.sin(a)]), np.array([-math.sin(a), math.cos(a)])
    p0 = np.array([10.0, 10.0])
    pts = np.array([p0, p0 + 400 * d, p0 + 400 * d + 4 * n, p0 + 4 * n])
    boxes = decompose_polygon(pts, 2.0)
    assert_guarantees(Polygon(pts), boxes, 2.0)
    assert len(boxes) <= 25


def test_nonconvex_u_shape_has_two_arms():
    pts = np.array([[0, 0], [30, 0], [30, 30], [20, 30], [20, 10], [10, 10], [10, 30], [0, 30]],
                   dtype=float)
    boxes = decompose_polygon(pts, 3.0)
    assert_guarantees(Polygon(pts), boxes, 3.0)
    assert len(boxes) == 3


def test_spiral_polygon():
    # a thick square spiral: many intervals per strip and long non-convex chains
    path = [(0, 0), (60, 0), (60, 60), (10, 60), (10, 20), (40, 20), (40, 40), (30, 40)]
    line = shapely.LineString(path)
    poly = line.buffer(4.0, cap_style="flat", join_style="mitre", quad_segs=1)
    pts = np.array(poly.exterior.coords)[:-1]
    boxes = decompose_polygon(pts, 1.5)
    assert_guarantees(poly, boxes, 1.5)


def test_polygon_closing_point_is_accepted():
    boxes = decompose_polygon([[0, 0], [4, 0], [4, 3], [0, 3], [0, 0]], 1.0)
    np.testing.assert_array_equal(boxes, [[0, 0, 4, 3]])


@pytest.mark.parametrize(("pts", "pattern"), [
    ([[0, 0], [1, 1]], "at least 3"),
    ([[0, 0], [1, 1], [2, 2]], "zero area"),
    ([[0, 0], [10, 10], [10, 0], [0, 12]], r"points\[0\].*simple"),
    ([[0, 0], [4, 0], [4, 0], [0, 3]], r"points\[2\].*repeats"),
    ([[0, 0], [10, 0], [10, 10], [5, 0], [0, 10]], "simple"),  # vertex on an edge
    ([[0, 0], [10, 0], [5, 0], [5, 5]], "simple"),  # edge folding back
])
def test_invalid_polygons(pts, pattern):
    with pytest.raises(ValueError, match=pattern):
        decompose_polygon(pts, 1.0)


def test_slanted_polygon_needs_positive_tolerance():
    with pytest.raises(ValueError, match="tolerance > 0"):
        decompose_polygon([[0, 0], [10, 0], [0, 10]], 0.0)
    with pytest.raises(ValueError, match="boxes"):
        decompose_polygon([[0, 0], [1000, 0], [0, 1000]], 1e-4)


# --------------------------------------------------------------------------- ellipses


@FAST
@given(st.floats(0.0, 100.0), st.floats(0.0, 100.0), st.floats(2.0, 60.0),
       st.floats(2.0, 60.0), st.floats(-180.0, 180.0), tolerances)
def test_ellipse_guarantees(cx, cy, rx, ry, angle, tol):
    inner, sagitta = ellipse_rings((cx, cy), (rx, ry), angle)
    boxes = decompose_ellipse((cx, cy), (rx, ry), angle, tolerance=tol)
    assert_guarantees(inner, boxes, tol, margin=sagitta)
    # points exactly on the true curve are covered
    t = np.linspace(0, 2 * math.pi, 997)
    a = math.radians(angle)
    u, v = rx * np.cos(t), ry * np.sin(t)
    px = cx + u * math.cos(a) - v * math.sin(a)
    py = cy + u * math.sin(a) + v * math.cos(a)
    x, y, e = px[:, None], py[:, None], 1e-9
    inside = ((boxes[None, :, 0] - e <= x) & (x <= boxes[None, :, 2] + e)
              & (boxes[None, :, 1] - e <= y) & (y <= boxes[None, :, 3] + e))
    assert inside.any(axis=1).all()


@FAST
@given(st.floats(-30.0, 130.0), st.floats(-30.0, 130.0), st.floats(5.0, 60.0),
       st.floats(5.0, 60.0), st.floats(0.0, 180.0))
def test_ellipse_clipped_to_map(cx, cy, rx, ry, angle):
    inner, sagitta = ellipse_rings((cx, cy), (rx, ry), angle)
    assume(inner.intersection(box(*MAP_BOUNDS)).area > 1.0)
    boxes = decompose_ellipse((cx, cy), (rx, ry), angle, tolerance=2.0, bounds=MAP_BOUNDS)
    assert_guarantees(inner, boxes, 2.0, clip=MAP_BOUNDS, margin=sagitta)


@pytest.mark.parametrize("transposed", [False, True])
def test_each_sweep_orientation_alone(transposed):
    """Both sweeps (rows, and columns via the mirror image in y = x) keep the guarantees
    on their own, whichever one decompose_* ends up choosing."""
    from jaxplan.maps import shapes

    e = shapes.Ellipse(40.0, 55.0, 30.0, 12.0, math.radians(35.0))
    pts = np.array([[0, 0], [50, 10], [20, 20], [60, 50], [5, 40]], dtype=float)
    if transposed:
        ell = shapes.swap_xy(shapes.ellipse_strip_boxes(e.transposed(), 1.0, None))
        chains = shapes.link_chains(shapes.polygon_slabs(pts[:, ::-1]))
        poly = shapes.swap_xy(shapes.chains_to_boxes(chains, 1.0, None))
    else:
        ell = shapes.ellipse_strip_boxes(e, 1.0, None)
        poly = shapes.chains_to_boxes(shapes.link_chains(shapes.polygon_slabs(pts)), 1.0, None)
    inner, sagitta = ellipse_rings((40.0, 55.0), (30.0, 12.0), 35.0)
    assert_guarantees(inner, ell, 1.0, margin=sagitta)
    assert_guarantees(Polygon(pts), poly, 1.0)


def test_circle_box_count():
    boxes = decompose_ellipse((100, 100), (50, 50), 0.0, tolerance=3.0)
    inner, sagitta = ellipse_rings((100, 100), (50, 50), 0.0)
    assert_guarantees(inner, boxes, 3.0, margin=sagitta)
    assert len(boxes) <= 30


def test_ellipse_needs_positive_tolerance():
    with pytest.raises(ValueError, match="tolerance > 0"):
        decompose_ellipse((0, 0), (5, 5), 0.0, tolerance=0.0)


# --------------------------------------------------------------------------- boxes, merging


def test_box_is_clipped():
    np.testing.assert_array_equal(decompose_box((-5, 10), (20, 200), (0, 0, 100, 100)),
                                  [[0, 10, 20, 100]])
    assert decompose_box((200, 10), (220, 20), (0, 0, 100, 100)).shape == (0, 4)


def test_merge_exact():
    boxes = np.array([[0, 0, 1, 1], [0, 1, 1, 2], [1, 0, 2, 2], [5, 5, 6, 6], [5, 5.5, 6, 7]])
    np.testing.assert_array_equal(merge_exact(boxes), [[0, 0, 2, 2], [5, 5, 6, 7]])


# --------------------------------------------------------------------------- bitmaps


def rasterise(boxes: np.ndarray, shape: tuple[int, int], origin, res) -> np.ndarray:
    """Occupancy (H, W), row 0 = top, of pixel-aligned boxes."""
    h, _ = shape
    out = np.zeros(shape, dtype=int)
    for x0, y0, x1, y1 in boxes:
        j0, j1 = round((x0 - origin[0]) / res), round((x1 - origin[0]) / res)
        i0, i1 = round((y0 - origin[1]) / res), round((y1 - origin[1]) / res)
        out[h - i1:h - i0, j0:j1] += 1
    return out


def pixel_shape(occ: np.ndarray, origin, res):
    h, _ = occ.shape
    return shapely.unary_union([box(origin[0] + j * res, origin[1] + (h - 1 - i) * res,
                                    origin[0] + (j + 1) * res, origin[1] + (h - i) * res)
                                for i, j in np.argwhere(occ)])


@pytest.mark.parametrize("seed", range(8))
def test_bitmap_round_trip_exact(seed):
    rng = np.random.default_rng(seed)
    h, w = rng.integers(1, 40, size=2)
    occ = rng.random((h, w)) < rng.uniform(0.05, 0.95)
    origin, res = (float(rng.uniform(-5, 5)), float(rng.uniform(-5, 5))), 0.5
    boxes = occupancy_to_boxes(occ, origin, res)
    covered = rasterise(boxes, occ.shape, origin, res)
    np.testing.assert_array_equal(covered, occ.astype(int))  # exact, and no overlaps
    runs = sum(np.count_nonzero(np.diff(np.r_[0, row.astype(int), 0]) == 1) for row in occ)
    assert len(boxes) <= runs


def test_bitmap_blocks_are_few_boxes():
    occ = np.zeros((60, 80), dtype=bool)
    occ[5:25, 10:70] = True       # one rectangle
    occ[30:55, 20:30] = True      # another
    occ[30:40, 30:60] = True      # an L with the previous one
    boxes = occupancy_to_boxes(occ, (0, 0), 1.0)
    assert len(boxes) == 3
    np.testing.assert_array_equal(rasterise(boxes, occ.shape, (0, 0), 1.0), occ.astype(int))


def test_bitmap_rows_are_flipped():
    occ = np.zeros((4, 3), dtype=bool)
    occ[0, 0] = True  # top-left pixel
    boxes = occupancy_to_boxes(occ, (10.0, 20.0), 2.0)
    np.testing.assert_array_equal(boxes, [[10, 26, 12, 28]])


@pytest.mark.parametrize("seed", range(3))
def test_bitmap_with_tolerance(seed):
    rng = np.random.default_rng(100 + seed)
    # a rasterised disc and a slanted bar: staircases that tolerance merging flattens
    yy, xx = np.mgrid[0:60, 0:70]
    occ = ((xx - 30) ** 2 + (yy - 30) ** 2 < 20**2) | (np.abs(yy - 0.5 * xx - 5) < 2)
    occ &= rng.random(occ.shape) < 0.98
    exact = occupancy_to_boxes(occ, (0, 0), 0.5)
    loose = occupancy_to_boxes(occ, (0, 0), 0.5, tolerance=1.5)
    assert len(loose) < len(exact)
    assert_guarantees(pixel_shape(occ, (0, 0), 0.5), loose, 1.5)


def test_bitmap_clipped_to_bounds():
    occ = np.ones((10, 10), dtype=bool)
    boxes = occupancy_to_boxes(occ, (-5.0, -5.0), 1.0, bounds=(0, 0, 100, 100))
    np.testing.assert_array_equal(boxes, [[0, 0, 5, 5]])


GREY = np.array([[0, 100, 200, 255], [255, 0, 127, 128], [30, 30, 250, 0]], dtype=np.int64)


def write(path: Path, data: bytes | str) -> Path:
    path.write_bytes(data.encode() if isinstance(data, str) else data)
    return path


def test_read_pgm_p2(tmp_path):
    body = "\n".join(" ".join(str(v) for v in row) for row in GREY)
    f = write(tmp_path / "a.pgm", f"P2\n# a comment\n4 3\n255\n{body}\n")
    np.testing.assert_array_equal(read_bitmap(f), GREY < 127.5)
    np.testing.assert_array_equal(read_bitmap(f, threshold=0.9, invert=True), ~(GREY < 229.5))


def test_read_pgm_p5_8_and_16_bit(tmp_path):
    f8 = write(tmp_path / "a.pgm", b"P5 4 3\n#c\n255\n" + GREY.astype(np.uint8).tobytes())
    np.testing.assert_array_equal(read_bitmap(f8), GREY < 127.5)
    big = GREY * 257
    f16 = write(tmp_path / "b.pgm", b"P5\n4 3\n65535\n" + big.astype(">u2").tobytes())
    np.testing.assert_array_equal(read_bitmap(f16), big < 0.5 * 65535)


def test_read_pbm_p1_and_p4(tmp_path):
    bits = np.array([[1, 0, 1, 1, 0, 0, 0, 0, 1, 1], [0, 1, 0, 0, 1, 1, 1, 1, 0, 1]])
    spaced = "\n".join(" ".join(map(str, r)) for r in bits)
    f1 = write(tmp_path / "a.pbm", f"P1\n# comment\n10 2\n{spaced}\n")
    np.testing.assert_array_equal(read_bitmap(f1), bits == 1)
    compact = "".join("".join(map(str, r)) for r in bits)
    f1b = write(tmp_path / "b.pbm", f"P1 10 2 {compact[:7]}\n{compact[7:]}")
    np.testing.assert_array_equal(read_bitmap(f1b), bits == 1)
    packed = np.packbits(bits.astype(np.uint8), axis=1).tobytes()  # rows padded to 2 bytes
    f4 = write(tmp_path / "c.pbm", b"P4\n10 2\n" + packed)
    np.testing.assert_array_equal(read_bitmap(f4), bits == 1)
    np.testing.assert_array_equal(read_bitmap(f4, invert=True), bits == 0)


def test_readers_agree_with_pillow(tmp_path):
    pil = pytest.importorskip("PIL.Image")
    rng = np.random.default_rng(7)
    grey = rng.integers(0, 256, size=(13, 21)).astype(np.uint8)
    pil.fromarray(grey).save(tmp_path / "g.pgm")
    pil.fromarray(grey).save(tmp_path / "g.png")
    np.testing.assert_array_equal(read_bitmap(tmp_path / "g.pgm"), grey < 127.5)
    np.testing.assert_array_equal(read_bitmap(tmp_path / "g.png"), grey < 127.5)
    mono = pil.fromarray(grey).convert("1")
    mono.save(tmp_path / "m.pbm")
    mono.save(tmp_path / "m.png")
    black = np.asarray(mono.convert("L")) == 0
    np.testing.assert_array_equal(read_bitmap(tmp_path / "m.pbm"), black)
    np.testing.assert_array_equal(read_bitmap(tmp_path / "m.png"), black)


def test_png_without_pillow(tmp_path, monkeypatch):
    pil = pytest.importorskip("PIL.Image")
    pil.fromarray(np.zeros((2, 2), dtype=np.uint8)).save(tmp_path / "z.png")
    monkeypatch.setitem(sys.modules, "PIL", None)
    with pytest.raises(ConfigError, match=r"z\.png: reading PNG images needs pillow"):
        read_bitmap(tmp_path / "z.png")


@pytest.mark.parametrize(("data", "pattern"), [
    (b"P3\n1 1\n255\n0 0 0\n", "not a PBM"),
    (b"GIF89a", "not a PBM"),
    (b"P2\n2 2\n255\n0 0 0\n", "expected 4 pixels"),
    (b"P2\n2 2\n255\n0 0 0 0 0\n", "expected 4 pixels"),
    (b"P2\n2 2\n255\n0 0 0 x\n", "non-negative integers"),
    (b"P2\n2 2\n15\n0 0 0 16\n", "exceeds maxval"),
    (b"P2\n2\n", "truncated image header"),
    (b"P2\n0 2\n255\n", "dimensions must be positive"),
    (b"P2\n2 2\n70000\n0 0 0 0", "maxval"),
    (b"P5\n2 2\n255\n\x00\x00\x00", "expected 4 raster bytes"),
    (b"P4\n9 2\n\x00\x00\x00", "expected 4 raster bytes"),
    (b"P1\n2 2\n1 0 2 1", "0 or 1"),
])
def test_bad_images(tmp_path, data, pattern):
    f = write(tmp_path / "bad.pgm", data)
    with pytest.raises(ConfigError, match=r"bad\.pgm: .*" + pattern):
        read_bitmap(f)


# --------------------------------------------------------------------------- loader

HEADER = """\
[map]
name = "t"
width = 100.0
height = 80.0
start = [5.0, 5.0]
goal = [95.0, 75.0]
"""


def test_load_full_map(tmp_path):
    occ = np.zeros((10, 20), dtype=np.uint8) + 255
    occ[2:5, 3:9] = 0
    (tmp_path / "img").mkdir()
    write(tmp_path / "img" / "room.pgm", b"P5 20 10 255\n" + occ.tobytes())
    f = write(tmp_path / "m.toml", HEADER + """\
tolerance = 2.0
description = "everything"

[[box]]
min = [10.0, 10.0]
max = [20.0, 30.0]

[[box]]
min = [-10.0, 60.0]
max = [10.0, 100.0]

[[polygon]]
points = [[40, 10], [60, 10], [50, 30]]

[[ellipse]]
center = [80.0, 40.0]
radii = [10.0, 5.0]
angle = 30.0

[[bitmap]]
file = "img/room.pgm"
origin = [30.0, 50.0]
resolution = 1.0
""")
    m = load_map(f)
    assert isinstance(m, Map)
    assert (m.name, m.width, m.height, m.start, m.goal, m.tolerance) == (
        "t", 100.0, 80.0, (5.0, 5.0), (95.0, 75.0), 2.0)
    assert m.source == str(f)
    assert list(m.shape_boxes) == ["box", "polygon", "ellipse", "bitmap"]
    assert m.shape_boxes["box"] == (2, 2)
    assert m.shape_boxes["bitmap"] == (1, 1)
    assert sum(b for _, b in m.shape_boxes.values()) == m.num_boxes
    assert m.boxes.dtype == np.float64 and m.boxes.shape == (m.num_boxes, 4)
    np.testing.assert_array_equal(m.boxes[1], [0, 60, 10, 80])  # clipped to the map
    np.testing.assert_array_equal(m.boxes[-1], [33, 55, 39, 58])  # rows flipped
    assert np.all(m.boxes[:, :2] >= 0) and np.all(m.boxes[:, 2] <= 100)
    assert np.all(m.boxes[:, 3] <= 80)
    assert "boxes" in m.summary()


def test_parse_map_defaults():
    import tomllib

    m = parse_map(tomllib.loads(HEADER), "mem.toml")
    assert m.tolerance == 3.0 and m.num_boxes == 0 and m.shape_boxes == {}
    assert m.boxes.shape == (0, 4)


def test_missing_map_file(tmp_path):
    with pytest.raises(ConfigError, match=r"nope\.toml: cannot read map file"):
        load_map(tmp_path / "nope.toml")


def test_non_utf8_map_file(tmp_path):
    f = write(tmp_path / "m.toml", b"\xff\xfe[map]")
    with pytest.raises(ConfigError, match=r"m\.toml: not UTF-8"):
        load_map(f)


BOX = "[[box]]\nmin = [1.0, 1.0]\nmax = [2.0, 2.0]\n"
TRI = "[[polygon]]\npoints = [[1, 1], [9, 1], [5, 9]]\n"
ELL = "[[ellipse]]\ncenter = [50, 40]\nradii = [5, 3]\n"
IMG = '[[bitmap]]\nfile = "i.pgm"\norigin = [0, 0]\nresolution = 1.0\n'

ERROR_CASES = [
    ("[map\nname = 1", "", "TOML syntax error"),
    (HEADER + "[[circle]]\nr = 1\n", "circle", "unknown key"),
    (HEADER + "colour = 1\n", "map.colour", "unknown key"),
    (HEADER.replace('name = "t"\n', ""), "map.name", "missing required field"),
    ("[[box]]\nmin = [0, 0]\nmax = [1, 1]\n", "map", "missing required field"),
    ("map = 3\n", "map", "expected a table"),
    (HEADER.replace("width = 100.0", 'width = "100"'), "map.width", "expected a number"),
    (HEADER.replace("width = 100.0", "width = nan"), "map.width", "must be finite"),
    (HEADER.replace("width = 100.0", "width = 0.0"), "map.width", "must be > 0"),
    (HEADER.replace("height = 80.0", "height = -1"), "map.height", "must be > 0"),
    (HEADER + "tolerance = -1.0\n", "map.tolerance", "must be >= 0"),
    (HEADER.replace("start = [5.0, 5.0]", "start = [inf, 5.0]"), "map.start[0]", "finite"),
    (HEADER.replace("start = [5.0, 5.0]", "start = [5.0]"), "map.start", "list of 2"),
    (HEADER.replace("start = [5.0, 5.0]", "start = [5.0, 81.0]"), "map.start", "inside"),
    (HEADER.replace("goal = [95.0, 75.0]", "goal = [-1, 5]"), "map.goal", "inside"),
    ("box = 3\n" + HEADER, "box", "expected an array of tables"),
    (HEADER + BOX + "[[box]]\nmin = [5, 5]\nmax = [5, 9]\n", "box[1].max", "greater than min"),
    (HEADER + "[[box]]\nmin = [5, 5]\nmax = [9, 1]\n", "box[0].max", "y: max 1 <= min 5"),
    (HEADER + "[[box]]\nmin = [101, 5]\nmax = [109, 9]\n", "box[0]", "entirely outside"),
    (HEADER + "[[box]]\nmin = [-9, 5]\nmax = [0, 9]\n", "box[0]", "entirely outside"),
    (HEADER + BOX + "colour = 1\n", "box[0].colour", "unknown key"),
    (HEADER + "[[box]]\nmin = [1, true]\nmax = [2, 2]\n", "box[0].min[1]", "expected a number"),
    (HEADER + "[[polygon]]\npoints = [[1, 1], [2, 2]]\n", "polygon[0].points", "at least 3"),
    (HEADER + "[[polygon]]\npoints = 5\n", "polygon[0].points", "list of"),
    (HEADER + "[[polygon]]\n", "polygon[0].points", "missing required field"),
    (HEADER + TRI + "[[polygon]]\npoints = [[1, 1], [2, 2], [3, 3]]\n", "polygon[1].points",
     "zero area"),
    (HEADER + "[[polygon]]\npoints = [[0, 0], [10, 10], [10, 0], [0, 12]]\n",
     "polygon[0].points[0]", "simple"),
    (HEADER + "[[polygon]]\npoints = [[0, 0], [10, 0], [10, 0], [0, 10]]\n",
     "polygon[0].points[2]", "repeats"),
    (HEADER + "[[polygon]]\npoints = [[0, 0], [10, 0], [1]]\n", "polygon[0].points[2]",
     "list of 2"),
    (HEADER + "[[polygon]]\npoints = [[0, 0], [10, 0], [1, nan]]\n", "polygon[0].points[2][1]",
     "finite"),
    (HEADER + "[[polygon]]\npoints = [[200, 0], [210, 0], [205, 9]]\n", "polygon[0]",
     "entirely outside"),
    (HEADER + "tolerance = 0.0\n" + TRI, "polygon[0]", "tolerance > 0"),
    (HEADER + "tolerance = 1e-7\n" + TRI, "polygon[0]", "boxes"),
    (HEADER + ELL.replace("[5, 3]", "[5, 0]"), "ellipse[0].radii[1]", "must be > 0"),
    (HEADER + ELL.replace("[5, 3]", "[-5, 3]"), "ellipse[0].radii[0]", "must be > 0"),
    (HEADER + ELL.replace("[50, 40]", "[150, 40]"), "ellipse[0]", "entirely outside"),
    (HEADER + ELL + "angle = inf\n", "ellipse[0].angle", "finite"),
    (HEADER + "tolerance = 0.0\n" + ELL, "ellipse[0]", "tolerance > 0"),
    (HEADER + IMG.replace("i.pgm", "missing.pgm"), "bitmap[0].file", "cannot read image"),
    (HEADER + IMG.replace("i.pgm", "junk.pgm"), "bitmap[0].file", "not a PBM"),
    (HEADER + IMG.replace("i.pgm", "short.pgm"), "bitmap[0].file", "expected 9 pixels"),
    (HEADER + IMG.replace("1.0", "0.0"), "bitmap[0].resolution", "must be > 0"),
    (HEADER + IMG.replace("[0, 0]", "[100, 0]"), "bitmap[0].origin", "entirely outside"),
    (HEADER + IMG + "threshold = 1.5\n", "bitmap[0].threshold", "must be <= 1"),
    (HEADER + IMG + "invert = 1\n", "bitmap[0].invert", "true or false"),
    (HEADER + IMG.replace('file = "i.pgm"\n', ""), "bitmap[0].file", "missing required"),
]


@pytest.mark.parametrize(("text", "field", "problem"), ERROR_CASES)
def test_map_errors(tmp_path, text, field, problem):
    write(tmp_path / "i.pgm", b"P2 3 3 1\n0 1 0\n1 1 1\n0 0 0\n")
    write(tmp_path / "junk.pgm", b"hello")
    write(tmp_path / "short.pgm", b"P2 3 3 1\n0 1 0 1\n")
    f = write(tmp_path / "bad_map.toml", text)
    where = f"{re.escape(str(f))}: " + (f"{re.escape(field)}: " if field else "")
    with pytest.raises(ConfigError, match="^" + where + ".*" + re.escape(problem)) as info:
        load_map(f)
    assert "\n" not in str(info.value)
    assert info.value.field == field


def test_valid_bitmap_map_loads(tmp_path):
    write(tmp_path / "i.pgm", b"P2 3 3 1\n0 1 0\n1 1 1\n0 0 0\n")
    m = load_map(write(tmp_path / "m.toml", HEADER + IMG))
    # dark pixels: top row's ends and the whole bottom row (y in [0, 1])
    assert m.shape_boxes == {"bitmap": (1, 3)}
    assert sorted(map(tuple, m.boxes.tolist())) == [(0, 0, 3, 1), (0, 2, 1, 3), (2, 2, 3, 3)]


CONFIG_MAPS = sorted((ROOT / "configs" / "maps").glob("*.toml"))


@pytest.mark.parametrize("path", CONFIG_MAPS or [None], ids=lambda p: p.name if p else "none")
def test_shipped_maps_load(path):
    if path is None:
        pytest.skip("no configs/maps/*.toml yet")
    m = load_map(path)
    assert m.num_boxes > 0
    assert np.all(m.boxes[:, 2] > m.boxes[:, 0]) and np.all(m.boxes[:, 3] > m.boxes[:, 1])
    assert np.all(m.boxes[:, :2] >= 0) and np.all(m.boxes[:, 2] <= m.width)
    assert np.all(m.boxes[:, 3] <= m.height)
