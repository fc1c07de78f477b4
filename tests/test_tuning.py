"""Tests of jaxplan.tuning: the relaxed local search, its gradient, the tuner, the command.

Synthetic repair problems (hand-built paths and boxes) keep this file fast: harvesting real
episodes compiles the whole planner and is exercised by the command, not here.
"""

from __future__ import annotations

import argparse
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplan import path as P
from jaxplan import validity
from jaxplan.errors import ConfigError
from jaxplan.tuning import command, harvest, relax, tune
from jaxplan.tuning.config import HarvestConfig, TuneConfig
from jaxplan.tuning.pipeline import check_config
from jaxplan.tuning.types import CostModel, RepairSet

CAP, BOXES, K, R = 6, 4, 8, 20
BOUNDS = (200.0, 100.0)


BAND = (30.0, 52.0, 80.0, 60.0)  # a box a mover sweeps, just above problem 0's path


def _problems(dtype=jnp.float32, live: bool = False) -> RepairSet:
    """Three blocked paths on a 200 x 100 map.

    0: robot segment blocked by a 20 x 30 box (arc in y or a mutation of point 1 repairs it);
    1: a two-point path (nothing to mutate: the candidate is the goal);
    2: segment 1 blocked, the mutation moves point 1.

    Every problem has one mover window, :data:`BAND`, counted when ``live`` (else the robot
    has passed it: the frozen model), so that both share one compiled program.
    """
    paths = [[(10, 50), (100, 50), (190, 50)],
             [(10, 20), (190, 20)],
             [(10, 80), (50, 80), (150, 80), (190, 60)]]
    boxes = [[(40, 35, 60, 65)], [(90, 10, 110, 30), (150, 0, 160, 8)],
             [(90, 72, 110, 88), (20, 90, 30, 100)]]
    pts = np.zeros((3, CAP, 2))
    bx = np.zeros((3, BOXES, 4))
    mk = np.zeros((3, BOXES), bool)
    for i, (p, b) in enumerate(zip(paths, boxes, strict=True)):
        pts[i] = [p[min(j, len(p) - 1)] for j in range(CAP)]
        bx[i, : len(b)] = b
        mk[i, : len(b)] = True
    f = lambda a: jnp.asarray(a, dtype)  # noqa: E731
    return RepairSet(points=f(pts), length=jnp.array([3, 2, 4], jnp.int32),
                     first=jnp.array([0, 0, 1], jnp.int32), boxes=f(bx), mask=jnp.asarray(mk),
                     rounds=jnp.array([K, K, 5], jnp.int32), bounds=f(BOUNDS),
                     movers=jnp.broadcast_to(f(BAND), (3, 1, 1, 4)),
                     mover_mask=jnp.full((3, 1, 1), live))


def _model(temperature=0.5, dtype=jnp.float32) -> CostModel:
    f = lambda a: jnp.asarray(a, dtype)  # noqa: E731
    return CostModel(f(temperature), f(0.05), f(150.0), f(0.25))


def _noise(dtype=jnp.float32, seed=0):
    """The same draws in either dtype (drawn in float32)."""
    n = relax.draw_noise(jax.random.key(seed), 3, K, jnp.float32)
    return jax.tree.map(lambda a: a.astype(dtype), n)


STEPS = 30


def _tune64(init: float, lr: float = 0.15, live: bool = False):
    """``tune_vicinity`` in float64: row 0 of its trace is ``(v, J(v), dJ/dv)`` at ``init``.

    Every test that needs J or its gradient goes through this one compiled program (``init``
    and ``lr`` are traced), which keeps the file's compile time down."""
    with jax.enable_x64(True):
        tr = tune.tune_vicinity(_problems(jnp.float64, live), _noise(jnp.float64),
                                _model(0.5,
                                       jnp.float64), restart_ticks=R, steps=STEPS, lr=lr, init=init,
                                lo=2.0, hi=120.0)
        return jax.device_get(tr)


def _vg64(v: float, live: bool = False) -> tuple[float, float]:
    tr = _tune64(v, live=live)
    return float(tr.objective[0]), float(tr.grad[0])


def test_gradient_equals_central_finite_differences():
    h = 1e-5
    grads = []
    for v in (12.0, 27.5, 41.0, 66.0, 101.0):
        _, g = _vg64(v)
        fd = (_vg64(v + h)[0] - _vg64(v - h)[0]) / (2 * h)
        np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-9)
        grads.append(g)
    assert max(abs(g) for g in grads) > 1e-3  # the check is not vacuous


