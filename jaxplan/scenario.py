"""Scenarios: a map, the robot, the environment (movers, hidden obstacles) and the clock.

Parsed at the boundary from TOML into frozen dataclasses (see ``docs/scenarios.md`` for the
format and for every modelling choice the paper leaves open). The core never reads files: it
gets :class:`jaxplan.world.WorldParams`, the padded array form built by
:func:`jaxplan.world.make_params`.
"""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

import numpy as np

from jaxplan import configs, limits
from jaxplan.errors import ConfigError, Fields
from jaxplan.limits import MAX_COORDINATE as C
from jaxplan.maps import Map, load_map

MOVER_MODELS = ("random-turns", "brownian")
ROBOT_SHAPES = ("point", "square")


@dataclasses.dataclass(frozen=True)
class Robot:
    size: float = 10.0  # side of the square robot (world units)
    speed: float = 150.0  # units per simulated second
    # Feasibility: "point" is the paper's feas() (the robot is a point: obstacles are not
    # inflated); "square" plans for the square (obstacles inflated by half the size). Contacts
    # are measured with the square against the true obstacles either way.
    shape: str = "square"


@dataclasses.dataclass(frozen=True)
class Clock:
    dt: float = 0.05  # simulated seconds per tick
    cutoff: float = 300.0  # a trial that has not reached the goal by then fails


@dataclasses.dataclass(frozen=True)
class Movers:
    count: int = 0
    size: float = 10.0
    speed_min: float = 0.10  # fraction of the robot's speed
    speed_max: float = 0.55
    model: str = "random-turns"
    turn_interval: float = 1.0  # random-turns: mean seconds between new random headings
    heading_noise: float = 1.0  # brownian: heading diffusion, rad / sqrt(s)


@dataclasses.dataclass(frozen=True)
class Sensing:
    radius: float = 60.0  # hidden obstacles become known within this distance of the robot
    unknown: bool = False  # every static obstacle starts hidden


@dataclasses.dataclass(frozen=True, eq=False)
class Scenario:
    name: str
    map: Map
    start: tuple[float, float]
    goal: tuple[float, float]
    robot: Robot
    clock: Clock
    movers: Movers
    sensing: Sensing
    hidden: np.ndarray  # (H, 4) extra obstacles, unknown until sensed
    source: str = "<memory>"
    description: str = ""
    # The cost model's beta (jaxplan.cost.check_price): a check costs 1 + beta x (known
    # obstacles) time units. A property of the computer the planners ran on, not of the world,
    # so no scenario file sets it: a calibration does (with_check_price).
    check_price_per_box: float = 0.0

    @property
    def max_ticks(self) -> int:
        return int(round(self.clock.cutoff / self.clock.dt))

    def with_robot_speed(self, speed: float | None) -> Scenario:
        """This scenario with the robot's speed replaced (itself when ``speed`` is None): the
        one place a calibration's fitted speed is applied (reproductions, sweeps, the API)."""
        if speed is None:
            return self
        return dataclasses.replace(self, robot=dataclasses.replace(self.robot, speed=speed))

    def with_check_price(self, per_box: float | None) -> Scenario:
        """This scenario with the cost model's check price per known obstacle replaced
        (itself when ``per_box`` is None): where a calibration's fitted beta is applied."""
        if per_box is None:
            return self
        return dataclasses.replace(self, check_price_per_box=float(per_box))

    def summary(self) -> str:
        env = []
        if self.movers.count:
            m = self.movers
            env.append(f"{m.count} movers of size {m.size:g} at {m.speed_min:.0%}-"
                       f"{m.speed_max:.0%} of the robot's speed ({m.model})")
        if len(self.hidden):
            env.append(f"{len(self.hidden)} hidden obstacles")
        if self.sensing.unknown:
            env.append("every static obstacle unknown until sensed")
        if len(self.hidden) or self.sensing.unknown:
            env.append(f"sensing radius {self.sensing.radius:g}")
        return "\n".join([
            f"scenario {self.name}: {self.description}".rstrip(": "),
            "  " + self.map.summary(),
            f"  start {self.start}, goal {self.goal}, straight-line distance "
            f"{float(np.hypot(*np.subtract(self.goal, self.start))):.1f}",
            f"  robot {self.robot.size:g} units ({self.robot.shape} for planning) at "
            f"{self.robot.speed:g} units/s; "
            f"dt {self.clock.dt:g} s, cutoff {self.clock.cutoff:g} s ({self.max_ticks} ticks)",
            "  environment: " + ("; ".join(env) if env else "static"),
        ])


