"""Closed-loop episodes (jaxplan.episode): the robot's motion rule, waiting, outcomes and the
metrics, checked tick by tick on recorded trials of the small scenarios (``conftest.py``)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from jaxplan.episode import GOAL_TOLERANCE
from jaxplan.errors import ConfigError
from jaxplan.planners.multistage import default_params
from tests.conftest import segments_hit

TRIALS = 8


def _traversed(rec):
    """Per tick, the polyline the robot followed: the start of the plan (the robot), the
    plan's points it passed (the motion rule drops them), then where it ended."""
    out = []
    for t in range(len(rec["robot"])):
        passed = int(rec["plan_len"][t] - rec["after_len"][t])
        pts = np.concatenate([rec["plan"][t, :passed + 1], rec["robot"][t][None]])
        out.append(pts)
    return out


def _all_obstacles(wp, rec):
    """Per tick, every obstacle (hidden or not, and the movers), inflated by the robot's
    half-size like jaxplan.world.all_obstacles, computed here in float32."""
    r = np.float32(wp.robot_half)
    h = np.float32(wp.mover_half)
    grow = np.array([-r, -r, r, r], np.float32)
    static = np.asarray(wp.boxes, np.float32) + grow
    movers = np.concatenate([rec["movers"] - h, rec["movers"] + h], axis=-1) + grow
    boxes = np.concatenate([np.broadcast_to(static, (len(movers),) + static.shape), movers], 1)
    mask = np.concatenate([np.asarray(wp.box_mask), np.asarray(wp.mover_mask)])
    return boxes, mask


def _touches_border(wp, robot):
    """Per tick: the robot's square touches or crosses the map's border."""
    half, bounds = np.float32(wp.robot_half), np.asarray(wp.bounds, np.float32)
    return ((robot <= half) | (robot >= bounds - half)).any(axis=-1)


def test_every_move_is_free_inside_the_map_and_within_the_speed(recorded):
    moves = 0
    for name, (wp, trials) in recorded.items():
        step = float(wp.robot_speed * wp.dt)
        bounds = np.asarray(wp.bounds)
        for rec in trials:
            trial = rec["record"]["trial"]
            # Plans start at the robot; the robot only moves along them.
            np.testing.assert_array_equal(rec["plan"][:, 0], rec["robot_prev"])
            np.testing.assert_array_equal(rec["robot_prev"][1:], rec["robot"][:-1])
            a, b, tick = [], [], []
            for t, pts in enumerate(_traversed(rec)):
                seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
                assert seg.sum() == pytest.approx(rec["moved"][t], abs=1e-3), (name, trial, t)
                if rec["moved"][t] > 0:
                    a.append(pts[:-1])
                    b.append(pts[1:])
                    tick += [t] * (len(pts) - 1)
                else:  # waiting (perhaps with a mover on top of it) is no move
                    assert (pts == pts[0]).all()
            a, b, tick = np.concatenate(a), np.concatenate(b), np.asarray(tick)
            # Each piece of every move is free of the obstacles known at its tick (the
            # planner's view), the last one included (a zero-length piece is a point test).
            hit = segments_hit(a, b, rec["boxes"][tick], rec["mask"][tick])
            assert not hit.any(), (name, trial, np.unique(tick[hit]))
            moves += len(np.unique(tick))
            # Never faster than the speed, never out of the map.
            assert (rec["moved"] <= step + 1e-4).all(), (name, trial, rec["moved"].max())
            chord = np.linalg.norm(rec["robot"] - rec["robot_prev"], axis=1)
            assert (chord <= rec["moved"] + 1e-4).all()
            half = float(wp.robot_half)
            assert ((rec["robot"] > half) & (rec["robot"] < bounds - half)).all(), (name, trial)
    assert moves > 500


def test_without_a_plan_the_robot_waits(recorded):
    no_plan_ticks = 0
    for wp, trials in recorded.values():
        step = np.float32(wp.robot_speed * wp.dt)
        for rec in trials:
            # The motion rule is given the robot's speed exactly when the planner has a plan.
            has_plan = rec["distance"] > 0
            np.testing.assert_array_equal(has_plan, rec["has_path"])
            np.testing.assert_allclose(rec["distance"][has_plan], step)
            no_plan_ticks += int((~has_plan).sum())
            still = rec["moved"] <= 0
            assert still[~has_plan].all()
            np.testing.assert_array_equal(rec["robot"][~has_plan], rec["robot_prev"][~has_plan])
            # waited counts exactly the ticks the robot did not move.
            np.testing.assert_array_equal(rec["waited"], np.cumsum(still))
            assert rec["record"]["waited_ticks"] == int(still.sum())
    assert no_plan_ticks >= 10


