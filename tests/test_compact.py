"""``jaxplan.compact``: a per-trial stage run only where it is needed (``on_active``), and a
lane's loop and branch batched without selecting its carry (``while_lanes``, ``when``).

The reference is the plain per-lane semantics ``where(active, fn(carry), carry)``; the stage
below has a data-dependent loop (as the planner's stages do), so a lane's result depends on
its own inputs only if compaction keeps lanes apart.
"""

from __future__ import annotations

import collections
from functools import partial

import jax
import jax.extend.core as jax_core
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplan import compact


def _stage(carry, consts):
    """Per trial: add ``step`` to ``x`` until it exceeds ``limit``; count the rounds."""
    x, rounds = carry
    step, limit = consts

    def body(c):
        return c[0] + step, c[1] + 1

    return jax.lax.while_loop(lambda c: c[0] <= limit, body, (x, rounds))


def _reference(active, carry, consts):
    x, rounds = jax.vmap(_stage, in_axes=((0, 0), (0, None)))(carry, consts)
    return (jnp.where(active, x, carry[0]), jnp.where(active, rounds, carry[1]))


def _inputs(seed, b):
    rng = np.random.default_rng(seed)
    active = rng.random(b) < 0.4
    x = rng.uniform(-5, 5, b).astype(np.float32)
    rounds = rng.integers(0, 3, b).astype(np.int32)
    step = rng.uniform(0.5, 3.0, b).astype(np.float32)
    return active, (x, rounds), (step, np.float32(20.0))


@pytest.mark.parametrize(("b", "group"), [(16, 1), (16, 3), (16, 16), (13, 4), (5, 8)])
def test_batched_matches_the_per_lane_semantics(b, group):
    active, carry, consts = _inputs(b * 10 + group, b)
    f = compact.on_active(_stage, group)
    got = jax.jit(jax.vmap(f, in_axes=(0, (0, 0), (0, None))))(active, carry, consts)
    want = _reference(active, carry, consts)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(np.asarray(g), np.asarray(w))
    assert np.asarray(active).any() and not np.asarray(active).all()
    # Unbatched: a cond, the same per lane.
    one = jax.jit(f)
    for i in range(b):
        x, r = one(active[i], (carry[0][i], carry[1][i]), (consts[0][i], consts[1]))
        assert float(x) == float(got[0][i]) and int(r) == int(got[1][i])


def test_unbatched_active_and_carry_leaves_are_broadcast():
    _, carry, consts = _inputs(1, 8)
    f = compact.on_active(_stage, 3)
    # ``active`` shared by all lanes, ``rounds`` unbatched: both broadcast to the batch.
    got = jax.jit(jax.vmap(f, in_axes=(None, (0, None), (0, None))))(
        jnp.asarray(True), (carry[0], jnp.int32(7)), consts)
    want = _reference(np.ones(8, bool), (carry[0], np.full(8, 7, np.int32)), consts)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(np.asarray(g), np.asarray(w))


def test_only_the_active_lanes_run_in_groups():
    """``fn`` sees ceil(active / group) groups of ``group`` lanes, and nothing when no lane is
    active (the lanes it sees are counted with a host callback)."""
    seen = collections.Counter()

    def counted(carry, consts):
        jax.debug.callback(lambda x: seen.update(lane=np.size(x)), carry[0])
        return _stage(carry, consts)

    f = jax.jit(jax.vmap(compact.on_active(counted, 4), in_axes=(0, (0, 0), (0, None))))
    _, carry, consts = _inputs(2, 16)
    for n_active, groups in ((0, 0), (1, 1), (5, 2), (8, 2), (16, 4)):
        seen.clear()
        active = np.arange(16) < n_active
        jax.block_until_ready(f(np.random.default_rng(n_active).permutation(active), carry,
                                consts))
        assert seen["lane"] == 4 * groups, (n_active, seen)


