"""``jaxplan reproduce``: experiment files, resumable cells (byte-identical after an
interruption), tables and claims, host shards, two ``--distributed`` processes, and device
sharding (1 vs 2 devices).

The cells run the small scenarios of ``conftest.py`` through the session's multistage Runner,
so nothing here compiles except the subprocesses (two devices; two distributed processes).
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from jaxplan import cli, compile_options, reproduce, runtime
from jaxplan.reproduce import analysis, cells
from jaxplan.reproduce.config import Calibration, load_experiment
from tests.conftest import ROOT

EXPERIMENT = """\
[experiment]
name = "tiny"
trials = 3
planners = ["multistage"]

[[table]]
name = "t-static"
title = "Static"
scenario = "{static}"
environment = "dynamic"
published.multistage = {{ success = 100, checks = 10, nn = 5, time = 1.5, std = 0.1 }}

[[table]]
name = "t-dynamic"
scenario = "{dynamic}"
environment = "partial"

[sweep]
name = "sw"
scenario = "{dynamic}"
movers = [1, 3]
"""


@pytest.fixture
def exp_file(small, tmp_path):
    p = tmp_path / "tiny.toml"
    p.write_text(EXPERIMENT.format(static=small.paths["static"], dynamic=small.paths["dynamic"]))
    return p


@pytest.fixture
def make_runner(runner):
    def make(planner, cfg):
        assert (planner.name, cfg) == (runner.planner.name, runner.cfg)
        return runner
    return make


def _files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and p.suffix in (".jsonl", ".md", ".csv", ".png")}


def test_experiment_expands_into_cells_and_the_sweep_reuses_the_table_cell(exp_file):
    exp = load_experiment(str(exp_file))
    assert [c.key for c in exp.cells()] == ["t-static/multistage", "t-dynamic/multistage",
                                            "sw-1/multistage"]
    assert exp.sweep_cell(3, "multistage").key == "t-dynamic/multistage"
    assert load_experiment(str(exp_file), trials=7).trials == 7
    assert load_experiment(str(exp_file)).fingerprint() != load_experiment(
        str(exp_file), trials=7).fingerprint()
    paper = load_experiment("paper")
    n = len(paper.planners)
    assert n == 7 and "rrt-epn" in paper.planners and paper.planners[-1] == "rrtx"
    assert all("rrtx" not in dict(t.published) for t in paper.tables)
    assert len(paper.cells()) == 5 * n + 4 * n  # five tables, four new sweep points
    assert dict(paper.tables[0].published)["drrt-noadv"].checks == 91644
    assert dict(paper.tables[4].published)["rrt-epn"].checks == 260688


def test_resume_after_an_interruption_is_byte_identical(exp_file, make_runner, tmp_path,
                                                        monkeypatch):
    exp = load_experiment(str(exp_file))
    whole, broken = tmp_path / "whole", tmp_path / "broken"
    reproduce.reproduce(exp, whole, progress=False, make_runner=make_runner, log=lambda s: None)
    reproduce.write_outputs(exp, whole)

    real, calls = cells.write_cell, []

    def dying(path, *a):  # the run is interrupted right after the first cell was written
        real(path, *a)
        calls.append(path)
        raise runtime.Interrupted([])

    monkeypatch.setattr(cells, "write_cell", dying)
    with pytest.raises(runtime.Interrupted):
        reproduce.reproduce(exp, broken, progress=False, make_runner=make_runner,
                            log=lambda s: None)
    assert len(calls) == 1
    with pytest.raises(FileNotFoundError, match="--resume"):
        reproduce.write_outputs(exp, broken)
    # A kill during a write leaves at most a temporary file, which is not a result.
    stray = cells.cell_path(broken, exp.cells()[1])
    stray.parent.mkdir(parents=True, exist_ok=True)
    (stray.parent / (stray.name + "x1.tmp")).write_text('{"trial": 0, "succ')
    monkeypatch.setattr(cells, "write_cell", lambda p, *a: (calls.append(p), real(p, *a)))
    timing = reproduce.reproduce(exp, broken, resume=True, progress=False,
                                 make_runner=make_runner, log=lambda s: None)
    assert timing["cells_run"] == 2 and len(calls) == 3
    assert timing["peak_rss_mib"] > 0  # this process's VmHWM (Linux)
    reproduce.write_outputs(exp, broken)
    a, b = _files(whole), _files(broken)
    assert set(a) >= {"cells/t-static/multistage.jsonl", "tables/t-static.md",
                      "tables/t-dynamic.csv", "reproduction.md", "plots/sw-time.png"}
    assert a.keys() == b.keys()
    assert [k for k in a if a[k] != b[k]] == []
    # The records are the experiment's trials, as run_trials gives them.
    recs = cells.read_jsonl(whole / "cells/t-static/multistage.jsonl")
    assert [r["trial"] for r in recs] == [0, 1, 2] and all(r["success"] for r in recs)
    assert recs == cells.read_cell(whole / "cells/t-static/multistage.jsonl", exp,
                                   exp.cells()[0])


def test_the_tables_say_what_made_them(exp_file, make_runner, tmp_path):
    """Issue 29 item 3: the tables carry the provenance of the cells they are made of (versions,
    commit, platform), the sha256 of each scenario's files and the calibration."""
    import json

    import jaxplan
    from jaxplan.scenario import contents_sha256

    exp = load_experiment(str(exp_file))
    out = tmp_path / "out"
    reproduce.reproduce(exp, out, progress=False, make_runner=make_runner, log=lambda s: None)
    reproduce.write_outputs(exp, out)
    prov = json.loads((out / "tables" / "provenance.json").read_text())
    assert prov["fingerprint"] == exp.fingerprint() and prov["experiment"] == exp.name
    keys = sorted(c.key for c in exp.cells())
    assert sorted(k for m in prov["made_by"] for k in m["cells"]) == keys
    assert len(prov["made_by"]) == 1  # one process made every cell
    made = prov["made_by"][0]["provenance"]
    assert made["jaxplan"] == jaxplan.__version__ and made["jax"] and made["python"]
    assert prov["scenario_sha256"] == {c.scenario: contents_sha256(c.scenario)
                                       for c in exp.cells()}
    text = (out / "reproduction.md").read_text()
    assert "## Provenance" in text and exp.fingerprint() in text
    assert all(h in text for h in prov["scenario_sha256"].values())


