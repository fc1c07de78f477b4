"""XLA:CPU compiler options that speed up jaxplan's vectorised programs, results unchanged.

Pass them to a compile at your boundary::

    f = jax.jit(collision.segments_hit_any, compiler_options=compile_options.cpu())
    # or: jax.jit(fn).lower(*args).compile(compile_options.cpu())

* ``xla_cpu_enable_fast_min_max``: min / max without NaN handling. jaxplan's kernels see no
  NaN (a NaN coordinate is invalid input, and with it the flags may differ);
* ``xla_cpu_prefer_vector_width=512``: 512-bit vectors where the CPU has AVX-512 (XLA's
  default is 256; LLVM keeps to the widest legal width on CPUs without it).

Both leave every output bit for bit equal on jaxplan's programs (``tests/test_query_runner.py``,
``tests/test_compile_options.py``; trial records of all five planners on three scenarios too,
by hand). Measured on this project's Xeon (AVX-512), the default compile and this one
alternating in one process:

* ``collision.segments_hit_any`` (best of 5; ``scripts/bench.py collision`` reports both
  compiles in every run): 100k x 64
  2.79 / 2.42 -> 4.39 / 4.63 G tests/s, 4096 x 64 1.56 / 1.55 -> 2.01 / 2.03 G, 4096 x 1500
  3.32 / 3.15 -> 4.20 / 4.14 G;
* RRT-Connect queries (one stream program, 64 lanes, batch 1024): office 950 / 964 -> 1174 /
  1147 plans/s, map 800 471 / 470 -> 555 / 545 (each option alone 1.07-1.15x);
* whole episodes one at a time: no gain (multistage 0.0625 / 0.0583 / 0.0667 -> 0.0642 /
  0.0607 / 0.0761 s per episode), so :mod:`jaxplan.experiment` does not use them.
"""

from __future__ import annotations

import jax

CPU_OPTIONS = {"xla_cpu_enable_fast_min_max": True, "xla_cpu_prefer_vector_width": 512}


def cpu(backend: str | None = None) -> dict:
    """:data:`CPU_OPTIONS` when ``backend`` (default: JAX's default backend) is the CPU, else
    no options."""
    return dict(CPU_OPTIONS) if (backend or jax.default_backend()) == "cpu" else {}


def enable_cache() -> None:
    """JAX's persistent compilation cache, where every jaxplan command keeps it
    (``$JAXPLAN_CACHE_DIR``, default ``~/.cache/jaxplan/xla``): a second run skips compiling.
    The one home of the cache setup (the CLI, ``tune-vicinity`` and the scripts call it)."""
    import os

    path = os.environ.get("JAXPLAN_CACHE_DIR",
                          os.path.join(os.path.expanduser("~"), ".cache", "jaxplan", "xla"))
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
