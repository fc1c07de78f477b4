"""RRTX (Otte & Frazzoli 2016): its graph's costs are the graph's shortest paths once the
queue is empty, edges cut by a new obstacle orphan their subtrees and the cascade repairs the
costs (and undoes them when the obstacle goes), its path on the static office shortens with
iterations to within a few % of the visibility-graph optimum, it keeps to the shared budget
rule, and its closed-loop records do not depend on the batch.

Compiled programs: small graph functions on a 200 x 200 map, one growth program on the office,
and one-trial plus batch-3 Runners on the small scenarios of ``conftest.py``.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import shortest_path

from jaxplan import cost, experiment, runtime, validity
from jaxplan.configs import resolve
from jaxplan.maps import load_map
from jaxplan.planners import get_planner
from jaxplan.planners import rrtx as R
from jaxplan.query import visibility
from jaxplan.trees import rrtx as X
from jaxplan.trees import rrtx_changes as C

CFG = R.RRTXConfig(capacity=96, neighbours=24)
WALL = np.array([[90.0, 0.0, 110.0, 150.0]], np.float32)  # a wall with a gap at the top
BLOCK = np.array([[60.0, 60.0, 140.0, 140.0]], np.float32)  # appears later, mid-map


def _view(boxes):
    boxes = np.asarray(boxes, np.float32).reshape(-1, 4)
    pad = np.zeros((4 - len(boxes), 4), np.float32)
    mask = np.arange(4) < len(boxes)
    return validity.make_view(jnp.asarray(np.concatenate([boxes, pad])), jnp.asarray(mask),
                              jnp.asarray([200.0, 200.0], jnp.float32))


def _params(**kw):
    p = R.default_params()._replace(eps=jnp.asarray(1e-4), delta=jnp.asarray(50.0))
    return p._replace(**{k: jnp.asarray(v, jnp.float32) for k, v in kw.items()})


def _grown(view, nodes=CFG.capacity, seed=0):
    """A graph grown on ``view`` until full (the robot at (20, 20), the goal at (180, 20))."""
    planner = R.make_rrtx(CFG)
    params = _params()
    st = planner.init(params, None, jnp.asarray([20.0, 20.0]), jnp.asarray([180.0, 20.0]), view)

    @jax.jit
    def run(st, key):
        def body(s):
            st, i = s
            st, _ = R.grow(CFG, params, st, view=view, key=jax.random.fold_in(key, i),
                           allowance=jnp.float32(1e6), nn_weight=jnp.float32(0.0))
            return st, i + 1

        return jax.lax.while_loop(lambda s: s[0].graph.count < nodes, body, (st, 0))[0]

    return run(st, jax.random.key(seed)), params


def _dijkstra(graph: X.Graph, r):
    """Exact cost-to-goal over the graph's usable edges (both directions of each entry)."""
    n = int(graph.count)
    use = np.asarray(jax.vmap(lambda v: X.usable(graph, v, r))(jnp.arange(n)))
    nbr, dist = np.asarray(graph.nbr[:n]), np.asarray(graph.dist[:n])
    rows, cols = np.nonzero(use)
    w = np.full((n, n), np.inf)
    np.minimum.at(w, (rows, nbr[rows, cols]), dist[rows, cols])
    w = np.minimum(w, w.T)
    w[~np.isfinite(w)] = 0.0
    return shortest_path(csr_matrix(w), indices=0, directed=False)


@pytest.fixture(scope="module")
def grown():
    return _grown(_view(WALL))


def test_an_empty_queue_leaves_every_cost_the_graphs_shortest_path(grown):
    st, params = grown
    g = st.graph
    r = R._radius(params, g, _view(WALL))
    g, pops = X.reduce_inconsistency(g, jnp.asarray(-1), r, params.eps, max_pops=10_000)
    assert int(pops) < 10_000
    _assert_consistent(g, r)
    n = int(g.count)
    want = _dijkstra(g, r)
    np.testing.assert_allclose(np.asarray(g.g[:n]), want, rtol=1e-4)
    np.testing.assert_allclose(np.asarray(g.lmc[:n]), want, rtol=1e-4)
    # Parents are neighbours and their edges realise the costs.
    par = np.asarray(g.parent[1:n])
    d = np.hypot(*(np.asarray(g.nodes[1:n]) - np.asarray(g.nodes[par])).T)
    np.testing.assert_allclose(np.asarray(g.lmc[1:n]), d + np.asarray(g.lmc)[par], rtol=1e-4)


