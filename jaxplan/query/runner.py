"""Large batches of one-shot queries on every core: contiguous chunks on worker threads.

One compiled program of :mod:`jaxplan.query` (``solve_stream`` with ``lanes`` refilled lanes,
or ``solve_batch`` for chunks of at most ``lanes`` queries) runs each chunk; the chunks run on
``workers`` threads (XLA releases the GIL while a program runs). Chunk ``j`` holds queries
``j * chunk ..`` and passes that offset as the program's traced ``first``, so query ``i``
still uses ``fold_in(key, i)``: its result does not depend on the worker count or the
chunking (``tests/test_query_runner.py``). The last chunk is padded with copies of its last
query; their results are dropped.

Why threads: one such program on this project's 2-core CPU keeps both cores busy (XLA's
thread pool) but does about one core's work. Measured on office (RRT-Connect, 64 lanes,
batch 1024, default compile): 1031 / 941 plans/s as it is (CPU seconds / wall seconds 1.96),
1246 / 1233 pinned to one core (``taskset -c 0``; 1.00), and 1967 / 1785 as two programs of
512 queries on two threads (map 800: 445 / 439 against 843 / 820). The chunk program is
compiled with :func:`jaxplan.compile_options.cpu` (same results, 1.16-1.24x plans/s).
``scripts/bench_rrt.py`` measures it all against OMPL in one process and on every core.
"""

from __future__ import annotations

import functools

import chex
import jax
import jax.numpy as jnp
import numpy as np

from jaxplan import compile_options
from jaxplan.query import solve as query
from jaxplan.runtime.threads import default_workers, map_threads
from jaxplan.validity import View

# Lanes per chunk program (RRT-Connect). Batch 1024, two threads, compile_options.cpu(),
# three rounds in one process (plans/s): office 2396 / 2440 / 2729 at 64 lanes, 2885 / 2808 /
# 3206 at 48, 2772 / 2762 / 2859 at 32, 2690 / 2716 / 3469 at 24; map 800 1233 / 1233 / 1247 at 64,
# 1280 / 1354 / 1289 at 48; office at batch 4096: 2938 / 3465 / 3181 at 64, 3517 / 3378 / 3144
# at 48. The paper's RRT (``algorithm="paper"``) does better with fewer: office 724 / 726 /
# 778 at 32 lanes, 539 / 547 / 563 at 64, 288 / 268 / 279 at 256; map 800 555 / 568 / 598 at
# 32, 232 / 209 / 211 at 256 (:data:`LANES_PAPER`).
LANES = 48
LANES_PAPER = 32


class QueryRunner:
    """A compiled chunk program and the threads that run it (one view shape, one ``cfg``).

    ``queries`` sets the chunk: ``ceil(queries / workers)`` (so a batch of that size keeps
    every worker busy once); any batch size can be run afterwards with the same program.
    ``lanes`` defaults to :data:`LANES` for RRT-Connect, :data:`LANES_PAPER` for the paper's
    RRT. ``compiler_options`` (XLA debug options; default
    :func:`jaxplan.compile_options.cpu`: faster on CPU, same results) go to the chunk
    program's compile.
    """

    def __init__(self, cfg: query.QueryConfig, view: View, queries: int, *,
                 lanes: int | None = None, workers: int | None = None,
                 compiler_options: dict | None = None):
        if queries < 1:
            raise ValueError(f"queries must be >= 1, got {queries}")
        if lanes is None:
            lanes = LANES if cfg.algorithm == "connect" else LANES_PAPER
        if lanes < 1:
            raise ValueError(f"lanes must be >= 1, got {lanes}")
        if workers is not None and workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.cfg, self.lanes = cfg, lanes
        self.workers = min(workers or default_workers(), queries)
        self.chunk = -(-queries // self.workers)
        self.streamed = self.chunk > lanes  # refilled lanes: a chunk pays for its mean query
        fn = functools.partial(query.solve_stream, lanes=lanes) if self.streamed else \
            query.solve_batch
        dtype = view.bounds.dtype
        ends = jax.ShapeDtypeStruct((self.chunk, 2), dtype)
        if compiler_options is None:
            compiler_options = compile_options.cpu()
        self._program = jax.jit(fn, static_argnames="cfg").lower(
            ends, ends, view, jax.random.key(0), cfg=cfg, first=jnp.int32(0)).compile(
                compiler_options)

    def _chunk(self, starts: np.ndarray, goals: np.ndarray, view: View, key: chex.Array,
               lo: int) -> query.QueryResult:
        n = min(self.chunk, len(starts) - lo)
        rows = np.minimum(np.arange(lo, lo + self.chunk), lo + n - 1)  # pad: repeat the last
        out = self._program(starts[rows], goals[rows], view, key, first=jnp.int32(lo))
        return jax.tree_util.tree_map(lambda x: np.asarray(x)[:n], out)

    def __call__(self, starts: chex.Array, goals: chex.Array, view: View, key: chex.Array
                 ) -> query.QueryResult:
        """``query.solve`` over ``starts, goals (Q, 2)``, query ``i`` with ``fold_in(key, i)``;
        NumPy arrays with a leading axis ``Q``, in query order."""
        dtype = np.dtype(view.bounds.dtype)
        starts, goals = np.asarray(starts, dtype), np.asarray(goals, dtype)
        if starts.ndim != 2 or starts.shape[1] != 2 or goals.shape != starts.shape:
            raise ValueError(f"starts and goals must both be (Q, 2), got {starts.shape} and "
                             f"{goals.shape}")
        if len(starts) == 0:
            raise ValueError("no queries")
        los = range(0, len(starts), self.chunk)
        parts: list = [None] * len(los)

        def chunk(j):  # XLA releases the GIL while it runs
            parts[j] = self._chunk(starts, goals, view, key, los[j])

        map_threads(chunk, len(los), self.workers)
        return jax.tree_util.tree_map(lambda *x: np.concatenate(x), *parts)