def test_resume_refuses_a_folder_of_another_experiment(exp_file, make_runner, tmp_path,
                                                       capsys, monkeypatch):
    exp = load_experiment(str(exp_file))
    out = tmp_path / "r"
    reproduce.reproduce(exp, out, progress=False, make_runner=make_runner, log=lambda s: None)
    monkeypatch.setattr(compile_options, "enable_cache", lambda: None)
    rc = cli.main(["reproduce", "--experiment", str(exp_file), "--out", str(out), "--resume",
                   "--trials", "2"])
    _, err = capsys.readouterr()
    assert rc == 2 and len(err.splitlines()) == 1 and "different experiment" in err
    # The same experiment resumes: nothing left to run, the tables are written.
    rc = cli.main(["reproduce", "--experiment", str(exp_file), "--out", str(out), "--resume"])
    out_text, err = capsys.readouterr()
    assert rc == 0, err
    assert "0 cells run" in out_text and (out / "reproduction.md").exists()
    assert json.loads((out / "timing.json").read_text())["cells_run"] == 0


@pytest.mark.parametrize(("edit", "fragment"), [
    (('planners = ["multistage"]', 'planners = ["multistage", "rrt-star"]'),
     "experiment.planners[1]: unknown planner 'rrt-star'"),
    (('environment = "dynamic"', 'environment = "stormy"'), "table[0].environment"),
    (("movers = [1, 3]", "movers = [1, -3]"), "sweep.movers"),
    (("trials = 3", "trials = 3\ntrails = 4"), "experiment.trails: unknown key"),
    (("published.multistage", "published.drrt"), "table[0].published.drrt: unknown planner"),
    (('name = "t-dynamic"', 'name = "t-static"'), "duplicate table name"),
    # The planners' traced parameters: names, planners and values as `jaxplan run --set`.
    (("[sweep]", "[params.multistage]\nvicinty = 30\n\n[sweep]"),
     "params.multistage.vicinty: not a parameter of multistage (available: vicinity"),
    (("[sweep]", "[params.multistage]\nvicinity = -1\n\n[sweep]"),
     "params.multistage.vicinity: vicinity must be > 0, got -1"),
    (("[sweep]", "[params.multistage]\nvicinity = \"far\"\n\n[sweep]"),
     "params.multistage.vicinity: expected a number"),
    (("[sweep]", "[params.rrt-star]\nvicinity = 30\n\n[sweep]"),
     "params.rrt-star: unknown planner"),
    (("[sweep]", "[params.drrt-adv]\ngoal_bias = 0.1\n\n[sweep]"),
     "params.drrt-adv: 'drrt-adv' is not one of experiment.planners (multistage)"),
    (("published.multistage", "params.multistage = { vicinity = 0 }\npublished.multistage"),
     "table[0].params.multistage.vicinity: vicinity must be > 0, got 0"),
    (('planners = ["multistage"]',
      'planners = ["multistage", "rrt-epn"]\n\n[params.rrt-epn]\noffspring = 2.5'),
     "params.rrt-epn.offspring: offspring must be an integer, got 2.5"),
    # Static settings: only the built-in baselines' tree capacity, an integer in range.
    (("[sweep]", "[static.multistage]\ntree_capacity = 2048\n\n[sweep]"),
     "static.multistage.tree_capacity: not a static setting of multistage (available: none)"),
    (('planners = ["multistage"]',
      'planners = ["multistage", "drrt-adv"]\n\n[static.drrt-adv]\ntree_capacity = 10'),
     "static.drrt-adv.tree_capacity"),
    (("[sweep]", "[static.drrt-adv]\ntree_capacity = 2048\n\n[sweep]"),
     "static.drrt-adv: 'drrt-adv' is not one of experiment.planners (multistage)"),
])
def test_bad_experiment_files_are_one_line_exit_2(exp_file, capsys, edit, fragment):
    exp_file.write_text(exp_file.read_text().replace(*edit))
    rc = cli.main(["reproduce", "--experiment", str(exp_file), "--out", str(exp_file.parent)])
    _, err = capsys.readouterr()
    assert rc == 2 and len(err.splitlines()) == 1 and "Traceback" not in err
    assert str(exp_file) in err and fragment in err, err