def _assert_consistent(g: X.Graph, r, rewired: bool = True):
    """RRTX's invariants once the queue is empty: ``g = lmc``; every reached node's cost is its
    parent edge plus its parent's cost, over a free edge; with ``rewired``, no node can improve
    through a node whose list holds it (that node's ``rewireNeighbors`` would have done it).
    The last holds while the graph only grows; after an orphaned node lost a running edge to
    culling, its other end may hold it without having changed since (so it never rewires it),
    in the paper as here."""
    n = int(g.count)
    gg, lmc, par = np.asarray(g.g[:n]), np.asarray(g.lmc[:n]), np.asarray(g.parent[:n])
    assert not bool(jnp.any(g.inq))
    np.testing.assert_array_equal(gg, lmc)
    reached = np.isfinite(lmc) & (np.arange(n) > 0)
    assert np.all(par[reached] >= 0) and np.all(par[~reached & (np.arange(n) > 0)] < 0)
    nodes = np.asarray(g.nodes[:n])
    d = np.hypot(*(nodes[reached] - nodes[par[reached]]).T)
    np.testing.assert_allclose(lmc[reached], d + lmc[par[reached]], rtol=1e-5)
    nbr, blocked = np.asarray(g.nbr[:n]), np.asarray(g.blocked[:n])
    edge = (nbr[reached] == par[reached, None]) & ~blocked[reached]
    assert np.all(edge.any(axis=1))  # the parent edge is a free entry of the list
    if not rewired:
        return
    use = np.asarray(jax.vmap(lambda v: X.usable(g, v, r))(jnp.arange(n)))
    rows, cols = np.nonzero(use)
    v = nbr[rows, cols]
    via = np.asarray(g.dist[:n])[rows, cols] + lmc[rows]
    assert np.all(lmc[v] <= via * (1 + 1e-5) + 1e-3)


def _update(st, params, prev, cur):
    cfg = CFG
    return R.update(cfg, params, st._replace(prev=prev.boxes), cur)


def test_a_new_obstacle_orphans_its_subtrees_and_the_cascade_repairs_the_costs(grown):
    st, params = grown
    before, after = _view(WALL), _view(np.concatenate([WALL, BLOCK]))
    r = R._radius(params, st.graph, before)
    base, _ = X.reduce_inconsistency(st.graph, jnp.asarray(-1), r, params.eps, max_pops=10_000)
    st = st._replace(graph=base, bot=jnp.asarray(-1, jnp.int32))
    cut, checks, _ = jax.jit(_update)(st, params, before, after)
    g = cut.graph
    n = int(g.count)
    nodes, nbr = np.asarray(g.nodes[:n]), np.asarray(g.nbr[:n])
    # The re-checked edges are those whose bounding box meets the new block, each charged once.
    lo = np.minimum(nodes[:, None], nodes[np.maximum(nbr, 0)])
    hi = np.maximum(nodes[:, None], nodes[np.maximum(nbr, 0)])
    b = BLOCK[0]
    near = (nbr >= 0) & (lo[..., 0] <= b[2]) & (hi[..., 0] >= b[0]) & (lo[..., 1] <= b[3]) & (
        hi[..., 1] >= b[1])
    lower = np.arange(n)[:, None] < nbr
    assert int(checks) == int(np.sum(near & lower)) > 0
    # Edges through the block are flagged; no parent edge is.
    hits = ~np.asarray(validity.segments_free(after, jnp.asarray(nodes[:, None].repeat(
        nbr.shape[1], 1).reshape(-1, 2)), jnp.asarray(nodes[np.maximum(nbr, 0)].reshape(-1, 2))))
    hits = hits.reshape(n, -1) & (nbr >= 0)
    np.testing.assert_array_equal(np.asarray(g.blocked[:n]) & (nbr >= 0), hits)
    par = np.asarray(g.parent[1:n])
    ok = par >= 0
    assert not np.any(hits[1:][ok] & (nbr[1:][ok] == par[ok, None]))
    # The cascade leaves the graph consistent around the block, some paths longer.
    g, _ = X.reduce_inconsistency(g, jnp.asarray(-1), r, params.eps, max_pops=10_000)
    _assert_consistent(g, r, rewired=False)
    assert np.any(np.asarray(g.g[:n]) > np.asarray(base.g[:n]) + 1.0)
    # The block goes: the freed edges and the cascade make the graph consistent again, every
    # cost finite, none longer than with the block and none shorter than before it (running
    # edges culled while their node was orphaned stay gone, as in the paper).
    gone, _, _ = jax.jit(_update)(cut._replace(graph=g), params, after, before)
    g2, _ = X.reduce_inconsistency(gone.graph, jnp.asarray(-1), r, params.eps, max_pops=10_000)
    assert not np.any(np.asarray(g2.blocked[:n]) & (nbr >= 0))
    _assert_consistent(g2, r, rewired=False)
    c0, c1, c2 = (np.asarray(x.g[:n]) for x in (base, g, g2))
    assert np.all(np.isfinite(c2)) and not np.all(np.isfinite(c1))
    assert np.all(c2 <= c1) and np.all(c2 >= c0 * (1 - 1e-5))
    assert np.sum(c2 < c1 - 1.0) > 0
    assert np.all(np.asarray(g2.g[:n]) >= np.asarray(base.g[:n]) * (1 - 1e-5))
    assert np.all(np.asarray(g2.g[:n]) <= np.asarray(g.g[:n]))
    assert np.all(np.isfinite(np.asarray(g2.g[:n])))
    assert np.sum(np.asarray(g2.g[:n]) < np.asarray(g.g[:n]) - 1.0) > 0


