"""The cost model (jaxplan.cost) and what came with it: priced lookups in the RRT's growth,
the busy rule of the episode, the point robot, the baselines' in-tree smoothing and CONNECT."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplan import cost, episode, validity, world
from jaxplan.planners import get_planner, replan
from jaxplan.scenario import load_scenario
from jaxplan.trees import rrt
from jaxplan.trees import treeops as T
from jaxplan.validity import Counters
from tests import reference as ref
from tests.test_treeops import random_boxes, random_tree, walk


def test_units_price_checks_and_scanned_nodes():
    c = Counters.zero().add(checks=7, nn=3, scanned=200)
    assert float(cost.units(c, 0.0)) == 7.0
    assert float(cost.units(c, 0.05)) == pytest.approx(17.0)
    b = cost.tick_budget(cost.CostParams(jnp.float32(4500.0), jnp.float32(0.01)), 0.05)
    assert float(b.units) == pytest.approx(225.0) and float(b.dt) == pytest.approx(0.05)
    params = get_planner("mprrt-adv").default_params()
    assert float(cost.of(params).checks_per_second) == cost.DEFAULT_CHECKS_PER_SECOND


@pytest.mark.parametrize("w", [0.0, 0.02, 0.2])
def test_priced_growth_keeps_within_its_units(w):
    cfg = rrt.RRTConfig(capacity=256, path_capacity=64)
    boxes = jnp.asarray([[30.0, 0.0, 40.0, 90.0], [60.0, 10.0, 70.0, 100.0]])
    view = validity.make_view(boxes, jnp.ones(2, bool), jnp.asarray([100.0, 100.0]))
    grow = jax.jit(lambda s, k, a: rrt.grow(s, view, k, max_checks=a, cfg=cfg,
                                            nn_weight=jnp.float32(w)))
    for seed in range(6):
        state = rrt.birrt_init(jnp.asarray([5.0, 5.0]), jnp.asarray([95.0, 95.0]), cfg)
        allowance = jnp.float32(60.0)
        for _ in range(4):
            state, c = grow(state, jax.random.key(seed), allowance)
            spent = float(cost.units(c, w))
            assert spent <= float(allowance) + 1e-3
            assert int(c.nn) == 2 * (int(c.nn) // 2)
            # Each lookup scans the tree it queries: at least the root, at most the capacity.
            assert int(c.nn) <= int(c.scanned) <= int(c.nn) * cfg.capacity
    # A positive price buys fewer iterations from the same allowance.
    s0 = rrt.birrt_init(jnp.asarray([5.0, 5.0]), jnp.asarray([95.0, 95.0]), cfg)
    free = jax.jit(lambda s, k: rrt.grow(s, view, k, max_checks=jnp.float32(400.0), cfg=cfg,
                                         nn_weight=jnp.float32(0)))
    dear = jax.jit(lambda s, k: rrt.grow(s, view, k, max_checks=jnp.float32(400.0), cfg=cfg,
                                         nn_weight=jnp.float32(1)))
    assert int(dear(s0, jax.random.key(0))[1].nn) < int(free(s0, jax.random.key(0))[1].nn)


class _Spender:
    """A planner that spends ``cost`` checks per step: the busy rule seen from outside."""

    def __init__(self, spend):
        self.spend = spend

    def planner(self):
        p = get_planner("multistage")

        def step(params, state, view, key, budget):
            return state._replace(counters=state.counters.add(checks=self.spend))

        return p._replace(step=step)


@pytest.mark.parametrize("spend", [100, 225, 500, 1000])
def test_an_overrunning_step_keeps_the_planner_busy_until_paid(spend):
    planner = _Spender(spend).planner()
    sc = load_scenario("office-dynamic")
    wp = world.make_params(sc)
    params = planner.default_params()
    state = episode.init(planner, wp, params, jax.random.key(0))
    budget = episode.budget(wp, params)
    units = float(budget.units)
    debt, steps = 0.0, 0
    ps, d = state.planner, jnp.float32(0.0)
    for _ in range(40):
        ps, d, busy, spent = episode.plan_step(planner, params, ps, view=None,
                                               key=jax.random.key(0),
                                               tick_budget=budget, debt=d)
        if not bool(busy):
            steps += 1
            assert float(spent) == spend
            debt = max(debt + spend - units, 0.0)
        else:
            assert float(spent) == 0.0
            debt -= units
        assert float(d) == pytest.approx(debt, abs=1e-2)
    # Over 40 ticks the planner runs about as often as the budget pays for.
    assert steps == pytest.approx(min(40, 40 * units / spend), abs=1.5)


def test_check_price_is_one_plus_beta_per_known_obstacle():
    assert float(cost.check_price(0.0, 434)) == 1.0  # beta 0: the unpriced model, exactly
    assert float(cost.check_price(0.005, 66)) == pytest.approx(1.33)
    assert float(cost.check_price(0.005, 434)) == pytest.approx(3.17)


class _Watcher:
    """A planner that records the budget it was given and spends checks and scans."""

    def __init__(self, checks, scanned):
        self.checks, self.scanned, self.seen = checks, scanned, []

    def planner(self):
        p = get_planner("multistage")

        def step(params, state, view, key, budget):
            self.seen.append((float(budget.units), float(budget.nn_weight)))
            return state._replace(counters=state.counters.add(checks=self.checks,
                                                              scanned=self.scanned))

        return p._replace(step=step)


@pytest.mark.parametrize("price", [1.0, 1.5, 3.25])
def test_a_priced_check_divides_the_budget_and_charges_its_price(price):
    """The planner counts in checks: it sees the budget and the lookup price divided by the
    check's price; what it spends and owes is in time units (checks at the price, scans at
    nn_weight)."""
    watcher = _Watcher(checks=40, scanned=300)
    planner = watcher.planner()
    sc = load_scenario("office-dynamic")
    wp = world.make_params(sc)
    params = planner.default_params()._replace(nn_weight=jnp.float32(0.1))
    state = episode.init(planner, wp, params, jax.random.key(0))
    budget = episode.budget(wp, params)
    units = float(budget.units)
    ps, d = state.planner, jnp.float32(0.0)
    debt = 0.0
    for _ in range(6):
        before = debt
        ps, d, busy, spent = episode.plan_step(planner, params, ps, view=None,
                                               key=jax.random.key(0), tick_budget=budget,
                                               debt=d, price=price)
        if bool(busy):
            debt -= units
            continue
        seen_units, seen_w = watcher.seen[-1]
        assert seen_units == pytest.approx(max(units - before, 0.0) / price, rel=1e-6)
        assert seen_w == pytest.approx(0.1 / price, rel=1e-6)
        assert float(spent) == pytest.approx(40 * price + 0.1 * 300, rel=1e-5)
        debt = max(debt + 40 * price + 30.0 - units, 0.0)
        assert float(d) == pytest.approx(debt, abs=1e-2)


def test_the_episode_prices_checks_by_the_known_obstacles_it_sees():
    """``WorldParams.check_price_per_box`` reaches the planner through the tick: a higher price
    leaves fewer checks per tick (at beta 0 the budget is the unpriced one, exactly)."""
    watcher = _Watcher(checks=1, scanned=0)
    planner = watcher.planner()
    sc = load_scenario("office-dynamic")
    for beta in (0.0, 0.01):
        wp = world.make_params(sc.with_check_price(beta))
        params = planner.default_params()
        state = episode.init(planner, wp, params, jax.random.key(0))
        watcher.seen.clear()
        episode.tick(planner, episode.EpisodeConfig(), wp, params=params, state=state,
                     key=jax.random.key(1))
        n = int(np.sum(np.asarray(world.known_obstacles(wp, state.world)[1])))
        units = float(episode.budget(wp, params).units)
        assert watcher.seen[-1][0] == pytest.approx(units / (1 + beta * n), rel=1e-6)
        if beta == 0.0:
            assert watcher.seen[-1][0] == units


def test_point_robot_sees_raw_obstacles_and_contacts_use_the_square():
    sc = load_scenario("office-dynamic")
    assert sc.robot.shape == "point"
    square = dataclasses.replace(sc, robot=dataclasses.replace(sc.robot, shape="square"))
    half = sc.robot.size / 2
    for s, margin in ((sc, 0.0), (square, half)):
        wp = world.make_params(s)
        ws = world.reset(jax.random.key(0), wp)
        known, kmask = world.known_obstacles(wp, ws)
        every, _ = world.all_obstacles(wp, ws)
        n = int(np.sum(np.asarray(wp.box_mask)))
        raw = np.asarray(wp.boxes)[:n]
        np.testing.assert_allclose(np.asarray(known)[:n], raw + [-margin, -margin, margin,
                                                                 margin], atol=1e-4)
        np.testing.assert_allclose(np.asarray(every)[:n], raw + [-half, -half, half, half],
                                   atol=1e-4)
        assert bool(np.all(np.asarray(kmask)[:n]))


def _route_of(parent, node):
    return walk(parent, node)[::-1]


def test_shortcut_route_never_lengthens_and_every_new_edge_is_free():
    rng = np.random.default_rng(3)
    n, cap = 64, 16
    fn = jax.jit(T.shortcut_route)
    made = 0
    for _ in range(150):
        nodes, parent, count = random_tree(rng, n, chain=0.8)
        boxes = random_boxes(rng, 6, 20)
        view = validity.make_view(jnp.asarray(boxes), jnp.ones(len(boxes), bool),
                                  jnp.asarray([150.0, 150.0]))
        end = int(rng.integers(0, count))
        rte = _route_of(parent, end)[:cap]
        length = len(rte)
        padded = np.asarray(rte + [rte[-1]] * (cap - length), np.int32)
        first = int(rng.integers(0, 2))
        tree = rrt.Tree(jnp.asarray(nodes), jnp.asarray(parent, jnp.int32), jnp.int32(count))
        out, checks = fn(tree, jnp.asarray(padded), jnp.int32(length), view, jnp.int32(first))
        par = np.asarray(out.parent)
        assert int(checks) == max(length - 2 - first, 0)
        for i in range(count):  # still a tree with the same root: every walk ends at 0
            assert walk(par, i)[-1] == 0
        new = _route_of(par, rte[-1])
        assert new[-1] == rte[-1] and set(new) <= set(rte)
        assert new[:first + 1] == rte[:first + 1]
        pts = np.asarray(nodes)
        old_len = sum(np.linalg.norm(pts[a] - pts[b]) for a, b in zip(rte, rte[1:], strict=False))
        new_len = sum(np.linalg.norm(pts[a] - pts[b]) for a, b in zip(new, new[1:], strict=False))
        assert new_len <= old_len + 1e-3
        changed = np.nonzero(par != parent)[0]
        for c in changed:  # only route nodes were rewired, each onto a free segment
            assert c in rte
            hit = ref.seg_box_f64(pts[par[c]][None].astype(np.float64),
                                  pts[c][None].astype(np.float64), boxes.astype(np.float64))
            assert not hit.any()
        made += len(changed)
    assert made > 20


def test_connect_extends_toward_the_forest_root_until_it_stops_advancing():
    cfg = replan.ReplanConfig(rrt=rrt.RRTConfig(capacity=64, path_capacity=16),
                              forest_size=4, connect_steps=32)
    boxes = jnp.asarray([[50.0, 0.0, 60.0, 100.0]])
    view = validity.make_view(boxes, jnp.ones(1, bool), jnp.asarray([100.0, 100.0]))
    tree = rrt.tree_init(jnp.asarray([10.0, 50.0]), 64)
    up = jnp.zeros(64, jnp.int32)
    q = jnp.asarray([90.0, 50.0])
    tree1, st, i, c = rrt.extend(tree, view, q, cfg.rrt, up == 0)
    assert int(st) == rrt.ADVANCED
    connect = jax.jit(lambda t, s, i, c, do: replan.connect_steps(
        t, view, q, cfg=cfg, up=up, status=s, index=i, counters=c, do=do,
        left=jnp.float32(1e6), w=jnp.float32(0.0)))
    t2, st2, _, c2 = connect(tree1, st, i, c, jnp.bool_(True))
    assert int(st2) == rrt.TRAPPED
    xs = np.asarray(t2.nodes[:int(t2.count), 0])
    assert int(t2.count) > int(tree1.count) + 2  # several midpoints toward the wall
    assert np.all(np.diff(xs) > 0) and xs.max() < 50.0
    assert int(c2.checks) == int(t2.count) - 1 + 1  # one per extend, the trapped one too
    t3, st3, _, c3 = connect(tree1, st, i, c, jnp.bool_(False))  # not this tree's subtree
    assert int(t3.count) == int(tree1.count) and int(c3.checks) == int(c.checks)


@pytest.mark.parametrize("mode", ["near", "all", "path", "tree"])
def test_validation_charges_follow_the_mode(mode):
    cfg = replan.ReplanConfig(rrt=rrt.RRTConfig(capacity=8, path_capacity=4), validation=mode)
    planner = replan.make_replan(cfg, get_planner("drrt-adv").default_params())
    view = validity.make_view(jnp.zeros((1, 4)), jnp.zeros(1, bool), jnp.asarray([10.0, 10.0]))
    state = planner.init(planner.default_params(), jax.random.key(0), jnp.asarray([1.0, 1.0]),
                         jnp.asarray([9.0, 9.0]), view)
    # Robot tree: 0 <- 1 <- 2 <- 3 and 0 <- 4 (5 nodes); goal tree: its root and one child.
    start = rrt.Tree(state.start.nodes, jnp.asarray([-1, 0, 1, 2, 0, -1, -1, -1], jnp.int32),
                     jnp.int32(5))
    gtree = rrt.Tree(state.goal_tree.nodes, jnp.asarray([-1, 0, -1, -1, -1, -1, -1, -1],
                                                        jnp.int32), jnp.int32(2))
    state = state._replace(start=start, goal_tree=gtree, route=jnp.asarray([0, 1, 2, 2]),
                           route_len=jnp.int32(3), has_plan=jnp.bool_(True))
    near_s = jnp.asarray([False, False, False, True, True, False, False, False])
    near_g = jnp.zeros(8, bool).at[1].set(True)
    for changed, want in ((True, {"near": 3, "all": 5, "path": 5, "tree": 7}),
                          (False, {"near": 3, "all": 0, "path": 5, "tree": 7})):
        got = replan.validation_checks(cfg, state, jnp.asarray([changed]), near_s, near_g)
        # "path": the route's edges 1, 2 plus the near edges 3, 4 of the robot tree, 1 of goal.
        assert int(got) == want[mode], (changed, int(got))
        # MP-RRT's PruneAndPrepend only when something changed (the fidelity model): "tree"
        # charges nothing on an unchanged tick; the other modes ignore the switch.
        lazy = replan.validation_checks(cfg, state, jnp.asarray([changed]), near_s, near_g,
                                        validate_unchanged=0.0)
        lazy_want = 0 if (mode == "tree" and not changed) else want[mode]
        assert int(lazy) == lazy_want, (changed, int(lazy))


def test_run_calibration_applies_the_experiments_fit_unless_overridden(tmp_path, monkeypatch,
                                                                       capsys):
    """``jaxplan run --calibration``: what reaches ``run_trials`` (stopped there, nothing runs
    or compiles)."""
    from jaxplan import cli, compile_options, experiment
    from jaxplan.reproduce.config import load_experiment

    class Stop(Exception):
        pass

    seen = {}

    def run_trials(scenario, planner, trials, **kw):
        seen.update(kw, scenario=scenario)
        raise Stop

    monkeypatch.setattr(experiment, "run_trials", run_trials)
    monkeypatch.setattr(compile_options, "enable_cache", lambda: None)
    cal = load_experiment("paper").calibration
    sc = load_scenario("office-dynamic")
    with pytest.raises(Stop):
        cli.main(["run", "--scenario", "office-dynamic", "--calibration", "paper",
                  "--nn-weight", "0.5", "--trials", "1"])
    assert seen["scenario"].robot.speed == cal.value("robot_speed") != sc.robot.speed
    assert seen["checks_per_second"] == cal.value("checks_per_second")
    assert seen["nn_weight"] == 0.5  # the command line wins
    with pytest.raises(Stop):  # also by --set, over the calibration's cost fields
        cli.main(["run", "--scenario", "office-dynamic", "--calibration", "paper",
                  "--set", "checks_per_second=900", "--trials", "1"])
    assert seen["checks_per_second"] is None
    assert float(seen["params"].checks_per_second) == 900.0
    bare = tmp_path / "bare.toml"
    with open(load_experiment("paper").file) as f:
        bare.write_text(f.read().split("\n# Written by scripts/calibrate.py")[0])
    capsys.readouterr()
    rc = cli.main(["run", "--calibration", str(bare), "--trials", "1"])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.splitlines()) == 1, err
    assert str(bare) in err and "no [calibration] table" in err, err
