"""Maps: TOML map files, shape decomposition into axis-aligned boxes, occupancy images.

See ``docs/maps.md`` for the file format and the decomposition guarantees.
"""

from jaxplan.maps.bitmap import occupancy_to_boxes, read_bitmap
from jaxplan.maps.loader import load_map, parse_map
from jaxplan.maps.shapes import (
    decompose_box,
    decompose_ellipse,
    decompose_polygon,
    merge_exact,
    polygon_problem,
)
from jaxplan.maps.types import Map

__all__ = [
    "Map",
    "decompose_box",
    "decompose_ellipse",
    "decompose_polygon",
    "load_map",
    "merge_exact",
    "occupancy_to_boxes",
    "parse_map",
    "polygon_problem",
    "read_bitmap",
]