PARAMS = """
[params.multistage]
restart_after = 2.0
vicinity = 30.0
"""


def test_params_set_the_traced_parameters_of_their_planner_only(exp_file):
    """``[params.<planner>]`` (every table and the sweep) and a table's ``params.<planner>``
    (winning name by name): into the cells, into the params the cells run with (on top of the
    calibration's cost fields), and into the fingerprint; other planners keep defaults."""
    from jaxplan.planners import get_planner

    text = exp_file.read_text().replace('planners = ["multistage"]',
                                        'planners = ["multistage", "drrt-adv"]')
    exp_file.write_text(text)
    base = load_experiment(str(exp_file))
    exp_file.write_text(text.replace("[sweep]", PARAMS + "\n[sweep]").replace(
        "published.multistage", "params.multistage = { vicinity = 10.0 }\npublished.multistage"))
    exp = load_experiment(str(exp_file))
    got = {c.key: c.params for c in exp.cells()}
    assert got["t-static/multistage"] == (("restart_after", 2.0), ("vicinity", 10.0))
    assert got["t-dynamic/multistage"] == got["sw-1/multistage"] == (
        ("restart_after", 2.0), ("vicinity", 30.0))
    assert got["t-static/drrt-adv"] == got["sw-1/drrt-adv"] == ()
    ms = cells.cell_params(exp, exp.cells()[0])
    assert (float(ms.vicinity), float(ms.restart_after)) == (10.0, 2.0)
    default = get_planner("multistage").default_params()
    assert float(ms.checks_per_second) == float(default.checks_per_second)
    drrt = exp.cells()[1]
    assert drrt.planner == "drrt-adv"
    assert [float(x) for x in cells.cell_params(exp, drrt)] == [
        float(x) for x in cells.cell_params(base, drrt)]
    assert exp.fingerprint() != base.fingerprint()
    # The file's order does not matter; a changed value does.
    exp_file.write_text(exp_file.read_text().replace(
        "restart_after = 2.0\nvicinity = 30.0", "vicinity = 30.0\nrestart_after = 2.0"))
    assert load_experiment(str(exp_file)).fingerprint() == exp.fingerprint()
    exp_file.write_text(exp_file.read_text().replace("vicinity = 30.0", "vicinity = 31.0"))
    assert load_experiment(str(exp_file)).fingerprint() != exp.fingerprint()
    # Cost fields set here win over the calibration's.
    cal = exp.__class__(**{**exp.__dict__, "calibration": Calibration(
        parameters=(("checks_per_second", 9000.0), ("nn_weight", 0.5)))})
    cell = dataclasses.replace(exp.cells()[0], params=(("nn_weight", 0.25),))
    p = cells.cell_params(cal, cell)
    assert (float(p.checks_per_second), float(p.nn_weight)) == (9000.0, 0.25)
    # The previous model's experiment sets none: its cells and fingerprint are as before the
    # field; the paper experiment sets MP-RRT's validation switch (the fidelity model).
    old = load_experiment("paper-unpriced")
    assert old.params == () and all(c.params == () for c in old.cells())
    d = old.as_dict()
    assert "params" not in d and not any("params" in t for t in d["tables"])
    assert "static" not in d
    paper = load_experiment("paper")
    assert dict(paper.params)["mprrt-adv"] == (("validate_unchanged", 0.0),)


