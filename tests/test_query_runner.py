"""jaxplan.query.runner: a batch split over worker threads gives every query the result it has
in one program (any worker count, padded last chunk, with or without the CPU compiler
options), in query order; bad arguments are refused."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplan import compile_options, query, validity
from jaxplan.query import runner as query_runner
from jaxplan.trees import connect, rrt

# Greedy shortcutting: the runner does not depend on it, and it compiles faster (the default,
# shortcut.converge, is tested through the query drivers in tests/test_query.py).
CFG = query.QueryConfig(algorithm="connect", connect=connect.ConnectConfig(capacity=128),
                        max_checks=768, shorten="greedy")
CFG_P = query.QueryConfig(algorithm="paper", rrt=rrt.RRTConfig(capacity=256, path_capacity=128),
                          max_checks=768, shorten="greedy")
Q, LANES = 22, 4
BOUNDS = np.array([200.0, 150.0], np.float32)
BOXES = np.array([[40, 0, 55, 110], [95, 40, 110, 150], [145, 0, 160, 100]], np.float32)


def _view():
    return validity.make_view(jnp.asarray(BOXES), jnp.ones(len(BOXES), bool),
                              jnp.asarray(BOUNDS))


def _ends(q=Q):
    rng = np.random.default_rng(0)  # starts left of the walls, goals right of them
    s = np.stack([rng.uniform(5, 35, q), rng.uniform(5, 145, q)], -1).astype(np.float32)
    g = np.stack([rng.uniform(165, 195, q), rng.uniform(5, 145, q)], -1).astype(np.float32)
    return s, g


@functools.cache
def _reference(cfg):
    s, g = _ends()
    fn = jax.jit(query.solve_stream, static_argnames=("cfg", "lanes"))
    return jax.tree_util.tree_map(np.asarray, fn(s, g, _view(), jax.random.key(7), cfg,
                                                 lanes=LANES))


def _assert_equal(a, b):
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


@pytest.mark.parametrize("workers", [1, 2, 3])
def test_chunks_on_threads_equal_one_program(workers):
    s, g = _ends()
    run = query_runner.QueryRunner(CFG, _view(), Q, lanes=LANES, workers=workers)
    assert run.workers == workers and run.chunk == -(-Q // workers)  # 3: a padded last chunk
    out = run(s, g, _view(), jax.random.key(7))
    ref = _reference(CFG)
    _assert_equal(out, ref)
    assert out.success.shape == (Q,)
    assert ref.success.sum() > 0 and len(set(ref.counters.nn.tolist())) > 1  # not vacuous
    if workers == 3:  # another batch size with the same program, and another key
        out5 = run(s[:5], g[:5], _view(), jax.random.key(7))
        _assert_equal(out5, jax.tree_util.tree_map(lambda x: x[:5], ref))
        other = run(s, g, _view(), jax.random.key(8))
        assert not np.array_equal(other.counters.nn, ref.counters.nn)


def test_compiler_options_leave_results_equal():
    s, g = _ends()
    plain = query_runner.QueryRunner(CFG, _view(), Q, lanes=LANES, workers=2,
                                     compiler_options={})
    fast = query_runner.QueryRunner(CFG, _view(), Q, lanes=LANES, workers=2,
                                    compiler_options=compile_options.CPU_OPTIONS)
    _assert_equal(fast(s, g, _view(), jax.random.key(7)), plain(s, g, _view(), jax.random.key(7)))


def test_small_chunks_run_the_batch_loop():
    s, g = _ends()
    run = query_runner.QueryRunner(CFG_P, _view(), Q, lanes=16, workers=2)  # chunk 11 <= 16
    assert not run.streamed
    _assert_equal(run(s, g, _view(), jax.random.key(7)), _reference(CFG_P))


def test_bad_arguments_are_refused():
    view = _view()
    for kw, msg in ((dict(queries=0), "queries"), (dict(queries=4, lanes=0), "lanes"),
                    (dict(queries=4, workers=0), "workers")):
        with pytest.raises(ValueError, match=msg):
            query_runner.QueryRunner(CFG, view, **kw)
    run = query_runner.QueryRunner(CFG, view, 4, workers=1)
    assert run.lanes == query_runner.LANES and not run.streamed  # the default for connect
    with pytest.raises(ValueError, match="starts and goals"):
        run(np.zeros((4, 3)), np.zeros((4, 3)), view, jax.random.key(0))
    with pytest.raises(ValueError, match="no queries"):
        run(np.zeros((0, 2)), np.zeros((0, 2)), view, jax.random.key(0))
