"""The gradient navigator (``jaxplan.navigate``) and its place in the multi-stage local search.

Random cases reuse ``tests/test_path.py``'s integer-grid generator and its float64 reference
for "free"; the moved point is off the grid, so soundness is checked against the reference
(accepted implies both new segments free), never the other way round.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplan import cost, navigate, validity
from jaxplan import path as P
from jaxplan.planners import get_planner, multistage
from tests import reference as ref
from tests.test_path import BOUNDS, CAP, ref_free
from tests.test_path import grid_cases as _cases
from tests.test_path import padded as _padded

STEPS, FRAC = 2, 0.5


def _view(boxes, mask):
    return validity.make_view(jnp.asarray(boxes), jnp.asarray(mask), jnp.asarray(BOUNDS))


# Case 0 is constructed: a segment through the lower half of a box, so the inside SDF's
# nearest face is below and the gradient pushes the inserted midpoint down, out of the box.
BOX0 = np.array([40.0, 45.0, 60.0, 65.0], np.float32)
PTS0 = np.array([[10.0, 50.0], [90.0, 48.0]], np.float32)  # through its lower half


@functools.cache
def _navigated(seed=3, n=128):
    boxes, mask, pts, lengths = _cases(seed, n)
    vic = np.random.default_rng(seed).uniform(2.0, 30.0, n).astype(np.float32)
    mask[0], boxes[0, 0], pts[0, :2], lengths[0], vic[0] = False, BOX0, PTS0, 2, 50.0
    mask[0, 0] = True

    def one(bx, mk, p, length, v):
        view = _view(bx, mk)
        path = P.make_path(p, length, CAP)
        first, _, _ = P.first_collision(path, view)
        out, ok, checks, evals = navigate.grad_insert(path, first, view, vicinity=v, steps=STEPS,
                                                      step_frac=FRAC)
        return first, out, ok, checks, evals

    res = jax.jit(jax.vmap(one))(boxes, mask, pts, lengths, vic)
    return (boxes, mask, pts, lengths), jax.tree.map(np.asarray, res)


def test_never_through_a_known_obstacle_and_unchanged_on_failure():
    (boxes, mask, pts, lengths), (first, out, ok, checks, evals) = _navigated()
    seen = dict(acc=0, rej=0)
    for c in range(len(lengths)):
        bx, L, f = boxes[c][mask[c]], int(lengths[c]), int(first[c])
        base = _padded(pts[c], L)
        if f < 0 or L + 1 > CAP:  # nothing to repair, or no room: no work at all
            assert not ok[c] and checks[c] == 0 and evals[c] == 0
        else:
            assert 2 <= evals[c] <= 2 * STEPS and evals[c] % 2 == 0
            assert checks[c] in (1, 2)
        if ok[c]:
            seen["acc"] += 1
            got = out.points[c][: L + 1]
            assert out.length[c] == L + 1
            np.testing.assert_array_equal(np.delete(got, f + 1, axis=0), base[:L])
            m = got[f + 1]
            assert ((m >= 0) & (m <= BOUNDS)).all()
            assert ref_free(base[f], m, bx) and ref_free(m, base[f + 1], bx)
            assert checks[c] == 2
        else:
            seen["rej"] += f >= 0
            assert out.length[c] == L
            np.testing.assert_array_equal(out.points[c], base)
    assert seen["acc"] > 10 and seen["rej"] > 10, seen  # both outcomes exercised


def test_raises_clearance_on_a_constructed_case():
    (boxes, mask, pts, _), (first, out, ok, checks, evals) = _navigated()
    a, b = PTS0
    assert first[0] == 0 and ok[0] and out.length[0] == 3 and checks[0] == 2
    m = out.points[0][1]
    assert m[1] < min(PTS0[:, 1])  # moved down, to the nearer face's side
    sdf = functools.partial(ref.segment_box_sdf_dense, box=BOX0, n=401)  # by sampling
    before, after = sdf(a, b), min(sdf(a, m), sdf(m, b))
    assert before < 0 < after
    # One evaluation at the midpoint (inside), one step, one evaluation that sees it clear.
    assert evals[0] == 4


def test_clearance_evaluations_are_priced_by_the_cost_model():
    c = validity.Counters.zero().add(checks=5, clearance=3)
    assert float(cost.units(c, 0.0)) == 5 + 3 * cost.CLEARANCE_UNITS
    assert c.plus(c).clearance == 6
    assert navigate.grad_bound(STEPS) == 2 + 2 * STEPS * cost.CLEARANCE_UNITS


def test_local_search_charges_the_navigator_within_the_budget():
    """The planner's local search with the navigator: what it spends is its checks plus its
    clearance evaluations at their price, the navigator ran on some lanes, and no tick
    overspends (spent plus the postProcess that follows stays within the budget)."""
    cfg = multistage.MultiStageConfig(navigator="grad", path_capacity=8)
    assert get_planner("multistage-grad").name == "multistage-grad"
    box = np.array([[30.0, 28.0, 40.0, 38.0], [0.0, 0.0, 1.0, 1.0]], np.float32)
    view = _view(box, np.array([True, False]))
    params = multistage.default_params()._replace(vicinity=jnp.asarray(6.0))
    planner = multistage.make_multistage(cfg)
    robot, goal = jnp.array([10.0, 30.0]), jnp.array([60.0, 40.0])
    state = planner.init(params, None, robot, goal, view)
    state = state._replace(path=P.make_path(jnp.stack([robot, goal]), 2, cfg.path_capacity),
                           has_path=jnp.ones((), bool))
    budget = cost.tick_budget(cost.default_params(), 0.05)  # 225 units

    def one(key):
        first, _, c0 = P.first_collision(state.path, view)
        out, used = multistage.local_search(cfg, params, state, view=view, key=key, budget=budget,
                                             used=c0.astype(jnp.float32), first=first)
        post, c_post = P.post_process(out.path, view)
        return out.counters, used, c0, c_post, P.first_collision(out.path, view)[0]

    keys = jax.vmap(jax.random.key)(jnp.arange(16))
    cnt, used, c0, c_post, first = jax.tree.map(np.asarray, jax.jit(jax.vmap(one))(keys))
    np.testing.assert_allclose(used, c0 + cnt.checks + cost.CLEARANCE_UNITS * cnt.clearance)
    assert (used + c_post <= float(budget.units)).all()
    assert (cnt.clearance > 0).any() and (first < 0).any()


@pytest.mark.parametrize("bad", [dict(navigator="potential"), dict(grad_steps=0)])
def test_config_is_validated(bad):
    with pytest.raises(ValueError):
        multistage.MultiStageConfig(**bad)


def test_steps_are_on_a_grid_and_exact_in_float32():
    """The step ``step_length(eta) * direction(g)`` is exact in float32 (so ``m + step`` rounds
    once, fused or not: results do not depend on the batch), and noise has no direction."""
    rng = np.random.default_rng(0)
    g = rng.normal(size=(64, 2)).astype(np.float32)
    q = np.asarray(jax.vmap(navigate.direction)(jnp.asarray(g)))
    np.testing.assert_array_equal(q * navigate.DIRECTION_GRID,
                                  np.round(q * navigate.DIRECTION_GRID))
    nq, ng = np.linalg.norm(q, axis=1), np.linalg.norm(g, axis=1)
    assert np.all(np.abs(nq - 1) <= np.sqrt(2) / 16)  # each component off by <= 1/16
    assert np.all(np.sum(q * g, axis=1) > 0.99 * ng * nq)  # within about 8 degrees
    assert not np.any(np.asarray(navigate.direction(jnp.array([0.0, -6e-8]))))
    eta = np.asarray(navigate.step_length(jnp.asarray(rng.uniform(0, 3e4, 64), jnp.float32)))
    exact = eta.astype(np.float64)[:, None] * q.astype(np.float64)
    np.testing.assert_array_equal((eta[:, None] * q).astype(np.float64), exact)
