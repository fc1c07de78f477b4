"""Experiment files (``configs/experiments/*.toml``) parsed into frozen dataclasses.

An experiment is a set of tables (a scenario x the planners, with the published figures to
compare against) and an optional sweep over the number of moving obstacles. It expands into
*cells*: one (scenario, planner, movers) combination, run for ``trials`` trials.

An optional ``[calibration]`` table records what a calibration script fitted, on which table
and seeds (:class:`Calibration`); it is reported and fingerprinted here, applied elsewhere.

Optional ``[params.<planner>]`` tables (and ``params.<planner>`` inside a ``[[table]]``, which
win for that table's cells) set a planner's traced parameters, as ``jaxplan run --set`` does:
``[params.multistage]`` / ``vicinity = 30.0``. They are checked by the same rules as ``--set``
(:func:`jaxplan.planners.params.set_param`), carried by each :class:`Cell` and part of the
fingerprint, so changed values never resume old cells.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json

from jaxplan import configs
from jaxplan import cost as cost_model
from jaxplan.errors import ConfigError, Fields
from jaxplan.limits import MAX_MOVERS, MAX_SEED, MAX_TRIALS
from jaxplan.planners import PLANNERS
from jaxplan.planners.registry import is_planner, unknown

ENVIRONMENTS = ("dynamic", "partial", "unknown")

Settings = tuple[tuple[str, float], ...]
"""Traced planner parameters set by an experiment file: (name, value) pairs, sorted by name."""

PlannerSettings = tuple[tuple[str, Settings], ...]
"""A ``params`` table: (planner, its :data:`Settings`) pairs, sorted by planner."""


@dataclasses.dataclass(frozen=True)
class Published:
    success: float  # percent
    checks: float
    nn: float
    time: float  # seconds
    std: float | None = None


@dataclasses.dataclass(frozen=True)
class Table:
    name: str
    title: str
    scenario: str
    environment: str  # dynamic, partial or unknown (which of the paper's claims it tests)
    published: tuple[tuple[str, Published], ...] = ()
    params: PlannerSettings = ()  # this table's params.<planner>: win over the experiment's


@dataclasses.dataclass(frozen=True)
class SweepFigure:
    """A published sweep figure, as stated in text: ``metric`` of ``planner`` lies in
    ``[low, high]`` (``low == high`` for "about x") at each of ``movers``."""

    planner: str
    metric: str  # "time" (seconds) or "success" (percent)
    movers: tuple[int, ...]
    low: float
    high: float


@dataclasses.dataclass(frozen=True)
class Sweep:
    name: str
    title: str
    scenario: str
    movers: tuple[int, ...]
    published: tuple[SweepFigure, ...] = ()


# The quantities a calibration may fit, and what they set: the scenario's robot speed, the
# cost model's budget and lookup price (jaxplan.cost) and the check's price per known obstacle
# (jaxplan.cost.check_price, carried by the scenario: Scenario.with_check_price).
CALIBRATED = ("robot_speed", *cost_model.FITTED, "check_price_per_box")


@dataclasses.dataclass(frozen=True)
class Calibration:
    """What was fitted, where: the ``[calibration]`` table (every field optional).

    ``parameters`` maps a fitted quantity to its value, ``residuals`` a planner to
    log(our mean time / published mean time) on ``table`` at the fit. The cell runner
    applies them (:data:`CALIBRATED`); the table is reported and is part of the experiment's
    fingerprint.
    """

    table: str | None = None  # the table the robot speed, budget and lookup price were fit on
    seed: int | None = None  # disjoint from the reported trials' experiment.seed
    trials: int | None = None
    command: str | None = None
    parameters: tuple[tuple[str, float], ...] = ()
    residuals: tuple[tuple[str, float], ...] = ()
    # the table the check price per known obstacle (beta) was fit on, and the residuals there
    price_table: str | None = None
    price_residuals: tuple[tuple[str, float], ...] = ()

    def value(self, name: str) -> float | None:
        return dict(self.parameters).get(name)

    @property
    def fitted_tables(self) -> tuple[str, ...]:
        """Every table something was fit on (the others are validation)."""
        return tuple(t for t in (self.table, self.price_table) if t)

    def scenario(self, sc):
        """``sc`` with the fitted robot speed and check price per known obstacle (each
        unchanged when not fitted)."""
        return (sc.with_robot_speed(self.value("robot_speed"))
                .with_check_price(self.value("check_price_per_box")))

    def cost(self) -> dict[str, float]:
        """The fitted cost-model values, as ``run_trials`` keywords (those fitted)."""
        return cost_model.fitted(*(self.value(k) for k in cost_model.FITTED))


@dataclasses.dataclass(frozen=True)
class Cell:
    """One scenario x planner (x mover count) run: ``key`` names its result file."""

    key: str
    scenario: str
    planner: str
    movers: int | None = None  # override of the scenario's mover count
    params: Settings = ()  # the planner's parameters set by the experiment file
    static: Settings = ()  # the planner's static settings ([static.<planner>])


@dataclasses.dataclass(frozen=True)
class Experiment:
    name: str
    trials: int
    seed: int
    planners: tuple[str, ...]
    tables: tuple[Table, ...]
    sweep: Sweep | None
    file: str = ""
    calibration: Calibration | None = None
    params: PlannerSettings = ()  # [params.<planner>]: for every table and the sweep
    static: PlannerSettings = ()  # [static.<planner>]: static settings (registry.STATIC)

    def settings(self, planner: str, table: Table | None = None) -> Settings:
        """The parameters the file sets for ``planner``: the experiment's ``params``, with
        ``table``'s own winning name by name."""
        merged = dict(dict(self.params).get(planner, ()))
        if table is not None:
            merged.update(dict(table.params).get(planner, ()))
        return tuple(sorted(merged.items()))

    def static_of(self, planner: str) -> Settings:
        return dict(self.static).get(planner, ())

    def table_cell(self, table: Table, planner: str) -> Cell:
        return Cell(f"{table.name}/{planner}", table.scenario, planner,
                    params=self.settings(planner, table), static=self.static_of(planner))

    def cells(self) -> list[Cell]:
        """Every cell, tables first; a sweep point equal to a table's scenario at its own
        mover count reuses that table's cell (see :meth:`sweep_cell`)."""
        out = [self.table_cell(t, p) for t in self.tables for p in self.planners]
        if self.sweep:
            for m in self.sweep.movers:
                for p in self.planners:
                    c = self.sweep_cell(m, p)
                    if c not in out:
                        out.append(c)
        return out

    def sweep_cell(self, movers: int, planner: str) -> Cell:
        from jaxplan.scenario import load_scenario

        s = self.sweep
        want = self.settings(planner)
        if load_scenario(s.scenario).movers.count == movers:
            for t in self.tables:  # the same run: same scenario, same parameters
                if t.scenario == s.scenario and self.settings(planner, t) == want:
                    return self.table_cell(t, planner)
        return Cell(f"{s.name}-{movers}/{planner}", s.scenario, planner, movers, want,
                    static=self.static_of(planner))

    def as_dict(self) -> dict:
        """The experiment as JSON data (``experiment.json``), without the file's location.

        Empty ``params`` (the experiment's, a table's) and an unset price fit are left out, so
        an experiment without them reads, and hashes, as before the fields existed."""
        d = dataclasses.asdict(dataclasses.replace(self, file=""))
        for t in [d, *d["tables"]]:
            if not t["params"]:
                del t["params"]
        if not d["static"]:
            del d["static"]
        if d["calibration"] is not None:
            for k in ("price_table", "price_residuals"):
                if not d["calibration"][k]:
                    del d["calibration"][k]
        return d

    def fingerprint(self) -> str:
        """A hash of everything that determines the results (not the file's location).

        The calibration and the ``params`` are included (absent ones leave the hash as it was
        before the fields existed). The sweep's published figures are not: they are text to
        compare against and decide nothing, so adding them does not invalidate finished
        cells."""
        d = self.as_dict()
        if d["calibration"] is None:
            del d["calibration"]
        if d["sweep"] is not None:
            del d["sweep"]["published"]
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


