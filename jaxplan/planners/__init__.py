"""Planners on one interface (:class:`jaxplan.planners.base.Planner`), by CLI name."""

from __future__ import annotations

from jaxplan.errors import ConfigError
from jaxplan.planners.base import Planner, PlannerStats
from jaxplan.planners.multistage import MultiStageConfig, MultiStageParams, make_multistage

PLANNERS = ("multistage",)


def get_planner(name: str, dt: float = 0.05) -> Planner:
    """The planner called ``name`` (see :data:`PLANNERS`) for a scenario with time step dt."""
    if name == "multistage":
        return make_multistage(MultiStageConfig(dt=dt))
    raise ConfigError(name, "", f"unknown planner (available: {', '.join(PLANNERS)})")


__all__ = ["PLANNERS", "MultiStageConfig", "MultiStageParams", "Planner", "PlannerStats",
           "get_planner", "make_multistage"]
