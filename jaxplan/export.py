"""``jaxplan export``: results as one row per trial, for pandas, spreadsheets and Planner Arena.

A result is a ``jaxplan run --out`` file, a ``jaxplan sweep --out`` file (complete, every
item's checksum) or a ``jaxplan reproduce --out`` folder (every cell file whole: closing
record, checksum, trial count, and the folder's fingerprint). Each row is one trial: where it
comes from (``source``, ``table``, ``scenario``, ``movers``), ``planner``, a sweep's ``param``
and ``value``,
``trial``, ``seed``, every record field (:data:`jaxplan.runtime.RECORD_FIELDS` and
:data:`~jaxplan.runtime.records.EXTRA_FIELDS`) and the provenance the result carries (the
``provenance`` of a run or sweep file, or of each reproduction cell, with the SHA-256 of the
scenario's files; a cell without one falls back to the reproduction's ``timing.json``; empty
where an older file has none).

Formats: ``csv`` (the standard library), ``sqlite`` in OMPL's benchmark database schema
(``ompl/scripts/ompl_benchmark_statistics.py``: tables ``experiments``, ``plannerConfigs``,
``enums``, ``runs``, ``progress``; one experiment per table or run file, one planner
configuration per planner, one ``runs`` row per trial with OMPL's ``time`` and ``solved``
columns beside ours), so Planner Arena can load it; ``parquet`` through pandas with pyarrow
(``pip install 'jaxplan[export]'``).
"""

from __future__ import annotations

import csv
import json
import os
import sqlite3
from pathlib import Path

from jaxplan import __version__
from jaxplan.errors import ConfigError
from jaxplan.runtime.records import EXTRA_FIELDS, FLOAT_FIELDS, RECORD_FIELDS

FORMATS = ("csv", "sqlite", "parquet")
PROVENANCE = ("jaxplan", "commit", "python", "jax", "jaxlib", "numpy", "platform", "cpu",
              "backend", "scenario_sha256")
HEAD = ("source", "table", "scenario", "movers", "planner", "param", "value")
METRICS = tuple(f for f in RECORD_FIELDS + EXTRA_FIELDS if f not in ("trial", "seed"))
COLUMNS = HEAD + ("trial", "seed") + METRICS + tuple(f"prov_{k}" for k in PROVENANCE)
BOOL_FIELDS = ("success",)


def _prov(d: dict | None) -> dict:
    d = d or {}
    return {f"prov_{k}": (None if d.get(k) is None else str(d.get(k))) for k in PROVENANCE}


def _row(source, table, scenario, *, movers, planner, rec, prov, param=None, value=None
         ) -> dict:
    row = dict(source=source, table=table, scenario=scenario, movers=movers, planner=planner,
               param=param, value=value, trial=rec["trial"], seed=rec["seed"])
    row.update({f: rec.get(f) for f in METRICS})
    row.update(prov)
    return row