def load_calibration(name_or_path: str) -> Calibration:
    """The ``[calibration]`` of an experiment (``--calibration`` of ``run``, ``sweep`` and
    ``tune-vicinity``), or a one-line :class:`ConfigError` when it has none."""
    cal = load_experiment(name_or_path).calibration
    if cal is None:
        raise ConfigError(name_or_path, "calibration",
                          "the experiment has no [calibration] table")
    return cal


def load_experiment(name_or_path: str, trials: int | None = None) -> Experiment:
    """Load a built-in experiment by name or a file by path; ``trials`` overrides its count."""
    path = configs.resolve(name_or_path, "experiments")
    file = str(path)
    top = Fields(file, "", configs.read_toml(path))
    ex = top.table_of("experiment")
    exp_trials = ex.integer("trials", 100, min=1, max=MAX_TRIALS)
    planners = ex.raw("planners", list(PLANNERS))
    if not isinstance(planners, list) or not planners:
        raise ex.error("planners", "expected a non-empty list of planner names")
    for i, p in enumerate(planners):
        if not isinstance(p, str) or not is_planner(p):
            raise ConfigError(file, f"experiment.planners[{i}]",
                              unknown(p).replace("unknown planner", f"unknown planner {p!r}"))
    exp = dict(name=ex.string("name", path.stem), trials=trials or exp_trials,
               seed=ex.integer("seed", 0, min=0, max=MAX_SEED), planners=tuple(planners))
    ex.done()
    if top.has("params"):
        exp["params"] = _params(top.table_of("params"), exp["planners"])
    if top.has("static"):
        exp["static"] = _static(top.table_of("static"), exp["planners"])
    tables = tuple(_table(t, file, exp["planners"]) for t in top.list_of_tables("table"))
    names = [t.name for t in tables]
    for i, n in enumerate(names):
        if n in names[:i]:
            raise ConfigError(file, f"table[{i}].name", f"duplicate table name {n!r}")
    sweep = _sweep(top.table_of("sweep"), file, exp["planners"]) if top.has("sweep") else None
    calibration = (_calibration(top.table_of("calibration"), exp, names)
                   if top.has("calibration") else None)
    top.done()
    if not tables and sweep is None:
        raise ConfigError(file, "", "no [[table]] and no [sweep]: nothing to run")
    return Experiment(tables=tables, sweep=sweep, file=file, calibration=calibration, **exp)