def test_zero_temperature_is_the_planners_arc_and_mutate():
    """At T = 0 the relaxed operators accept exactly when jaxplan.path's do, and the length
    they add (before postProcess for the mutation) is the path's."""
    data = _problems()
    view_of = lambda i: validity.make_view(data.boxes[i], data.mask[i], data.bounds)  # noqa: E731
    zero = jnp.float32(0.0)

    def one(i, key, v):
        pth = P.Path(data.points[i], data.length[i])
        view = view_of(i)
        u = jax.random.uniform(key, (2,), jnp.float32, -1.0, 1.0)  # path.arc's and mutate's draw
        out_a, ok_a, _ = P.arc(pth, data.first[i], view, key=key, vicinity=v)
        out_m, ok_m, _ = P.mutate(pth, data.first[i], view, key, v)
        a, _, m, lm = relax.round_attempt(data.points[i], data.length[i], data.first[i],
                                          boxes=data.boxes[i], mask=data.mask[i],
                                          bounds=data.bounds, u=u, w=u, vicinity=v,
                                          temperature=zero)
        dm = P.path_cost(out_m) - P.path_cost(pth)
        return ok_a, a, ok_m, m, lm, dm

    keys = jax.random.split(jax.random.key(3), 64)
    f = jax.jit(jax.vmap(jax.vmap(jax.vmap(one, in_axes=(None, 0, None)),
                                  in_axes=(0, None, None)), in_axes=(None, None, 0)))
    ok_a, a, ok_m, m, lm, dm = jax.device_get(f(jnp.arange(3), keys,
                                                jnp.array([15.0, 40.0, 90.0])))
    np.testing.assert_array_equal(ok_a, a == 1.0)
    np.testing.assert_array_equal(ok_m, m == 1.0)
    assert set(np.unique(a)) <= {0.0, 1.0} and set(np.unique(m)) <= {0.0, 1.0}
    np.testing.assert_allclose(lm[ok_m], dm[ok_m], atol=1e-3)
    assert ok_a.any() and ok_m.any() and (~ok_a).any() and (~ok_m).any()  # both outcomes
    assert not ok_m[:, 1].any()  # a two-point path has nothing to mutate


def test_soft_free_limits():
    c = jnp.array([-3.0, -1e-3, 1e-3, 4.0])
    np.testing.assert_array_equal(relax.soft_free(c, 0.0), [0.0, 0.0, 1.0, 1.0])
    s = relax.soft_free(c, 0.5)
    assert np.all(np.diff(np.asarray(s)) > 0) and 0 < float(s[0]) < 0.01


GRID = np.linspace(2.0, 120.0, 40)


@pytest.fixture(scope="module")
def grid_values():
    """``J`` and ``dJ/dv`` on GRID (one compiled program shared by several tests)."""
    return tuple(np.array(a) for a in zip(*[_vg64(v) for v in GRID], strict=True))


def test_objective_finite_and_bounded_on_a_grid(grid_values):
    js, gs = grid_values
    assert np.all(np.isfinite(js)) and np.all(np.isfinite(gs))
    assert np.all(js > 0)
    # a problem costs at most R failed ticks and a restart, plus a detour (< 2 units/v here)
    assert np.all(js <= R * 0.05 + 0.25 + 2 * 120.0 / 150.0)
    assert js[0] > js.min() + 0.1 and js[-1] > js.min()  # too small and too large both cost


def test_tune_moves_to_the_grid_optimum_from_both_sides(grid_values):
    js, _ = grid_values
    best = GRID[int(np.argmin(js))]
    for init in (5.0, 60.0):  # (a second basin, past a jump of problem 0, starts near 80)
        tr = _tune64(init)
        assert tr.vicinity.shape == (STEPS + 1,) and tr.vicinity[0] == pytest.approx(init)
        assert tr.objective[-1] < tr.objective[0]
        assert abs(np.log(tr.vicinity[-1] / best)) < np.log(1.5), (init, tr.vicinity[-1], best)
        assert np.all((tr.vicinity >= 2.0 - 1e-4) & (tr.vicinity <= 120.0 + 1e-3))


def test_tune_is_deterministic():
    a, b = _tune64(50.0), _tune64(50.0)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


def test_es_estimate_of_the_unrelaxed_gradient(grid_values):
    data, noise, model = _problems(), _noise(), _model()
    # far above the optimum every problem is repaired and the detour grows with v
    est, err = tune.es_gradient(jnp.float32(GRID[-3]), data, noise, model=model, restart_ticks=R,
                                key=jax.random.key(1), pairs=16, sigma=0.1)
    assert np.isfinite(float(est)) and float(err) >= 0
    assert float(est) > 0 and grid_values[1][-3] > 0


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="lo < hi"):
        tune.tune_vicinity(_problems(), _noise(), _model(), restart_ticks=R, lo=10.0, hi=5.0,
                           init=7.0)
    with pytest.raises(ValueError, match="outside"):
        tune.tune_vicinity(_problems(), _noise(), _model(), restart_ticks=R, init=500.0)
    with pytest.raises(ValueError, match="steps"):
        tune.tune_vicinity(_problems(), _noise(), _model(), restart_ticks=R, steps=-1)
    with pytest.raises(ValueError, match="restart_ticks"):
        relax.objective(10.0, _problems(), _noise(), _model(), 0)
    with pytest.raises(ValueError, match="temperature"):
        check_config(TuneConfig(temperature=-1.0))