def test_descendants_close_the_orphans_under_children():
    rng = np.random.default_rng(0)
    n = 200
    parent = np.array([-1] + [int(rng.integers(0, i)) for i in range(1, n)])
    parent[rng.choice(n, 5, replace=False)] = -1  # a few detached roots
    orphan = np.zeros(n, bool)
    orphan[rng.choice(n, 6, replace=False)] = True
    want = orphan.copy()
    for v in range(n):  # parents precede children
        if parent[v] >= 0 and want[parent[v]]:
            want[v] = True
    g = X.init(jnp.zeros(2), n, 4)._replace(parent=jnp.asarray(parent, jnp.int32))
    np.testing.assert_array_equal(np.asarray(C.descendants(g, jnp.asarray(orphan))), want)


def test_the_ball_shrinks_by_the_papers_rule():
    area = 800.0 * 600.0
    g = X.gamma(area, scale=1.0)
    assert g == pytest.approx(math.sqrt(3.0) * math.sqrt(area / math.pi))
    for n in (2, 100, 5000):
        want = min(g * math.sqrt(math.log(n) / n), 60.0)
        assert float(X.radius(jnp.asarray(n), g, 60.0)) == pytest.approx(want, rel=1e-6)


def test_growth_keeps_to_the_budget_rule():
    """Iterations run while the next one's bound fits the allowance (the first always):
    what is spent lies within one bound of the allowance, and every iteration scans twice
    (``nearest`` and ``near``) unless its point is blocked."""
    view = _view(WALL)
    planner = R.make_rrtx(CFG)
    params = _params()
    st = planner.init(params, None, jnp.asarray([20.0, 20.0]), jnp.asarray([180.0, 20.0]), view)
    w = jnp.float32(0.05)
    for allowance in (0.0, 60.0, 400.0):
        out, cnt = jax.jit(lambda s, a: R.grow(CFG, params, s, view=view, key=jax.random.key(1),
                                               allowance=a, nn_weight=w))(st, allowance)
        spent = float(cost.units(cnt, w))
        bound = float(R.iteration_bound(out.graph.count, CFG.neighbours, w))
        assert spent <= max(allowance, 0.0) + bound
        assert int(cnt.nn) >= 1 and int(cnt.scanned) <= int(cnt.nn) * int(out.graph.count)
        if allowance > bound:
            assert spent >= allowance - bound
        st = out


