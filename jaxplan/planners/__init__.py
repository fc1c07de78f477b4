"""Planners on one interface (:class:`jaxplan.planners.base.Planner`), by CLI name: the
built-ins (:data:`PLANNERS`) and plug-ins (:mod:`jaxplan.planners.registry`)."""

from __future__ import annotations

from jaxplan.planners.base import Planner, PlannerStats
from jaxplan.planners.drrt import make_drrt
from jaxplan.planners.mprrt import make_mprrt
from jaxplan.planners.multistage import MultiStageConfig, MultiStageParams, make_multistage
from jaxplan.planners.registry import (
    BUILTIN,
    get_planner,
    is_planner,
    planner_names,
    register_planner,
    unregister_planner,
)
from jaxplan.planners.replan import ReplanConfig, ReplanParams
from jaxplan.planners.rrt_epn import EPNConfig, EPNParams, make_rrt_epn

PLANNERS = BUILTIN
"""The built-in planners' names (:func:`planner_names` adds the registered and installed
plug-ins)."""

__all__ = ["PLANNERS", "EPNConfig", "EPNParams", "MultiStageConfig", "MultiStageParams",
           "Planner", "PlannerStats", "ReplanConfig", "ReplanParams", "get_planner",
           "is_planner", "make_drrt", "make_mprrt", "make_multistage", "make_rrt_epn",
           "planner_names", "register_planner", "unregister_planner"]
