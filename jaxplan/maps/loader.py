"""Map TOML files -> :class:`~jaxplan.maps.types.Map` (see ``docs/maps.md`` for the format).

Every problem with the input is a :class:`~jaxplan.errors.ConfigError` whose message is
one line ``file: field: problem``, the field being a path such as ``polygon[3].points[2]``.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from jaxplan.errors import ConfigError, Fields, beyond, check_vector
from jaxplan.limits import MAX_COORDINATE as C
from jaxplan.maps.bitmap import occupancy_to_boxes, read_bitmap
from jaxplan.maps.movingai import load_octile_map
from jaxplan.maps.shapes import (
    Bounds,
    Ellipse,
    box_overlaps,
    decompose_box,
    decompose_ellipse,
    decompose_polygon,
    drop_closing_point,
    empty_boxes,
    polygon_overlaps,
    polygon_problem,
)
from jaxplan.maps.types import Map

KINDS = ("box", "polygon", "ellipse", "bitmap")
DEFAULT_TOLERANCE = 3.0


def load_map(path: str | Path) -> Map:
    """Read, validate and decompose the map file at ``path``: a map TOML file, or a Moving AI
    octile ``.map`` file (:mod:`jaxplan.maps.movingai`)."""
    file = str(path)
    if Path(path).suffix.lower() == ".map":
        return load_octile_map(path)
    try:
        raw = Path(path).read_bytes()
    except OSError as e:
        raise ConfigError(file, "", f"cannot read map file: {e.strerror or e}") from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as e:
        raise ConfigError(file, "", f"not UTF-8 text (byte {e.start})") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(file, "", f"TOML syntax error: {e}") from None
    return parse_map(data, file, Path(path).parent)


def parse_map(data: Mapping[str, Any], file: str = "<memory>",
              base_dir: str | Path | None = None) -> Map:
    """Validate an already parsed map table and decompose its shapes into boxes.

    ``base_dir`` is where relative bitmap paths are looked up (default: the current folder).
    The boxes are ``(B, 4)``, kinds in the order box, polygon, ellipse, bitmap, and shapes
    in file order within a kind.
    """
    top = Fields(file, "", data)
    header = top.table_of("map")
    tables = {kind: top.list_of_tables(kind) for kind in KINDS}
    top.done()

    name = header.string("name")
    width = header.number("width", min=0, strict_min=True, bound=C)
    height = header.number("height", min=0, strict_min=True, bound=C)
    start = _point_inside(header, "start", width, height)
    goal = _point_inside(header, "goal", width, height)
    tol = header.number("tolerance", DEFAULT_TOLERANCE, min=0)
    header.string("description", "")
    header.done()

    bounds = (0.0, 0.0, width, height)
    folder = Path(base_dir) if base_dir is not None else Path.cwd()
    parsers: dict[str, Callable[[Fields], np.ndarray]] = {
        "box": lambda t: _parse_box(t, bounds),
        "polygon": lambda t: _parse_polygon(t, tol, bounds),
        "ellipse": lambda t: _parse_ellipse(t, tol, bounds),
        "bitmap": lambda t: _parse_bitmap(t, tol, bounds, folder),
    }
    parts: list[np.ndarray] = []
    counts: dict[str, tuple[int, int]] = {}
    for kind in KINDS:
        if not tables[kind]:
            continue
        boxes = [parsers[kind](t) for t in tables[kind]]
        counts[kind] = (len(boxes), sum(len(b) for b in boxes))
        parts.extend(boxes)
    all_boxes = np.concatenate(parts, axis=0) if parts else empty_boxes()
    return Map(name=name, width=width, height=height, boxes=all_boxes, start=start, goal=goal,
               source=file, shape_boxes=counts, tolerance=tol)


def _point_inside(f: Fields, key: str, width: float, height: float) -> tuple[float, float]:
    x, y = f.point(key)
    if not (0.0 <= x <= width and 0.0 <= y <= height):
        raise f.error(key, f"must lie inside the map [0, {width:g}] x [0, {height:g}], "
                      f"got ({x:g}, {y:g})")
    return x, y


def _outside(f: Fields, bounds: Bounds) -> ConfigError:
    return ConfigError(f.file, f.prefix, f"lies entirely outside the map "
                       f"[0, {bounds[2]:g}] x [0, {bounds[3]:g}]")


def _decomposed(f: Fields, make: Callable[[], np.ndarray]) -> np.ndarray:
    """Run a decomposition, turning its ``ValueError`` into a ConfigError on the shape."""
    try:
        return make()
    except ValueError as e:
        raise ConfigError(f.file, f.prefix, str(e)) from None


def _parse_box(f: Fields, bounds: Bounds) -> np.ndarray:
    lo, hi = f.point("min", bound=C), f.point("max", bound=C)
    f.done()
    for axis, label in enumerate("xy"):
        if hi[axis] <= lo[axis]:
            raise f.error("max", f"must be greater than min in both axes "
                          f"({label}: max {hi[axis]:g} <= min {lo[axis]:g})")
    if not box_overlaps(lo, hi, bounds):
        raise _outside(f, bounds)
    return decompose_box(lo, hi, bounds)


def _parse_polygon(f: Fields, tol: float, bounds: Bounds) -> np.ndarray:
    raw = f.raw("points")
    f.done()
    key = f.name("points")
    if not isinstance(raw, list):
        raise f.error("points", "expected a list of [x, y] points")
    if len(raw) < 3:
        raise f.error("points", f"a polygon needs at least 3 points, got {len(raw)}")
    pts = np.array([check_vector(p, 2, f.file, f"{key}[{j}]", bound=C) for j, p in enumerate(raw)])
    pts = drop_closing_point(pts)
    problem = polygon_problem(pts)
    if problem is not None:
        idx, msg = problem
        raise ConfigError(f.file, key if idx is None else f"{key}[{idx}]", msg)
    if not polygon_overlaps(pts, bounds):
        raise _outside(f, bounds)
    return _decomposed(f, lambda: decompose_polygon(pts, tol, bounds))


def _parse_ellipse(f: Fields, tol: float, bounds: Bounds) -> np.ndarray:
    center = f.point("center", bound=C)
    radii = f.vector("radii", 2, bound=C)
    angle = f.number("angle", 0.0)
    f.done()
    for k, r in enumerate(radii):
        if r <= 0:
            raise ConfigError(f.file, f"{f.name('radii')}[{k}]", f"must be > 0, got {r:g}")
    if not Ellipse(center[0], center[1], radii[0], radii[1], math.radians(angle)).overlaps(bounds):
        raise _outside(f, bounds)
    return _decomposed(f, lambda: decompose_ellipse(center, radii, angle, tolerance=tol,
                                                    bounds=bounds))


def _parse_bitmap(f: Fields, tol: float, bounds: Bounds, folder: Path) -> np.ndarray:
    name = f.string("file")
    origin = f.point("origin", bound=C)
    res = f.number("resolution", min=0, strict_min=True, bound=C)
    threshold = f.number("threshold", 0.5, min=0, max=1)
    invert = f.boolean("invert", False)
    f.done()
    if not name:
        raise f.error("file", "must name an image file")
    path = folder / name
    try:
        occ = read_bitmap(path, threshold, invert)
    except ConfigError as e:
        raise f.error("file", f"{path}: {e.problem}") from None
    h, w = occ.shape
    lo, hi = origin, (origin[0] + w * res, origin[1] + h * res)
    if max(abs(hi[0]), abs(hi[1])) > C:
        raise f.error("resolution", f"the {w} x {h} image at resolution {res:g} reaches "
                      f"({hi[0]:g}, {hi[1]:g}): " + beyond(C, max(abs(hi[0]), abs(hi[1]))))
    if not box_overlaps(lo, hi, bounds):
        raise f.error("origin", f"the {w} x {h} image at resolution {res:g} covers "
                      f"[{lo[0]:g}, {hi[0]:g}] x [{lo[1]:g}, {hi[1]:g}], entirely outside the "
                      f"map [0, {bounds[2]:g}] x [0, {bounds[3]:g}]")
    return _decomposed(f, lambda: occupancy_to_boxes(occ, origin, res, tol, bounds))
