"""Gradient-based tuning of the multi-stage planner's vicinity (docs/vicinity.md).

* :mod:`jaxplan.tuning.harvest` records real repair problems from the planner's episodes;
* :mod:`jaxplan.tuning.relax` is the smooth relaxation of the local search, ``objective(v)``;
* :mod:`jaxplan.tuning.tune` runs optax Adam on it (and an ES estimate of the unrelaxed
  gradient);
* :mod:`jaxplan.tuning.pipeline` chains them for a scenario; :mod:`jaxplan.tuning.command` is
  ``jaxplan tune-vicinity``.
"""

import importlib

# Loaded on first use, so that ``jaxplan.tuning.command`` (imported by the CLI to build its
# parser) does not import jax.
_WHERE = {
    "arc_attempt": "relax", "draw_noise": "relax", "mutate_attempt": "relax",
    "objective": "relax", "problem_cost": "relax", "problem_costs": "relax",
    "problem_terms": "relax", "repair_survival": "relax",
    "round_attempt": "relax", "soft_free": "relax",
    "es_gradient": "tune", "objective_at": "tune", "tune_vicinity": "tune",
    "value_and_grad": "tune",
    "CostModel": "types", "Noise": "types", "RepairSet": "types", "TuneTrace": "types",
    "tune_scenario": "pipeline", "TuneConfig": "config", "HarvestConfig": "config",
}
__all__ = sorted(_WHERE)


def __getattr__(name: str):
    if name in _WHERE:
        return getattr(importlib.import_module(f"jaxplan.tuning.{_WHERE[name]}"), name)
    raise AttributeError(f"module 'jaxplan.tuning' has no attribute {name!r}")
