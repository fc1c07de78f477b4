"""RRT-EP/N (jaxplan.planners.rrt_epn, epn_ops): the evaluation ranks feasible paths first and
counts intersections; every operator keeps a path's ends, its bounds and its capacity; the
operators that promise feasibility keep it; the planner solves static scenarios, restarts its
RRT after ``restart_after`` seconds without a feasible individual, and its records do not
depend on how trials are split.

Compiled programs: one jitted operator call (the operator index is traced), one evaluation,
one batched Runner (batch 4) on the small scenarios of ``conftest.py``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplan import collision, cost, episode, experiment, runtime, validity, world
from jaxplan import path as P
from jaxplan.planners import epn_ops as E
from jaxplan.planners import get_planner
from jaxplan.planners import rrt_epn as R
from jaxplan.scenario import load_scenario

BOXES = np.array([[60.0, 0.0, 70.0, 140.0], [130.0, 60.0, 140.0, 200.0]], np.float32)
VIEW = validity.make_view(jnp.asarray(BOXES), jnp.ones(2, bool), jnp.asarray([200.0, 200.0]))
C = 16
PARAMS = R.default_params()
W = R.weights(PARAMS)


def _path(points) -> P.Path:
    return P.make_path(jnp.asarray(points, jnp.float32), len(points), C)


PARENTS = [
    [[20, 20], [50, 150], [100, 150], [100, 40], [180, 40], [180, 180]],  # feasible
    [[20, 20], [50, 100], [120, 100], [120, 40], [180, 40], [180, 180]],  # crosses wall 1 once
    [[20, 20], [65, 50], [180, 180]],  # node inside the first wall
    [[20, 20], [180, 180]],  # no interior node
]


@jax.jit
def _evaluate(path):
    return E.evaluate(path, VIEW, W)


@jax.jit
def _apply(op, key, parent, mate):
    ev = E.evaluate(parent, VIEW, W)
    return E.apply(op, key, parent, ev, mate=mate, view=VIEW, prm=PARAMS)


def test_feasible_paths_rank_before_infeasible_ones_and_intersections_are_counted():
    around = _path(PARENTS[0])
    through = _path([[20, 20], [180, 100], [180, 180]])  # crosses both walls
    free, cut = _evaluate(around), _evaluate(through)
    assert bool(free.feasible) and not bool(cut.feasible)
    assert float(free.score) < E.INFEASIBLE <= float(cut.score)
    assert int(cut.hits[0]) == 2 and int(jnp.sum(cut.hits)) == 2
    # mu = 2 intersections, eta = 2 per infeasible segment (one such segment)
    assert float(cut.score) == pytest.approx(E.INFEASIBLE + 2 + 2)
    # a check per segment and per interior node; a gap query per segment of a feasible path
    assert int(free.checks) == 5 + 4 and int(cut.checks) == 2 + 1
    assert int(free.gaps) == 5 and int(cut.gaps) == 0
    # The feasible cost: length + turning + clearance shortfall, each term as documented.
    seg = np.diff(np.asarray(around.points[:6]), axis=0)
    length = np.sum(np.hypot(seg[:, 0], seg[:, 1]))
    angles, _ = E.turning(around)
    gaps = validity.segments_gap(VIEW, around.points[:5], around.points[1:6])
    want = (float(W.length) * length + float(W.smooth) * float(jnp.sum(angles))
            + float(W.clear) * float(jnp.sum(jnp.maximum(W.clearance - gaps, 0.0))))
    assert float(free.score) == pytest.approx(want, rel=1e-5)


def test_gap_is_the_exact_distance_of_free_segments():
    pts = jax.random.uniform(jax.random.key(3), (400, 2, 2)) * 200.0
    a, b = pts[:, 0], pts[:, 1]
    free = np.asarray(validity.segments_free(VIEW, a, b))
    assert free.sum() > 50
    got = np.asarray(validity.segments_gap(VIEW, a, b))[free]
    exact = np.asarray(collision.segments_clearance(a, b, jnp.asarray(BOXES)))[free]
    np.testing.assert_allclose(got, exact, rtol=1e-4, atol=1e-3)
    assert np.all(got > 0)


@pytest.mark.parametrize("op", range(len(E.OPERATORS)))
def test_every_operator_keeps_ends_bounds_and_capacity(op):
    for pi, parent in enumerate(PARENTS):
        parent = _path(parent)
        mate = _path(PARENTS[(pi + 1) % len(PARENTS)])
        for s in range(12):
            child, checks = _apply(jnp.int32(op), jax.random.key(s), parent, mate)
            n = int(child.length)
            pts = np.asarray(child.points)
            assert 2 <= n <= C, (E.OPERATORS[op], pi, n)
            np.testing.assert_array_equal(pts[0], np.asarray(parent.points[0]))
            np.testing.assert_array_equal(pts[n - 1], [180.0, 180.0])
            assert np.all(np.isfinite(pts)) and np.all(pts >= 0) and np.all(pts <= 200)
            assert 0 <= int(checks) <= 1


def test_delete_keeps_a_feasible_path_feasible_and_repair_leaves_the_box():
    feasible = _path(PARENTS[0])
    cut = _path(PARENTS[1])
    for s in range(16):
        child, _ = _apply(jnp.int32(E.OPERATORS.index("delete")), jax.random.key(s),
                          feasible, feasible)
        assert bool(_evaluate(child).feasible)
        child, checks = _apply(jnp.int32(E.OPERATORS.index("repair")), jax.random.key(s),
                               cut, cut)
        assert int(checks) == 1 and int(child.length) == int(cut.length) + 1
        new = np.asarray(child.points[2])  # inserted after the infeasible segment's start
        inside = np.all((new >= BOXES[0, :2]) & (new <= BOXES[0, 2:]))
        assert not inside
        assert int(jnp.sum(_evaluate(child).hits)) < int(jnp.sum(_evaluate(cut).hits)) + 2


def test_operator_probabilities_have_a_floor_and_follow_success():
    p = R.probabilities(jnp.asarray([0.0] * 7 + [1.0]), 0.02)
    assert float(jnp.sum(p)) == pytest.approx(1.0)
    assert float(p[0]) == pytest.approx(0.02) and float(p[7]) == pytest.approx(1 - 7 * 0.02)
    uniform = R.probabilities(jnp.zeros(8), 0.02)
    np.testing.assert_allclose(np.asarray(uniform), 1 / 8, rtol=1e-6)


@pytest.fixture(scope="module")
def epn_runner(small):
    sc = small.scenario("dynamic")
    return runtime.Runner(get_planner("rrt-epn"), experiment.episode_config(sc),
                             chunk_ticks=200)


def _records(small, runner, name, trials, first_trial=0):
    return experiment.run_trials(small.scenario(name), "rrt-epn", trials, batch=4,
                                 first_trial=first_trial, capacity=small.capacity,
                                 runner=runner)


def test_static_scenario_is_solved_and_records_do_not_depend_on_the_split(small, epn_runner):
    records = _records(small, epn_runner, "static", 8)
    assert all(r["success"] for r in records), records
    assert all(r["contacts"] == 0 for r in records), records
    assert all(r["validation_checks"] > 0 and r["gap_queries"] > 0 for r in records)
    # every unit spent is priced by the cost model (no lookups priced: nn_weight 0 here)
    assert all(r["cost_units"] == pytest.approx(
        r["collision_checks"] + cost.GAP_UNITS * r["gap_queries"], rel=1e-6) for r in records)
    # the robot only moves along free segments: never shorter than the straight line
    assert all(r["path_length"] >= 160 * 2 ** 0.5 - 1e-3 for r in records)
    assert _records(small, epn_runner, "static", 4, first_trial=2) == records[2:6]


def test_restarts_after_two_seconds_without_a_feasible_individual(small, epn_runner):
    # The hidden wall cuts start from goal for good: no individual is ever feasible again, so
    # an RRT is grown from the robot every restart_after (2 s) plus its growth time.
    records = _records(small, epn_runner, "wall", 4)
    cutoff = small.scenario("wall").clock.cutoff
    for r in records:
        assert not r["success"]
        assert 2 <= r["restarts"] <= cutoff / 2.0, r


def test_after_a_move_every_individual_starts_at_the_robot_without_passed_waypoints():
    best = _path([[20, 20], [50, 150], [100, 150], [180, 180]])
    sharer = _path([[20, 20], [50, 150], [100, 40], [180, 180]])  # shares waypoint (50, 150)
    other = _path([[20, 20], [120, 20], [180, 180]])
    pop = jax.tree.map(lambda *x: jnp.stack(x), best, sharer, other)
    pop = R.Population(pop.points, pop.length, jnp.zeros(3), jnp.ones(3, bool),
                       jnp.zeros((3, C - 1), jnp.int32), jnp.zeros((3, C), bool))
    left = _path([[70, 150], [100, 150], [180, 180]])  # the robot passed (50, 150)
    out = R.follow(pop, jnp.int32(0), left)
    np.testing.assert_array_equal(np.asarray(out.length), [3, 3, 3])
    pts = np.asarray(out.points)
    np.testing.assert_array_equal(pts[:, 0], [[70, 150]] * 3)
    np.testing.assert_array_equal(pts[1, :3], [[70, 150], [100, 40], [180, 180]])
    np.testing.assert_array_equal(pts[2, :3], [[70, 150], [120, 20], [180, 180]])
    np.testing.assert_array_equal(pts[0, :3], np.asarray(left.points[:3]))


def test_a_trial_evolves_bit_for_bit_the_same_alone_and_in_a_batch():
    """RRT-EP/N ranks paths by float scores, so a last-bit difference in a path length
    changes its run. On office-unknown, trial 0 alone and in a batch of 16 scored a path
    differently at tick 6 when ``safe_norm`` summed the squares with a reduction (XLA fused a
    multiply-add into it in one program and not in the other); per-axis arithmetic is exact.
    (With the reduction this test fails; with a batch of 4 it did not show.)"""
    sc = load_scenario("office-unknown")
    planner = get_planner("rrt-epn")
    cfg, wp = experiment.episode_config(sc), world.make_params(sc)
    params = planner.default_params()
    keys = runtime.trial_keys(0, np.arange(16))

    init = jax.jit(lambda k: episode.init(planner, wp, params, k))
    tick = jax.jit(lambda s, k: episode.tick(planner, cfg, wp, params=params, state=s, key=k))
    alone, batch = init(keys[0]), jax.vmap(init)(keys)
    tick_b = jax.jit(jax.vmap(lambda s, k: episode.tick(planner, cfg, wp, params=params, state=s,
                                                        key=k)))
    for _ in range(8):
        alone, batch = tick(alone, keys[0]), tick_b(batch, keys)
    for a, b in zip(jax.tree.leaves(alone), jax.tree.leaves(batch), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b)[0])