def contents_sha256(name_or_path: str) -> str:
    """SHA-256 of the files a scenario's results depend on: the scenario file, its map file
    and, for a map TOML file, the images of its ``[[bitmap]]`` entries (read as bytes, not
    parsed into a scenario: about a millisecond). A file that cannot be read adds its name."""
    h = hashlib.sha256()

    def add(label: str, file: Path) -> None:
        h.update(label.encode() + b"\0" + str(file.name).encode() + b"\0")
        try:
            h.update(file.read_bytes())
        except OSError:
            h.update(b"unreadable")

    path = configs.resolve(name_or_path, "scenarios")
    add("scenario", path)
    ref = (configs.read_toml(path).get("scenario") or {}).get("map")
    if isinstance(ref, str):
        map_path = configs.resolve(ref, "maps", path.parent)
        add("map", map_path)
        if map_path.suffix.lower() != ".map":
            for entry in configs.read_toml(map_path).get("bitmap") or []:
                if isinstance(entry, dict) and isinstance(entry.get("file"), str):
                    add("bitmap", map_path.parent / entry["file"])
    return h.hexdigest()


def load_scenario(name_or_path: str) -> Scenario:
    """Load a built-in scenario by name or a scenario TOML file by path."""
    path = configs.resolve(name_or_path, "scenarios")
    return parse_scenario(configs.read_toml(path), str(path), path.parent)


def parse_scenario(data: dict, file: str, base_dir: Path | None = None) -> Scenario:
    top = Fields(file, "", data)
    sc = top.table_of("scenario")
    name = sc.string("name")
    map_ref = sc.string("map")
    try:
        map_path = configs.resolve(map_ref, "maps", base_dir)
    except ConfigError as e:  # unknown map name or missing file: blame the scenario's field
        raise ConfigError(file, "scenario.map", e.problem) from None
    the_map = load_map(map_path)  # errors inside the map file name that file
    description = sc.string("description", "")
    start = sc.point("start", the_map.start)
    goal = sc.point("goal", the_map.goal)
    sc.done()

    robot = _robot(top)
    clock = _clock(top)
    movers = _movers(top, robot)
    sensing = _sensing(top)
    hidden = _hidden(top, the_map)
    top.done()

    s = Scenario(name=name, map=the_map, start=start, goal=goal, robot=robot, clock=clock,
                 movers=movers, sensing=sensing, hidden=hidden, source=file,
                 description=description)
    _check_endpoints(s, file)
    _check_movers_fit(s, file)
    return s


def _robot(top: Fields) -> Robot:
    t = top.table_of("robot", {})
    r = Robot(size=t.number("size", Robot.size, min=0, strict_min=True, bound=C),
              speed=t.number("speed", Robot.speed, min=0, strict_min=True,
                             max=limits.MAX_ROBOT_SPEED),
              shape=t.string("shape", Robot.shape, choices=ROBOT_SHAPES))
    t.done()
    return r


def _clock(top: Fields) -> Clock:
    t = top.table_of("clock", {})
    c = Clock(dt=t.number("dt", Clock.dt, min=0, strict_min=True, max=10.0),
              cutoff=t.number("cutoff", Clock.cutoff, min=0, strict_min=True))
    t.done()
    if c.dt > c.cutoff:
        raise t.error("dt", f"must be <= cutoff ({c.cutoff:g} s), got {c.dt:g}")
    if c.cutoff / c.dt > 10_000_000:
        raise t.error("cutoff", f"cutoff / dt = {c.cutoff / c.dt:.0f} ticks is too many")
    return c


def _movers(top: Fields, robot: Robot) -> Movers:
    if not top.has("movers"):
        return Movers()
    t = top.table_of("movers")
    m = Movers(count=t.integer("count", min=0, max=limits.MAX_MOVERS),
               size=t.number("size", robot.size, min=0, strict_min=True, bound=C),
               speed_min=t.number("speed_min", Movers.speed_min, min=0,
                                  max=limits.MAX_MOVER_SPEED),
               speed_max=t.number("speed_max", Movers.speed_max, min=0,
                                  max=limits.MAX_MOVER_SPEED),
               model=t.string("model", Movers.model, choices=MOVER_MODELS),
               turn_interval=t.number("turn_interval", Movers.turn_interval, min=0,
                                      strict_min=True),
               heading_noise=t.number("heading_noise", Movers.heading_noise, min=0))
    if m.speed_max < m.speed_min:
        raise t.error("speed_max", f"must be >= speed_min ({m.speed_min:g}), got {m.speed_max:g}")
    t.done()
    return m


