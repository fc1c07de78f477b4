"""The planners' traced parameters by name: their domains, and setting them from text.

One rule for every place a parameter is set by name: ``jaxplan run --set NAME=VALUE``, an
experiment file's ``[params.<planner>]`` (:mod:`jaxplan.reproduce.config`) and the values a
sweep varies (:mod:`jaxplan.sweep`). A set value keeps the default leaf's shape, dtype and
weak type, so it stays a traced argument of the same compiled program.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import jax.numpy as jnp

from jaxplan.errors import ConfigError
from jaxplan.limits import MAX_CHECKS_PER_SECOND, MAX_NN_WEIGHT
from jaxplan.planners import get_planner

PARAM_DOMAINS = {
    # name: (lowest, highest, lowest excluded)
    "vicinity": (0.0, 1e6, True),
    "restart_after": (0.0, 1e6, False),
    "goal_bias": (0.0, 1.0, False),
    "waypoint_bias": (0.0, 1.0, False),
    "forest_bias": (0.0, 1.0, False),
    "waypoint_radius": (0.0, 1e6, False),
    "validate_unchanged": (0.0, 1.0, False),
    "checks_per_second": (0.0, MAX_CHECKS_PER_SECOND, True),
    "nn_weight": (0.0, MAX_NN_WEIGHT, False),
}
"""Each sweepable parameter's domain: vicinity > 0 (world units), restart_after >= 0 (s),
probabilities in [0, 1], waypoint_radius >= 0, validate_unchanged in [0, 1],
checks_per_second in (0, 100000], nn_weight in
[0, 1000] (time units per scanned node)."""


def check_values(param: str, values, field: str = "--values",
                 file: str = "command line") -> None:
    """Every value inside ``param``'s domain (:data:`PARAM_DOMAINS`), or a one-line error
    naming ``file`` and ``field``."""
    lo, hi, strict = PARAM_DOMAINS.get(param, (None, None, False))
    for v in values:
        if not math.isfinite(v):
            raise ConfigError(file, field, f"{param} must be finite, got {v}")
        if lo is not None and (v <= lo if strict else v < lo):
            raise ConfigError(file, field,
                              f"{param} must be {'>' if strict else '>='} {lo:g}, got {v:g}")
        if hi is not None and v > hi:
            raise ConfigError(file, field, f"{param} must be <= {hi:g}, got {v:g}")


def param_names(planner_name: str) -> tuple[str, ...]:
    """Names of the sweepable parameters of a planner (traced ones first)."""
    return tuple(get_planner(planner_name).default_params()._fields)


def set_param(params, name: str, value: float, field: str = "--set",
              file: str = "command line"):
    """``params`` with field ``name`` set to ``value``, checked against its domain
    (:data:`PARAM_DOMAINS`) and dtype (an integer field takes whole numbers only); a one-line
    ``ConfigError`` naming ``file`` and ``field`` for a bad one. The new leaf has the old one's
    shape, dtype and weak type, so the value stays a traced argument of the same compiled
    program (no recompilation per value)."""
    check_values(name, [value], field, file)
    old = jnp.asarray(getattr(params, name))
    if jnp.issubdtype(old.dtype, jnp.integer) and value != int(value):
        raise ConfigError(file, field, f"{name} must be an integer, got {value!r}")
    return params._replace(**{name: jnp.full_like(old, value)})


def set_params(planner_name: str, settings: Sequence[str], field: str = "--set"):
    """The planner's default params with ``NAME=VALUE`` settings applied (the traced
    parameters a sweep varies, e.g. ``vicinity=30``), each checked by :func:`set_param`;
    ``ConfigError`` naming ``field`` for a bad one."""
    params = get_planner(planner_name).default_params()
    for item in settings:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep or name not in params._fields:
            raise ConfigError("command line", field,
                              f"expected NAME=VALUE with NAME one of "
                              f"{', '.join(param_names(planner_name))}, got {item!r}")
        try:
            value = float(text)
        except ValueError:
            raise ConfigError("command line", field,
                              f"{name}: expected a number, got {text!r}") from None
        params = set_param(params, name, value, field)
    return params
