"""Parameter sweeps: a grid of values of one planner parameter x trials, batched.

Every traced planner parameter (a field of the planner's params pytree: ``vicinity`` and
``restart_after`` for the multi-stage planner; ``goal_bias``, ``waypoint_bias``,
``waypoint_radius``, ``forest_bias`` for the baselines) is swept inside one compiled
program: the (value, trial) pairs are the slots of one vmapped episode program whose params
carry a leading axis (:class:`jaxplan.runtime.Runner` with ``per_slot_params``), or, with
``batch=1``, one-trial programs on worker threads that take the value as a traced argument.
Either way nothing recompiles between values. The cost model's ``checks_per_second`` (the
budget) and ``nn_weight`` are traced fields of every planner's params too
(:mod:`jaxplan.cost`), so sweeping them compiles once as well.

Trial ``t`` uses ``fold_in(key(seed), t)`` under every value (common random numbers), so the
value is the only thing that differs between the rows of a column of trials, and a trial's
record equals the one ``jaxplan run`` gives with that parameter value.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from collections.abc import Callable

import jax.numpy as jnp
import numpy as np

from jaxplan import cost as cost_model
from jaxplan import experiment, runtime, world
from jaxplan.errors import ConfigError
from jaxplan.limits import MAX_GRID_VALUES
from jaxplan.planners import get_planner
from jaxplan.planners.params import check_values, param_names
from jaxplan.runtime.threads import map_threads
from jaxplan.scenario import Scenario
from jaxplan.stats import count_ci, mean_ci, wilson

"""Sweepable parameters that are not traced (one compiled program per value)."""

OBJECTIVE = "time_s"
"""The sweep's objective: mean time to goal over all trials, a failure counting as the
cutoff (so a value that fails more often is worse, never better)."""


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    scenario: str
    planner: str
    param: str
    values: tuple[float, ...]
    trials: int
    seed: int = 0
    # An experiment's [calibration] applied to every item (``jaxplan sweep --calibration``):
    # its name and the fitted values it set. None: the scenario's speed and the cost model's
    # defaults. Part of the fingerprint (reproduce.config.Calibration).
    calibration: str | None = None
    robot_speed: float | None = None
    checks_per_second: float | None = None
    nn_weight: float | None = None
    check_price_per_box: float | None = None

    def items(self) -> list[tuple[int, int]]:
        """(value index, trial) pairs in slot order: value-major."""
        return [(v, t) for v in range(len(self.values)) for t in range(self.trials)]

    def cost(self) -> dict[str, float]:
        """The calibrated cost-model fields (those set), as ``experiment.with_cost`` keywords."""
        return cost_model.fitted(self.checks_per_second, self.nn_weight)

    def scenario_of(self, scenario: Scenario) -> Scenario:
        """``scenario`` with the calibrated robot speed and check price (each unchanged when
        not set)."""
        return scenario.with_robot_speed(
            None if self.robot_speed is None else float(self.robot_speed)).with_check_price(
            self.check_price_per_box)


def calibrated_spec(spec: SweepSpec, name: str, cal) -> SweepSpec:
    """``spec`` with the fitted values of ``cal`` (a :class:`jaxplan.reproduce.config.
    Calibration`) of experiment ``name``."""
    return dataclasses.replace(spec, calibration=name, robot_speed=cal.value("robot_speed"),
                               check_price_per_box=cal.value("check_price_per_box"),
                               **cal.cost())


def parse_values(text: str, field: str = "--values") -> tuple[float, ...]:
    """``start:stop:num`` (``num`` evenly spaced values, both ends included, like
    ``numpy.linspace``) or a comma-separated list ``10,20,50``: non-empty, every item a finite
    number (an empty item such as ``10,,30`` is an error), at most
    :data:`jaxplan.limits.MAX_GRID_VALUES` values."""
    def bad(problem: str) -> ConfigError:
        return ConfigError("command line", field, f"{text!r}: {problem}")

    if not text.strip():
        raise bad("empty; expected start:stop:num or a comma list")
    try:
        if ":" in text:
            parts = text.split(":")
            if len(parts) != 3:
                raise ValueError
            start, stop, num = float(parts[0]), float(parts[1]), int(parts[2])
            if num < 1:
                raise bad("num must be >= 1")
            if num > MAX_GRID_VALUES:
                raise bad(f"num must be <= {MAX_GRID_VALUES} (grid values), got {num}")
            if not (math.isfinite(start) and math.isfinite(stop)):
                raise bad("expected finite values")
            vals = np.linspace(start, stop, num)
        else:
            items = text.split(",")
            for i, x in enumerate(items):
                if not x.strip():
                    raise bad(f"item {i + 1} is empty")
            if len(items) > MAX_GRID_VALUES:
                raise bad(f"{len(items)} values; at most {MAX_GRID_VALUES}")
            vals = np.array([float(x) for x in items])
    except ConfigError:
        raise
    except ValueError:
        raise bad("expected start:stop:num or a comma list") from None
    if len(vals) == 0 or not np.all(np.isfinite(vals)):
        raise bad("expected finite values")
    return tuple(float(v) for v in vals)


def _base_params(planner_name: str, cost: dict | None):
    return experiment.with_cost(get_planner(planner_name).default_params(), **(cost or {}))


def stacked_params(planner_name: str, param: str, values, repeat: int,
                   cost: dict | None = None):
    """The planner's default params (with the calibrated ``cost`` fields, if any) with
    ``param`` set per row: row ``v * repeat + t`` holds ``values[v]`` (leading axis
    ``len(values) * repeat``); a swept cost field wins over the calibration's."""
    default = _base_params(planner_name, cost)
    if param is not None and param not in default._fields:
        raise ConfigError("command line", "--param",
                          f"{param!r} is not a parameter of {planner_name} "
                          f"(available: {', '.join(param_names(planner_name))})")
    n = len(values) * repeat
    rows = {k: jnp.broadcast_to(jnp.asarray(getattr(default, k)), (n,))
            for k in default._fields}
    if param is not None:
        dtype = jnp.asarray(getattr(default, param)).dtype
        rows[param] = jnp.repeat(jnp.asarray(values, dtype), repeat)
    return type(default)(**rows)


