"""Experiment files (``configs/experiments/*.toml``) parsed into frozen dataclasses.

An experiment is a set of tables (a scenario x the planners, with the published figures to
compare against) and an optional sweep over the number of moving obstacles. It expands into
*cells*: one (scenario, planner, movers) combination, run for ``trials`` trials.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json

from jaxplan import configs
from jaxplan.errors import ConfigError, Fields
from jaxplan.limits import MAX_MOVERS, MAX_SEED, MAX_TRIALS
from jaxplan.planners import PLANNERS

ENVIRONMENTS = ("dynamic", "partial", "unknown")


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


@dataclasses.dataclass(frozen=True)
class Sweep:
    name: str
    title: str
    scenario: str
    movers: tuple[int, ...]


@dataclasses.dataclass(frozen=True)
class Cell:
    """One scenario x planner (x mover count) run: ``key`` names its result file."""

    key: str
    scenario: str
    planner: str
    movers: int | None = None  # override of the scenario's mover count


@dataclasses.dataclass(frozen=True)
class Experiment:
    name: str
    trials: int
    seed: int
    planners: tuple[str, ...]
    tables: tuple[Table, ...]
    sweep: Sweep | None
    file: str = ""

    def cells(self) -> list[Cell]:
        """Every cell, tables first; a sweep point equal to a table's scenario at its own
        mover count reuses that table's cell (see :meth:`sweep_cell`)."""
        out = [Cell(f"{t.name}/{p}", t.scenario, p) for t in self.tables for p in self.planners]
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
        if load_scenario(s.scenario).movers.count == movers:
            for t in self.tables:
                if t.scenario == s.scenario:
                    return Cell(f"{t.name}/{planner}", t.scenario, planner)
        return Cell(f"{s.name}-{movers}/{planner}", s.scenario, planner, movers)

    def fingerprint(self) -> str:
        """A hash of everything that determines the results (not the file's location)."""
        d = dataclasses.asdict(dataclasses.replace(self, file=""))
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]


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
        if p not in PLANNERS:
            raise ConfigError(file, f"experiment.planners[{i}]",
                              f"unknown planner {p!r} (available: {', '.join(PLANNERS)})")
    exp = dict(name=ex.string("name", path.stem), trials=trials or exp_trials,
               seed=ex.integer("seed", 0, min=0, max=MAX_SEED), planners=tuple(planners))
    ex.done()
    tables = tuple(_table(t, file) for t in top.list_of_tables("table"))
    names = [t.name for t in tables]
    for i, n in enumerate(names):
        if n in names[:i]:
            raise ConfigError(file, f"table[{i}].name", f"duplicate table name {n!r}")
    sweep = _sweep(top.table_of("sweep"), file) if top.has("sweep") else None
    top.done()
    if not tables and sweep is None:
        raise ConfigError(file, "", "no [[table]] and no [sweep]: nothing to run")
    return Experiment(tables=tables, sweep=sweep, file=file, **exp)


def _scenario(f: Fields, key: str, file: str) -> str:
    from jaxplan.scenario import load_scenario

    name = f.string(key)
    try:
        load_scenario(name)
    except ConfigError as e:
        raise ConfigError(file, f.name(key), f"{name!r}: {e.problem}") from None
    return name


def _table(t: Fields, file: str) -> Table:
    name = t.string("name")
    out = dict(name=name, title=t.string("title", name), scenario=_scenario(t, "scenario", file),
               environment=t.string("environment", choices=ENVIRONMENTS))
    pub = []
    if t.has("published"):
        p = t.table_of("published")
        for planner in list(p.table):
            if planner not in PLANNERS:
                raise p.error(planner, f"unknown planner (available: {', '.join(PLANNERS)})")
            q = p.table_of(planner)
            pub.append((planner, Published(
                success=q.number("success", min=0, max=100), checks=q.number("checks", min=0),
                nn=q.number("nn", min=0), time=q.number("time", min=0),
                std=q.number("std", None, min=0) if q.has("std") else None)))
            q.done()
        p.done()
    t.done()
    return Table(published=tuple(pub), **out)


def _sweep(s: Fields, file: str) -> Sweep:
    movers = s.raw("movers")
    if (not isinstance(movers, list) or not movers
            or not all(isinstance(m, int) and not isinstance(m, bool) and 0 <= m <= MAX_MOVERS
                       for m in movers)):
        raise s.error("movers", f"expected a non-empty list of integers in [0, {MAX_MOVERS}]")
    name = s.string("name", "sweep")
    out = Sweep(name=name, title=s.string("title", name), scenario=_scenario(s, "scenario", file),
                movers=tuple(movers))
    s.done()
    return out


