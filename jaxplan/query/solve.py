"""One-shot path queries on a static map: a bidirectional RRT, then shortcutting.

Two RRTs (``QueryConfig.algorithm``): ``"connect"`` (default), RRT-Connect like OMPL's
RRTConnect (:mod:`jaxplan.trees.connect`); ``"paper"``, the multistage planner's bidirectional RRT
(:func:`jaxplan.trees.rrt.grow`, unchanged).

:func:`solve` answers one query (start, goal) on one :class:`jaxplan.validity.View`; it is
pure and written for one query: ``jax.vmap`` it at the edge and
``jax.jit`` at the caller's boundary. Two faster batch drivers give the same per-query
results (query ``i`` uses ``fold_in(key, i)``; for ``"connect"``, node coordinates may
differ by an ulp between :func:`solve` and the batch programs, XLA rounding differently)::

    cfg = query.QueryConfig()
    run = jax.jit(query.solve_batch, static_argnames="cfg")
    out = run(starts, goals, view, jax.random.key(0), cfg=cfg)   # QueryResult, leading axis Q

* :func:`solve_batch`: the RRT loop at the batch level over a vmapped one-query step
  (:func:`lane_step`), so trees are updated in place instead of selected whole every
  iteration, as a vmapped ``while_loop`` does; it pays for its slowest query;
* :func:`solve_stream`: a fixed number of lanes, each refilled with the next query when its
  own finishes, so a large batch pays for the mean query rather than the slowest.

Both take a traced ``first`` (query ``i`` of the batch uses ``fold_in(key, first + i)``), so a
batch can be cut into chunks: :class:`jaxplan.query.runner.QueryRunner` runs one chunk per
core on threads (1.7-1.9x plans/s over one program on this project's 2-core CPU).

The paper's RRT is :mod:`jaxplan.trees.rrt` (``birrt_init``, ``grow`` within a budget of collision
checks, ``extract_path``; the drivers run ``grow``'s loop body themselves, as they run
``connect.iteration`` for RRT-Connect) and the shortcutting (``QueryConfig.shorten``) is
:func:`jaxplan.shortcut.converge` (default: random shortcuts until no gain, OMPL-style) or
:func:`jaxplan.path.post_process` (``"greedy"``: the paper's Algorithm 5, one pass). Query
``i``'s shortcutter draws from ``fold_in(fold_in(key, i), shortcut.KEY_TAG)`` in every
driver; its checks are in the query's counters. Both use only conservative
collision tests (:mod:`jaxplan.collision`), so a returned path never touches an (inflated)
obstacle.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp

from jaxplan import fastrng, shortcut, taut
from jaxplan.path import Path
from jaxplan.trees import connect, rrt
from jaxplan.validity import Counters, View


@dataclasses.dataclass(frozen=True)
class QueryConfig:
    """Static configuration of a one-shot query (hashable: pass it as a static argument)."""

    algorithm: str = "connect"  # "connect": RRT-Connect (jaxplan.trees.connect); "paper": rrt.grow
    rrt: rrt.RRTConfig = rrt.PLANNER_RRT  # "paper", as multistage
    connect: connect.ConnectConfig = connect.ConnectConfig()  # "connect"
    # Collision-check budget of the RRT (shortening not included); why 16384: docs/planners.md.
    max_checks: int = 16384
    # "taut" (default): "converge", then pulled taut in its homotopy class (jaxplan.taut);
    # "converge": jaxplan.shortcut.converge (its own budget, shortcut.max_checks); "greedy":
    # the paper's Algorithm 5 (jaxplan.path.post_process). Measured in docs/benchmarks.md.
    shorten: str = "taut"
    shortcut: shortcut.ShortcutConfig = shortcut.ShortcutConfig()
    taut: taut.TautConfig = taut.TautConfig()  # shorten = "taut"

    def __post_init__(self):
        if self.algorithm not in ("connect", "paper"):
            raise ValueError(f"algorithm must be 'connect' or 'paper', got {self.algorithm!r}")
        if self.shorten not in shortcut.MODES:
            raise ValueError(f"shorten must be one of {shortcut.MODES}, got {self.shorten!r}")

    @property
    def path_capacity(self) -> int:
        return self.connect.path_capacity if self.algorithm == "connect" else self.rrt.path_capacity


class QueryResult(NamedTuple):
    """What :func:`solve` returns for one query (leading batch axis under vmap)."""

    raw: Path  # the RRT's path, (P, 2) points; the start alone when it failed
    short: Path  # ``raw`` after shortcutting (``cfg.shorten``), (P, 2)
    success: chex.Array  # () bool: the trees connected and the path fits ``cfg.rrt.path_capacity``
    counters: Counters  # RRT and shortcutting work: checks, lookups (scanned: 0, not priced)


def solve(start: chex.Array, goal: chex.Array, view: View, key: chex.Array,
          cfg: QueryConfig) -> QueryResult:
    """One query from ``start (2,)`` to ``goal (2,)`` on the static ``view``.

    The RRT (``cfg.algorithm``) grows for at most ``cfg.max_checks`` collision checks (it stops
    when the trees connect, when a tree fills up or when the budget is spent); a successful
    path is then shortcut (``cfg.shorten``). On failure both paths are the start alone
    (length 1) and no shortcutting check is made. The counters add both stages' work.
    """
    chex.assert_shape([start, goal], (2,))
    dtype = view.bounds.dtype
    start = jnp.asarray(start, dtype)
    goal = jnp.asarray(goal, dtype)
    if cfg.algorithm == "connect":
        st = connect.grow(start, goal, view, key=key, cfg=cfg.connect, max_checks=cfg.max_checks)
        raw, ok = connect.extract(st, cfg.connect)
        grown = Counters(st.checks, st.nn, jnp.zeros_like(st.nn), jnp.zeros_like(st.nn),
                         jnp.zeros_like(st.nn))
    else:
        state = rrt.birrt_init(start, goal, cfg.rrt)
        state, grown = rrt.grow(state, view, key, max_checks=jnp.int32(cfg.max_checks), cfg=cfg.rrt)
        grown = grown._replace(scanned=jnp.zeros_like(grown.scanned))  # queries: not priced
        raw, ok = rrt.extract_path(state, cfg.rrt)
    short, shortcut_checks = _shorten(raw, view, key, cfg)
    counters = grown.add(checks=shortcut_checks)
    chex.assert_shape(raw.points, (cfg.path_capacity, 2))
    return QueryResult(raw, short, ok, counters)


def _shorten(raw: Path, view: View, key: chex.Array, cfg: QueryConfig
             ) -> tuple[Path, chex.Array]:
    """The query's shortcutting of ``raw`` with the query's ``key``: ``(short, checks)``."""
    return shortcut.shorten(raw, view, jax.random.fold_in(key, shortcut.KEY_TAG), mode=cfg.shorten,
                            cfg=cfg.shortcut, taut_cfg=cfg.taut)


class Lane(NamedTuple):
    """One query in flight inside :func:`solve_batch` / :func:`solve_stream`."""

    tree: rrt.BiRRT
    counters: Counters  # the RRT's work so far
    i: chex.Array  # () int32 iterations done
    key: chex.Array  # the query's key


def lane_init(start: chex.Array, goal: chex.Array, key: chex.Array, cfg: QueryConfig) -> Lane:
    """A query before its first RRT iteration (``start, goal (2,)``)."""
    tree = rrt.birrt_init(start, goal, cfg.rrt)
    return Lane(tree, Counters.zero(), jnp.zeros((), jnp.int32), key)


def lane_active(lane: Lane, cfg: QueryConfig) -> chex.Array:
    """``()`` bool: ``rrt.grow``'s loop condition (with ``max_checks = cfg.max_checks``)."""
    return (~lane.tree.connected & ~rrt.exhausted(lane.tree)
            & (lane.counters.checks + 2 <= cfg.max_checks) & (lane.i < cfg.max_checks))