def one_value_params(planner_name: str, param: str, value, cost: dict | None = None):
    """The planner's default params (with the calibrated ``cost`` fields) with
    ``param = value`` (every field an array)."""
    default = _base_params(planner_name, cost)
    default = type(default)(*(jnp.asarray(x) for x in default))
    dtype = jnp.asarray(getattr(default, param)).dtype
    return default._replace(**{param: jnp.asarray(value, dtype)})


def run_sweep(spec: SweepSpec, scenario: Scenario, batch: int = 1, *, workers: int | None = None,
              done: dict[int, dict] | None = None,
              progress: Callable[[int], None] | None = None,
              capacity: world.Capacity | None = None,
              runner: runtime.Runner | None = None) -> dict[int, dict]:
    """Records of every (value, trial) item, keyed by item index ``v * trials + t``.

    ``done`` holds items already finished (resume): they are not run again, and new records
    are added to it as they finish, so an interrupted sweep keeps what it finished.
    ``batch > 1``: one vmapped program of ``batch`` slots over all pending items;
    ``batch == 1``: one-trial programs on ``workers`` threads (default: one per core).
    ``capacity`` pads the world (shared programs across scenarios); ``runner`` reuses a
    compiled :class:`~jaxplan.runtime.Runner` of the same planner and episode configuration
    (its ``per_slot_params`` must be ``batch > 1``).
    """
    done = {} if done is None else done
    if runner is not None and runner.per_slot_params != (batch > 1):
        raise ValueError("run_sweep: runner.per_slot_params must be batch > 1")
    items = spec.items()
    todo = np.array([i for i in range(len(items)) if i not in done], int)
    if spec.param not in param_names(spec.planner):
        stacked_params(spec.planner, spec.param, spec.values, 1)  # raises the clear error
    check_values(spec.param, spec.values)
    if len(todo) == 0:
        return done
    planner = get_planner(spec.planner)
    scenario = spec.scenario_of(scenario)
    wp = world.make_params(scenario, capacity)
    lock = threading.Lock()

    def report(*_):
        if progress is not None:
            with lock:
                progress(len(done))

    cfg = experiment.episode_config(scenario)
    _run_items(spec, planner, cfg, wp=wp, rows=todo, batch=batch, workers=workers, done=done,
               report=report, runner=runner)
    return done


