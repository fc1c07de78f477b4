"""RRT-Connect (Kuffner & LaValle, ICRA 2000) for one-shot queries, like OMPL's RRTConnect.

Two trees, rooted at the start (tree 0) and at the goal (tree 1). Iteration ``i`` uses
``fold_in(key, i)`` and tree ``A = i % 2`` (the trees swap every iteration, as in OMPL):

1. sample ``q`` uniformly in the map's rectangle (with probability ``goal_bias`` the root of
   tree B instead; OMPL's RRTConnect has no goal bias, hence the default 0);
2. EXTEND A toward ``q``: from A's nearest node a step of at most ``range`` toward ``q``; one
   exact segment test; blocked means TRAPPED (no node), as OMPL's ``growTree``;
3. if A advanced to ``q_new``: CONNECT B toward ``q_new``. OMPL repeats range-limited EXTENDs
   until one is blocked or reaches ``q_new``; here one first-contact test of the whole segment
   from B's nearest node gives the same outcome: REACHED (the trees share ``q_new``), or the
   last of OMPL's ``range`` steps before the contact is added as one node (OMPL's chain of
   collinear intermediate nodes is skipped; nothing is added when not even one step fits).

The path is A's branch to the shared node then B's (``rrt.extract_path``), shortcut by the
caller. ``range`` defaults to OMPL's: 0.2 x the diagonal of the map's rectangle.

All functions are for one query (vmap at the edge). The state keeps each tree in its own
``cfg.capacity`` rows (struct of arrays ``x, y, parent`` of shape ``(2, M)``: row ``t`` of the
leading axis is tree ``t``), so the nearest node of one tree is one min reduction over that
tree's rows, masked by its count only (:func:`nearest_in`: no argmin, no second pass), and
nodes are added with one-element scatters (no select over whole trees). Each tree holds up
to ``cfg.capacity`` nodes; when one is full before the trees connect, both start afresh
(``cfg.restart``, default) or the query stops.

Measured (office, 64 lanes; the machine is noisy, so only same-run ratios): one shared
512-row pool with an int32 min reduction, 3.1 us per lane-iteration; the same pool with the
float keys of :func:`nearest_in`, 1.7 us (1.17x / 1.24x plans/s at batch 1024 on office /
800); this layout, about the same speed, but queries no longer fail because the two trees
together filled the pool (success 0.934 -> 0.937 on office, 0.957 -> 0.978 on 800 with the
default budget; the queries that succeeded before are unchanged); restarts when a tree fills
up: success 0.986 on office, 0.982 on 800, 0.88-0.93x plans/s. The capacity is also the
restart threshold, and the best one depends on the map (batch 1024, 64 lanes, consecutive
runs): office gives 986 / 1425 / 1550 / 1638 plans/s at 512 / 256 / 128 / 64 nodes per tree
(success 0.986-0.994; smaller trees are mostly scanned faster: a schedule restarting at 64
or 128 nodes, doubling, with 512-row scans, gave no gain), but map 800 needs big trees
(success 0.982 / 0.971 / 0.931 / 0.887 at 512 / 384 / 192 / 128): the default, 512, is for
the harder map. The samples are drawn with :mod:`jaxplan.fastrng` (jax.random's
values, unrolled: 1.07-1.15x plans/s). Tried and dropped, no gain in plans/s: drawing the
samples of 8-32 iterations at once into a buffer carried by the lanes.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp

from jaxplan import collision, fastrng
from jaxplan.collision import segment as seg
from jaxplan.path import Path
from jaxplan.trees import rrt
from jaxplan.validity import View

# Rows per block of the nearest-node reduction (:func:`nearest_in`).
NEAREST_BLOCK = 128


@dataclasses.dataclass(frozen=True)
class ConnectConfig:
    """Static configuration of RRT-Connect (hashable)."""

    capacity: int = 512  # nodes per tree
    goal_bias: float = 0.0  # probability the sample is tree B's root (OMPL: none)
    range_fraction: float = 0.2  # EXTEND step = this x the map's diagonal (OMPL's default)
    path_capacity: int = 128  # capacity of the extracted raw path
    # When a tree fills up before the trees connect: start both afresh (the counters and the
    # iteration count go on, so the samples do too) instead of stopping. OMPL's trees grow
    # without a bound; with fixed-size trees a restart is the way to keep searching, and it
    # also cuts RRT's heavy-tailed run times (Wedge & Branicky 2008).
    restart: bool = True


class State(NamedTuple):
    """Both trees of one query, ``M = cfg.capacity`` rows each: tree 0 is rooted at the start,
    tree 1 at the goal (row 0 of each), later rows are added in order; rows past a tree's
    count are stale (masked)."""

    x: chex.Array  # (2, M) node x per tree; rows past the count are stale
    y: chex.Array  # (2, M) node y
    parent: chex.Array  # (2, M) int32 parent row in the same tree, -1 for the roots
    count: chex.Array  # (2,) int32 rows in use per tree (>= 1)
    connected: chex.Array  # () bool
    bridge: chex.Array  # (2,) int32 rows of the shared node in tree 0 and tree 1 (-1 until then)
    checks: chex.Array  # () int32 collision checks so far
    nn: chex.Array  # () int32 nearest-neighbour lookups so far
    i: chex.Array  # () int32 iterations done
    key: chex.Array  # the query's key
    restarts: chex.Array  # () int32 times the trees were started afresh (cfg.restart)


def _roots(start: chex.Array, goal: chex.Array) -> tuple[chex.Array, chex.Array]:
    """``(bridge (2,), connected ())`` of two fresh trees: rows (0, 0) when start == goal."""
    same = jnp.all(start == goal)
    return jnp.where(same, jnp.zeros((2,), jnp.int32), jnp.full((2,), -1, jnp.int32)), same


def init(start: chex.Array, goal: chex.Array, key: chex.Array, cfg: ConnectConfig) -> State:
    """One-node trees at ``start (2,)`` and ``goal (2,)`` (connected when they coincide)."""
    chex.assert_shape([start, goal], (2,))
    m = cfg.capacity
    if m < 2:
        raise ValueError(f"capacity must be >= 2, got {m}")
    goal = jnp.asarray(goal, start.dtype)
    bridge, same = _roots(start, goal)
    first = jnp.arange(m) == 0
    x = jnp.where(first, jnp.stack([start[0], goal[0]])[:, None], 0.0).astype(start.dtype)
    y = jnp.where(first, jnp.stack([start[1], goal[1]])[:, None], 0.0).astype(start.dtype)
    z = jnp.zeros((), jnp.int32)
    return State(x, y, jnp.full((2, m), -1, jnp.int32), jnp.ones((2,), jnp.int32), same,
                 bridge, z, z, z, key, z)


def reset(st: State, start: chex.Array, goal: chex.Array, *, key: chex.Array, do: chex.Array,
          cfg: ConnectConfig) -> State:
    """``init(start, goal, key)`` where ``do`` (traced bool), else ``st``; O(1) writes (rows
    past the counts are left stale: they are masked)."""
    goal = jnp.asarray(goal, start.dtype)
    bridge, same = _roots(start, goal)
    w = lambda a, b: jnp.where(do, a, b)  # noqa: E731
    kd = w(jax.random.key_data(key), jax.random.key_data(st.key))
    z = jnp.zeros((), jnp.int32)
    return State(st.x.at[:, 0].set(w(jnp.stack([start[0], goal[0]]), st.x[:, 0])),
                 st.y.at[:, 0].set(w(jnp.stack([start[1], goal[1]]), st.y[:, 0])),
                 st.parent, w(1, st.count).astype(jnp.int32), w(same, st.connected),
                 w(bridge, st.bridge), w(z, st.checks), w(z, st.nn), w(z, st.i),
                 jax.random.wrap_key_data(kd), w(z, st.restarts))


def active(st: State, cfg: ConnectConfig, max_checks: int) -> chex.Array:
    """``()`` bool: not connected, room for one more node in each tree, budget for one more
    iteration."""
    return (~st.connected & jnp.all(st.count < cfg.capacity) & (st.checks + 2 <= max_checks)
            & (st.i < max_checks))


def nearest_in(st: State, t: chex.Array, q: chex.Array) -> chex.Array:
    """Row ``() int32`` of the node of tree ``t`` (() int32 or bool) nearest to ``q (2,)``.

    One min reduction over the tree's rows: the squared distance's bits (non-negative
    floats order as their int32 bits) with the low ``ceil(log2 M)`` bits replaced by the row,
    so the minimum also names its row (no argmin, no second pass). Distances that differ
    only in those low bits (relative 2^-(23 - log2 M)) tie, and the lowest row wins. Rows
    past the tree's count are masked (after a restart they hold the old trees' nodes).

    The keys are reduced as floats, not ints (XLA's CPU float min vectorises, its int32 min
    does not), first across blocks of :data:`NEAREST_BLOCK` rows elementwise, then within one
    block: the same minimum, 2.7-3x faster at 64 lanes x 512 rows. One is added to each
    key's exponent field so that no key is subnormal (CPUs may flush those to zero); that
    shift is monotone, so the order, and the row found, are those of the int32 keys.
    """
    m = st.x.shape[1]
    bits = max(1, (m - 1).bit_length())
    t = jnp.asarray(t, jnp.int32)
    xs = jax.lax.dynamic_index_in_dim(st.x, t, 0, keepdims=False)
    ys = jax.lax.dynamic_index_in_dim(st.y, t, 0, keepdims=False)
    d2 = jnp.square(xs - q[0]) + jnp.square(ys - q[1])
    low = (1 << bits) - 1
    row = jnp.arange(m, dtype=jnp.int32)
    key = (jax.lax.bitcast_convert_type(d2, jnp.int32) & ~low) + (row + (1 << 23))
    key = jax.lax.bitcast_convert_type(key, d2.dtype)
    key = jnp.where(row < st.count[t], key, jnp.inf)  # rows left from before a restart
    if m % NEAREST_BLOCK == 0 and m > NEAREST_BLOCK:
        key = jnp.min(key.reshape(m // NEAREST_BLOCK, NEAREST_BLOCK), axis=0)
    return jax.lax.bitcast_convert_type(jnp.min(key), jnp.int32) & low


def segment_free(view: View, a: chex.Array, b: chex.Array) -> chex.Array:
    """``()`` bool: one exact-or-conservative check of ``a -> b (2,)`` (EXTEND's test)."""
    return ~collision.segment_hits_any_set(a, b, view.boxes)


def contact(view: View, a: chex.Array, b: chex.Array) -> chex.Array:
    """``()`` fraction of ``a -> b`` before the first contact (CONNECT's test)."""
    return first_contact(a, b, view.boxes)


def first_contact(p0: chex.Array, p1: chex.Array, bs: collision.BoxSet) -> chex.Array:
    """``()`` fraction of ``p0 -> p1`` before its first contact with ``bs`` (1 when free).

    ``collision.segment_first_contact_set``'s ``t`` (the same conservative hit flags; for more
    than 64 boxes through the sign-selected form, same flags, faster on long sets), with one
    min reduction instead of an argmin and a gather, and the two divisions per box replaced
    by products with the direction's reciprocals: one more rounding, far inside the 8-ulp
    rounding-down of ``t``. Measured on map 800 (404 boxes), 64 lanes, same run: 3.45 us per
    lane-iteration with the argmin form, 2.5 with the min, 2.2-2.3 with both changes.
    """
    hit_set = seg.segment_hits_set_signed if bs.lox.shape[0] > 64 else seg.segment_hits_set
    hits = hit_set(p0, p1, bs)
    d = p1 - p0
    near_x = jnp.where(d[0] > 0, bs.lox, bs.hix)
    near_y = jnp.where(d[1] > 0, bs.loy, bs.hiy)
    rx = 1.0 / jnp.where(d[0] == 0, 1.0, d[0])
    ry = 1.0 / jnp.where(d[1] == 0, 1.0, d[1])
    tx = jnp.where(d[0] == 0, -1.0, (near_x - p0[0]) * rx)
    ty = jnp.where(d[1] == 0, -1.0, (near_y - p0[1]) * ry)
    t = jnp.maximum(tx, ty)
    eps = jnp.finfo(t.dtype).eps
    t = jnp.clip(t - 8.0 * eps * (1.0 + jnp.abs(t)), 0.0, 1.0)
    return jnp.minimum(jnp.min(jnp.where(hits, t, 2.0)), 1.0).astype(p0.dtype)


def step_range(view: View, cfg: ConnectConfig) -> chex.Array:
    """``()`` the EXTEND step: ``range_fraction`` x the diagonal of the map's rectangle."""
    return cfg.range_fraction * jnp.sqrt(jnp.sum(jnp.square(view.bounds)))


def iteration(st: State, view: View, cfg: ConnectConfig, max_checks: int,
              gate: chex.Array | None = None) -> State:
    """One RRT-Connect iteration (module docstring); a no-op once inactive or unless ``gate``.

    Trees are written only where a node is added (one-element scatters), so batch loops
    over lanes can gate iterations for free.
    """
    m = cfg.capacity
    live = active(st, cfg, max_checks)
    if gate is not None:
        live = live & gate
    dtype = st.x.dtype
    a_is1 = st.i % 2 == 1  # tree A is tree 1 (the goal tree) on odd iterations
    ta = a_is1.astype(jnp.int32)
    tb = 1 - ta
    rng = step_range(view, cfg).astype(dtype)

    def node(t, row):
        return jnp.stack([st.x[t, row], st.y[t, row]])

    # jax.random's draws, unrolled (fastrng: bit for bit; 1.07-1.15x plans/s).
    k_bias, k_uni = fastrng.split(fastrng.fold_in(st.key, st.i))
    q = fastrng.uniform(k_uni, (2,), dtype) * view.bounds
    if cfg.goal_bias > 0:  # else the draw could never be below it: skip it (same result)
        q = jnp.where(fastrng.uniform(k_bias, ()) < cfg.goal_bias, node(tb, 0), q)

    # EXTEND A toward q (at most one range step; blocked: trapped).
    ia = nearest_in(st, ta, q)
    pa = node(ta, ia)
    d = q - pa
    dist = jnp.sqrt(jnp.sum(jnp.square(d)))
    scale = jnp.minimum(1.0, rng / jnp.where(dist > 0, dist, 1.0))
    qa = jnp.where(dist <= rng, q, jnp.clip(pa + scale * d, 0.0, view.bounds))
    test_a = live & (dist > 0)
    add_a = test_a & segment_free(view, pa, qa)

    # CONNECT B toward qa: one first-contact test of the whole segment.
    ib = nearest_in(st, tb, qa)
    pb = node(tb, ib)
    e = qa - pb
    ln = jnp.sqrt(jnp.sum(jnp.square(e)))
    t = contact(view, pb, qa)
    reached = t >= 1.0
    # Blocked: OMPL's last whole range step before the contact (backed off by a few ulps).
    margin = 64.0 * jnp.finfo(dtype).eps * (jnp.max(view.bounds) + ln)
    steps = jnp.floor(jnp.maximum(t * ln - margin, 0.0) / rng)
    s = jnp.where(reached, 1.0, jnp.minimum(steps * rng / jnp.where(ln > 0, ln, 1.0), 1.0))
    qb = jnp.where(reached, qa, pb + s * e)
    add_b = add_a & (ln > 0) & (reached | (steps >= 1))

    # Writes: A's node at tree A's next row, B's at tree B's (row m: dropped). Room: active.
    row_a, row_b = st.count[ta], st.count[tb]
    trees = jnp.stack([ta, tb])
    rows = jnp.stack([jnp.where(add_a, row_a, m), jnp.where(add_b, row_b, m)])
    x = st.x.at[trees, rows].set(jnp.stack([qa[0], qb[0]]), mode="drop")
    y = st.y.at[trees, rows].set(jnp.stack([qa[1], qb[1]]), mode="drop")
    parent = st.parent.at[trees, rows].set(jnp.stack([ia, ib]), mode="drop")
    count = st.count + jnp.where(jnp.arange(2) == ta, add_a, add_b).astype(jnp.int32)

    met = add_a & reached
    shared_b = jnp.where(ln > 0, row_b, ib)  # qa coincides with B's nearest node: no new node
    bridge = jnp.where(a_is1, jnp.stack([shared_b, row_a]), jnp.stack([row_a, shared_b]))
    bridge = jnp.where(met, bridge, st.bridge)
    checks = st.checks + test_a.astype(jnp.int32) + (add_a & (ln > 0)).astype(jnp.int32)
    nn = st.nn + live.astype(jnp.int32) + add_a.astype(jnp.int32)
    connected = st.connected | met
    restart = jnp.zeros((), bool)
    if cfg.restart:  # O(1): the trees' old rows are masked by the counts
        restart = ~connected & jnp.any(count >= m)
        count = jnp.where(restart, 1, count)
    return State(x, y, parent, count, connected, bridge.astype(jnp.int32), checks, nn,
                 st.i + live.astype(jnp.int32), st.key, st.restarts + restart.astype(jnp.int32))


def as_birrt(st: State) -> rrt.BiRRT:
    """The trees as :class:`jaxplan.trees.rrt.BiRRT` (for ``rrt.extract_path``)."""
    def tree(t):
        return rrt.Tree(jnp.stack([st.x[t], st.y[t]], -1), st.parent[t], st.count[t])

    return rrt.BiRRT(tree(0), tree(1), st.connected, st.bridge)


def extract(st: State, cfg: ConnectConfig) -> tuple[Path, chex.Array]:
    """``(path (P, 2), ok)``: start -> shared node -> goal, or the start alone on failure."""
    return rrt.extract_path(as_birrt(st), rrt.RRTConfig(path_capacity=cfg.path_capacity))


def grow(start: chex.Array, goal: chex.Array, view: View, *, key: chex.Array, cfg: ConnectConfig,
         max_checks: int) -> State:
    """Iterate :func:`iteration` from :func:`init` until inactive (one query)."""
    chex.assert_shape([start, goal], (2,))
    st = init(start, goal, key, cfg)
    return jax.lax.while_loop(lambda s: active(s, cfg, max_checks),
                              lambda s: iteration(s, view, cfg, max_checks), st)