def test_success_means_at_the_goal_before_the_cutoff(small, recorded):
    cutoff = small.scenario("static").clock.cutoff
    for name in ("static", "dynamic"):
        wp, trials = recorded[name]
        for rec in trials:
            r = rec["record"]
            assert rec["finished"] and r["success"], (name, r)
            assert np.max(np.abs(rec["robot"][-1] - np.asarray(wp.goal))) <= GOAL_TOLERANCE
            # Not at the goal before: the trial ends on arrival.
            assert (np.max(np.abs(rec["robot"][:-1] - np.asarray(wp.goal)), axis=1)
                    > GOAL_TOLERANCE).all()
            assert not rec["success"][:-1].any()
            ticks = len(rec["robot"])
            assert r["time_s"] == pytest.approx(ticks * float(wp.dt), rel=1e-5)
            assert r["time_s"] <= cutoff


def test_a_trial_that_times_out_fails_at_the_cutoff(small, runner):
    """Behind the hidden wall the goal is out of reach: every trial runs to the cutoff
    (waiting on its blocked path: restart_after is huge)."""
    cutoff = small.scenario("wall").clock.cutoff
    patient = default_params()._replace(vicinity=jnp.asarray(50.0),
                                        restart_after=jnp.asarray(1e6))
    records = small.records(runner, "wall", TRIALS, params=patient)
    for r in records:
        assert not r["success"], r
        assert r["time_s"] == pytest.approx(cutoff, abs=1e-3), r
        assert r["waited_ticks"] > 0


def test_path_length_is_the_sum_of_the_moves(recorded):
    for name, (_, trials) in recorded.items():
        for rec in trials:
            travelled = np.array([np.linalg.norm(np.diff(p, axis=0), axis=1).sum()
                                  for p in _traversed(rec)])
            np.testing.assert_allclose(rec["path_length"], np.cumsum(travelled),
                                       rtol=1e-5, atol=1e-3, err_msg=name)
            if rec["finished"]:
                assert rec["record"]["path_length"] == pytest.approx(travelled.sum(), rel=1e-5)
            # The straight line is the shortest way.
            start, end = rec["robot_prev"][0], rec["robot"][-1]
            assert rec["path_length"][-1] >= np.linalg.norm(end - start) - 1e-3


def test_contacts_count_the_ticks_the_robot_overlaps_any_obstacle(recorded):
    """Contacts with every obstacle, known or not: the movers (which ignore the robot) and,
    constructed here, a hidden wall the robot only senses once inside it (sensing radius 0)."""
    per_scenario = {}
    for name, (wp, trials) in recorded.items():
        per_scenario[name] = 0
        for rec in trials:
            boxes, mask = _all_obstacles(wp, rec)
            p = rec["robot"][:, None]
            inside = ((p[..., 0] >= boxes[..., 0]) & (p[..., 0] <= boxes[..., 2])
                      & (p[..., 1] >= boxes[..., 1]) & (p[..., 1] <= boxes[..., 3]) & mask)
            contact = inside.any(axis=1) | _touches_border(wp, rec["robot"])
            np.testing.assert_array_equal(rec["contacts"], np.cumsum(contact), err_msg=name)
            per_scenario[name] += int(contact.sum())
    assert per_scenario["static"] == 0
    assert per_scenario["wall"] == 0  # sensed in time: the robot stops short of it
    # Once inside the wall the robot cannot move (every segment from it collides), so it
    # stays in contact until the end.
    assert per_scenario["contact"] > 0
    for rec in recorded["contact"][1]:
        first = int(np.argmax(rec["contacts"] > 0))
        assert rec["contacts"][first] == 1
        np.testing.assert_array_equal(np.diff(rec["contacts"][first:]), 1)


def test_the_robot_does_not_squeeze_between_a_wall_and_the_border(small, recorder):
    """The map border is an obstacle like the others: the robot's square stays inside the
    map, so it cannot pass the 8-unit gap under the wall (it used to, in about 30 ticks)."""
    wp = small.params("border")
    half, bounds = float(wp.robot_half), np.asarray(wp.bounds)
    wall = np.asarray(wp.boxes)[0]
    assert wall[1] < 2 * half  # the gap below the wall is narrower than the robot
    for trial in range(2):
        rec = recorder.trial(wp, trial, max_ticks=60)
        robot = rec["robot"]
        assert ((robot >= half) & (robot <= bounds - half)).all(), (trial, robot.min(0))
        assert (robot[:, 0] < wall[0]).all() and rec["contacts"][-1] == 0


def test_a_start_touching_the_border_is_rejected(small):
    """A robot whose square touches the (inflated, closed) border would be in contact from
    the first tick and could never move, so the loader refuses such a start."""
    with pytest.raises(ConfigError, match="scenario.start"):
        small.scenario("edge")