def _args(*argv):
    parser = argparse.ArgumentParser()
    command.add_arguments(parser)
    return parser.parse_args(list(argv))


@pytest.mark.parametrize("argv, match", [
    (("--steps", "-1"), "steps"),
    (("--lr", "0"), "lr"),
    (("--init", "500"), "init"),
    (("--lr", "nan"), "finite"),
    (("--trials", "0"), "trials"),
    (("--grid", "20,500"), "grid"),
])
def test_command_bad_input_is_a_config_error(argv, match):
    with pytest.raises(ConfigError, match=match):
        command.run(_args(*argv))


def test_command_unknown_scenario_is_a_config_error():
    with pytest.raises(ConfigError):
        command.run(_args("--scenario", "no-such-scenario", "--steps", "1"))


def test_command_defaults_and_printing(capsys):
    a = _args()
    assert a.scenario == "office-dynamic" and a.out is None and a.grid == () and a.init is None
    c = command.config_from_args(a)
    assert c == TuneConfig(harvest=c.harvest) and c.harvest == HarvestConfig()
    rows = [dict(step=i, vicinity=50.0 - i, objective=0.5, grad=1e-3) for i in range(3)]
    result = dict(scenario="office-dynamic", seed=0, final=48.0, trajectory=rows,
                  es=dict(grad=1e-3, stderr=1e-4, pairs=8, sigma=0.1),
                  grid=[dict(vicinity=20.0, relaxed=0.4, grad=0.0, unrelaxed=0.5)],
                  harvest=dict(problems=96, trials=16, blocked_ticks=700, restart_cost=0.2,
                               mean_rounds=30.0),
                  wall_s=dict(total=1.0, harvest=0.5, tune=0.5))
    command.print_result(result)
    out = capsys.readouterr().out
    assert "final vicinity 48.00" in out and "ES estimate" in out and "unrelaxed" in out


def test_rounds_follow_the_local_search_budget_rule():
    length, first = np.array([3, 10, 30, 5]), np.array([0, 4, 20, 1])
    got = harvest.allowed_rounds(length, first, 225, cap=64)
    for n, ln, f in zip(got, length, first, strict=True):  # the while loop, literally
        used, rounds = f + 1, 0
        while used + 5 + 2 * (ln + 2) <= 225:
            used += harvest.round_cost(f)
            rounds += 1
        assert n == min(rounds, 64)
    assert harvest.allowed_rounds(np.array([3]), np.array([0]), 225, cap=4)[0] == 4


def test_near_boxes_keeps_the_nearest_within_reach():
    points = np.array([[[0.0, 0.0], [10.0, 0.0], [10.0, 0.0]]])
    boxes = np.array([[[100, 100, 110, 110], [12, -1, 14, 1], [500, 0, 510, 5], [-30, 0, -20, 4],
                       [5, 5, 6, 6]]], float)
    mask = np.array([[True, True, True, True, False]])
    b, m, dropped = harvest.near_boxes(points, np.array([0]), boxes, mask=mask, capacity=2,
                                       reach=150.0)
    np.testing.assert_array_equal(b[0], boxes[0, [1, 3]])  # nearest first, far and masked out
    assert m[0].all() and dropped == 1  # three were in reach, two kept