def lane_step(lane: Lane, view: View, cfg: QueryConfig, gate: chex.Array | None = None
              ) -> Lane:
    """One iteration of ``rrt.grow``'s loop body, a no-op once the lane is inactive.

    ``gate`` (optional traced bool) also makes it a no-op when False.

    Iterating this until :func:`lane_active` is False gives exactly ``rrt.grow``'s result;
    the trees are written only where a node is added, so a batch loop over lanes costs no
    select over the trees (which a vmapped ``while_loop`` would add every iteration).
    """
    live = lane_active(lane, cfg)
    if gate is not None:
        live = live & gate
    tree, d = rrt.birrt_iteration(lane.tree, view, fastrng.fold_in(lane.key, lane.i),
                                  cfg.rrt, live)
    return Lane(tree, lane.counters.add(d.checks, d.nn), lane.i + live.astype(jnp.int32),
                lane.key)


def _reset(lane: Lane, start: chex.Array, goal: chex.Array, *, key: chex.Array, do: chex.Array,
           cfg: QueryConfig) -> Lane:
    """``lane_init(start, goal, key)`` where ``do``, else ``lane``; O(1) (rows past ``count``
    are left stale: nothing reads them)."""
    def root(tree: rrt.Tree, p: chex.Array) -> rrt.Tree:
        at = jnp.where(do, 0, tree.nodes.shape[0])
        return rrt.Tree(tree.nodes.at[at].set(p, mode="drop"),
                        tree.parent.at[at].set(-1, mode="drop"),
                        jnp.where(do, 1, tree.count).astype(jnp.int32))

    fresh = rrt.birrt_init(start, goal, cfg.rrt)
    t = lane.tree
    tree = rrt.BiRRT(root(t.start, start), root(t.goal, goal),
                     jnp.where(do, fresh.connected, t.connected),
                     jnp.where(do, fresh.bridge, t.bridge))
    w = lambda a, b: jnp.where(do, a, b)  # noqa: E731
    return Lane(tree, Counters(w(0, lane.counters.checks), w(0, lane.counters.nn),
                                 w(0, lane.counters.scanned), w(0, lane.counters.clearance),
                                 w(0, lane.counters.gap)),
                w(0, lane.i).astype(jnp.int32), jax.random.wrap_key_data(
                    w(jax.random.key_data(key), jax.random.key_data(lane.key))))


