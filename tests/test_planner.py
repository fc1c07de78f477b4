"""The multi-stage planner in closed loop (jaxplan.planners.multistage): it solves static
scenarios, the paths it takes are free, it keeps to its per-tick budget, its counters match
an instrumented count, and it restarts when blocked for ``restart_after`` seconds.

Every test runs on the small scenarios of ``conftest.py`` through two compiled programs
shared by the session: the Runner (batch 8 here) and the unbatched tick recorder.
"""

from __future__ import annotations

import collections

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplan import cost, validity
from jaxplan import path as P
from jaxplan.planners import MultiStageConfig
from jaxplan.planners.multistage import default_params
from tests.conftest import SMALL_WALL, segments_hit

# One tick's budget at the default cost model (the small scenarios' dt is 0.05 s).
TICK_UNITS = cost.DEFAULT_CHECKS_PER_SECOND * 0.05

TRIALS = 8
WALL_ROW = 2  # the hidden wall's row among the known obstacles (after the two map boxes)


def _static_known(wp, rec, sensed: bool = True):
    """Per tick: the known static obstacles (movers masked out; hidden ones too unless
    ``sensed``, then those sensed by that tick are kept)."""
    n_static = wp.boxes.shape[0]
    mask = rec["mask"].copy()
    mask[:, n_static:] = False
    if not sensed:
        mask[:, :n_static] &= ~np.asarray(wp.box_hidden)
    return rec["boxes"], mask


def _path_segments(points, length):
    """All valid segments of per-tick paths: ``(a, b, tick)``."""
    t, i = np.nonzero(np.arange(points.shape[1] - 1)[None] < (length - 1)[:, None])
    return points[t, i], points[t, i + 1], t


def _taken(rec):
    """Ticks on which an RRT path was taken (has_path set, or set again after a restart)."""
    has = rec["has_path"]
    before = np.concatenate([[False], has[:-1]])
    restarted = np.diff(np.concatenate([[rec["initial"]["restarts"]], rec["restarts"]])) > 0
    return has & (~before | restarted)


def _increments(rec, name):
    return np.diff(np.concatenate([[rec["initial"][name]], rec[name]]))


def test_static_scenario_is_always_solved(small, runner):
    records = small.records(runner, "static", TRIALS)
    assert [r["trial"] for r in records] == list(range(TRIALS))
    assert all(r["success"] for r in records), records
    assert all(r["contacts"] == 0 for r in records), records
    assert all(0 < r["time_s"] < small.scenario("static").clock.cutoff for r in records)


def test_taken_rrt_paths_are_free_of_static_obstacles(recorded):
    n_taken = n_trials = 0
    for name, (wp, trials) in recorded.items():
        n_trials += len(trials)
        for rec in trials:
            boxes, mask = _static_known(wp, rec)
            take = _taken(rec)
            first = np.argmax(rec["has_path"])
            assert rec["has_path"][first], f"{name}: no path within the recorded ticks"
            assert take[first]
            # The path the robot follows on the tick it was taken (after the local search and
            # postProcess of that tick), against the static obstacles known at that tick.
            for t in np.nonzero(take)[0]:
                a, b, _ = _path_segments(rec["plan"][t:t + 1], rec["plan_len"][t:t + 1])
                assert len(a) >= 1
                hit = segments_hit(a, b, np.repeat(boxes[t:t + 1], len(a), 0),
                                   np.repeat(mask[t:t + 1], len(a), 0))
                assert not hit.any(), (name, rec["record"]["trial"], t, a[hit], b[hit])
                n_taken += 1
            np.testing.assert_array_equal(rec["plan"][first, 0], rec["robot_prev"][first])
            np.testing.assert_array_equal(rec["plan"][first, rec["plan_len"][first] - 1],
                                          np.asarray(wp.goal))
            # Every operator only creates segments it tested free, and the robot moves
            # along free segments, so the path followed on every later tick stays free of
            # the static obstacles that were never hidden.
            boxes, mask = _static_known(wp, rec, sensed=False)
            a, b, t = _path_segments(rec["plan"], np.where(rec["has_path"], rec["plan_len"], 1))
            hit = segments_hit(a, b, boxes[t], mask[t])
            assert not hit.any(), (name, rec["record"]["trial"], np.unique(t[hit]))
    assert n_taken >= n_trials >= 16


def test_each_tick_keeps_to_the_budget_unless_an_rrt_path_is_taken(recorded, recorder):
    budget = TICK_UNITS
    # A taken path's postProcess (a raw RRT path of at most rrt.path_capacity points) and its
    # first check (at most path_capacity - 1 segments) are the only extras.
    cfg = MultiStageConfig()
    extras = (cfg.rrt.path_capacity - 2) + (cfg.path_capacity - 1)
    worst = 0
    for name, (_, trials) in recorded.items():
        for rec in trials:
            used = _increments(rec, "checks")
            take = _taken(rec)
            assert (used >= 0).all()
            assert (used[~take] <= budget).all(), (name, np.nonzero(used[~take] > budget))
            worst = max(worst, int(used[~take].max(initial=0)))
            assert (used[take] <= budget + extras).all(), (name, used[take])
    assert worst >= budget - 2  # the RRT and the local search do use the whole budget