def _scenario(f: Fields, key: str, file: str) -> str:
    from jaxplan.scenario import load_scenario

    name = f.string(key)
    try:
        load_scenario(name)
    except ConfigError as e:
        raise ConfigError(file, f.name(key), f"{name!r}: {e.problem}") from None
    return name


def _table(t: Fields, file: str, planners: tuple[str, ...]) -> Table:
    name = t.string("name")
    out = dict(name=name, title=t.string("title", name), scenario=_scenario(t, "scenario", file),
               environment=t.string("environment", choices=ENVIRONMENTS))
    pub = []
    if t.has("published"):
        p = t.table_of("published")
        for planner in list(p.table):
            if not is_planner(planner):
                raise p.error(planner, unknown(planner))
            q = p.table_of(planner)
            pub.append((planner, Published(
                success=q.number("success", min=0, max=100), checks=q.number("checks", min=0),
                nn=q.number("nn", min=0), time=q.number("time", min=0),
                std=q.number("std", None, min=0) if q.has("std") else None)))
            q.done()
        p.done()
    if t.has("params"):
        out["params"] = _params(t.table_of("params"), planners)
    t.done()
    return Table(published=tuple(pub), **out)


def _params(p: Fields, planners: tuple[str, ...]) -> PlannerSettings:
    """A ``params`` table: ``params.<planner>.<name> = number`` for the traced parameters of
    the experiment's planners, each checked as ``jaxplan run --set`` checks it (name, domain,
    integer fields). Sorted, and without empty planner tables (the same run, the same
    fingerprint, whatever the file's order)."""
    from jaxplan.planners import get_planner
    from jaxplan.planners.params import set_param

    out = []
    for planner in list(p.table):
        if not is_planner(planner):
            raise p.error(planner, unknown(planner))
        if planner not in planners:
            raise p.error(planner, f"{planner!r} is not one of experiment.planners "
                          f"({', '.join(planners)})")
        q = p.table_of(planner)
        default = get_planner(planner).default_params()
        settings = []
        for name in list(q.table):
            if name not in default._fields:
                raise q.error(name, f"not a parameter of {planner} "
                              f"(available: {', '.join(default._fields)})")
            value = q.number(name)
            set_param(default, name, value, q.name(name), p.file)  # raises for a bad value
            settings.append((name, value))
        q.done()
        if settings:
            out.append((planner, tuple(sorted(settings))))
    p.done()
    return tuple(sorted(out))