def test_inside_a_vmapped_loop():
    """As in an episode: the stage runs in every tick of a vmapped while loop whose lanes
    stop at different ticks; the loop's result equals the per-lane reference loop."""
    active, carry, consts = _inputs(3, 12)
    f = compact.on_active(_stage, 5)
    ticks = jnp.asarray(np.random.default_rng(3).integers(1, 6, 12), jnp.int32)

    def episode(on, x, rounds, step, n, stage):
        def body(c):
            i, x, r = c
            x, r = stage(on ^ (i % 2 == 1), (x - 30.0, r), (step, consts[1]))
            return i + 1, x, r
        return jax.lax.while_loop(lambda c: c[0] < n, body, (jnp.int32(0), x, rounds))[1:]

    def plain(on, carry, consts):
        return jax.lax.cond(on, _stage, lambda c, _: c, carry, consts)

    run = jax.jit(jax.vmap(episode, in_axes=(0, 0, 0, 0, 0, None)), static_argnums=5)
    got = run(active, *carry, consts[0], ticks, f)
    want = run(active, *carry, consts[0], ticks, plain)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(np.asarray(g), np.asarray(w))


def test_group_must_be_positive():
    with pytest.raises(ValueError, match="group"):
        compact.on_active(_stage, 0)


# ``while_lanes`` and ``when``: the loop and the branch of a lane, batched without selecting
# the carry. The test body writes one row of a table by index per iteration (as an RRT adds
# a node), masked by ``live`` as the contract asks.

N_ROWS = 32


def _cond(c, consts):
    table, count, x = c
    step, limit = consts
    return (x <= limit) & (count < N_ROWS)


def _body(c, consts, live):
    table, count, x = c
    step, _ = consts
    at = jnp.where(live, count, N_ROWS)  # out of range: dropped
    table = table.at[at].set(x, mode="drop")
    return table, count + live.astype(jnp.int32), x + jnp.where(live, step, 0.0)


def _plain_loop(c, consts):
    return jax.lax.while_loop(lambda c: _cond(c, consts),
                              lambda c: _body(c, consts, jnp.ones((), bool)), c)


def _loop_inputs(seed, b):
    rng = np.random.default_rng(seed)
    table = jnp.zeros((b, N_ROWS), jnp.float32)
    count = jnp.asarray(rng.integers(0, 4, b), jnp.int32)
    x = jnp.asarray(rng.uniform(-5, 5, b), jnp.float32)
    step = jnp.asarray(rng.uniform(0.3, 3.0, b), jnp.float32)
    return (table, count, x), (step, jnp.float32(20.0))


def test_while_lanes_equals_each_lanes_own_loop():
    carry, consts = _loop_inputs(4, 12)
    loop = jax.jit(jax.vmap(partial(compact.while_lanes, _cond, _body),
                            in_axes=((0, 0, 0), (0, None))))
    got = loop(carry, consts)
    want = jax.jit(jax.vmap(_plain_loop, in_axes=((0, 0, 0), (0, None))))(carry, consts)
    one = jax.jit(partial(compact.while_lanes, _cond, _body))
    counts = set()
    for i in range(12):
        row = one(jax.tree.map(lambda a, i=i: a[i], carry), (consts[0][i], consts[1]))
        for g, w, r in zip(got, want, row, strict=True):
            np.testing.assert_array_equal(np.asarray(g[i]), np.asarray(w[i]))
            np.testing.assert_array_equal(np.asarray(r), np.asarray(w[i]))
        counts.add(int(got[1][i]))
    assert len(counts) > 3  # the lanes ran different numbers of iterations


def test_while_lanes_never_selects_the_carry():
    """The batched loop's condition is one scalar for the batch. (A vmapped while_loop with a
    batched condition, a ``bool[B]``, is lowered with a select of every carry leaf in every
    iteration.)"""
    carry, consts = _loop_inputs(5, 8)

    def predicate_shapes(f):
        jaxpr = jax.make_jaxpr(f)(carry, consts)
        found = []

        def walk(j):
            for e in j.eqns:
                if e.primitive.name == "while":
                    found.append(e.params["cond_jaxpr"].jaxpr.outvars[0].aval.shape)
                for sub in jax_core.jaxprs_in_params(e.params):
                    walk(sub)

        walk(jaxpr.jaxpr)
        return found

    axes = ((0, 0, 0), (0, None))
    assert predicate_shapes(jax.vmap(_plain_loop, in_axes=axes)) == [(8,)]  # the reference
    assert predicate_shapes(jax.vmap(partial(compact.while_lanes, _cond, _body),
                                     in_axes=axes)) == [()]


def _put(c, consts, do):
    table, count = c
    (value,) = consts
    at = jnp.where(do, count, N_ROWS)
    return table.at[at].set(value, mode="drop"), count + do.astype(jnp.int32)


