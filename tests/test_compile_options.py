"""jaxplan.compile_options: the CPU options leave the collision kernels' outputs bit for bit
equal (exact touches, points, axis-aligned and signed-zero segments, zero-width boxes), and
are only given for the CPU backend."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplan import collision, compile_options


def _problem(n_seg=3000, n_box=70, seed=0):
    """Integer-grid segments and boxes (many exact touches), with degenerate cases mixed in."""
    rng = np.random.default_rng(seed)
    p0 = rng.integers(-2, 22, (n_seg, 2)).astype(np.float32)
    p1 = rng.integers(-2, 22, (n_seg, 2)).astype(np.float32)
    p1[::7] = p0[::7]  # points
    p1[1::7, 0] = p0[1::7, 0]  # vertical
    p1[2::7, 1] = p0[2::7, 1]  # horizontal
    p0[3::11] *= -0.0  # signed zeros
    lo = rng.integers(0, 18, (n_box, 2)).astype(np.float32)
    size = rng.integers(0, 5, (n_box, 2)).astype(np.float32)  # some zero-width boxes
    boxes = np.concatenate([lo, lo + size], 1)
    mask = rng.random(n_box) < 0.9
    return jnp.asarray(p0), jnp.asarray(p1), jnp.asarray(boxes), jnp.asarray(mask)


@pytest.mark.parametrize("kernel", ["segments_hit_any", "segments_first_contact",
                                    "segments_hit_matrix"])
def test_cpu_options_leave_the_kernels_outputs_equal(kernel):
    fn = getattr(collision, kernel)
    args = _problem()
    low = jax.jit(fn).lower(*args)
    plain = low.compile()(*args)
    fast = low.compile(compile_options.CPU_OPTIONS)(*args)
    for a, b in zip(jax.tree_util.tree_leaves(plain), jax.tree_util.tree_leaves(fast),
                    strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    hits = np.asarray(jax.tree_util.tree_leaves(plain)[0])
    assert 0 < np.mean(hits != 0) < 1  # both outcomes occur: the comparison is not vacuous


def test_options_only_for_the_cpu():
    assert compile_options.cpu("cpu") == compile_options.CPU_OPTIONS
    assert compile_options.cpu("gpu") == {} and compile_options.cpu("tpu") == {}
    got = compile_options.cpu("cpu")
    got["xla_cpu_prefer_vector_width"] = 1  # a copy: the module's dict is unchanged
    assert compile_options.CPU_OPTIONS["xla_cpu_prefer_vector_width"] == 512
