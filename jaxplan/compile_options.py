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

**Loop kernels** (:func:`enable_loop_kernels`; ``JAXPLAN_LOOP_KERNELS=1`` turns them on when
``jaxplan`` is imported): XLA:CPU's ``xla_cpu_small_while_loop_byte_threshold`` backend
option compiles a ``while`` loop whose body it can emit as one kernel (no scatter, sort or
library call inside) into a single function, instead of dispatching each of its operations as
a separate thunk on every iteration. An episode's tick is mostly small operations, so its
loops (and, where the whole tick qualifies, the episode's own loop) run as compiled code, and
the planners' row writes take a form that qualifies (:func:`for_loop_kernels`). Off by
default because the kernels take longer to compile (README gives the figures). Inside one
kernel LLVM may fuse a product and a sum that XLA's default code rounds apart, so the
computations where that changed a record are kept out of loop kernels
(:func:`outside_loop_kernels`): RRT-EP/N's clearance and a vmapped ``path.advance``; with
them the records are those of XLA's default code (``scripts/records_check.py``).
``scripts/bench.py engine`` and ``floors`` measure what it gains against an older checkout.
A process-wide XLA flag, so it is set through ``XLA_FLAGS`` before JAX starts its backend.
"""

from __future__ import annotations

import os
import re
import sys

CPU_OPTIONS = {"xla_cpu_enable_fast_min_max": True, "xla_cpu_prefer_vector_width": 512}


def cpu(backend: str | None = None) -> dict:
    """:data:`CPU_OPTIONS` when ``backend`` (default: JAX's default backend) is the CPU, else
    no options."""
    import jax

    return dict(CPU_OPTIONS) if (backend or jax.default_backend()) == "cpu" else {}


def enable_cache() -> None:
    """JAX's persistent compilation cache, where every jaxplan command keeps it
    (``$JAXPLAN_CACHE_DIR``, default ``~/.cache/jaxplan/xla``): a second run skips compiling.
    The one home of the cache setup (the CLI, ``tune-vicinity`` and the scripts call it)."""
    import jax

    path = os.environ.get("JAXPLAN_CACHE_DIR",
                          os.path.join(os.path.expanduser("~"), ".cache", "jaxplan", "xla"))
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


LOOP_KERNEL_OPTION = "xla_cpu_small_while_loop_byte_threshold"
LOOP_KERNEL_BYTES = 1_000_000_000  # every loop XLA can emit as one kernel, whatever its size
OPT_IN = "JAXPLAN_LOOP_KERNELS"  # "1": import jaxplan turns loop kernels on


_FLAGS_BEFORE: str | None = None  # XLA_FLAGS before enable_loop_kernels added the option


def environ_before() -> dict:
    """``os.environ`` as it was before :func:`enable_loop_kernels` changed ``XLA_FLAGS``: for
    subprocesses that must choose for themselves (an older checkout run as a baseline)."""
    env = dict(os.environ)
    if f"{LOOP_KERNEL_OPTION}={LOOP_KERNEL_BYTES}" in env.get("XLA_FLAGS", ""):
        env.pop("XLA_FLAGS")
        if _FLAGS_BEFORE is not None:
            env["XLA_FLAGS"] = _FLAGS_BEFORE
    return env


def _backend_started() -> bool:
    bridge = sys.modules.get("jax._src.xla_bridge")
    started = getattr(bridge, "backends_are_initialized", None)
    return bool(started and started())


def enable_loop_kernels() -> bool:
    """Compile loops as single kernels where XLA:CPU can (see the module's docstring): adds
    ``--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=...`` to
    ``XLA_FLAGS``. Returns whether the option is in effect for this process.

    A no-op when ``XLA_FLAGS`` already sets backend options (the user's choice stands) and
    when JAX's backend has already started (XLA reads its flags once). ``import jaxplan``
    calls it when ``$JAXPLAN_LOOP_KERNELS`` is ``1``; it does not import JAX."""
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_backend_extra_options" in flags or _backend_started():
        return loop_kernels_on()
    global _FLAGS_BEFORE
    _FLAGS_BEFORE = os.environ.get("XLA_FLAGS")
    os.environ["XLA_FLAGS"] = " ".join(
        filter(None, [flags, f"--xla_backend_extra_options={LOOP_KERNEL_OPTION}="
                             f"{LOOP_KERNEL_BYTES}"]))
    return True


def for_loop_kernels(kernel_form, thunk_form):
    """``kernel_form`` when loop kernels are on (:func:`loop_kernels_on`, read at trace time),
    else ``thunk_form``: two bodies with the same results, one written so a loop around it can
    be one kernel (one-row writes, no scatter or sort), one for XLA's default (scatters, one
    thunk where the one-row writes would be a loop of them)."""
    return kernel_form if loop_kernels_on() else thunk_form


def loop_kernels_on() -> bool:
    """Whether ``XLA_FLAGS`` asks for loop kernels (for provenance: set after JAX's backend
    started, it takes effect in the next process only)."""
    m = re.search(LOOP_KERNEL_OPTION + r"=(\d+)", os.environ.get("XLA_FLAGS", ""))
    return bool(m) and int(m.group(1)) >= LOOP_KERNEL_BYTES


def outside_loop_kernels(x):
    """``x (S,)`` unchanged, through a sort XLA:CPU cannot put in a loop kernel: the loops
    around it keep XLA's default, one thunk per operation. For arithmetic whose rounding
    depends on where XLA fuses products and sums into fused multiply-adds (RRT-EP/N's
    clearance, :func:`jaxplan.validity.segments_gap`), so its records stay those of programs
    compiled without loop kernels."""
    import jax.numpy as jnp

    first = jnp.sort(jnp.stack([x[0], x[0]]))[0]  # the same value (a sort of two copies)
    return x.at[0].set(first)
