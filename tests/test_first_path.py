"""The RRT stage shared by the multi-stage planner and RRT-EP/N
(jaxplan.planners.first_path): a first path taken, nothing grown without an allowance, a
restart where the trees are full without meeting or the path does not fit."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from jaxplan import shortcut, validity
from jaxplan.planners import first_path
from jaxplan.trees import rrt
from tests.test_rrt import GAP, GOAL, RING, START, _view

CFG = rrt.RRTConfig(capacity=128, path_capacity=64)
ROBOT = np.array([12.0, 40.0], np.float32)  # where a restarted tree is rooted


@functools.partial(jax.jit, static_argnames=("capacity", "shorten"))
def _stage(view, growing, allowance, key, capacity, shorten="greedy"):
    tree = rrt.birrt_init(jnp.asarray(START), jnp.asarray(GOAL), CFG)
    k_grow, k_short = jax.random.split(key)
    return first_path.grow_first_path(
        tree, view, growing=growing, allowance=allowance, grow_key=k_grow,
        shorten_key=k_short, restart_at=jnp.asarray(ROBOT), goal=jnp.asarray(GOAL),
        rrt_cfg=CFG, capacity=capacity, shorten=shorten,
        shortcut_cfg=shortcut.ShortcutConfig(), nn_weight=jnp.float32(0.0))


def _free(view, path):
    pts = np.asarray(path.points)[: int(path.length)]
    ok = jax.jit(jax.vmap(lambda a, b: validity.segment_free(view, a, b)))(pts[:-1], pts[1:])
    return bool(np.all(np.asarray(ok)))


def test_a_first_path_is_taken_shortened_and_charged():
    view = _view(*GAP)
    out = _stage(view, jnp.bool_(True), jnp.float32(5000.0), jax.random.key(0), capacity=32)
    assert bool(out.need) and bool(out.extracted) and bool(out.take)
    assert not bool(out.restart)
    pts = np.asarray(out.path.points)[: int(out.path.length)]
    np.testing.assert_array_equal(pts[0], START)
    np.testing.assert_array_equal(pts[-1], GOAL)
    assert 2 < int(out.path.length) <= 32  # the wall needs a corner; it fits the capacity
    assert _free(view, out.path)
    assert int(out.grown.checks) > 0 and int(out.grown.nn) > 0
    assert int(out.shorten_checks) > 0  # postProcess tested shortcuts


def test_no_allowance_grows_nothing_and_a_planner_with_a_path_takes_none():
    view = _view(*GAP)
    out = _stage(view, jnp.bool_(False), jnp.float32(0.0), jax.random.key(0), capacity=32)
    assert not bool(out.need) and not bool(out.take) and not bool(out.restart)
    assert int(out.tree.start.count) == 1 and int(out.tree.goal.count) == 1
    assert int(out.grown.checks) == 0 and int(out.grown.nn) == 0


def test_full_trees_that_never_meet_restart_at_the_robot():
    view = _view(*RING)  # the goal is walled in: the trees fill up without meeting
    out = _stage(view, jnp.bool_(True), jnp.float32(1e6), jax.random.key(1), capacity=32)
    assert not bool(out.take) and bool(out.restart)
    np.testing.assert_array_equal(np.asarray(out.tree.start.nodes[0]), ROBOT)
    assert int(out.tree.start.count) == 1 and int(out.tree.goal.count) == 1
    assert int(out.grown.checks) > 0


def test_a_path_longer_than_the_capacity_is_not_taken_and_restarts():
    view = _view(*GAP)
    out = _stage(view, jnp.bool_(True), jnp.float32(5000.0), jax.random.key(0), capacity=2)
    assert bool(out.need) and bool(out.extracted)
    assert not bool(out.take) and bool(out.restart)  # the corner needs more than 2 points
    np.testing.assert_array_equal(np.asarray(out.tree.start.nodes[0]), ROBOT)


def test_the_multistage_shortening_modes_are_the_shortcut_modules():
    """One home for shortening: the multi-stage planner's ``shorten`` is
    :func:`jaxplan.shortcut.shorten` with the key folded by ``KEY_TAG``, in every mode."""
    from jaxplan.planners import multistage as M

    view = _view(*GAP)
    raw = _stage(view, jnp.bool_(True), jnp.float32(5000.0), jax.random.key(3), capacity=32)
    tree = raw.tree  # connected: walk its unshortened path
    path, ok = rrt.extract_path(tree._replace(connected=jnp.bool_(True)), CFG)
    assert bool(ok)
    key = jax.random.key(5)
    for mode in shortcut.MODES:
        cfg = M.MultiStageConfig(shorten=mode)
        got, c = jax.jit(lambda p, k, cfg=cfg: M.shorten(cfg, p, view, k))(path, key)
        want, c_want = jax.jit(lambda p, k, mode=mode: shortcut.shorten(
            p, view, jax.random.fold_in(k, shortcut.KEY_TAG), mode=mode))(path, key)
        np.testing.assert_array_equal(np.asarray(got.points), np.asarray(want.points))
        assert int(got.length) == int(want.length) and int(c) == int(c_want), mode