def test_static_settings_build_their_planner_and_enter_the_fingerprint(exp_file):
    """``[static.<planner>]``: a baseline's tree capacity, carried by its cells, in the
    fingerprint, and built into the planner the cells run (a compiled shape)."""
    from jaxplan.planners.registry import configured

    text = exp_file.read_text().replace('planners = ["multistage"]',
                                        'planners = ["multistage", "drrt-adv"]')
    exp_file.write_text(text)
    base = load_experiment(str(exp_file))
    exp_file.write_text(text.replace("[sweep]", "[static.drrt-adv]\ntree_capacity = 2048\n\n"
                                                "[sweep]"))
    exp = load_experiment(str(exp_file))
    assert exp.fingerprint() != base.fingerprint()
    got = {c.key: c.static for c in exp.cells()}
    assert got["t-static/drrt-adv"] == (("tree_capacity", 2048),)
    assert got["t-static/multistage"] == ()
    import jax
    import jax.numpy as jnp

    from jaxplan import validity

    planner = configured("drrt-adv", got["t-static/drrt-adv"])
    view = validity.make_view(jnp.zeros((1, 4)), jnp.zeros(1, bool), jnp.asarray([10.0, 10.0]))
    state = planner.init(planner.default_params(), jax.random.key(0), jnp.zeros(2),
                         jnp.ones(2), view)
    assert state.start.nodes.shape[0] == 2048