def _run_items(spec, planner, cfg, *, wp, rows, batch, workers, done, report, runner=None
               ) -> None:
    """Run items ``rows`` (indices into ``spec.items()``) into ``done``."""
    items = spec.items()
    keys = runtime.trial_keys(spec.seed, [items[i][1] for i in rows])
    if batch > 1:
        runner = runner or runtime.Runner(planner, cfg, per_slot_params=True)
        every = stacked_params(spec.planner, spec.param, spec.values, spec.trials, spec.cost())
        params = runtime.take_rows(every, rows)
        runner.run(wp, params, keys, rows, progress=report, batch=min(batch, len(rows)),
                   compact=False,
                   out=done)
    else:
        runner = runner or runtime.Runner(planner, cfg)

        def params_of(v):  # every value with the same dtypes: one compiled program
            return one_value_params(spec.planner, spec.param, spec.values[v], spec.cost())

        runner.warm(wp, params_of(0), 1)

        def one(j):
            params = params_of(items[rows[j]][0])
            runner.run(wp, params, keys[j:j + 1], rows[j:j + 1], progress=report, batch=1, out=done)

        map_threads(one, len(rows), workers)
    for i in rows:  # raw results -> trial records
        if int(i) in done and "trial" not in done[int(i)]:
            done[int(i)] = runtime.trial_record(items[i][1], spec.seed, done[int(i)])


def records_by_value(spec: SweepSpec, done: dict[int, dict]) -> list[list[dict]]:
    """``[value][trial]`` trial records (every item must be done)."""
    items = spec.items()
    def rec(i):
        r = done[i]
        return r if "trial" in r else runtime.trial_record(items[i][1], spec.seed, r)
    return [[rec(v * spec.trials + t) for t in range(spec.trials)]
            for v in range(len(spec.values))]


def summarize(spec: SweepSpec, recs: list[list[dict]]) -> list[dict]:
    """One row per value: success (Wilson), the objective (t interval), checks, NN, contacts,
    restarts (bootstrap intervals of the mean, never below 0: :func:`jaxplan.stats.count_ci`)."""
    rows = []
    for value, rs in zip(spec.values, recs, strict=True):
        ok = sum(r["success"] for r in rs)
        lo, hi = wilson(ok, len(rs))
        row = dict(value=value, trials=len(rs), success=dict(mean=ok / len(rs), lo=lo, hi=hi))
        row[OBJECTIVE] = mean_ci([r[OBJECTIVE] for r in rs])
        for k in ("collision_checks", "nn_lookups", "contacts", "restarts"):
            row[k] = count_ci([r[k] for r in rs])
        rows.append(row)
    return rows


def best_value(spec: SweepSpec, recs: list[list[dict]], resamples: int = 2000,
               seed: int = 0) -> dict:
    """The grid value with the lowest mean objective and a 95 % bootstrap interval of it.

    Trials are resampled together across values (they share their random numbers); the
    argmin over the grid of each resample's means gives the distribution of the best value;
    its 2.5 and 97.5 percentiles bound the interval. ``near`` lists the values whose mean lies
    inside the best value's own 95 % t-interval of the mean.
    """
    x = np.array([[r[OBJECTIVE] for r in rs] for rs in recs])  # (V, T)
    means = x.mean(1)
    b = int(np.argmin(means))
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, x.shape[1], (resamples, x.shape[1]))
    arg = np.argmin(x[:, idx].mean(2), axis=0)  # (resamples,)
    vals = np.asarray(spec.values)[arg]
    ci = mean_ci(x[b])
    near = [float(v) for v, m in zip(spec.values, means, strict=True)
            if not math.isnan(ci["lo"]) and ci["lo"] <= m <= ci["hi"]]
    return dict(value=float(spec.values[b]), mean=float(means[b]),
                lo=float(np.percentile(vals, 2.5)), hi=float(np.percentile(vals, 97.5)),
                near=near or [float(spec.values[b])], resamples=resamples)
