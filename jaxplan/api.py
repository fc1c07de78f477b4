"""The Python entry point: ``jaxplan.run`` runs trials as ``jaxplan run`` does.

    import jaxplan
    result = jaxplan.run("office-dynamic", "multistage", trials=20, seed=0,
                         calibration="paper")
    result.summary["success_rate"]          # the row ``jaxplan run`` prints
    result.records[0]["time_s"]             # one dict per trial, in trial order
    frame = result.to_pandas()              # one row per trial (pandas installed)

The same rules as the command line: trial ``i`` draws from ``fold_in(key(seed), i)``, the
planner is charged by :mod:`jaxplan.cost`, and the records are those of
:func:`jaxplan.experiment.run_trials` (:data:`jaxplan.runtime.RECORD_FIELDS`).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any, NamedTuple

from jaxplan import limits
from jaxplan.errors import ConfigError

WHERE = "jaxplan.run"  # what an error names in place of a file


class RunResult(NamedTuple):
    """What :func:`run` returns."""

    records: list[dict]  # one per trial, in trial order (jaxplan.runtime.RECORD_FIELDS)
    summary: dict  # the paper's columns over the trials (jaxplan.report.summary_row)

    def to_pandas(self):
        """The records as a ``pandas.DataFrame``, one row per trial (needs pandas)."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("RunResult.to_pandas needs pandas: pip install pandas") from None
        return pd.DataFrame.from_records(self.records)


def _params(planner, params):
    """``params``: None (the planner's defaults), a mapping ``{name: number}`` (checked as
    ``--set`` is) or a params pytree of the planner's type."""
    from jaxplan.planners.params import set_param

    default = planner.default_params()
    if params is None:
        return default
    if isinstance(params, Mapping):
        out = default
        for name, value in params.items():
            if name not in default._fields:
                raise ConfigError(WHERE, "params",
                                  f"{name!r} is not a parameter of {planner.name} "
                                  f"({', '.join(default._fields)})")
            out = set_param(out, name, float(value), "params", WHERE)
        return out
    if type(params) is not type(default):
        raise ConfigError(WHERE, "params", f"expected a mapping or a "
                          f"{type(default).__name__}, got {type(params).__name__}")
    return params


def run(scenario, planner="multistage", *, trials: int = 100, seed: int = 0,
        params: Any = None, calibration: str | None = None,
        checks_per_second: float | None = None, nn_weight: float | None = None,
        batch: int | None = None, workers: int | None = None,
        progress: bool = False) -> RunResult:
    """Run ``trials`` episodes of ``planner`` on ``scenario``; see the module docstring.

    ``scenario``: a built-in name, a TOML path or a :class:`jaxplan.scenario.Scenario`;
    ``planner``: a name (:func:`jaxplan.planners.planner_names`, plug-ins included) or a
    :class:`jaxplan.planners.base.Planner`. ``calibration``: an experiment whose fitted robot
    speed, budget and lookup price apply where ``checks_per_second`` / ``nn_weight`` are not
    given (as ``--calibration``). ``batch`` / ``workers``: as ``jaxplan run`` (default: the
    fastest measured schedule). ``progress``: show a progress bar."""
    import contextlib

    from jaxplan import compile_options, report
    from jaxplan.experiment import episode_config, run_trials
    from jaxplan.planners import get_planner
    from jaxplan.planners.base import Planner
    from jaxplan.runtime import Runner
    from jaxplan.scenario import Scenario, load_scenario

    limits.integer("trials", trials, 1, limits.MAX_TRIALS, WHERE)
    limits.seed("seed", seed, WHERE)
    if batch is not None:
        limits.integer("batch", batch, 1, limits.MAX_BATCH, WHERE)
    if workers is not None:
        limits.integer("workers", workers, 1, limits.MAX_WORKERS, WHERE)
    if isinstance(scenario, (str, os.PathLike)):
        scenario = load_scenario(os.fspath(scenario))
    elif not isinstance(scenario, Scenario):
        raise ConfigError(WHERE, "scenario", "expected a name, a path or a Scenario, "
                          f"got {type(scenario).__name__}")
    if calibration is not None:
        from jaxplan.reproduce.config import load_calibration

        cal = load_calibration(calibration)
        scenario = cal.scenario(scenario)
        cost = cal.cost()
        checks_per_second = cost["checks_per_second"] if checks_per_second is None \
            else checks_per_second
        nn_weight = cost["nn_weight"] if nn_weight is None else nn_weight
    if checks_per_second is not None:
        limits.number("checks_per_second", checks_per_second, lo=0,
                      hi=limits.MAX_CHECKS_PER_SECOND, strict_lo=True, file=WHERE)
    if nn_weight is not None:
        limits.number("nn_weight", nn_weight, lo=0, hi=limits.MAX_NN_WEIGHT, file=WHERE)
    if isinstance(planner, str):
        planner = get_planner(planner)
    elif not isinstance(planner, Planner):
        raise ConfigError(WHERE, "planner", "expected a planner name or a Planner, "
                          f"got {type(planner).__name__}")
    compile_options.enable_cache()
    runner = Runner(planner, episode_config(scenario))
    bar = (report.progress_bar(trials, f"{planner.name} on {scenario.name}") if progress
           else contextlib.nullcontext(None))
    with bar as advance:
        records = run_trials(scenario, planner.name, trials, seed=seed, batch=batch,
                             workers=workers, params=_params(planner, params),
                             checks_per_second=checks_per_second, nn_weight=nn_weight,
                             progress=advance, runner=runner)
    return RunResult(records, report.summary_row(planner.name, records))