def test_when_equals_a_cond_per_lane():
    rng = np.random.default_rng(6)
    b = 10
    pred = jnp.asarray(rng.random(b) < 0.5)
    carry = (jnp.zeros((b, N_ROWS), jnp.float32), jnp.asarray(rng.integers(0, 9, b), jnp.int32))
    consts = (jnp.asarray(rng.uniform(1, 2, b), jnp.float32),)
    got = jax.jit(jax.vmap(lambda p, c, k: compact.when(p, _put, c, k)))(pred, carry, consts)
    for i in range(b):
        c_i = jax.tree.map(lambda a, i=i: a[i], carry)
        k_i = (consts[0][i],)
        want = jax.lax.cond(pred[i], lambda c, k: _put(c, k, jnp.ones((), bool)),
                            lambda c, _: c, c_i, k_i)
        one = jax.jit(lambda p, c, k: compact.when(p, _put, c, k))(pred[i], c_i, k_i)
        for g, w, o in zip(got, want, one, strict=True):
            np.testing.assert_array_equal(np.asarray(g[i]), np.asarray(w))
            np.testing.assert_array_equal(np.asarray(o), np.asarray(w))
    assert np.asarray(pred).any() and not np.asarray(pred).all()


# ``by_size``: a function written for a static working size, at the smallest size that holds
# the data (a lane's own under one trial, the largest lane's under vmap).


def _prefix_min(carry, consts, s):
    """The smallest of the first ``count`` values, read from a prefix of length ``s``."""
    x, count = carry
    (offset,) = consts
    head = x[:s]
    live = jnp.arange(s) < count
    return jnp.min(jnp.where(live, head + offset, jnp.inf)), count


@pytest.mark.parametrize("sizes", [(4, 16, 64), (64,), (8, 64)])
def test_by_size_gives_each_lane_its_own_result(sizes):
    rng = np.random.default_rng(len(sizes))
    x = rng.normal(size=(9, 64)).astype(np.float32)
    count = np.array([1, 3, 4, 5, 16, 2, 64, 7, 30], np.int32)
    offset = np.float32(0.5)
    f = partial(compact.by_size, sizes=sizes, fn=_prefix_min)
    got = jax.jit(jax.vmap(lambda c, k, n: f(n, carry=(c, k), consts=(offset,))))(x, count,
                                                                                 count)
    for i in range(len(x)):
        want = np.min(x[i, :count[i]]) + offset
        one = jax.jit(lambda c, k, n: f(n, carry=(c, k), consts=(offset,)))(x[i], count[i],
                                                                          count[i])
        assert float(got[0][i]) == float(one[0]) == float(want)
    # Small batches only of small lanes run the small branch: the results are the same.
    small = jax.jit(jax.vmap(lambda c, k, n: f(n, carry=(c, k), consts=(offset,))))(
        x[:4], count[:4], count[:4])
    np.testing.assert_array_equal(np.asarray(small[0]), np.asarray(got[0][:4]))


def _which(carry, consts, s):
    return jnp.full((), s, jnp.int32)


def test_by_size_runs_the_largest_lanes_class_under_vmap():
    sizes = (4, 16, 64)
    f = jax.jit(jax.vmap(lambda n: compact.by_size(n, sizes, _which, jnp.zeros(()), ())))
    np.testing.assert_array_equal(np.asarray(f(jnp.array([1, 2, 3], jnp.int32))), [4] * 3)
    np.testing.assert_array_equal(np.asarray(f(jnp.array([1, 9, 3], jnp.int32))), [16] * 3)
    np.testing.assert_array_equal(np.asarray(f(jnp.array([1, 99, 3], jnp.int32))), [64] * 3)
    one = jax.jit(lambda n: compact.by_size(n, sizes, _which, jnp.zeros(()), ()))
    assert [int(one(jnp.int32(n))) for n in (0, 4, 5, 16, 17, 64, 65)] == \
        [4, 4, 16, 16, 64, 64, 64]
    # vmap of vmap: the inner vmap takes its rows' largest class; the outer axis is batched
    # as JAX batches any switch (every branch, then a select): still each lane's own result.
    ff = jax.jit(jax.vmap(jax.vmap(lambda n: compact.by_size(n, sizes, _which, jnp.zeros(()),
                                                             ()))))
    np.testing.assert_array_equal(np.asarray(ff(jnp.array([[1, 2], [3, 20]], jnp.int32))),
                                  [[4, 4], [64, 64]])
    # Under one vmap: a switch on one scalar index (the batch's class), no select.
    jaxpr = str(jax.make_jaxpr(jax.vmap(lambda n: compact.by_size(n, sizes, _which,
                                                                  jnp.zeros(()), ())))(
        jnp.array([1, 2], jnp.int32)))
    assert jaxpr.count("cond[") == 1 and "select_n" not in jaxpr
    assert "reduce_max" in jaxpr