def test_params_change_the_records_of_their_cells_without_recompiling(
        exp_file, make_runner, runner, tmp_path, capsys, monkeypatch):
    """A table's ``params.multistage`` changes that table's records only, through the same
    compiled programs; the sweep point that reused the table's cell gets its own (default
    parameters: the table's old records); a changed value is refused by ``--resume``."""
    base = load_experiment(str(exp_file), trials=2)
    exp_file.write_text(exp_file.read_text().replace(
        'environment = "partial"', 'environment = "partial"\n'
        "params.multistage = { vicinity = 5.0, restart_after = 0.5 }"))
    exp = load_experiment(str(exp_file), trials=2)
    assert [c.key for c in exp.cells()] == [c.key for c in base.cells()] + ["sw-3/multistage"]
    old, new = tmp_path / "old", tmp_path / "new"
    reproduce.reproduce(base, old, progress=False, make_runner=make_runner, log=lambda s: None)
    compiled = (runner.start._cache_size(), runner.advance._cache_size())
    reproduce.reproduce(exp, new, progress=False, make_runner=make_runner, log=lambda s: None)
    assert (runner.start._cache_size(), runner.advance._cache_size()) == compiled

    def recs(folder, key):
        return cells.read_jsonl(folder / "cells" / f"{key}.jsonl")

    for key in ("t-static/multistage", "sw-1/multistage"):
        assert recs(new, key) == recs(old, key)
    assert recs(new, "sw-3/multistage") == recs(old, "t-dynamic/multistage")
    assert recs(new, "t-dynamic/multistage") != recs(old, "t-dynamic/multistage")
    reproduce.write_outputs(exp, new)
    assert "`vicinity = 5`" in (new / "reproduction.md").read_text()
    exp_file.write_text(exp_file.read_text().replace("vicinity = 5.0", "vicinity = 6.0"))
    monkeypatch.setattr(compile_options, "enable_cache", lambda: None)
    rc = cli.main(["reproduce", "--experiment", str(exp_file), "--out", str(new), "--resume",
                   "--trials", "2"])
    _, err = capsys.readouterr()
    assert rc == 2 and len(err.splitlines()) == 1 and "different experiment" in err, err


