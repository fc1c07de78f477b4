"""The documented bounds of every size and number the command line and the config files take.

Each limit is one that finishes: the largest allowed input runs, with a progress display
(plain lines every 10 s when stderr is not a terminal). A value outside its bound is a
:class:`~jaxplan.errors.ConfigError` (one line, exit code 2) before anything is compiled.
"""

from __future__ import annotations

import math

from jaxplan.errors import ConfigError

MAX_SEED = 2**32 - 1
"""Seeds are ``0 <= seed < 2**32``: ``jax.random.key`` keeps 32 bits of the seed (2**32 gives
the same key as 0), and larger Python ints overflow."""
MAX_TRIAL_INDEX = 2**32 - 1  # trial i uses fold_in(key, i) with a uint32 i
MAX_TRIALS = 100_000
"""Trials per run, reproduce cell or sweep value: `jaxplan run --trials 100000` ran ~47
office-dynamic trials per second on this project's 2-core machine (~35 min for all)."""
MAX_BATCH = 1_024
"""Slots of one vmapped program: `jaxplan run --trials 1024 --batch 1024 --workers 1` ran in
58 s with a 977 MB peak on this project's 2-core machine."""
MAX_WORKERS = 256  # threads
MAX_GRID_VALUES = 1_000  # values of a sweep grid
MAX_SWEEP_ITEMS = 200_000
"""Values x trials of one sweep: office-dynamic items ran at ~30 per second on this project's
2-core machine (one-trial programs on 2 threads), so the largest sweep takes ~2 hours."""
MAX_CHECKS_PER_SECOND = 100_000.0
"""The cost model's budget (time units per simulated second; jaxplan.cost), 11x the calibrated
9,000: `jaxplan run --trials 2 --checks-per-second 100000` took 15 s (multi-stage) and 17 s
(MP-RRT-adv, `--calibration paper`), compilation included."""
MAX_NN_WEIGHT = 1_000.0
"""Time units per node a nearest-neighbour lookup scans (the calibrated value is 0.08)."""
MAX_RENDER_STEPS = 100_000  # `jaxplan render --steps 100000` (office-dynamic): 12 s
MAX_RENDER_STATES = 10_000_000  # (steps + 1) x movers positions kept for the traces (~80 MB)
MAX_FPS = 100
MAX_SHARDS = 10_000

# ``jaxplan tune-vicinity`` (jaxplan.tuning): each bound is one that finishes.
MAX_TUNE_STEPS = 1_000
"""Adam steps, run in one compiled program: a step at the defaults (96 problems, K about 40)
took 1.6 s on this project's 2-core machine (40 steps 76 s, 80 steps 141 s of tuning), so
the largest run takes about half an hour; the command says so before it starts."""
MAX_TUNE_TRIALS = 1_024  # episodes harvested (one vmapped program, as --batch)
MAX_TUNE_TICKS = 6_000  # ticks recorded per episode: the shipped scenarios' 300 s cutoff
MAX_TUNE_TRIAL_TICKS = 64_000
"""Trials x ticks of one harvest: every recorded tick keeps the path and the known boxes
(about 7 kB a tick on the 800 map's 404 boxes), so the record stays within ~0.5 GB."""
MAX_TUNE_PROBLEMS = 1_024  # repair problems kept (a step's cost grows with them: ~17 s each)
MAX_TUNE_ATTEMPTS = 256  # K: arc+mutate rounds per tick the model counts (default ~40-90)
MAX_ES_PAIRS = 256  # antithetic pairs of the ES estimate (two objective evaluations each)
MAX_TUNE_LR = 10.0  # Adam's rate on log(vicinity): 10 already jumps e**10 in one step
MAX_TEMPERATURE = 1_000.0  # world units of the sigmoid's clearance scale
MAX_TUNE_HORIZON = 10.0  # s of the movers' future recorded per problem (200 windows at dt 0.05)

MAX_COORDINATE = 1e18
"""Largest magnitude of any coordinate or length of a map or scenario (width, height, points,
box corners, polygon vertices, ellipse centres and radii, a bitmap's origin and extent, hidden
obstacles, robot and mover sizes, the sensing radius), in world units. The world runs in
float32 (largest finite value 3.4e38): with every coordinate within 1e18, a squared distance
between two points of the map's frame (at most 2 x (2e18)**2 = 8e36) stays finite, so no
kernel overflows. A value beyond it is an error naming the field."""

MAX_MOVERS = 10_000
"""Movers in one scenario: `jaxplan run --trials 1` of office-dynamic with 10,000 movers ran
to its 300 s cutoff in 123 s on this project's 2-core machine (compilation included), with a
progress line every ~10 s."""
MAX_ROBOT_SPEED = 100_000.0  # world units per simulated second
MAX_MOVER_SPEED = 10.0  # speed_min / speed_max: a fraction of the robot's speed
MIN_PLACEMENT_FRACTION = 0.01
"""Movers must fit the map under the placement rule (inside the map, off the obstacles, a
robot's length away from start and goal): at least this fraction of the map must be valid for
a mover's centre, so rejection sampling (32 rounds x 64 tries) always places every mover."""
MAX_BITMAP_PIXELS = 4096 * 4096
"""Pixels of one bitmap (checked from the header): `jaxplan info` of a 4096 x 4096 map whose
image holds 300 rectangles and a wall took 2.6 s (343 MB peak)."""
MAX_BITMAP_RUNS = 100_000
"""Runs of occupied pixels of one bitmap, in its rows and in its columns (each counted): the
decomposition is linear in them (a 600 x 600 noise image, 90,000 runs each way, took 6 s on
this project's busy 2-core machine). A bitmap also needs at most 20,000 boxes, as a polygon."""


def integer(flag: str, value, lo: int, hi: int, file: str = "command line") -> int:
    """``value`` as an int in ``[lo, hi]``, or a one-line error naming ``flag``."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(file, flag, f"expected an integer, got {value!r}")
    if value < lo:
        raise ConfigError(file, flag, (f"must be > {lo - 1}" if lo == 1 else f"must be >= {lo}")
                          + f", got {value}")
    if value > hi:
        raise ConfigError(file, flag, f"must be <= {hi}, got {value}")
    return value


def number(flag: str, value, *, lo: float | None = None, hi: float | None = None,
           strict_lo: bool = False, file: str = "command line") -> float:
    """``value`` as a finite float within its bounds, or a one-line error naming ``flag``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(file, flag, f"expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ConfigError(file, flag, f"must be finite, got {v}")
    if lo is not None and (v <= lo if strict_lo else v < lo):
        raise ConfigError(file, flag, f"must be {'>' if strict_lo else '>='} {lo:g}, got {v:g}")
    if hi is not None and v > hi:
        raise ConfigError(file, flag, f"must be <= {hi:g}, got {v:g}")
    return v


def seed(flag: str, value, file: str = "command line") -> int:
    return integer(flag, value, 0, MAX_SEED, file)