class _Ops(NamedTuple):
    """One algorithm's lane functions, for one lane (the drivers vmap them)."""

    init: Callable  # (start, goal, key) -> lane
    active: Callable  # lane -> () bool
    step: Callable  # (lane, view, gate | None) -> lane
    reset: Callable  # (lane, start, goal, key, do) -> lane: init where do
    extract: Callable  # (lane, done) -> (raw Path, ok); nothing walked unless done
    counters: Callable  # lane -> Counters of the RRT


def _ops(cfg: QueryConfig) -> _Ops:
    if cfg.algorithm == "connect":
        cc, mc = cfg.connect, cfg.max_checks

        def c_extract(st: connect.State, done: chex.Array) -> tuple[Path, chex.Array]:
            return connect.extract(st._replace(connected=st.connected & done,
                                               bridge=jnp.where(done, st.bridge, -1)), cc)

        return _Ops(lambda s, g, k: connect.init(s, g, k, cc),
                    lambda st: connect.active(st, cc, mc),
                    lambda st, view, gate: connect.iteration(st, view, cc, mc, gate),
                    lambda st, s, g, k, do: connect.reset(st, s, g, key=k, do=do, cfg=cc),
                    c_extract, lambda st: Counters(st.checks, st.nn, jnp.zeros_like(st.nn),
                                                   jnp.zeros_like(st.nn),
                                                   jnp.zeros_like(st.nn)))

    def p_extract(lane: Lane, done: chex.Array) -> tuple[Path, chex.Array]:
        # Lanes not done get bridge -1: their branch walks make no step.
        t = lane.tree
        masked = rrt.BiRRT(t.start, t.goal, t.connected & done, jnp.where(done, t.bridge, -1))
        return rrt.extract_path(masked, cfg.rrt)

    return _Ops(lambda s, g, k: lane_init(s, g, k, cfg), lambda ln: lane_active(ln, cfg),
                lambda ln, view, gate: lane_step(ln, view, cfg, gate),
                lambda ln, s, g, k, do: _reset(ln, s, g, key=k, do=do, cfg=cfg),
                p_extract, lambda ln: ln.counters)