def test_a_mover_crossing_a_small_arc_blocks_it_again_a_larger_one_survives():
    """Problem 0's arc in +y (u = (0.5, 0.5): dev = v / 2) moves the robot's segment
    (10, 50) -> (100, 50) to y = 50 + v / 2; a mover sweeps :data:`BAND`, y in [52, 60] over
    x in [30, 80] (the arc's legs at x = 10 and 100 stay clear of it)."""
    data, frozen = _problems(live=True), _problems()
    u = jnp.array([0.5, 0.5])
    up, down = jnp.array([0.0, 0.9]), jnp.array([0.0, -0.9])  # moves point 1 by -+0.9 v
    zero = jnp.float32(0.0)
    survival = jax.jit(relax.repair_survival)

    def surv(v, w=up):
        return [float(x) for x in survival(data.points[0], data.first[0], u, w,
                                           jnp.float32(v), data.movers[0],
                                           data.mover_mask[0], zero)]

    assert surv(10.0) == [0.0, 0.0]  # the arc at y = 55; (10, 50) -> (100, 59) crosses it
    assert surv(40.0) == [1.0, 0.0]  # y = 70 clears it; (10, 50) -> (100, 86) does not
    assert surv(4.0) == [0.0, 0.0]  # y = 52 touches it (touching is a hit)
    assert surv(3.0) == [1.0, 0.0]  # y = 51.5 passes below
    assert surv(10.0, down) == [0.0, 1.0]  # the mutation away from the mover survives
    noise, model = _noise(), _model(0.0)
    both = jax.jit(lambda v, d: (relax.problem_costs(v, d, noise, model, R),
                                 relax.objective(v, d, noise, model, R)))  # one program
    b = {}
    for v in (20.0, 60.0):
        (c0, b0), j0 = both(jnp.float32(v), frozen)  # frozen: every window already passed
        (c1, b[v]), j1 = both(jnp.float32(v), data)
        np.testing.assert_array_equal(c0, c1)  # the movers' future does not touch the cost
        np.testing.assert_allclose(b0, 0.0, atol=1e-6)
        np.testing.assert_allclose(j1, jnp.mean(c1) / (1 - jnp.mean(b[v])), rtol=1e-6)
        np.testing.assert_allclose(j0, jnp.mean(c0), rtol=1e-5)
        assert float(j1) >= float(j0) and np.all((b[v] >= 0) & (b[v] <= 1))
    # at 60 problem 1's arcs that clear its box (y = 20 + dev, dev > 32) land in the band
    assert float(b[60.0][1]) > 0.5 and float(b[20.0][1]) == 0.0


def test_gradient_with_movers_equals_finite_differences():
    h, grads = 1e-5, []
    for v in (9.0, 23.0, 47.0):
        j, g = _vg64(v, live=True)
        fd = (_vg64(v + h, live=True)[0] - _vg64(v - h, live=True)[0]) / (2 * h)
        np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-9)
        assert j > _vg64(v)[0]  # the re-blocked repairs cost
        grads.append(g)
    assert max(abs(g) for g in grads) > 1e-3


def test_future_movers_keeps_the_nearest_sweeps_and_stops_once_passed():
    # one problem: robot at 0, blocked segment 0 -> (30, 0); two frames a window apart
    points = np.array([[[0.0, 0.0], [30.0, 0.0], [60.0, 0.0]]])
    track = np.zeros((1, 4, 3, 4))  # W + 1 = 4 frames, 3 movers
    for f in range(4):
        track[0, f, 0] = (10 + 5 * f, 5, 12 + 5 * f, 7)  # near, moving +x
        track[0, f, 1] = (500, 500, 502, 502)  # far
        track[0, f, 2] = (15, 0, 17, 2)  # nearest, but not a real mover
    valid = np.array([[True, True, False]])
    # the robot reaches point 1 after 30 units, at speed 100: 0.3 s; windows of 0.1 s
    b, m = harvest.future_movers(points, np.array([3]), np.array([0]), track=track, valid=valid,
                                 capacity=1,
                                 horizon=1.0, window_s=0.1, speed=100.0)
    assert b.shape == (1, 3, 1, 4) and m.shape == (1, 3, 1)
    np.testing.assert_array_equal(b[0, :, 0], [(10, 5, 17, 7), (15, 5, 22, 7), (20, 5, 27, 7)])
    np.testing.assert_array_equal(m[0, :, 0], [True, True, True])
    _, m = harvest.future_movers(points, np.array([3]), np.array([0]), track=track, valid=valid,
                                 capacity=1,
                                 horizon=1.0, window_s=0.1, speed=150.0)  # passed at 0.2 s
    np.testing.assert_array_equal(m[0, :, 0], [True, True, False])
    _, m = harvest.future_movers(points, np.array([3]), np.array([0]), track=track, valid=valid,
                                 capacity=1,
                                 horizon=0.1, window_s=0.1, speed=100.0)  # the horizon
    np.testing.assert_array_equal(m[0, :, 0], [True, False, False])


def test_command_calibration():
    with pytest.raises(ConfigError, match="unknown experiment"):
        command.run(_args("--calibration", "nope"))
    from jaxplan.reproduce.config import load_calibration

    cal = load_calibration("paper")
    c = command.config_from_args(_args("--calibration", "paper"), cal)
    assert (c.harvest.checks_per_second, c.harvest.nn_weight) == (
        cal.value("checks_per_second"), cal.value("nn_weight"))
    assert command.config_from_args(_args()).harvest.checks_per_second is None
    with pytest.raises(ConfigError, match="horizon"):
        command.config_from_args(_args("--horizon", "-1"))


def test_the_parser_reads_the_configs_without_jax():
    """``jaxplan.tuning.config`` is the one home of the tuner's defaults: the CLI's parser
    reads them from there without importing jax (no copied table)."""
    code = ("import sys, jaxplan.tuning.command as c, argparse; p = argparse.ArgumentParser(); "
            "c.add_arguments(p); assert 'jax' not in sys.modules, 'jax imported'")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
