"""scripts/bench.py's report writer, and the optimisations it measured keep results identical.

* the sign-picked segment test (used for box sets of more than two scan chunks) gives the same
  flags as the min/max one, on random, integer-grid (exact touches), axis-parallel and
  zero-length segments, with padding;
* the one-division direction in ``segment.separating_axes`` equals ``d / max(|dx|, |dy|)``
  bit for bit (ties, zeros and signed zeros included), in float32 and float64;
* ``docs/benchmarks.md`` is written from sections, with the machine line and an RRT section
  read from ``scripts/bench_rrt.py --json`` output;
* ``scripts/bench.py`` finds its ``scripts/benchmarks/`` package when run as a script.

The benchmark modules are imported as ``scripts/bench.py`` imports them: ``benchmarks.<name>``
with ``scripts/`` first on ``sys.path`` (scripts/ is not a package).
"""

from __future__ import annotations

import importlib
import json
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplan.collision import segment as S

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = ROOT / "scripts"


@pytest.fixture
def bench(monkeypatch):
    """``name -> scripts/benchmarks/<name>.py``, imported with scripts/ on ``sys.path``."""
    monkeypatch.syspath_prepend(str(SCRIPTS))
    return lambda name: importlib.import_module(f"benchmarks.{name}")


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_one_division_direction_equals_two_divisions(dtype):
    rng = np.random.default_rng(1)
    n = 20000
    d = rng.normal(0, 50, (n, 2))
    d[:2000, 1] = d[:2000, 0]  # |dx| == |dy|
    d[2000:3000, 1] = -d[2000:3000, 0]
    d[3000:4000, 0] = 0.0  # vertical
    d[4000:5000, 1] = -0.0  # horizontal, negative zero
    d[5000:5100] = 0.0  # points
    d[5100:5200] = -0.0
    d[5200:6000] *= 1e-30  # tiny
    d[6000:7000] *= 1e30 if dtype == np.float64 else 1e3
    p0 = rng.uniform(-800, 800, (n, 2)).astype(dtype)
    p1 = (p0 + d).astype(dtype)
    bs = S.prepare_boxes(jnp.zeros((1, 4), dtype))
    with jax.enable_x64(dtype == np.float64):
        got = jax.jit(jax.vmap(lambda a, b: S.separating_axes(a, b, bs)[1:3]))(p0, p1)
    dd = (p1 - p0).astype(dtype)
    m = np.max(np.abs(dd), 1, keepdims=True)
    want = dd / np.where(m > 0, m, dtype(1))
    np.testing.assert_array_equal(np.stack([np.asarray(g) for g in got], 1), want)


def test_signed_segment_test_matches_min_max_form():
    rng = np.random.default_rng(0)
    both = jax.jit(jax.vmap(lambda a, b, bs: (S.segment_hits_set(a, b, bs),
                                              S.segment_hits_set_signed(a, b, bs)),
                            in_axes=(0, 0, None)))
    for grid in (False, True):
        n_seg, n_box = 4000, 96
        if grid:  # integer coordinates: exact touches of corners and edges
            p0 = rng.integers(0, 20, (n_seg, 2)).astype(np.float32)
            p1 = rng.integers(0, 20, (n_seg, 2)).astype(np.float32)
            lo = rng.integers(0, 18, (n_box, 2))
            boxes = np.concatenate([lo, lo + rng.integers(0, 4, (n_box, 2))], 1)
        else:
            p0 = rng.uniform(0, 800, (n_seg, 2)).astype(np.float32)
            p1 = (p0 + rng.normal(0, 60, (n_seg, 2))).astype(np.float32)
            lo = rng.uniform(0, 800, (n_box, 2))
            boxes = np.concatenate([lo, lo + rng.uniform(0, 60, (n_box, 2))], 1)
        p1[:200, 0] = p0[:200, 0]  # vertical
        p1[200:400, 1] = p0[200:400, 1]  # horizontal
        p1[400:500] = p0[400:500]  # points
        mask = rng.uniform(size=n_box) < 0.8
        bs = S.prepare_boxes(jnp.asarray(boxes, jnp.float32), jnp.asarray(mask))
        a, b = both(jnp.asarray(p0), jnp.asarray(p1), bs)
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        assert np.asarray(a).any()
        # and the scan that uses it (3 chunks) agrees with the plain reduction
        anyhit = jax.jit(jax.vmap(S.segment_hits_any_set, in_axes=(0, 0, None)))
        np.testing.assert_array_equal(np.asarray(anyhit(jnp.asarray(p0), jnp.asarray(p1), bs)),
                                      np.asarray(a).any(1))


