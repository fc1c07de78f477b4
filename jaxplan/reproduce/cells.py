"""Running an experiment's cells: one result file per cell, written atomically, resumable.

Layout of an output folder::

    experiment.json          the experiment (its fingerprint decides whether --resume may go on)
    cells/<table>/<planner>.jsonl   per-trial records of one cell (JSON Lines; pandas.read_json(
                             path, lines=True) reads it)

A cell's file appears only when the cell is complete (written to a temporary file and renamed),
so after a kill at any moment every file present is whole. Each file carries what it claims:
its records (trial ``i`` of seed ``s`` on line ``i``), then a closing record
``{"end": {"cell", "fingerprint", "trials", "seed", "sha256", "contents", "provenance"}}``
with the experiment's fingerprint, the SHA-256 of the lines before it, the SHA-256 of the
cell's scenario and map files, and what made it (versions, platform, commit). ``resume``
recomputes the cells whose file is missing, incomplete or corrupt, or whose scenario's files
changed since (said in one line each), and refuses a folder whose cells
were made by another experiment (checked from the cells themselves, not only from
``experiment.json``). Trial ``i`` draws from ``fold_in(key(seed), i)``, so a resumed run is
byte-identical to an uninterrupted one.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Callable, Sequence
from pathlib import Path

from jaxplan import experiment, runtime, world
from jaxplan.errors import ConfigError
from jaxplan.planners import get_planner
from jaxplan.planners.base import Planner
from jaxplan.planners.params import set_param
from jaxplan.planners.registry import configured
from jaxplan.report import write_json, write_text
from jaxplan.reproduce.config import Calibration, Cell, Experiment
from jaxplan.scenario import Scenario, contents_sha256, load_scenario


def scenario_of(cell: Cell, calibration: Calibration | None = None) -> Scenario:
    """The cell's scenario, with the calibrated robot speed when there is one."""
    sc = load_scenario(cell.scenario)
    if calibration is not None:
        sc = calibration.scenario(sc)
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


END = "end"
"""Key of a cell file's closing record (its last line)."""


class BadCell(Exception):
    """A cell file that is incomplete or corrupt (its cell runs again); ``str()`` says why."""


def contents(cell: Cell) -> str:
    """SHA-256 of the cell's scenario and map files (:func:`jaxplan.scenario.contents_sha256`):
    a cell whose files changed under the same name runs again on ``--resume``."""
    return contents_sha256(cell.scenario)


def cell_text(exp: Experiment, cell: Cell, records: list[dict]) -> str:
    """The cell file: one JSON line per record, then the closing record (with the contents
    hash of the cell's scenario and what made it: :func:`jaxplan.reproduce.run.provenance`)."""
    from jaxplan.reproduce.run import provenance

    # Not the devices: no record depends on their count, and shards of one machine run with
    # different device settings still merge into the files one process writes.
    made_by = {k: v for k, v in provenance().items() if k != "devices"}
    body = "".join(json.dumps(r, sort_keys=True) + "\n" for r in records)
    end = dict(cell=cell.key, fingerprint=exp.fingerprint(), trials=len(records),
               seed=exp.seed, sha256=hashlib.sha256(body.encode()).hexdigest(),
               contents=contents(cell), provenance=made_by)
    return body + json.dumps({END: end}, sort_keys=True) + "\n"


def write_cell(path: Path, exp: Experiment, cell: Cell, records: list[dict]) -> None:
    """Atomically: the file is complete or absent."""
    write_text(path, cell_text(exp, cell, records))


def read_jsonl(path: Path) -> list[dict]:
    """The records of a cell file (without its closing record); no checks (see
    :func:`read_cell`)."""
    rows = [json.loads(line) for line in Path(path).read_text().splitlines() if line]
    return [r for r in rows if not (isinstance(r, dict) and END in r)]


def read_cell(path: Path, exp: Experiment, cell: Cell) -> list[dict]:
    """The records of ``cell``'s file, checked against what it claims and against ``exp``.

    Raises :class:`BadCell` for a file that is incomplete or corrupt (no closing record, a
    cut-off or edited line, a wrong trial count, trial index or seed) and
    :class:`ConfigError` for a whole file made by another experiment (another fingerprint).
    """
    return read_cell_end(path, exp, cell)[1]


def read_cell_end(path: Path, exp: Experiment, cell: Cell) -> tuple[dict, list[dict]]:
    """:func:`read_cell` with the file's closing record: ``(end, records)``."""
    end, records = read_closed(path)
    if end["cell"] != cell.key:
        raise BadCell(f"it is the file of cell {end['cell']!r}")
    if end["fingerprint"] != exp.fingerprint():
        raise ConfigError(str(path), "fingerprint", f"this cell was made by a different "
                          f"experiment ({end['trials']} trials, seed {end['seed']}, fingerprint "
                          f"{end['fingerprint']}); use another --out, or run without --resume")
    if end["trials"] != exp.trials:
        raise BadCell(f"{len(records)} records, expected {exp.trials}")
    if end["seed"] != exp.seed:
        raise BadCell(f"its trials are of seed {end['seed']}, expected seed {exp.seed}")
    if "contents" in end and end["contents"] != contents(cell):  # older cells: no hash
        raise BadCell(f"the files of scenario {cell.scenario!r} changed since it ran")
    return end, records