@pytest.fixture(scope="module")
def instrumented(small, recorder):
    """Trials with every geometry call counted: movers block paths (local search) in the
    dynamic one; the wall one is blocked for good, restarts (after 0.25 s blocked, at tick 9)
    and regrows its RRT."""
    quick = default_params()._replace(vicinity=jnp.asarray(50.0),
                                      restart_after=jnp.asarray(0.25))
    return [recorder.trial(small.params("dynamic"), 1, instrument=True),
            recorder.trial(small.params("wall"), 0, params=quick, instrument=True,
                           max_ticks=16)]


CHECK_CALLS = ("segment_contact", "segment_free", "first_collision", "first_hit", "arc",
               "mutate")


def test_counters_match_an_instrumented_count(instrumented):
    total = collections.Counter()
    for rec in instrumented:
        counts = rec["counts"]
        assert len(counts) == len(rec["checks"])
        for c in counts:
            total.update(c)
            # Every geometry call of a tick is made by one of the planner's four stages
            # (the motion rule's are muted), and vectorised calls only inside the counted
            # operators.
            assert {k.split(".")[0] for k in c} <= {"check", "rrt", "search", "shorten"}, c
            assert not any(k.endswith(".segments_free") for k in c), c
        checks = np.array([sum(v for k, v in c.items() if k.split(".")[1] in CHECK_CALLS)
                           for c in counts])
        nn = np.array([sum(v for k, v in c.items() if k.endswith(".nn")) for c in counts])
        np.testing.assert_array_equal(_increments(rec, "checks"), checks)
        np.testing.assert_array_equal(_increments(rec, "nn"), nn)
        assert rec["record"]["collision_checks"] == rec["initial"]["checks"] + checks.sum()
        assert rec["record"]["nn_lookups"] == rec["initial"]["nn"] + nn.sum()
    # The trials exercise every kind of call: RRT EXTENDs (one lookup each, two per
    # iteration), arcs and mutations, postProcess and the first-collision scans.
    for tag in ("rrt.nn", "rrt.segment_contact", "rrt.segment_free", "rrt.first_collision",
                "check.first_collision", "search.arc", "search.mutate", "search.first_hit",
                "shorten.segment_free"):
        assert total[tag] > 0, (tag, total)
    assert total["rrt.nn"] % 2 == 0
    assert total["rrt.nn"] // 2 <= total["rrt.segment_contact"] <= total["rrt.nn"]


def test_budget_overrun_is_only_the_documented_extras(instrumented, recorder):
    """Per tick: checks - (the taken RRT path's postProcess and first check) <= budget."""
    budget = TICK_UNITS
    for rec in instrumented:
        used = _increments(rec, "checks")
        extras = np.array([c["rrt.segment_free"] + c["rrt.first_collision"]
                           for c in rec["counts"]])
        take = _taken(rec)
        assert (extras[~take] == 0).all()
        assert (used - extras <= budget).all(), np.nonzero(used - extras > budget)


_first_collision = jax.jit(P.first_collision)


def _view(*boxes):
    b = np.zeros((4, 4), np.float32)
    m = np.zeros(4, bool)
    for i, r in enumerate(boxes):
        b[i], m[i] = r, True
    return validity.make_view(jnp.asarray(b), jnp.asarray(m), jnp.asarray([100.0, 100.0]))


# Boxes on exactly one segment of the path below: s0 x = 10; s1 the diagonal y = 60 - x;
# s2 x = 50 (two boxes, E met first going up); s3 y = 80.
S0, S1 = [5, 15, 15, 25], [25, 30, 30, 35]
S2E, S2F, S3 = [47, 40, 53, 45], [47, 60, 53, 65], [70, 75, 80, 85]


@pytest.mark.parametrize(("boxes", "index", "obstacle", "checks"), [
    ((), -1, -1, 4),  # free: all length - 1 segments checked
    ((S0,), 0, 0, 1),  # first segment blocked: one check
    ((S3, S2E), 2, 1, 3),  # the first blocked segment counts, not the later ones
    ((S3,), 3, 0, 4),  # only the last one
    ((S2E, S1), 1, 1, 2),
    ((S2F, S2E), 2, 1, 3),  # the obstacle met first along the segment, not the lower row
])
def test_first_collision_counts_a_sequential_scan(boxes, index, obstacle, checks):
    """The documented counting rule (a vectorised test counted as a scan from the robot that
    stops at the first collision) on a hand-made path: robot -> 3 corners -> goal."""
    pts = np.array([[10, 10], [10, 50], [50, 10], [50, 80], [90, 80]], np.float32)
    path = P.make_path(jnp.asarray(pts), 5, 8)
    i, o, c = _first_collision(path, _view(*boxes))
    assert (int(i), int(o), int(c)) == (index, obstacle, checks)