def test_docs_writer_renders_sections_and_rrt_json(tmp_path, bench):
    common, page = bench("common"), bench("page")
    rrt = tmp_path / "rrt.json"
    rrt.write_text(json.dumps({"title": "RRT growth", "command": "python scripts/bench_rrt.py",
                               "rows": [{"batch": 16, "s": 0.25}, {"batch": 64, "s": 0.5}]}))
    sec = common.section("Thing", "python scripts/bench.py thing",
                         common.md_table(["a", "b"], [[1, "2x"]]), "a note")
    mach = dict(cpu="CPU X", cores=2, load=1.0, jax="0", jaxlib="0", numpy="0",
                backend="cpu", python="3", commit="abc")
    out = tmp_path / "benchmarks.md"
    page.write_docs([sec, page.rrt_section(str(rrt))], mach, "python scripts/bench.py all",
                    12.0, out)
    text = out.read_text()
    for want in ("# Benchmarks", "CPU X, 2 cores", "commit abc", "## Thing",
                 "`python scripts/bench.py thing`", "| a | b |", "| 1 | 2x |", "a note",
                 "## RRT growth", "| batch | s |", "| 64 | 0.5 |"):
        assert want in text, want
    # a bare list of rows works too
    rrt.write_text(json.dumps([{"x": 1}]))
    assert "| x |" in page.rrt_section(str(rrt))["table"]


def test_reproduce_section_sums_cells_by_planner_and_judges_the_targets(tmp_path, bench):
    page = bench("page")
    timing = tmp_path / "timing.json"
    timing.write_text(json.dumps({
        "cells_run": 3, "wall_s": 200.0, "compile_s": 15.0, "peak_rss_mib": 3000.0,
        "commit": "abc", "load": 1.5,
        "cells": {"t1/multistage": {"wall_s": 10.0, "compile_s": 5.0},
                  "t2/multistage": {"wall_s": 20.0, "compile_s": 2.0},
                  "t1/mprrt-adv": {"wall_s": 170.0, "compile_s": 8.0}}}))
    sec = page.reproduce_section(str(timing))
    assert "| mprrt-adv | 1 | 170.0 | 8.0 | 162.0 | 85% |" in sec["table"]
    assert "| multistage | 2 | 30.0 | 7.0 | 23.0 | 15% |" in sec["table"]
    assert sec["table"].index("mprrt-adv") < sec["table"].index("multistage")
    for want in ("wall 200.0 s of at most 180 s (missed)",
                 "compilation 15.0 s (8%) of at most 20 s (met)",
                 "peak RSS 3000 MiB of at most 2 GB (missed)"):
        assert want in sec["notes"], want


def test_thunk_profile_names_the_stage_and_function_chain_and_restores_functions(bench):
    thunks = bench("thunks")
    assert thunks.chain("jit(run)/while/body/S_grow/F_grow/while/body/F_extend/F_nearest/min"
                        ) == "grow: grow > extend > nearest"
    assert thunks.chain("jit(run)/while/body/S_observe/add") == "observe: -"
    assert thunks.chain("jit(run)/while/body/add") == "-: -"
    # scopes traced under vmap (the pair's EXTENDs, compacted groups, batched programs)
    assert thunks.chain("jit(run)/while/body/vmap(S_grow)/while/body/vmap(vmap(F_extend))/"
                        "vmap(vmap(F_nearest))/min") == "grow: extend > nearest"
    from jaxplan.trees import rrt

    before = rrt.nearest
    tree = rrt.tree_init(jnp.zeros(2), 4)
    with thunks.scoped((("jaxplan.trees.rrt", ("nearest", "no_such_function")),)):
        assert rrt.nearest is not before and rrt.nearest.__wrapped__ is before
        hlo = jax.jit(lambda q: rrt.nearest(tree, q)).lower(jnp.ones(2)).compile().as_text()
    assert rrt.nearest is before  # restored
    assert "/F_nearest/" in hlo  # the compiled instructions carry the function's scope


