"""Fixed-capacity paths and the multi-stage planner's path operators."""

from __future__ import annotations

from typing import NamedTuple

import chex


class Path(NamedTuple):
    """A polyline with a fixed capacity.

    ``points[0]`` is the robot's position, ``points[length - 1]`` the goal; rows at and after
    ``length`` are padding (their content is unspecified but finite).
    """

    points: chex.Array  # (P, 2)
    length: chex.Array  # () int32, number of valid points (>= 1)
