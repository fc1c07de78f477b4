"""The baselines (DRRT and MP-RRT, adv and noadv) in closed loop on the small scenarios of
``conftest.py``: they solve static scenarios, their trees stay free and well formed, the forest
keeps its bounds, they keep to the shared budget and counting rules, adv and noadv differ only
in the advance rule, and trial records do not depend on the batch size.

Compiled programs: one batched Runner per planner (batch 8, the static test) plus one at
batch 3 (invariance), and an unbatched tick recorder for drrt-noadv and mprrt-adv.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplan import cost, episode, experiment, runtime, world
from jaxplan.planners import PLANNERS, drrt, get_planner, mprrt
from jaxplan.trees import treeops as T
from tests.conftest import segments_hit

BASELINES = [p for p in PLANNERS if p.startswith(("drrt", "mprrt"))]
TRIALS = 8


@pytest.fixture(scope="module")
def runners(small):
    sc = small.scenario("dynamic")
    cfg = experiment.episode_config(sc)
    return {name: runtime.Runner(get_planner(name), cfg, chunk_ticks=200)
            for name in BASELINES}


def _records(small, runners, name, scenario, batch=8, trials=TRIALS, first_trial=0):
    return experiment.run_trials(small.scenario(scenario), name, trials, batch=batch,
                                 first_trial=first_trial, capacity=small.capacity,
                                 runner=runners[name])


@pytest.mark.parametrize("name", BASELINES)
def test_static_scenario_is_always_solved(small, runners, name):
    records = _records(small, runners, name, "static")
    assert all(r["success"] for r in records), records
    assert all(r["contacts"] == 0 for r in records), records


def test_records_do_not_depend_on_batch_size(small, runners):
    name = "mprrt-adv"
    full = _records(small, runners, name, "dynamic")
    sc = small.scenario("dynamic")
    other = runtime.Runner(runners[name].planner, runners[name].cfg, chunk_ticks=200)
    assert _records(small, {name: other}, name, "dynamic", batch=3) == full
    # A later slice of trials on its own gives the same records as in the full run.
    part = experiment.run_trials(sc, name, 3, first_trial=4, batch=3, capacity=small.capacity,
                                 runner=other)
    assert part == full[4:7]


def test_adv_and_noadv_configs_differ_only_in_the_advance_rule():
    for adv, noadv in ((drrt.drrt_config(True), drrt.drrt_config(False)),
                       (mprrt.mprrt_config(True), mprrt.mprrt_config(False))):
        assert adv.advance and not noadv.advance
        assert dataclasses.replace(adv, advance=False, name=noadv.name) == noadv
    for make in (drrt.make_drrt, mprrt.make_mprrt):
        a, b = make(True).default_params(), make(False).default_params()
        assert all(float(x) == float(y) for x, y in zip(a, b, strict=True))


# ---------------------------------------------------------------------------------------------
# Tick-by-tick recordings (unbatched).


class Recorder:
    """One trial tick by tick: the planner state after each tick, the view it planned in and
    the plan the motion rule got."""

    def __init__(self, planner, cfg):
        self.planner, self.cfg = planner, cfg
        self._init = jax.jit(lambda wp, params, key: episode.init(planner, wp, params, key))
        self._tick = jax.jit(self._tick_aux)

    def _tick_aux(self, wp, params, state, key):
        aux = {}

        def hook(name, fn):  # jaxplan.episode.tick's phases: what the planner saw and got
            def wrapped(*a):
                out = fn(*a)
                if name == "observe":
                    aux["boxes"], aux["mask"] = out.boxes, out.mask
                elif name == "move":
                    aux["plan"], aux["plan_len"] = out.plan.points, out.plan.length
                return out
            return wrapped

        new = episode.tick(self.planner, self.cfg, wp, params=params, state=state, key=key,
                           hook=hook)
        return new, aux

    def trial(self, wp, trial, max_ticks=None):
        params = self.planner.default_params()
        key = runtime.trial_keys(0, [trial])[0]
        state = self._init(wp, params, key)
        boxes, mask = world.known_obstacles(wp, state.world)
        out = [dict(state=jax.device_get(state), boxes=np.asarray(boxes), mask=np.asarray(mask))]
        for _ in range(max_ticks or self.cfg.max_ticks):
            if bool(state.done):
                break
            state, aux = self._tick(wp, params, state, key)
            out.append(dict(state=jax.device_get(state), **jax.device_get(aux)))
        return out


@pytest.fixture(scope="module")
def recorded(small):
    sc = small.scenario("dynamic")
    cfg = experiment.episode_config(sc)
    out = {}
    for name in ("drrt-noadv", "mprrt-adv"):
        rec = Recorder(get_planner(name), cfg)
        out[name] = {s: [rec.trial(small.params(s), i, ticks) for i in range(n)]
                     for s, n, ticks in (("dynamic", 3, None), ("wall", 2, 80))}
    return out


def _trees(ps):
    return (("start", ps.start), ("goal", ps.goal_tree))


_component_roots = jax.jit(T.component_roots)  # jitted: its while loop compiles once


def _roots(tree):
    c = int(tree.count)
    return np.asarray(_component_roots(jnp.asarray(tree.parent)))[:c]


@pytest.mark.parametrize("name", ["drrt-noadv", "mprrt-adv"])
def test_trees_stay_free_and_well_formed(recorded, name):
    ticks = 0
    for scenario in ("dynamic", "wall"):
        for trial in recorded[name][scenario]:
            for t in trial[1:]:
                ps = t["state"].planner
                slots = {(int(a), int(b)) for a, b in zip(ps.forest.tree, ps.forest.root,
                                                       strict=True) if a >= 0}
                assert len(slots) <= 25
                for k, (_, tree) in enumerate(_trees(ps)):
                    c = int(tree.count)
                    par, up = tree.parent[:c], _roots(tree)
                    assert par[0] == -1 and np.all(par[up] == -1)  # a forest, no cycles
                    e = np.nonzero(par >= 0)[0]
                    hit = segments_hit(tree.nodes[e], tree.nodes[par[e]],
                                       np.repeat(t["boxes"][None], len(e), 0),
                                       np.repeat(t["mask"][None], len(e), 0))
                    assert not hit.any(), (name, scenario, t["state"].tick, e[hit])
                    others = sorted(set(up.tolist()) - {0})
                    if name.startswith("drrt"):
                        assert not others  # DRRT trims everything cut off
                    for r in others:  # MP-RRT: every other component is a saved subtree
                        assert (k, r) in slots
                        assert np.sum(up == r) >= 5
                ticks += 1
    assert ticks > 100


def _changed(prev, cur):
    return (prev["mask"] != cur["mask"]) | (cur["mask"] & np.any(prev["boxes"] != cur["boxes"],
                                                                 axis=1))


def _candidates(tree, boxes, changed):
    """NumPy: edges whose bounding box overlaps a changed known obstacle."""
    c = int(tree.count)
    e = np.nonzero(tree.parent[:c] >= 0)[0]
    a, b = tree.nodes[e], tree.nodes[tree.parent[e]]
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    bx = boxes[changed]
    over = ((lo[:, None, 0] <= bx[None, :, 2]) & (hi[:, None, 0] >= bx[None, :, 0])
            & (lo[:, None, 1] <= bx[None, :, 3]) & (hi[:, None, 1] >= bx[None, :, 1]))
    return int(np.sum(np.any(over, axis=1)))


@pytest.mark.parametrize("name", ["drrt-noadv", "mprrt-adv"])
def test_validation_is_charged_as_the_original_and_the_budget_rule_holds(recorded, name):
    """Per tick: DRRT is charged every edge whenever an obstacle changed, MP-RRT every node of
    both trees (jaxplan.cost); a busy planner does nothing; the debt follows the episode's
    rule."""
    units = cost.DEFAULT_CHECKS_PER_SECOND * 0.05
    grown = 0
    for scenario in ("dynamic", "wall"):
        for trial in recorded[name][scenario]:
            for prev, t in zip(trial[:-1], trial[1:], strict=True):
                before, after = prev["state"].planner, t["state"].planner
                busy = int(t["state"].metrics.busy - prev["state"].metrics.busy)
                checks = int(after.counters.checks - before.counters.checks)
                nn = int(after.counters.nn - before.counters.nn)
                val = int(after.validation - before.validation)
                debt0, debt1 = float(prev["state"].debt), float(t["state"].debt)
                if busy:
                    assert checks == nn == val == 0
                    assert debt1 == pytest.approx(debt0 - units, abs=1e-3)
                    continue
                assert debt1 == pytest.approx(max(debt0 + checks - units, 0.0), abs=1e-3)
                changed = _changed(prev, t)
                if name.startswith("mprrt"):
                    assert val == int(before.start.count + before.goal_tree.count)
                else:  # Ferguson's InvalidateNodes: every edge, whenever anything changed
                    edges = sum(int(np.sum(tree.parent[:int(tree.count)] >= 0))
                                for _, tree in _trees(before))
                    assert val == (edges if changed.any() else 0), (val, edges)
                adv_nn = 0 if name.endswith("noadv") else int(not _linked(after))
                iters = (nn - adv_nn) // 2
                assert checks - val >= 0
                grown += iters
    assert grown > 50


def _linked(ps):
    g = int(ps.goal_at)
    return 0 <= g < int(ps.start.count) and _roots(ps.start)[g] == 0


def test_noadv_waits_while_disconnected_and_adv_heads_for_the_node_nearest_the_goal(recorded,
                                                                                    small):
    goal = np.asarray(small.params("wall").goal)
    waited = advanced = 0
    for scenario in ("dynamic", "wall"):
        for trial in recorded["drrt-noadv"][scenario]:
            for prev, t in zip(trial[:-1], trial[1:], strict=True):
                ps = t["state"].planner
                assert bool(ps.has_plan) == _linked(ps)
                if not ps.has_plan:
                    np.testing.assert_array_equal(t["state"].world.robot, prev["state"].world.robot)
                    waited += 1
        for trial in recorded["mprrt-adv"][scenario]:
            for t in trial[1:]:
                ps = t["state"].planner
                assert bool(ps.has_plan)
                if _linked(ps):
                    continue
                c, up = int(ps.start.count), _roots(ps.start)
                d = np.linalg.norm(ps.start.nodes[:c] - goal, axis=1)
                d[up != 0] = np.inf
                end = ps.start.nodes[ps.route[int(ps.route_len) - 1]]
                np.testing.assert_allclose(np.linalg.norm(end - goal), d.min(), rtol=1e-6)
                advanced += 1
    assert waited > 20 and advanced > 20


def test_the_plan_is_a_tree_path_from_the_robot(recorded):
    for name in ("drrt-noadv", "mprrt-adv"):
        for trial in recorded[name]["dynamic"]:
            for t in trial[1:-1]:
                if "plan" not in t:
                    continue
                ps = t["state"].planner
                n = int(ps.route_len)
                rte = ps.route[:n]
                assert rte[0] == 0
                # After the move the tree was re-rooted at the robot: consecutive route nodes
                # are parent and child, walking down from the root.
                assert np.all(ps.start.parent[rte[1:]] == rte[:-1])
                np.testing.assert_array_equal(ps.start.nodes[0], t["state"].world.robot)


# ---------------------------------------------------------------------------------------------
# The command line.


def test_cli_run_and_animate_take_every_baseline_name(small, runners, monkeypatch, tmp_path,
                                                      capsys):
    import json

    from jaxplan import cli, compile_options

    real = runtime.Runner
    monkeypatch.setattr(experiment, "Runner", lambda planner, cfg, chunk_ticks=200: (
        runners[planner.name] if runners[planner.name].cfg == cfg else real(planner, cfg,
                                                                             chunk_ticks)))
    monkeypatch.setattr(compile_options, "enable_cache", lambda: None)
    out = tmp_path / "r.json"
    rc = cli.main(["run", "--scenario", str(small.paths["dynamic"]), "--planner", "drrt-adv",
                   "--trials", "3", "--batch", "8", "--out", str(out)])
    stdout, err = capsys.readouterr()
    assert rc == 0, err
    data = json.loads(out.read_text())
    assert data["planner"] == "drrt-adv" and "drrt-adv" in stdout
    assert data["trials"] == _records(small, runners, "drrt-adv", "dynamic")[:3]

    gif = tmp_path / "a.gif"
    rc = cli.main(["animate", "--scenario", str(small.paths["near"]), "--planner", "mprrt-adv",
                   "-o", str(gif)])
    stdout, err = capsys.readouterr()
    assert rc == 0, err
    assert "reached the goal" in stdout and gif.stat().st_size > 0


def test_animation_draws_the_forest(small, tmp_path):
    from PIL import Image

    from jaxplan import animate

    n = 4
    nodes = np.zeros((n, 2), np.float32)
    nodes[1], nodes[2] = (20.0, 20.0), (180.0, 180.0)
    tree = (nodes, np.array([-1, 0, -1, -1], np.int32), np.int32(3))
    forest = (nodes, np.array([-1, -1, 1, -1], np.int32), np.int32(3))  # 2 -> 1, diagonal
    frame = dict(robot=np.array([20.0, 20.0], np.float32), movers=np.zeros((0, 2), np.float32),
                 sensed=np.zeros((1,), bool), path=np.zeros((2, 2), np.float32),
                 path_len=np.int32(0), done=False, time=np.float32(0.0), trees=[tree],
                 forest=[forest])
    frames = jax.tree.map(lambda *a: np.stack(a), frame, frame)
    gif = tmp_path / "f.gif"
    animate.write_gif(small.scenario("static"), frames, gif, max_frames=2)
    rgb = np.asarray(Image.open(gif).convert("RGB")).astype(int)
    want = np.array(animate.FOREST_COLOR) * 255
    assert np.any(np.abs(rgb - want).max(axis=-1) < 40), "no forest-coloured pixel"


_invalidate = jax.jit(T.invalidate, static_argnames=("chunk", "every_edge", "block"))


def test_invalidate_all_charges_every_edge_whenever_anything_changed():
    from jaxplan import collision
    from jaxplan.trees import rrt

    nodes = jnp.asarray([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [50.0, 50.0]])
    tree = rrt.Tree(nodes, jnp.asarray([-1, 0, 1, 0], jnp.int32), jnp.asarray(4, jnp.int32))
    boxes = jnp.asarray([[4.0, -1.0, 6.0, 1.0], [90.0, 90.0, 95.0, 95.0]])
    bs = collision.prepare_boxes(boxes)
    # Edge 1 crosses box 0; edge 3 (the diagonal) only has its bounding box meet it.
    for changed, near_checks in (([True, False], 2), ([False, True], 0), ([False, False], 0)):
        changed = jnp.asarray(changed)
        cut, checks = _invalidate(tree, bs, changed)
        cut_all, checks_all = _invalidate(tree, bs, changed, every_edge=True)
        assert int(checks) == near_checks
        assert int(checks_all) == (3 if bool(changed.any()) else 0)
        np.testing.assert_array_equal(cut, cut_all)
        assert bool(cut[1]) == bool(changed[0]) and not bool(cut[2] | cut[3])
    with pytest.raises(ValueError, match="validation"):
        drrt.drrt_config(validation="sometimes")


@pytest.mark.parametrize("batch", [1, 4])
def test_predrawn_samples_are_the_ones_drawn_in_the_loop(small, runners, monkeypatch, batch):
    """DRRT's growth reads the samples of its first ``replan.PREDRAWN`` iterations from one draw
    before its loop and draws the rest inside it: with one predrawn sample (nearly every
    iteration drawn in the loop) the records are the same, one trial and batched."""
    from jaxplan.planners import replan

    name = "drrt-noadv"
    want = _records(small, runners, name, "dynamic", batch=batch, trials=4)
    monkeypatch.setattr(replan, "PREDRAWN", 1)
    fresh = runtime.Runner(get_planner(name), runners[name].cfg, chunk_ticks=200)
    got = _records(small, {name: fresh}, name, "dynamic", batch=batch, trials=4)
    assert got == want
    assert sum(r["nn_lookups"] for r in want) > 8 * 4  # the trials grew past one iteration