def test_floors_bound_compilation_and_the_batched_ratio(bench):
    floors = bench("floors")
    sec = floors.floors_section({"office-dynamic": [2.0, 1.0, 3.0], "800-dynamic": [3.0] * 3},
                                {1: [50.0] * 3, 32: [12.0, 10.0, 14.0], 128: [20.0] * 3},
                                {"multistage": [150.0] * 3, "mprrt-noadv": [90.0, 80.0, 99.0]},
                                "office-dynamic", 3)
    t = sec["table"]
    assert "| office-dynamic | 2.00 (1.00-3.00) |" in t
    assert "| 32 | 12.0 (10.0-14.0) |" in t
    # best batch 32 (12 us): multistage 150 / 12 = 12.5x < 20x, mprrt-noadv 90 / 12 = 7.5x
    assert "| multistage | 150.0 (150.0-150.0) | 12.5x | 20x | out of reach |" in t
    assert "| mprrt-noadv | 90.0 (80.0-99.0) | 7.5x | 10x | out of reach |" in t
    assert "at least 30 s of null-planner programs" in sec["notes"]  # 12 x mean(2, 3) / 1
    assert "(missed before any planner code)" in sec["notes"]
    sec = floors.floors_section({"m": [1.0]}, {8: [5.0]}, {"drrt-adv": [60.0]}, "m", 1)
    assert "| drrt-adv | 60.0 (60.0-60.0) | 12.0x | 10x | reachable |" in sec["table"]
    assert "(met before any planner code)" in sec["notes"]  # 12 x 1 s


def test_the_null_planner_is_a_planner_that_never_plans(bench):
    """Traced, not compiled: one tick of its episode has the shapes of the state it starts
    from, and its plan is the segment from the robot to the goal."""
    from jaxplan import episode, experiment, world
    from jaxplan.scenario import load_scenario

    null = bench("floors").null_planner()
    sc = load_scenario("office-dynamic")
    wp, cfg = world.make_params(sc), experiment.episode_config(sc)
    params, key = null.default_params(), jax.random.key(0)
    s0 = jax.eval_shape(lambda k: episode.init(null, wp, params, k), key)
    s1 = jax.eval_shape(lambda s, k: episode.tick(null, cfg, wp, params=params, state=s, key=k),
                        s0, key)
    assert jax.tree.structure(s1) == jax.tree.structure(s0)
    assert [a.shape for a in jax.tree.leaves(s1)] == [a.shape for a in jax.tree.leaves(s0)]
    path, has = null.plan(jnp.asarray([sc.start, sc.goal], jnp.float32))
    np.testing.assert_array_equal(np.asarray(path.points[:2]), [sc.start, sc.goal])
    assert int(path.length) == 2 and bool(has)


def test_vmap_trials_runs_one_trial_unbatched_with_the_same_results():
    from jaxplan.runtime import vmap_trials

    def f(c, x):  # a cond and a while loop, as the planners use them
        y = jax.lax.cond(x[0] > 0, lambda v: v * c, lambda v: v - c, x)
        return jax.lax.while_loop(lambda v: v[1] < 10.0, lambda v: v + 1.0, y)

    g = jax.jit(vmap_trials(f, (None, 0)))
    h = jax.jit(jax.vmap(f, in_axes=(None, 0)))
    for x in (jnp.array([[1.0, 2.0]]), jnp.array([[1.0, 2.0], [-1.0, 30.0], [0.0, 0.0]])):
        np.testing.assert_array_equal(np.asarray(g(2.0, x)), np.asarray(h(2.0, x)))
    one = jax.make_jaxpr(vmap_trials(f, (None, 0)))(2.0, jnp.ones((1, 2)))
    assert "cond" in str(one)  # not turned into a select


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs Linux /proc")
def test_memory_peak_is_the_childs_own(bench):
    """A child of a big process reports its own peak, not the parent's (ru_maxrss would)."""
    held = np.ones(300 * 2**20, np.uint8)  # this process: at least 300 MiB resident
    code = (f"import json, resource, sys; sys.path.insert(0, {str(SCRIPTS)!r}); "
            "from benchmarks.memory import rss; "
            "print(json.dumps([rss('VmHWM'), "
            "resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024]))")
    own, inherited = json.loads(subprocess.run([sys.executable, "-c", code], check=True,
                                               capture_output=True, text=True).stdout)
    assert held.sum() == held.size
    assert inherited >= 300 * 2**20 > 4 * own > 0
    memory = bench("memory")
    assert 0 < memory.rss() <= memory.rss("VmHWM")