def _sweep_rows(path: Path, data: dict) -> tuple[list[dict], list[dict]]:
    """A ``jaxplan sweep --out`` file: every item checked (its checksum, a trial record),
    item ``i`` is value ``i // trials``, trial ``i % trials`` (value-major)."""
    from jaxplan.runtime.records import record_problem
    from jaxplan.sweep.report import record_sha

    try:
        spec, items, sums = data["spec"], data["items"], data["item_sha256"]
        values, trials = list(spec["values"]), int(spec["trials"])
        scenario, planner, param = spec["scenario"], spec["planner"], spec["param"]
    except (KeyError, TypeError, ValueError):
        raise ConfigError(str(path), "spec", "not the output of jaxplan sweep") from None
    if not data.get("complete", False):
        raise ConfigError(str(path), "complete", "an interrupted sweep (complete: false): not "
                          "a complete result (finish it with jaxplan sweep --resume)")
    if len(items) != len(values) * trials:
        raise ConfigError(str(path), "items", f"{len(items)} items, expected "
                          f"{len(values) * trials}: not a complete result")
    prov = _prov(data.get("provenance"))
    rows = []
    for i in range(len(values) * trials):
        rec = items.get(str(i))
        why = "missing" if rec is None else record_problem(rec)
        if why is None and sums.get(str(i)) != record_sha(rec):
            why = "its checksum does not match"
        if why is not None:
            raise ConfigError(str(path), f"items.{i}", why)
        rows.append(_row("sweep", f"{param}={values[i // trials]:g}", scenario, movers=None,
                         planner=planner,
                         rec=rec, prov=prov, param=param, value=values[i // trials]))
    exps = [dict(name=f"{scenario} {param} sweep", totaltime=None, runcount=len(rows),
                 seed=spec.get("seed", 0), setup=json.dumps(spec, sort_keys=True),
                 planners={planner: json.dumps([])}, prov=data.get("provenance") or {},
                 rows=rows)]
    return rows, exps


def _run_rows(path: Path) -> tuple[list[dict], list[dict]]:
    from jaxplan.report import read_run

    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError, UnicodeDecodeError):
        data = None  # read_run says what is wrong
    if isinstance(data, dict) and "spec" in data and "items" in data:
        return _sweep_rows(path, data)
    data = read_run(path)
    if not data.get("complete", False):
        raise ConfigError(str(path), "complete", "an interrupted run (complete: false): not "
                          "a complete result")
    for key in ("scenario", "planner", "seed"):
        if key not in data:
            raise ConfigError(str(path), key, "missing: not the output of jaxplan run")
    prov = _prov(data.get("provenance"))
    rows = [_row("run", data["scenario"], data["scenario"], movers=None, planner=data["planner"],
                 rec=r, prov=prov)
            for r in data["trials"]]
    exp = dict(name=data["scenario"], totaltime=data.get("wall_s"), runcount=len(rows),
               seed=data["seed"], setup=json.dumps({k: data.get(k) for k in
                                                    ("scenario", "planner", "seed", "params",
                                                     "provenance")}, sort_keys=True),
               planners={data["planner"]: json.dumps(data.get("params") or [])},
               prov=data.get("provenance") or {}, rows=rows)
    return rows, [exp]


def _folder_rows(path: Path) -> tuple[list[dict], list[dict]]:
    from jaxplan.reproduce.cells import BadCell, read_closed

    meta_path = path / "experiment.json"
    try:
        meta = json.loads(meta_path.read_text())
        fingerprint, exp = meta["fingerprint"], meta["experiment"]
        tables = {t["name"]: t["scenario"] for t in exp["tables"]}
    except OSError as e:
        raise ConfigError(str(meta_path), "", f"cannot read: {e.strerror or e} (not a "
                          "jaxplan reproduce folder)") from None
    except (ValueError, KeyError, TypeError):
        raise ConfigError(str(meta_path), "", "not a reproduction's experiment.json") from None
    sweep = exp.get("sweep") or {}
    timing = {}
    t_path = path / "timing.json"
    if t_path.exists():
        try:
            timing = json.loads(t_path.read_text())
        except (OSError, ValueError):
            timing = {}
    machine = {k: timing.get(k) for k in PROVENANCE if k in timing}  # reproduce.machine()
    files = sorted((path / "cells").glob("*/*.jsonl"))
    if not files:
        raise ConfigError(str(path), "cells", "no finished cells: not a complete result")
    _check_present(path, {(f.parent.name, f.stem) for f in files}, exp)
    rows, exps = [], {}
    for f in files:
        try:
            end, records = read_closed(f)
        except BadCell as e:
            raise ConfigError(str(f), "", f"{e}: not a complete result (finish it with "
                              "jaxplan reproduce --resume)") from None
        if end["fingerprint"] != fingerprint:
            raise ConfigError(str(f), "fingerprint", "made by another experiment than "
                              "experiment.json's")
        table, planner = f.parent.name, f.stem
        movers = None
        if table in tables:
            scenario = tables[table]
        elif sweep and table.startswith(f"{sweep.get('name')}-"):
            scenario, movers = sweep["scenario"], int(table.rsplit("-", 1)[1])
        else:
            raise ConfigError(str(f), "", f"cell table {table!r} is not in experiment.json")
        # A cell's own record of what made it, where it has one (older cells: timing.json's).
        cell_prov = _prov(dict(end.get("provenance") or machine,
                               scenario_sha256=end.get("contents")))
        these = [_row("reproduce", table, scenario, movers=movers, planner=planner, rec=r,
                      prov=cell_prov)
                 for r in records]
        rows += these
        e = exps.setdefault(table, dict(name=table, totaltime=None, runcount=len(records),
                                        seed=end["seed"], planners={}, prov=machine, rows=[],
                                        setup=json.dumps(dict(experiment=exp["name"],
                                                              scenario=scenario,
                                                              movers=movers,
                                                              fingerprint=fingerprint),
                                                         sort_keys=True)))
        e["planners"][planner] = json.dumps(dict(exp.get("params") or {}).get(planner) or [])
        e["rows"] += these
    return rows, list(exps.values())


def _check_present(path: Path, have: set, exp: dict) -> None:
    """Every table's cell of every planner is there, and each sweep point's cells are all
    there or all absent (absent: the point reuses a table's cell); else one line."""
    planners = list(exp["planners"])
    want = [(t["name"], p) for t in exp["tables"] for p in planners]
    sweep = exp.get("sweep") or {}
    for m in sweep.get("movers") or ():
        point = [(f"{sweep['name']}-{m}", p) for p in planners]
        if any(c in have for c in point):
            want += point
    missing = [f"{t}/{p}" for t, p in want if (t, p) not in have]
    if missing:
        raise ConfigError(str(path), "cells", f"{len(missing)} cells missing (first: "
                          f"{missing[0]}): not a complete result (finish it with jaxplan "
                          "reproduce --resume)")


def load(results: str | os.PathLike) -> tuple[list[dict], list[dict]]:
    """``(rows, experiments)`` of a run file or a reproduction folder (see the module)."""
    path = Path(results)
    if path.is_dir():
        return _folder_rows(path)
    if not path.exists():
        raise ConfigError(str(path), "", "no such file or folder")
    return _run_rows(path)


def write_csv(rows: list[dict], out: Path) -> None:
    with open(out, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS, lineterminator="\n")
        w.writeheader()
        w.writerows(rows)


def _sql_type(field: str) -> str:
    if field in BOOL_FIELDS:
        return "BOOLEAN"
    return "REAL" if field in FLOAT_FIELDS else "INTEGER"


def write_sqlite(exps: list[dict], out: Path) -> None:
    """OMPL's benchmark database (the schema of ``ompl_benchmark_statistics.py``)."""
    con = sqlite3.connect(out)
    try:
        c = con.cursor()
        c.execute("PRAGMA FOREIGN_KEYS = ON")
        c.executescript("""CREATE TABLE experiments
            (id INTEGER PRIMARY KEY AUTOINCREMENT, name VARCHAR(512), totaltime REAL,
            timelimit REAL, memorylimit REAL, runcount INTEGER, version VARCHAR(128),
            hostname VARCHAR(1024), cpuinfo TEXT, date DATETIME, seed VARCHAR(24),
            setup TEXT);
            CREATE TABLE plannerConfigs
            (id INTEGER PRIMARY KEY AUTOINCREMENT, name VARCHAR(512) NOT NULL, settings TEXT);
            CREATE TABLE enums
            (name VARCHAR(512), value INTEGER, description TEXT, PRIMARY KEY (name, value));
            CREATE TABLE runs
            (id INTEGER PRIMARY KEY AUTOINCREMENT, experimentid INTEGER, plannerid INTEGER,
            FOREIGN KEY (experimentid) REFERENCES experiments(id) ON DELETE CASCADE,
            FOREIGN KEY (plannerid) REFERENCES plannerConfigs(id) ON DELETE CASCADE);
            CREATE TABLE progress
            (runid INTEGER, time REAL, PRIMARY KEY (runid, time),
            FOREIGN KEY (runid) REFERENCES runs(id) ON DELETE CASCADE)""")
        # OMPL's run properties first (Planner Arena's defaults: time, solved), then ours.
        extra = [("time", "REAL"), ("solved", "BOOLEAN"), ("trial", "INTEGER"),
                 ("seed", "INTEGER"), ("movers", "INTEGER")]
        extra += [(f, _sql_type(f)) for f in METRICS]
        for name, kind in extra:
            c.execute(f"ALTER TABLE runs ADD {name} {kind}")
        names = ["experimentid", "plannerid"] + [n for n, _ in extra]
        insert = f"INSERT INTO runs ({','.join(names)}) VALUES ({','.join('?' * len(names))})"
        configs: dict[tuple[str, str], int] = {}
        for e in exps:
            prov = e["prov"]
            c.execute("INSERT INTO experiments (name, totaltime, timelimit, memorylimit, "
                      "runcount, version, hostname, cpuinfo, date, seed, setup) VALUES "
                      "(?,?,?,?,?,?,?,?,?,?,?)",
                      (e["name"], e["totaltime"], None, None, e["runcount"],
                       f"jaxplan {prov.get('jaxplan') or __version__}", prov.get("hostname"),
                       prov.get("cpu"), None, str(e["seed"]), e["setup"]))
            exp_id = c.lastrowid
            for r in e["rows"]:
                key = (r["planner"], e["planners"].get(r["planner"], "[]"))
                if key not in configs:
                    c.execute("INSERT INTO plannerConfigs (name, settings) VALUES (?, ?)",
                              (f"jaxplan_{key[0]}", key[1]))
                    configs[key] = c.lastrowid
                values = [exp_id, configs[key], r["time_s"], int(bool(r["success"])),
                          r["trial"], r["seed"], r["movers"]]
                values += [int(r[f]) if f in BOOL_FIELDS else r[f] for f in METRICS]
                c.execute(insert, values)
        con.commit()
    finally:
        con.close()


def require_parquet(out) -> None:
    """A one-line error, before any work, when pandas or pyarrow is missing."""
    import importlib.util

    missing = [m for m in ("pandas", "pyarrow") if importlib.util.find_spec(m) is None]
    if missing:
        raise ConfigError(str(out), "--format", f"parquet needs {' and '.join(missing)}: "
                          "pip install 'jaxplan[export]'")


def write_parquet(rows: list[dict], out: Path) -> None:
    import pandas as pd

    pd.DataFrame.from_records(rows, columns=list(COLUMNS)).to_parquet(out, index=False)


def export(results, fmt: str, out: str | os.PathLike) -> int:
    """Write ``results`` (see :func:`load`) to ``out`` as ``fmt`` (atomically); returns the
    number of rows."""
    from jaxplan import outputs

    if fmt not in FORMATS:
        raise ConfigError("command line", "--format", f"expected one of {', '.join(FORMATS)},"
                          f" got {fmt!r}")
    if fmt == "parquet":
        require_parquet(out)
    rows, exps = load(results)
    with outputs.atomic_path(out, keep_suffix=True) as tmp:
        if fmt == "csv":
            write_csv(rows, tmp)
        elif fmt == "sqlite":
            tmp.unlink()  # sqlite writes a fresh file
            write_sqlite(exps, tmp)
        else:
            write_parquet(rows, tmp)
    return len(rows)
