"""Planners on one interface (:class:`jaxplan.planners.base.Planner`), by CLI name."""

from __future__ import annotations

from jaxplan.errors import ConfigError
from jaxplan.planners.base import Planner, PlannerStats
from jaxplan.planners.drrt import make_drrt
from jaxplan.planners.mprrt import make_mprrt
from jaxplan.planners.multistage import MultiStageConfig, MultiStageParams, make_multistage
from jaxplan.planners.replan import ReplanConfig, ReplanParams
from jaxplan.planners.rrt_epn import EPNConfig, EPNParams, make_rrt_epn

PLANNERS = ("multistage", "rrt-epn", "drrt-noadv", "drrt-adv", "mprrt-noadv", "mprrt-adv",
            "multistage-grad")


def get_planner(name: str) -> Planner:
    """The planner called ``name`` (see :data:`PLANNERS`)."""
    if name == "multistage":
        return make_multistage(MultiStageConfig())
    if name == "rrt-epn":
        return make_rrt_epn(EPNConfig())
    if name == "multistage-grad":  # the gradient navigator as third operator
        return make_multistage(MultiStageConfig(navigator="grad"), name)
    if name in ("drrt-noadv", "drrt-adv"):
        return make_drrt(advance=name.endswith("-adv"))
    if name in ("mprrt-noadv", "mprrt-adv"):
        return make_mprrt(advance=name.endswith("-adv"))
    raise ConfigError(name, "", f"unknown planner (available: {', '.join(PLANNERS)})")


__all__ = ["PLANNERS", "EPNConfig", "EPNParams", "MultiStageConfig", "MultiStageParams",
           "Planner", "PlannerStats", "ReplanConfig", "ReplanParams", "get_planner",
           "make_drrt", "make_mprrt", "make_multistage", "make_rrt_epn"]