def test_shards_partition_the_cells(tmp_path, capsys):
    exp = load_experiment("paper")
    all_cells = exp.cells()
    parts = [cells.shard_of(all_cells, i, 3) for i in range(3)]
    assert sorted(c.key for p in parts for c in p) == sorted(c.key for c in all_cells)
    assert sum(len(p) for p in parts) == len(all_cells)
    rc = cli.main(["reproduce", "--shard", "3/3", "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert rc == 2 and "--shard" in err and "0 <= I < N" in err, err


def _records(times, checks, nn, success=True):
    return [dict(trial=i, seed=0, success=success, time_s=t, collision_checks=c, nn_lookups=n,
                 contacts=0, path_length=1.0, restarts=0, waited_ticks=0, motion_checks=0,
                 nn_scanned=10 * n, validation_checks=c // 2, cost_units=float(c),
                 busy_ticks=0)
            for i, (t, c, n) in enumerate(zip(times, checks, nn, strict=True))]


def test_claims_follow_the_statistics(exp_file):
    exp = load_experiment(str(exp_file))
    exp = exp.__class__(**{**exp.__dict__, "planners": ("multistage", "drrt-adv")})
    rng = np.random.default_rng(0)

    def results(fast, slow):
        return {t.name: {"multistage": _records(*fast(t)), "drrt-adv": _records(*slow(t))}
                for t in exp.tables}

    n = 40
    ms = lambda t: (rng.normal(8, 0.5, n), rng.normal(1000, 50, n), rng.normal(100, 5, n))  # noqa: E731
    base = lambda t: (rng.normal(20 if t.environment == "dynamic" else 12, 6, n),  # noqa: E731
                      rng.normal(5000, 500, n), rng.normal(900, 50, n))
    verdicts = analysis.claims(exp, results(ms, base))
    assert [c["holds"] for c in verdicts] == [True, True, True, True]
    assert [c["holds_paired"] for c in verdicts] == [True, True, True, True]
    same = analysis.claims(exp, results(ms, ms))
    assert [c["holds"] for c in same] == [False, False, False, False]
    assert [c["holds_paired"] for c in same] == [False, False, False, False]


_TWO_DEVICES = """
import json, sys
from jaxplan import world
from jaxplan.experiment import run_trials
from jaxplan.scenario import load_scenario
import jax
sc = load_scenario(sys.argv[1])
cap = world.Capacity(boxes=3, movers=3)
out = dict(devices=len(jax.devices()),
           threads=run_trials(sc, "multistage", 4, batch=1, capacity=cap),
           batch=run_trials(sc, "multistage", 4, batch=2, capacity=cap))
print(json.dumps(out))
"""


def test_records_are_the_same_on_one_and_two_devices(small, runner):
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2",
               JAX_PLATFORMS="cpu")
    proc = subprocess.run([sys.executable, "-c", _TWO_DEVICES, str(small.paths["dynamic"])],
                          capture_output=True, text=True, cwd=ROOT, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = json.loads(proc.stdout.splitlines()[-1])
    assert got["devices"] == 2
    want = small.records(runner, "dynamic", 4, batch=8)
    assert got["threads"] == want
    assert got["batch"] == want


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_two_processes_split_the_cells_and_merge_into_the_one_process_tables(
        exp_file, make_runner, tmp_path, capsys, monkeypatch):
    """``--distributed`` for real: two ``jaxplan reproduce`` processes and the coordinator
    (hosted by process 0) on 127.0.0.1, one output folder. Each runs its own cells, none runs
    twice, and the tables merged by ``--resume`` are byte-identical to a one-process run."""
    exp = load_experiment(str(exp_file))
    shared = tmp_path / "two"
    address = f"127.0.0.1:{_free_port()}"
    env = dict(os.environ, JAX_PLATFORMS="cpu", JAXPLAN_CACHE_DIR=str(tmp_path / "xla"),
               JAX_COORDINATOR_BIND_ADDRESS=address)  # not every interface
    env.pop("XLA_FLAGS", None)
    for k in [k for k in env if k.lower().endswith("_proxy")]:  # gRPC to 127.0.0.1 direct
        del env[k]
    procs = [subprocess.Popen(
        [sys.executable, "-m", "jaxplan", "reproduce", "--experiment", str(exp_file),
         "--out", str(shared), "--distributed", "--coordinator", address,
         "--num-processes", "2", "--process-id", str(i)],
        cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for i in range(2)]
    # Meanwhile, here: the same experiment in one process (the session's Runner).
    whole = tmp_path / "one"
    reproduce.reproduce(exp, whole, progress=False, make_runner=make_runner, log=lambda s: None)
    reproduce.write_outputs(exp, whole)
    outs = []
    for p in procs:
        try:
            out, err = p.communicate(timeout=600)
        except subprocess.TimeoutExpired:
            for q in procs:
                q.kill()
            raise
        assert p.returncode == 0, err[-3000:]
        outs.append(out)
    keys = [c.key for c in exp.cells()]
    ran = []
    for i, out in enumerate(outs):
        timing = json.loads(reproduce.timing_path(shared, (i, 2)).read_text())
        ran.append(list(timing["cells"]))
        assert f"shard {i}/2 done: {len(ran[i])} cells" in out
        assert ran[i] == [c.key for c in cells.shard_of(exp.cells(), i, 2)]
    assert ran[0] and ran[1] and sorted(ran[0] + ran[1]) == sorted(keys)  # split, none twice
    assert not (shared / "reproduction.md").exists()  # a shard writes no tables
    monkeypatch.setattr(compile_options, "enable_cache", lambda: None)
    rc = cli.main(["reproduce", "--experiment", str(exp_file), "--out", str(shared),
                   "--resume"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert "0 cells run" in out
    a, b = _files(whole), _files(shared)
    assert {"tables/t-static.csv", "tables/t-dynamic.md", "reproduction-cells.csv",
            "reproduction.md", "cells/sw-1/multistage.jsonl"} <= set(a)
    assert a.keys() == b.keys()
    assert [k for k in a if a[k] != b[k]] == []


def _claims(exp, cell, records):
    return cells.cell_text(exp, cell, records)


@pytest.mark.parametrize(("damage", "fragment"), [
    (lambda t: "".join(t.splitlines(True)[:-2] + t.splitlines(True)[-1:]), "checksum"),
    (lambda t: "".join(t.splitlines(True)[:-1]), "no closing record"),
    (lambda t: "", "empty"),
    (lambda t: t[:-25], "cut off"),
    (lambda t: t.replace('"success": true', '"success": false', 1), "checksum"),
    (lambda t: t + "\n", "no closing record"),
    (lambda t: b"\xff\xfe".decode("latin-1") + t, "checksum"),
])
def test_incomplete_or_corrupt_cells_are_never_used(exp_file, tmp_path, damage, fragment):
    exp = load_experiment(str(exp_file))
    cell = exp.cells()[0]
    p = cells.cell_path(tmp_path, cell)
    cells.write_cell(p, exp, cell, _records([1.0] * 3, [10] * 3, [5] * 3))
    assert cells.cell_problem(p, exp, cell) is None
    p.write_text(damage(p.read_text()))
    problem = cells.cell_problem(p, exp, cell)
    assert problem is not None and fragment in problem, problem


@pytest.mark.parametrize(("records", "fragment"), [
    (_records([1.0] * 2, [10] * 2, [5] * 2), "2 records, expected 3"),
    ([dict(r, seed=7) for r in _records([1.0] * 3, [10] * 3, [5] * 3)], "of seed 7"),
    ([dict(r, trial=2 - r["trial"]) for r in _records([1.0] * 3, [10] * 3, [5] * 3)],
     "line 1 is trial 2"),
    ([{"trial": 0}, {"trial": 1}, {"trial": 2}], "not a trial record"),
])
def test_a_cell_must_hold_what_its_experiment_claims(exp_file, tmp_path, records, fragment):
    exp = load_experiment(str(exp_file))
    cell = exp.cells()[0]
    p = cells.cell_path(tmp_path, cell)
    cells.write_cell(p, exp, cell, records)
    assert fragment in cells.cell_problem(p, exp, cell)


def test_resume_reruns_a_damaged_cell_and_says_so(exp_file, make_runner, tmp_path):
    exp = load_experiment(str(exp_file))
    out = tmp_path / "r"
    reproduce.reproduce(exp, out, progress=False, make_runner=make_runner, log=lambda s: None)
    p = cells.cell_path(out, exp.cells()[1])
    good = p.read_bytes()
    p.write_bytes(good[:-1])  # a half-written last line
    logged = []
    timing = reproduce.reproduce(exp, out, resume=True, progress=False,
                                 make_runner=make_runner, log=logged.append)
    assert timing["cells_run"] == 1 and p.read_bytes() == good
    assert logged[0] == f"{p}: its last line is cut off; running the cell again"


def test_resume_checks_the_fingerprint_from_the_cells(exp_file, tmp_path, capsys,
                                                      monkeypatch):
    """experiment.json deleted, --resume --trials 2 on 3-trial cells: refused, not relabelled."""
    exp = load_experiment(str(exp_file))
    out = tmp_path / "r"
    for c in exp.cells():
        cells.write_cell(cells.cell_path(out, c), exp, c, _records([1.0] * 3, [10] * 3, [5] * 3))
    monkeypatch.setattr(compile_options, "enable_cache", lambda: None)
    rc = cli.main(["reproduce", "--experiment", str(exp_file), "--out", str(out), "--resume",
                   "--trials", "2"])
    _, err = capsys.readouterr()
    assert rc == 2 and len(err.splitlines()) == 1 and "Traceback" not in err
    assert "different experiment (3 trials, seed 0" in err
    assert not (out / "experiment.json").exists()  # the folder is left as it was