def _static(p: Fields, planners: tuple[str, ...]) -> PlannerSettings:
    """A ``static`` table: ``static.<planner>.<name> = integer`` (``registry.STATIC``)."""
    from jaxplan.planners.registry import STATIC

    out = []
    for planner in list(p.table):
        if planner not in planners:
            raise p.error(planner, f"{planner!r} is not one of experiment.planners "
                          f"({', '.join(planners)})")
        q = p.table_of(planner)
        settings = []
        for name in list(q.table):
            takes = [k for k, (who, _, _) in STATIC.items() if planner in who]
            if name not in takes:
                raise q.error(name, f"not a static setting of {planner} (available: "
                              f"{', '.join(takes) or 'none'})")
            _, lo, hi = STATIC[name]
            settings.append((name, q.integer(name, min=lo, max=hi)))
        q.done()
        if settings:
            out.append((planner, tuple(sorted(settings))))
    p.done()
    return tuple(sorted(out))


def _int_list(f: Fields, key: str, most: int) -> tuple[int, ...]:
    v = f.raw(key)
    if (not isinstance(v, list) or not v
            or not all(isinstance(m, int) and not isinstance(m, bool) and 0 <= m <= most
                       for m in v)):
        raise f.error(key, f"expected a non-empty list of integers in [0, {most}]")
    return tuple(v)


def _sweep(s: Fields, file: str, planners: tuple[str, ...]) -> Sweep:
    movers = _int_list(s, "movers", MAX_MOVERS)
    name = s.string("name", "sweep")
    figures = []
    for f in s.list_of_tables("published"):
        planner = f.string("planner")
        if planner not in planners:
            raise f.error("planner", f"{planner!r} is not one of experiment.planners "
                          f"({', '.join(planners)})")
        metric = f.string("metric", choices=("time", "success"))
        at = _int_list(f, "movers", MAX_MOVERS)
        for m in at:
            if m not in movers:
                raise f.error("movers", f"{m} is not a point of the sweep (sweep.movers)")
        top = 100 if metric == "success" else None
        low = f.number("low", min=0, max=top)
        high = f.number("high", min=0, max=top)
        if high < low:
            raise f.error("high", f"must be >= low ({low:g}), got {high:g}")
        f.done()
        figures.append(SweepFigure(planner, metric, at, low, high))
    out = Sweep(name=name, title=s.string("title", name), scenario=_scenario(s, "scenario", file),
                movers=movers, published=tuple(figures))
    s.done()
    return out


def _named_numbers(f: Fields, allowed: tuple[str, ...] | None = None, what: str = "",
                   positive: bool = False) -> tuple[tuple[str, float], ...]:
    """A table of name -> finite number, in the file's order."""
    out = []
    for key in list(f.table):
        if allowed is not None and key not in allowed:
            raise f.error(key, f"not one of {what} ({', '.join(allowed)})")
        out.append((key, f.number(key, min=0) if positive else f.number(key)))
    f.done()
    return tuple(out)


def _calibration(c: Fields, exp: dict, tables: list[str]) -> Calibration:
    out = {}
    if c.has("table"):
        out["table"] = c.string("table")
        if out["table"] not in tables:
            raise c.error("table", f"{out['table']!r} is not a [[table]] of this experiment "
                          f"({', '.join(tables) or 'none'})")
    if c.has("price_table"):
        out["price_table"] = c.string("price_table")
        if out["price_table"] not in tables:
            raise c.error("price_table", f"{out['price_table']!r} is not a [[table]] of this "
                          f"experiment ({', '.join(tables) or 'none'})")
    if c.has("seed"):
        out["seed"] = c.integer("seed", min=0)
        if out["seed"] == exp["seed"]:
            raise c.error("seed", f"must differ from experiment.seed ({exp['seed']}): the fit's "
                          "trials must be disjoint from the reported ones")
    if c.has("trials"):
        out["trials"] = c.integer("trials", min=1)
    if c.has("command"):
        out["command"] = c.string("command")
    if c.has("parameters"):
        out["parameters"] = _named_numbers(c.table_of("parameters"), CALIBRATED,
                                           "the calibrated quantities", positive=True)
    for key in ("residuals", "price_residuals"):
        if c.has(key):
            out[key] = _named_numbers(c.table_of(key), exp["planners"], "experiment.planners")
    c.done()
    return Calibration(**out)