def test_static_office_path_shortens_to_within_a_few_percent_of_the_optimum():
    m = load_map(resolve("office", "maps"))
    boxes = m.walled_boxes(5.0).astype(np.float32)
    view = validity.make_view(jnp.asarray(boxes), jnp.ones(len(boxes), bool),
                              jnp.asarray([m.width, m.height], jnp.float32))
    start, goal = jnp.asarray(m.start, jnp.float32), jnp.asarray(m.goal, jnp.float32)
    best = visibility.Visibility(boxes.astype(np.float64), m.width, m.height).shortest(
        np.asarray(start, np.float64), np.asarray(goal, np.float64))
    cfg = R.RRTXConfig(capacity=4096)
    planner = R.make_rrtx(cfg)
    params = planner.default_params()
    st = planner.init(params, None, start, goal, view)

    @jax.jit
    def until(st, c, key):
        st = R.grow_until(cfg, params, st, view=view, nodes=c, key=key)
        return (st, *R.robot_path_length(cfg, params, st, view))

    lengths = []
    for c in (256, 1024, 4096):
        st, length, has = until(st, c, jax.random.key(c))
        assert bool(has)
        lengths.append(float(length))
    assert all(b <= a for a, b in zip(lengths, lengths[1:], strict=False)), lengths
    assert lengths[-1] < lengths[0]
    assert lengths[-1] <= 1.04 * best, (lengths, best)


@pytest.fixture(scope="module")
def runners(small):
    cfg = experiment.episode_config(small.scenario("dynamic"))
    planner = get_planner("rrtx")
    return {b: runtime.Runner(planner, cfg, chunk_ticks=200) for b in (1, 3)}


def _records(small, runner, scenario, batch, trials=6, first_trial=0):
    return experiment.run_trials(small.scenario(scenario), "rrtx", trials, batch=batch,
                                 first_trial=first_trial, capacity=small.capacity,
                                 runner=runner)


def test_static_scenario_is_always_solved(small, runners):
    records = _records(small, runners[3], "static", 3)
    assert all(r["success"] for r in records), records
    assert all(r["contacts"] == 0 for r in records), records
    assert all(r["restarts"] == 0 for r in records)


def test_records_do_not_depend_on_the_batch(small, runners):
    alone = _records(small, runners[1], "dynamic", 1)
    assert _records(small, runners[3], "dynamic", 3) == alone
    assert _records(small, runners[3], "dynamic", 3, trials=3, first_trial=2) == alone[2:5]
    assert any(r["validation_checks"] > 0 for r in alone)  # the movers made it re-check


def test_a_cut_robot_segment_unlinks_the_robot_and_it_links_again_around(grown):
    st, params = grown
    view = _view(WALL)
    linked, _ = R.link_robot(CFG, params, st._replace(bot=jnp.asarray(-1, jnp.int32)), view)
    assert bool(linked.has_plan) and int(linked.bot) > 0
    pos, node = np.asarray(linked.pos), np.asarray(linked.graph.nodes[linked.bot])
    mid = (pos + node) / 2
    block = np.concatenate([WALL, [[mid[0] - 1, mid[1] - 1, mid[0] + 1, mid[1] + 1]]])
    assert not np.allclose(pos, node)  # a segment to cut
    out, checks, _ = R.update(CFG, params, linked._replace(prev=view.boxes), _view(block))
    assert int(out.bot) == -1 and int(checks) >= 1
    again, used = R.link_robot(CFG, params, out, _view(block))
    b = int(again.bot)
    assert b != int(linked.bot) or not bool(again.has_plan)
    if bool(again.has_plan):
        assert bool(validity.segment_free(_view(block), jnp.asarray(pos), again.graph.nodes[b]))
    assert int(used.nn) == 1 and int(used.checks) >= 1


def test_anytime_growth_ends_where_no_sample_can_join():
    """Everything but a unit corner holding the goal is blocked: (almost) no sample joins, and
    ``grow_until`` stops after its round limit instead of looping for ever."""
    view = _view([[0.0, 1.0, 200.0, 200.0], [1.0, 0.0, 200.0, 1.0]])
    planner = R.make_rrtx(CFG)
    params = _params()
    st = planner.init(params, None, jnp.asarray([100.0, 100.0]), jnp.asarray([0.5, 0.5]), view)
    out = jax.jit(lambda s: R.grow_until(CFG, params, s, view=view, nodes=8,
                                         key=jax.random.key(0)))(st)
    assert int(out.graph.count) < 8