def test_entry_point_finds_its_package_and_lists_every_subcommand(bench):
    """``python scripts/bench.py`` imports ``benchmarks`` from its own folder (no PYTHONPATH
    to scripts/, run from elsewhere), and the path the subprocesses re-execute is that entry
    point."""
    entry = bench("common").BENCH
    assert entry == SCRIPTS / "bench.py"

    def usage(*args):
        return subprocess.run([sys.executable, str(entry), *args, "--help"], cwd=ROOT.parent,
                              capture_output=True, text=True, check=True).stdout

    top = usage()
    for cmd in ("collision", "episodes", "memory", "profile", "thunks", "floors", "all",
                "_memory-child"):
        assert cmd in top, cmd
    assert "--baseline-src" in usage("profile")
    assert "scenario planner trials ticks" in usage("_memory-child")


def test_lane_use_replays_the_runners_slot_policy(monkeypatch):
    """scripts/lane_use.py's replay of Runner's slots on trial lengths (hand-counted cases)."""
    monkeypatch.syspath_prepend(str(SCRIPTS))
    lane_use = importlib.import_module("lane_use")
    # Two slots, nothing pending: both run until the long trial ends (5 chunks of 200 ticks).
    assert lane_use.replay(np.array([10, 1000]), 2) == (2000, 1010)
    # Compacted: the survivor moves to a one-slot batch once the short trial is done.
    assert lane_use.replay(np.array([10, 1000]), 2, compact=True) == (20 + 990, 1010)
    # Refilled: a finished slot takes the next trial at once (stop after 1 done while pending).
    assert lane_use.replay(np.array([5, 5, 5, 5]), 2) == (20, 20)
    # Trial 2 takes trial 0's slot after 3 ticks; nothing is pending then, so the program
    # runs until all are done: 6 more ticks, one slot idle for the last 2: 3*2 + 6*2.
    assert lane_use.replay(np.array([3, 9, 4]), 2) == (18, 16)
    assert [len(g) for g in lane_use.shares(5, 2)] == [3, 2]


def test_batch_anatomy_counts_what_compacted_groups_run(monkeypatch):
    """scripts/batch_anatomy.py: each tick's lanes with work, busiest first, in groups that run
    to their slowest lane (hand-counted)."""
    monkeypatch.syspath_prepend(str(SCRIPTS))
    anatomy = importlib.import_module("batch_anatomy")
    work = np.array([[3, 0, 1, 2], [0, 0, 0, 0], [0, 5, 0, 0]])
    assert anatomy.grouped_lane_iterations(work, 1) == 3 + 1 + 2 + 5  # what is needed
    assert anatomy.grouped_lane_iterations(work, 2) == (3 + 3) + (1 + 1) + (5 + 5)
    assert anatomy.grouped_lane_iterations(work, 4) == 4 * 3 + 4 * 5


def test_engine_section_with_and_without_the_batched_mode(bench):
    engine = bench("engine")

    def rows(ms_default, ms_batch, digest="d"):
        out = [dict(scenario="s", planner="p", mode="default", trials=4, ms=m, records=digest)
               for m in ms_default]
        return out + [dict(scenario="s", planner="p", mode="batch", trials=4, ms=m,
                           records=digest) for m in ms_batch]

    both = engine.engine_section({"before": rows([30.0, 30.0], [60.0]),
                                  "after": rows([10.0, 12.0], [20.0])}, "base", 8, "cmd")
    assert "| s | p | 4 | 30.00 (30.00-30.00) | 60.00 (60.00-60.00) | 11.00 (10.00-12.00) | " \
           "20.00 (20.00-20.00) | 2.73x | 1.50x | yes / yes |" in both["table"]
    assert "0 of 1 cells" in both["notes"]
    alone = engine.engine_section({"before": rows([30.0], []), "after": rows([9.0], [])},
                                  "base", 0, "cmd")
    assert "| s | p | 4 | 30.00 (30.00-30.00) | 9.00 (9.00-9.00) | 3.33x | yes / - |" \
        in alone["table"]
    assert "batch" not in alone["table"] and "*batch" not in alone["notes"]
    assert "1 of 1 cells" in alone["notes"]
    differ = engine.engine_section({"before": rows([30.0], [], "x"), "after": rows([9.0], [])},
                                   "base", 0, "cmd")
    assert "| NO / - |" in differ["table"]