def read_closed(path: Path) -> tuple[dict, list[dict]]:
    """``(end, records)`` of a cell file that is whole: its closing record (``cell``,
    ``fingerprint``, ``trials``, ``seed``, ``sha256``) matches its lines, and they are
    ``trials`` trial records, trial ``i`` on line ``i + 1``, all of ``seed``. Raises
    :class:`BadCell` saying what is wrong otherwise (checks nothing about the experiment)."""
    try:
        text = Path(path).read_bytes().decode("utf-8")
    except OSError as e:
        raise BadCell(f"unreadable ({e.strerror or e})") from None
    except UnicodeDecodeError:
        raise BadCell("not UTF-8 text") from None
    if not text:
        raise BadCell("empty")
    if not text.endswith("\n"):
        raise BadCell("its last line is cut off")
    body, _, last = text[:-1].rpartition("\n")
    body = body + "\n" if body else ""
    try:
        end = json.loads(last)[END]
        claims = (end["cell"], end["fingerprint"], end["trials"], end["seed"], end["sha256"])
    except (ValueError, KeyError, TypeError):
        raise BadCell("no closing record (incomplete)") from None
    if hashlib.sha256(body.encode()).hexdigest() != claims[4]:
        raise BadCell("its lines do not match the closing record's checksum")
    try:
        records = [json.loads(line) for line in body.splitlines()]
    except ValueError:
        raise BadCell("a line is not JSON") from None
    if len(records) != claims[2]:
        raise BadCell(f"{len(records)} records, expected {claims[2]}")
    for i, r in enumerate(records):
        why = runtime.record_problem(r)
        if why is not None:
            raise BadCell(f"line {i + 1} is not a trial record: {why}")
        if r["trial"] != i or r["seed"] != claims[3]:
            raise BadCell(f"line {i + 1} is trial {r['trial']} of seed {r['seed']}, expected "
                          f"trial {i} of seed {claims[3]}")
    return end, records


def cell_problem(path: Path, exp: Experiment, cell: Cell) -> str | None:
    """None if ``cell``'s file is present and whole; else why it must run (again)."""
    if not Path(path).exists():
        return "missing"
    try:
        read_cell(path, exp, cell)
    except BadCell as e:
        return str(e)
    return None


def prepare(exp: Experiment, out: Path, resume: bool, cells: Sequence[Cell] | None = None
            ) -> None:
    """Check that a resumed folder was made by the same experiment (``experiment.json``;
    the cells are checked by :func:`read_cell`). A fresh run removes the files of ``cells``
    (default: every cell); both remove the temporary files a kill left behind."""
    out = Path(out)
    meta = out / "experiment.json"
    want = dict(fingerprint=exp.fingerprint())
    if meta.exists():
        try:
            have = json.loads(meta.read_text()).get("fingerprint")
        except (OSError, ValueError, AttributeError):
            have = None
        if resume and have != want["fingerprint"]:
            raise ConfigError(str(meta), "fingerprint", "this folder holds results of a "
                              "different experiment (or trial count); use another --out")
    for c in exp.cells() if cells is None else cells:
        p = cell_path(out, c)
        if p.parent.is_dir():
            for tmp in p.parent.glob(f".{p.name}.*.tmp"):  # left by a kill while writing
                tmp.unlink(missing_ok=True)
        if not resume:
            p.unlink(missing_ok=True)  # a fresh run starts clean


def mark(exp: Experiment, out: Path) -> None:
    """Write ``experiment.json`` (after the cells were checked: a refused resume leaves the
    folder as it was)."""
    Path(out).mkdir(parents=True, exist_ok=True)
    write_json(Path(out) / "experiment.json", dict(fingerprint=exp.fingerprint(),
                                                   experiment=exp.as_dict()))


def shard_of(cells: list[Cell], index: int, count: int) -> list[Cell]:
    """The cells one of ``count`` hosts runs (round robin over the experiment's cell order)."""
    return [c for i, c in enumerate(cells) if i % count == index]


class CellRunner:
    """Runs cells, one compiled program per (planner, map), and counts compile time."""

    def __init__(self, exp: Experiment, make_runner: Callable | None = None):
        self.exp = exp
        self.caps = capacities(exp.cells())
        self._make = make_runner or (lambda planner, cfg: runtime.Runner(planner, cfg))
        self._runners: dict = {}
        self.compile_s = 0.0

    def runner(self, cell: Cell, sc: Scenario):
        key = (cell.planner, cell.static, sc.map.name, sc.clock.dt, sc.max_ticks)
        if key not in self._runners:
            planner = configured(cell.planner, cell.static)
            self._runners[key] = self._make(planner, experiment.episode_config(sc))
        return self._runners[key]

    def run(self, cell: Cell, progress=None) -> list[dict]:
        sc = scenario_of(cell, self.exp.calibration)
        runner = self.runner(cell, sc)
        cap = self.caps[sc.map.name]
        params = cell_params(self.exp, cell, runner.planner)
        self.compile_s += runner.warm(world.make_params(sc, cap), params, 1)
        return experiment.run_trials(sc, cell.planner, self.exp.trials, seed=self.exp.seed,
                                     capacity=cap, runner=runner, params=params,
                                     progress=progress)


def cell_params(exp: Experiment, cell: Cell, planner: Planner | None = None):
    """The params ``cell`` runs with: ``planner``'s defaults (default: the cell's planner),
    the calibrated cost-model fields, then the cell's own settings (``params.<planner>`` of
    the experiment file, which win over the calibration). Every leaf keeps the default's
    shape and dtype, so all cells of a planner share one compiled program."""
    planner = planner or get_planner(cell.planner)
    cal = exp.calibration
    params = experiment.with_cost(planner.default_params(), **({} if cal is None else cal.cost()))
    for name, value in cell.params:
        params = set_param(params, name, value, f"params.{cell.planner}.{name}", exp.file)
    return params