def _keys(key: chex.Array, q: int, first: int | chex.Array = 0) -> chex.Array:
    """``(q,)`` keys of queries ``first .. first + q - 1``: ``fold_in(key, i)``."""
    ids = jnp.asarray(first, jnp.uint32) + jnp.arange(q, dtype=jnp.uint32)
    return jax.vmap(lambda i: jax.random.fold_in(key, i))(ids)


def solve_batch(starts: chex.Array, goals: chex.Array, view: View, key: chex.Array,
                cfg: QueryConfig, first: int | chex.Array = 0) -> QueryResult:
    """:func:`solve` over ``starts, goals (Q, 2)``; query ``i`` uses ``fold_in(key, first + i)``
    (``first``, traced: the batch's offset in a larger one, see :mod:`jaxplan.query.runner`).

    Every field of the result gains a leading axis of size ``Q``; query ``i``'s result equals
    ``solve(starts[i], goals[i], view, fold_in(key, first + i), cfg)`` and does not depend
    on ``Q``.
    The RRT loop runs at the batch level (``while any lane is active: vmap(step)``)
    rather than as a vmapped ``while_loop``, so the trees are updated in place; a batch
    still runs as many iterations as its slowest query.
    """
    chex.assert_rank([starts, goals], 2)
    chex.assert_equal_shape([starts, goals])
    chex.assert_axis_dimension(starts, 1, 2)
    dtype, ops = view.bounds.dtype, _ops(cfg)
    keys = _keys(key, starts.shape[0], first)
    lanes = jax.vmap(ops.init)(starts.astype(dtype), goals.astype(dtype), keys)
    lanes = jax.lax.while_loop(
        lambda ln: jnp.any(jax.vmap(ops.active)(ln)),
        lambda ln: jax.vmap(ops.step, in_axes=(0, None, None))(ln, view, None), lanes)

    def finish(ln, k):
        raw, ok = ops.extract(ln, jnp.ones((), bool))
        short, shortcut_checks = _shorten(raw, view, k, cfg)
        return QueryResult(raw, short, ok, ops.counters(ln).add(checks=shortcut_checks))

    return jax.vmap(finish)(lanes, keys)


class _Stream(NamedTuple):
    lanes: Lane | connect.State  # (L, ...) queries in flight
    qid: chex.Array  # (L,) int32 query of each lane, -1 once the queries have run out
    next: chex.Array  # () int32 next query to hand out
    raw: Path  # (Q, P, 2) / (Q,) raw paths of the finished queries
    ok: chex.Array  # (Q,) bool
    checks: chex.Array  # (Q,) int32 RRT checks
    nn: chex.Array  # (Q,) int32 RRT nearest-neighbour lookups