def _sensing(top: Fields) -> Sensing:
    t = top.table_of("sensing", {})
    s = Sensing(radius=t.number("radius", Sensing.radius, min=0, bound=C),
                unknown=t.boolean("unknown", Sensing.unknown))
    t.done()
    return s


def _hidden(top: Fields, the_map: Map) -> np.ndarray:
    rows = []
    for t in top.list_of_tables("hidden"):
        lo, hi = t.point("min", bound=C), t.point("max", bound=C)
        for k, axis in enumerate("xy"):
            if hi[k] <= lo[k]:
                raise t.error("max", f"max {axis} ({hi[k]:g}) must exceed min {axis} ({lo[k]:g})")
        if hi[0] < 0 or hi[1] < 0 or lo[0] > the_map.width or lo[1] > the_map.height:
            raise t.error("min", "box lies outside the map")
        t.done()
        rows.append([*lo, *hi])
    return np.asarray(rows, np.float64).reshape(-1, 4)


def _check_endpoints(s: Scenario, file: str) -> None:
    half = s.robot.size / 2
    boxes = np.concatenate([s.map.boxes, s.hidden]).reshape(-1, 4)
    for field, p in (("start", s.start), ("goal", s.goal)):
        x, y = p
        if not (half < x < s.map.width - half and half < y < s.map.height - half):
            raise ConfigError(file, f"scenario.{field}",
                              f"{p} is outside the map (the robot needs more than {half:g} "
                              f"units of margin inside {s.map.width:g} x {s.map.height:g})")
        inside = ((x >= boxes[:, 0] - half) & (x <= boxes[:, 2] + half)
                  & (y >= boxes[:, 1] - half) & (y <= boxes[:, 3] + half))
        if inside.any():
            b = boxes[int(np.argmax(inside))]
            raise ConfigError(file, f"scenario.{field}",
                              f"{p} puts the robot inside obstacle {b.tolist()}")


def placement_fraction(s: Scenario, grid: int = 256) -> float:
    """The fraction of a ``grid x grid`` lattice of the map where a mover's centre may start
    under :func:`jaxplan.world.dynamics`' placement rule: inside the map by its half-size, off
    every obstacle (hidden ones too) inflated by its half-size, and farther than its half-size
    plus 1.5 robot sizes from the start and the goal (in the max norm)."""
    h = s.movers.size / 2
    xs = (np.arange(grid) + 0.5) / grid * s.map.width
    ys = (np.arange(grid) + 0.5) / grid * s.map.height
    ok = np.ones((grid, grid), bool)  # [y, x]
    ok[:, (xs < h) | (xs > s.map.width - h)] = False
    ok[(ys < h) | (ys > s.map.height - h), :] = False
    keep = h + 1.5 * s.robot.size
    rects = [(*p, *p) for p in (s.start, s.goal)]
    grow = [keep] * 2
    for b in np.concatenate([s.map.boxes, s.hidden]).reshape(-1, 4):
        rects.append(tuple(b))
        grow.append(h)
    for (x0, y0, x1, y1), g in zip(rects, grow, strict=True):
        i0, i1 = np.searchsorted(xs, x0 - g), np.searchsorted(xs, x1 + g, side="right")
        j0, j1 = np.searchsorted(ys, y0 - g), np.searchsorted(ys, y1 + g, side="right")
        ok[j0:j1, i0:i1] = False
    return float(ok.mean())


def _check_movers_fit(s: Scenario, file: str) -> None:
    m = s.movers
    if not m.count:
        return
    if m.size >= min(s.map.width, s.map.height):
        raise ConfigError(file, "movers.size", f"a mover of size {m.size:g} does not fit the "
                          f"{s.map.width:g} x {s.map.height:g} map")
    frac = placement_fraction(s)
    if frac < limits.MIN_PLACEMENT_FRACTION:
        raise ConfigError(file, "movers.size",
                          f"movers of size {m.size:g} fit on only {100 * frac:.2f} % of the "
                          f"map (off the obstacles, away from start and goal); the placement "
                          f"needs at least {100 * limits.MIN_PLACEMENT_FRACTION:g} %")
