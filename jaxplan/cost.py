"""One cost model for every planner: what a tick's compute budget pays for.

The paper's planners ran in real time: planning time that kept the robot waiting counts in
its time to goal. Here every planner gets the same compute budget per simulated second, in
abstract *time units*, and every operation a real implementation spends time on is charged
from it by the same rule:

* a **segment check** (one segment, or one point, tested against the whole known obstacle
  set) costs ``1`` unit: the unit of the model;
* a **nearest-neighbour lookup** is a linear scan (the paper's framework had no spatial
  index) and costs ``nn_weight`` units per node it scans;
* a **clearance evaluation** (the signed distance of one segment to the whole known obstacle
  set, with its gradient; only the gradient navigator, :mod:`jaxplan.navigate`, makes them)
  costs :data:`CLEARANCE_UNITS` units;
* the **validation** each original algorithm does is charged as segment checks: the
  multi-stage planner re-checks its path every tick, DRRT every edge of its trees whenever the
  known obstacles changed (InvalidateNodes), MP-RRT every node and edge of its trees and forest
  every tick (PruneAndPrepend).

A check's **price** may grow with the obstacles it is tested against: :func:`check_price`,
``1 + beta x n`` units for ``n`` known obstacles (beta = ``WorldParams.check_price_per_box``,
0 by default, when every check costs one unit whatever the map). Lookups are not priced by
the obstacles.

A broad phase may skip work whose answer cannot change, but what is charged is what the
original algorithm pays. The model's two traced parameters live in :class:`CostParams`
(sweepable without recompiling; they enter through budget comparisons, so they have no useful
gradient); :func:`tick_budget` turns them into one
tick's :class:`Budget`, which every planner's ``step`` receives.

A planner step that spends more than its tick's budget keeps the planner busy: the overrun is
carried as debt, and the planner does not run again until the following ticks' budgets have
paid it back (the robot meanwhile follows the last plan). See ``jaxplan.episode``.
"""

from __future__ import annotations

from typing import NamedTuple

import chex
import jax.numpy as jnp

from jaxplan.validity import Counters

DEFAULT_CHECKS_PER_SECOND = 4500.0
GAP_UNITS = 4.0
"""Units per gap query (``Counters.gap``: the distance of one free segment to the whole known
set, :func:`jaxplan.collision.segment_gap_set`, RRT-EP/N's clearance term), by the same rule
as :data:`CLEARANCE_UNITS`, XLA's operation count: 83 operations per box against a check's
21.5 (3.9x); wall time 2.2x at 64 boxes, 4.2x at 512 (``python scripts/grad_study.py
price``)."""
DEFAULT_NN_WEIGHT = 0.0
CLEARANCE_UNITS = 32.0
"""Units per clearance evaluation with its gradient (``Counters.clearance``), by operation
count: ``segment_clearance`` evaluates the point SDF at 16 candidate parameters per box, each
about one box's separating-axis test (XLA counts 19 checks of work for the value); a gradient
through the minimising candidate adds little, JAX's reverse mode through every candidate makes
it 107; 32 (2 x 16) lies between. The JAX kernels' wall-time ratio on a CPU is far higher
(1,300-7,900: ``python scripts/grad_study.py price``); docs/planners.md, "Gradient navigator".
"""


class CostParams(NamedTuple):
    """Traced cost-model parameters (a pytree of scalars)."""

    checks_per_second: chex.Array  # () budget: time units (segment checks) per simulated second
    nn_weight: chex.Array  # () units per node scanned by a nearest-neighbour lookup


class Budget(NamedTuple):
    """One tick's budget as a planner sees it."""

    units: chex.Array  # () float32 time units the planner may spend this tick
    nn_weight: chex.Array  # () float32 units per node scanned
    dt: chex.Array  # () float32 simulated seconds per tick (the scenario's clock)


def default_params() -> CostParams:
    return CostParams(jnp.asarray(DEFAULT_CHECKS_PER_SECOND, jnp.float32),
                      jnp.asarray(DEFAULT_NN_WEIGHT, jnp.float32))


def of(params) -> CostParams:
    """The cost fields of a planner's params pytree (every planner's params carry them)."""
    return CostParams(params.checks_per_second, params.nn_weight)


def tick_budget(params: CostParams, dt: chex.Array) -> Budget:
    """The budget of one tick of ``dt`` simulated seconds."""
    dt = jnp.asarray(dt, jnp.float32)
    units = jnp.asarray(params.checks_per_second, jnp.float32) * dt
    return Budget(units, jnp.asarray(params.nn_weight, jnp.float32), dt)


def check_price(per_box: chex.Array, known: chex.Array) -> chex.Array:
    """``() float32``: the units one check (and one clearance or gap evaluation) costs when
    ``known`` obstacles are known: ``1 + per_box x known``, exactly 1 when ``per_box`` is 0.

    A check tests a segment against every known obstacle, so its work has a fixed part (the
    call, the segment's setup) and a part per obstacle. The episode divides a tick's budget
    and the lookup price by it (:func:`jaxplan.episode.plan_step`), so planners keep counting
    in checks."""
    return 1.0 + jnp.asarray(per_box, jnp.float32) * jnp.asarray(known, jnp.float32)


def units(counters: Counters, nn_weight: chex.Array) -> chex.Array:
    """``() float32`` time units the work in ``counters`` costs."""
    return (counters.checks.astype(jnp.float32)
            + jnp.asarray(nn_weight, jnp.float32) * counters.scanned.astype(jnp.float32)
            + CLEARANCE_UNITS * counters.clearance.astype(jnp.float32)
            + GAP_UNITS * counters.gap.astype(jnp.float32))


def iteration_bound(count_a: chex.Array, count_b: chex.Array, nn_weight: chex.Array
                    ) -> chex.Array:
    """``() float32``: the most one bidirectional RRT iteration costs: 2 checks and 2 lookups
    that scan at most the two trees' ``count_a`` and ``count_b`` nodes."""
    return 2.0 + jnp.asarray(nn_weight, jnp.float32) * (count_a + count_b).astype(jnp.float32)


FITTED = ("checks_per_second", "nn_weight")
"""The cost model's quantities a calibration may fit (with the robot's speed)."""


def fitted(checks_per_second: float | None = None, nn_weight: float | None = None
           ) -> dict[str, float]:
    """The fitted cost-model values that are set, as keywords of
    :func:`jaxplan.experiment.with_cost` and ``run_trials``: the one rule reproductions,
    sweeps and the API share."""
    return {k: v for k, v in zip(FITTED, (checks_per_second, nn_weight), strict=True)
            if v is not None}