def solve_stream(starts: chex.Array, goals: chex.Array, view: View, key: chex.Array,
                 cfg: QueryConfig, lanes: int = 256, first: int | chex.Array = 0) -> QueryResult:
    """:func:`solve_batch` with ``lanes`` queries in flight, refilled as queries finish.

    Same results as :func:`solve_batch` (query ``i`` uses ``fold_in(key, first + i)``, outputs in
    query order), but a lane whose query has finished takes the next unstarted query, so
    ``Q`` queries cost about ``Q / lanes`` times the *mean* query's iterations instead of the
    slowest's. The raw paths are extracted when an eighth of the lanes have finished (a
    finished lane idles until then); the shortcutting runs on all of them at the end.
    """
    chex.assert_rank([starts, goals], 2)
    chex.assert_equal_shape([starts, goals])
    chex.assert_axis_dimension(starts, 1, 2)
    q, dtype, cap, ops = starts.shape[0], view.bounds.dtype, cfg.path_capacity, _ops(cfg)
    nl = min(lanes, q)
    starts, goals = starts.astype(dtype), goals.astype(dtype)
    keys = _keys(key, q, first)
    init = _Stream(
        lanes=jax.vmap(ops.init)(starts[:nl], goals[:nl], keys[:nl]),
        qid=jnp.arange(nl, dtype=jnp.int32), next=jnp.asarray(nl, jnp.int32),
        raw=Path(jnp.zeros((q, cap, 2), dtype), jnp.ones((q,), jnp.int32)),
        ok=jnp.zeros((q,), bool), checks=jnp.zeros((q,), jnp.int32),
        nn=jnp.zeros((q,), jnp.int32))
    active = jax.vmap(ops.active)

    def harvest(st: _Stream, done: chex.Array) -> _Stream:
        """Store the paths of the ``done (L,)`` lanes and hand them new queries.

        Runs once per quorum of finished lanes (the outer loop), never per RRT iteration;
        everything is O(1)-per-lane scatters, so XLA keeps the buffers in place.
        """
        raw, ok = jax.vmap(ops.extract)(st.lanes, done)
        at = jnp.where(done, st.qid, q)  # q: dropped
        rank = jnp.cumsum(done.astype(jnp.int32)) - 1
        new = jnp.where(done, st.next + rank, -1)
        new = jnp.where(new < q, new, -1)
        take = jnp.clip(new, 0, q - 1)
        c = jax.vmap(ops.counters)(st.lanes)
        lanes_ = jax.vmap(ops.reset)(st.lanes, starts[take], goals[take], keys[take], new >= 0)
        return _Stream(
            lanes=lanes_, qid=jnp.where(done, new, st.qid),
            next=st.next + jnp.sum(done.astype(jnp.int32)),
            raw=Path(st.raw.points.at[at].set(raw.points, mode="drop"),
                     st.raw.length.at[at].set(raw.length, mode="drop")),
            ok=st.ok.at[at].set(ok, mode="drop"),
            checks=st.checks.at[at].set(c.checks, mode="drop"),
            nn=st.nn.at[at].set(c.nn, mode="drop"))

    # Harvesting costs as much as tens of RRT iterations (the branch walks): the inner loop
    # iterates until an eighth of the lanes are done (the finished ones idle meanwhile), or
    # every busy lane is; the outer loop harvests.
    quorum = max(1, nl // 8)

    def finished(lanes_, busy):
        return busy & ~active(lanes_)

    def iterate(st: _Stream) -> _Stream:
        busy = st.qid >= 0
        n_busy = jnp.sum(busy.astype(jnp.int32))

        def more(lanes_):
            n_done = jnp.sum(finished(lanes_, busy).astype(jnp.int32))
            return (n_done < quorum) & (n_done < n_busy)

        lanes_ = jax.lax.while_loop(
            more, lambda ln: jax.vmap(ops.step, in_axes=(0, None, 0))(ln, view, busy), st.lanes)
        st = st._replace(lanes=lanes_)
        return harvest(st, finished(lanes_, busy))

    st = jax.lax.while_loop(lambda s: jnp.any(s.qid >= 0), iterate, init)
    short, shortcut_checks = jax.vmap(_shorten, in_axes=(0, None, 0, None))(st.raw, view, keys,
                                                                         cfg)
    return QueryResult(st.raw, short, st.ok, Counters(st.checks + shortcut_checks, st.nn,
                                                       jnp.zeros_like(st.nn),
                                                       jnp.zeros_like(st.nn),
                                                       jnp.zeros_like(st.nn)))

