"""The tuner's configuration, free of jax so the CLI's parser can read its defaults."""

from __future__ import annotations

import dataclasses
import math


@dataclasses.dataclass(frozen=True)
class HarvestConfig:
    trials: int = 16  # episodes (trial ids 0 .. trials-1)
    ticks: int = 200  # ticks recorded per episode (10 s at dt 0.05)
    max_problems: int = 96  # N: problems kept (evenly spaced over all blocked ticks)
    # K: cap on the rounds per tick the model counts; None: as many as the tick's budget
    # allows the most generous harvested problem (rounded up to a multiple of 8; ~40 on
    # office at the default budget, ~90 at the paper's calibrated one)
    attempts: int | None = None
    box_capacity: int = 32  # B: nearest known boxes kept per problem
    reach: float = 160.0  # boxes within this of the blocked segment's neighbourhood are kept
    # The movers' future (docs/vicinity.md, "Movers move on"): a repair is re-checked every
    # tick until the robot has passed it; the movers' boxes swept over windows of ``stride``
    # ticks up to ``horizon`` seconds after the blocked tick, the ``mover_capacity`` movers
    # nearest the blocked segment. horizon 0: movers frozen (a repair is final).
    horizon: float = 1.0  # s (the planner's restart_after)
    stride: int = 2  # ticks per window
    mover_capacity: int = 8
    # The cost model of the harvested episodes (None: jaxplan.cost's defaults); a
    # calibration sets them (jaxplan tune-vicinity --calibration).
    checks_per_second: float | None = None
    nn_weight: float | None = None

    def windows(self, dt: float) -> int:
        """``W``: windows of ``stride`` ticks covering ``horizon`` seconds (0: none)."""
        return (math.ceil(self.horizon / (self.stride * dt) - 1e-9) if self.horizon > 0
                else 0)


@dataclasses.dataclass(frozen=True)
class TuneConfig:
    steps: int = 40  # Adam steps
    lr: float = 0.1  # Adam learning rate on log(v), cosine-decayed to 5 % over the steps
    init: float | None = None  # initial vicinity; None: the best of ``starts`` (relaxed J)
    starts: tuple[float, ...] = (5.0, 10.0, 20.0, 35.0, 50.0, 80.0)  # coarse grid for init
    lo: float = 2.0  # clip range of v
    hi: float = 120.0
    temperature: float = 0.2  # world units, soft free = sigmoid(clearance / temperature)
    es_pairs: int = 8  # antithetic pairs of the ES estimate at the final value (0: none)
    es_sigma: float = 0.1  # ES perturbation in log(v)
    grid: tuple[float, ...] = ()  # also evaluate J (relaxed and unrelaxed) at these vicinities
    harvest: HarvestConfig = HarvestConfig()
