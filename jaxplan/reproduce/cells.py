"""Running an experiment's cells: one result file per cell, written atomically, resumable.

Layout of an output folder::

    experiment.json          the experiment (its fingerprint decides whether --resume may go on)
    cells/<table>/<planner>.jsonl   per-trial records of one cell (JSON Lines; pandas.read_json(
                             path, lines=True) reads it)

A cell's file appears only when the cell is complete (written to a temporary file and renamed),
so after a kill at any moment every file present is whole; ``resume`` recomputes the cells
whose file is missing. Trial ``i`` draws from ``fold_in(key(seed), i)``, so a resumed run is
byte-identical to an uninterrupted one.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable, Sequence
from pathlib import Path

from jaxplan import experiment, world
from jaxplan.errors import ConfigError
from jaxplan.planners import get_planner
from jaxplan.report import write_json, write_text
from jaxplan.reproduce.config import Calibration, Cell, Experiment
from jaxplan.scenario import Scenario, load_scenario


def scenario_of(cell: Cell, calibration: Calibration | None = None) -> Scenario:
    """The cell's scenario, with the calibrated robot speed when there is one."""
    sc = load_scenario(cell.scenario)
    speed = calibration.value("robot_speed") if calibration else None
    if speed is not None:
        sc = dataclasses.replace(sc, robot=dataclasses.replace(sc.robot, speed=speed))
    if cell.movers is None:
        return sc
    return dataclasses.replace(sc, name=f"{sc.name}-{cell.movers}-movers",
                               movers=dataclasses.replace(sc.movers, count=cell.movers))


def capacities(cells: Sequence[Cell]) -> dict[str, world.Capacity]:
    """One padded capacity per map, so every cell on a map shares one compiled program per
    planner (padding does not change results)."""
    by_map: dict[str, list[Scenario]] = {}
    for c in cells:
        sc = scenario_of(c)
        by_map.setdefault(sc.map.name, []).append(sc)
    return {m: world.capacity_for(*scs) for m, scs in by_map.items()}


def cell_path(out: Path, cell: Cell) -> Path:
    return Path(out) / "cells" / f"{cell.key}.jsonl"


def write_jsonl(path: Path, records: list[dict]) -> None:
    """Atomically: the file is complete or absent."""
    write_text(path, "".join(json.dumps(r, sort_keys=True) + "\n" for r in records))


def read_jsonl(path: Path) -> list[dict]:
    return [json.loads(line) for line in Path(path).read_text().splitlines() if line]


def prepare(exp: Experiment, out: Path, resume: bool) -> None:
    """Create ``out``; check that a resumed folder was made by the same experiment."""
    out = Path(out)
    meta = out / "experiment.json"
    want = dict(fingerprint=exp.fingerprint(), experiment=dataclasses.asdict(
        dataclasses.replace(exp, file="")))
    if meta.exists():
        try:
            have = json.loads(meta.read_text()).get("fingerprint")
        except (OSError, ValueError):
            have = None
        if resume and have != want["fingerprint"]:
            raise ConfigError(str(meta), "fingerprint", "this folder holds results of a "
                              "different experiment (or trial count); use another --out")
    if not resume and (out / "cells").exists():
        for p in sorted((out / "cells").rglob("*.jsonl")):  # a fresh run starts clean
            p.unlink()
    out.mkdir(parents=True, exist_ok=True)
    write_json(meta, want)


def shard_of(cells: list[Cell], index: int, count: int) -> list[Cell]:
    """The cells one of ``count`` hosts runs (round robin over the experiment's cell order)."""
    return [c for i, c in enumerate(cells) if i % count == index]


class CellRunner:
    """Runs cells, one compiled program per (planner, map), and counts compile time."""

    def __init__(self, exp: Experiment, make_runner: Callable | None = None):
        self.exp = exp
        self.caps = capacities(exp.cells())
        self._make = make_runner or (lambda planner, cfg: experiment.Runner(planner, cfg))
        self._runners: dict = {}
        self.compile_s = 0.0

    def runner(self, cell: Cell, sc: Scenario):
        key = (cell.planner, sc.map.name, sc.clock.dt, sc.max_ticks)
        if key not in self._runners:
            planner = get_planner(cell.planner)
            self._runners[key] = self._make(planner, experiment.episode_config(sc))
        return self._runners[key]

    def run(self, cell: Cell, progress=None) -> list[dict]:
        cal = self.exp.calibration
        sc = scenario_of(cell, cal)
        runner = self.runner(cell, sc)
        cap = self.caps[sc.map.name]
        self.compile_s += runner.warm(world.make_params(sc, cap),
                                      runner.planner.default_params(), 1)
        cost = {} if cal is None else {k: cal.value(k) for k in ("checks_per_second",
                                                                 "nn_weight")}
        return experiment.run_trials(sc, cell.planner, self.exp.trials, seed=self.exp.seed,
                                     capacity=cap, runner=runner, progress=progress, **cost)