# --------------------------------------------------------------------------------------------
# Restarts: the hidden wall cuts the map in two once it is sensed.


def _blocked_at_tick_start(rec):
    """Per tick: does the path the tick starts from (the previous tick's, after its move;
    the robot alone before the first tick) touch the obstacles known in this tick? Computed
    here, not read from the planner."""
    pts = np.concatenate([rec["path"][:1], rec["path"][:-1]])
    lens = np.concatenate([[1], np.where(rec["has_path"][:-1], rec["path_len"][:-1], 1)])
    a, b, t = _path_segments(pts, lens)
    hit = segments_hit(a, b, rec["boxes"][t], rec["mask"][t])
    return np.bincount(t[hit], minlength=len(lens)) > 0


@pytest.mark.parametrize("restart_after", [1.0, 0.5])
def test_restarts_restart_after_seconds_of_blocking(small, recorder, restart_after):
    wp = small.params("wall")
    params = default_params()._replace(vicinity=jnp.asarray(50.0),
                                       restart_after=jnp.asarray(restart_after))
    dt = 0.05  # the small scenarios' clock
    for trial in range(2):
        rec = recorder.trial(wp, trial, params=params, max_ticks=60)
        blocked = _blocked_at_tick_start(rec)
        t0 = int(np.argmax(blocked))
        assert blocked[t0], "the wall never blocked the path"
        # Blocked from the first tick the wall is known (every path crosses it).
        assert t0 == int(np.argmax(rec["mask"][:, WALL_ROW])) > 0
        restarts = _increments(rec, "restarts")
        t_restart = int(np.argmax(restarts > 0))
        assert restarts[t_restart] == 1
        assert t_restart - t0 == round(restart_after / dt), (t0, t_restart)
        assert blocked[t0:t_restart + 1].all()  # blocked without a break until then
        np.testing.assert_array_equal(rec["blocked_by"][t0:t_restart], WALL_ROW)
        # The restart drops the path and the RRT starts over from the robot.
        assert not rec["has_path"][t_restart]
        assert rec["path_len"][t_restart] == 1


def test_blocked_for_good_restarts_unless_restart_after_is_huge(small, runner, recorder):
    lo, hi = SMALL_WALL
    assert lo[0] <= 0 and hi[0] >= small.scenario("wall").map.width  # it spans the map
    wp = small.params("wall")
    for trial in range(2):  # default restart_after (1 s): restarts and regrows its RRT
        rec = recorder.trial(wp, trial, max_ticks=60)
        assert rec["restarts"][-1] >= 1 and not rec["has_path"][-1]
        assert _increments(rec, "nn")[-1] > 0
    small.records(runner, "dynamic", TRIALS)  # compiled for batch 8
    sizes = (runner.start._cache_size(), runner.advance._cache_size())
    traces = recorder.traces
    never = default_params()._replace(vicinity=jnp.asarray(50.0),
                                      restart_after=jnp.asarray(1e6))
    patient = small.records(runner, "wall", TRIALS, params=never)
    assert all(r["restarts"] == 0 and not r["success"] for r in patient), patient
    rec = recorder.trial(wp, 0, params=never, max_ticks=60)
    first = int(np.argmax(rec["has_path"]))
    assert rec["has_path"][first:].all()  # keeps its blocked path; the RRT never regrows
    assert _increments(rec, "nn")[first + 1:].sum() == 0
    assert rec["restarts"][-1] == 0
    # restart_after is traced: neither program was compiled again.
    assert (runner.start._cache_size(), runner.advance._cache_size()) == sizes
    assert recorder.traces == traces


def test_vicinity_is_traced_and_used(small, runner, recorder):
    default = small.records(runner, "dynamic", TRIALS)
    sizes = (runner.start._cache_size(), runner.advance._cache_size())
    traces = recorder.traces
    narrow = default_params()._replace(vicinity=jnp.asarray(5.0),
                                       restart_after=jnp.asarray(1.0))
    other = small.records(runner, "dynamic", TRIALS, params=narrow)
    recorder.trial(small.params("dynamic"), 1, params=narrow)
    assert (runner.start._cache_size(), runner.advance._cache_size()) == sizes
    assert recorder.traces == traces
    # The local search (which the movers trigger) draws its offsets within the vicinity,
    # so another vicinity gives other runs.
    assert [r["collision_checks"] for r in other] != [r["collision_checks"] for r in default]