@pytest.mark.parametrize("sizes", [(), (4, 4), (8, 4), (0, 4)])
def test_by_size_refuses_bad_sizes(sizes):
    with pytest.raises(ValueError, match="by_size"):
        compact.by_size(jnp.int32(1), sizes, _which, jnp.zeros(()), ())


@pytest.mark.parametrize("group", [1, 3, 4, 9, 20])
def test_by_size_in_groups_gives_each_lane_its_own_result(group):
    rng = np.random.default_rng(group)
    x = rng.normal(size=(9, 64)).astype(np.float32)
    count = np.array([1, 3, 4, 5, 16, 2, 64, 7, 30], np.int32)
    offset = np.float32(-1.0)
    f = jax.jit(jax.vmap(lambda c, k, n: compact.by_size(n, (4, 16, 64), _prefix_min, (c, k),
                                                         (offset,), group=group)))
    got, back = f(x, count, count)
    np.testing.assert_array_equal(np.asarray(back), count)
    want = [np.min(x[i, :count[i]]) + offset for i in range(len(x))]
    np.testing.assert_array_equal(np.asarray(got), np.asarray(want, np.float32))


def test_by_size_groups_take_their_own_class():
    # Sorted by size, groups of 2: (1, 2) -> 4, (3, 9) -> 16, (99) with (9) -> 64 for the
    # overlapping last group (its first lane written by the group before).
    f = jax.jit(jax.vmap(lambda n: compact.by_size(n, (4, 16, 64), _which, jnp.zeros(()), (),
                                                   group=2)))
    np.testing.assert_array_equal(np.asarray(f(jnp.array([9, 1, 99, 3, 2], jnp.int32))),
                                  [16, 4, 64, 16, 4])


def test_per_trial_runs_alone_for_one_trial_and_batched_under_vmap():
    # Two bodies told apart by their results: one trial gets alone's, every vmapped lane
    # batched's (also under two vmaps and with an unbatched argument).
    f = compact.per_trial(lambda x, y: x + y, lambda x, y: x * y)
    x, y = jnp.arange(4.0), jnp.float32(3.0)
    assert float(jax.jit(f)(x[1], y)) == 4.0
    np.testing.assert_array_equal(np.asarray(jax.jit(jax.vmap(f, in_axes=(0, None)))(x, y)),
                                  np.asarray(x * 3.0))
    xx = jnp.arange(6.0).reshape(2, 3)
    got = jax.jit(jax.vmap(jax.vmap(f, in_axes=(0, None)), in_axes=(0, None)))(xx, y)
    np.testing.assert_array_equal(np.asarray(got), np.asarray(xx * 3.0))
    yy = jnp.arange(4.0) + 1
    np.testing.assert_array_equal(np.asarray(jax.vmap(f)(x, yy)), np.asarray(x * yy))


def test_per_trial_is_differentiable_through_alone():
    # Reverse and forward mode take alone's derivatives, one trial and vmapped (a bare
    # custom_vmap function has no reverse mode; with loop kernels on, path.advance is a
    # per_trial function and tests differentiate through it).
    f = compact.per_trial(lambda x, y: x * x * y, lambda x, y: x * x * y + 0.0)
    assert float(jax.grad(f)(jnp.float32(3.0), jnp.float32(2.0))) == 12.0
    x = jnp.arange(4.0)
    g = jax.jit(jax.vmap(jax.grad(f), in_axes=(0, None)))(x, jnp.float32(2.0))
    np.testing.assert_array_equal(np.asarray(g), np.asarray(4.0 * x))
    _, t = jax.jvp(f, (jnp.float32(1.0), jnp.float32(5.0)), (jnp.float32(1.0), jnp.float32(0.0)))
    assert float(t) == 10.0
