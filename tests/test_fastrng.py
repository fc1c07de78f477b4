"""jaxplan.fastrng gives jax.random's threefry draws bit for bit (the planners' records and
the query results rely on it), and falls back to jax.random where it does not apply."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplan import fastrng

KEYS = jax.vmap(lambda i: jax.random.fold_in(jax.random.key(11), i))(jnp.arange(64))


def _same(a, b):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_fold_in_and_split_equal_jax_random():
    data = lambda k: jax.random.key_data(k)  # noqa: E731
    for i in (0, 1, 7, 2 ** 31 - 1, 2 ** 32 - 1):
        got = jax.jit(jax.vmap(lambda k, i=i: data(fastrng.fold_in(k, i))))(KEYS)
        want = jax.jit(jax.vmap(lambda k, i=i: data(jax.random.fold_in(k, i))))(KEYS)
        _same(got, want)
    i = jnp.arange(64) * 7919  # traced per-key data
    _same(jax.jit(jax.vmap(lambda k, i: data(fastrng.fold_in(k, i))))(KEYS, i),
          jax.jit(jax.vmap(lambda k, i: data(jax.random.fold_in(k, i))))(KEYS, i))
    for n in (1, 2, 5, 33):
        _same(jax.jit(jax.vmap(lambda k, n=n: data(fastrng.split(k, n))))(KEYS),
              jax.jit(jax.vmap(lambda k, n=n: data(jax.random.split(k, n))))(KEYS))


@pytest.mark.parametrize("shape, lo, hi", [((), 0.0, 1.0), ((2,), 0.0, 1.0),
                                           ((3, 5), -1.0, 1.0), ((7,), 2.5, 600.0)])
def test_uniform_equals_jax_random(shape, lo, hi):
    got = jax.jit(jax.vmap(lambda k: fastrng.uniform(k, shape, jnp.float32, lo, hi)))(KEYS)
    want = jax.jit(jax.vmap(lambda k: jax.random.uniform(k, shape, jnp.float32, lo, hi)))(KEYS)
    _same(got, want)
    assert got.shape == (64, *shape) and got.dtype == jnp.float32


@pytest.mark.parametrize("shape, lo, hi", [((), 0, 1), ((), 0, 7), ((), 0, 25), ((3,), -5, 9),
                                           ((4,), 0, 2 ** 31 - 1), ((2,), -2 ** 31, 2 ** 31 - 1),
                                           ((), 3, 3), ((), 5, -2)])
def test_randint_equals_jax_random(shape, lo, hi):
    got = jax.jit(jax.vmap(lambda k: fastrng.randint(k, shape, lo, hi)))(KEYS)
    want = jax.jit(jax.vmap(lambda k: jax.random.randint(k, shape, lo, hi)))(KEYS)
    _same(got, want)
    assert got.shape == (64, *shape) and got.dtype == jnp.int32


def test_randint_with_traced_bounds_equals_jax_random():
    # The replanning baselines draw a waypoint index below a traced count (1..W).
    hi = jnp.arange(64) % 9 - 1  # 0 and -1 too: then minval is returned
    got = jax.jit(jax.vmap(lambda k, h: fastrng.randint(k, (), 0, jnp.maximum(h, 1))))(KEYS, hi)
    want = jax.jit(jax.vmap(lambda k, h: jax.random.randint(k, (), 0, jnp.maximum(h, 1))))(
        KEYS, hi)
    _same(got, want)
    _same(jax.jit(jax.vmap(lambda k, h: fastrng.randint(k, (2,), 0, h)))(KEYS, hi),
          jax.jit(jax.vmap(lambda k, h: jax.random.randint(k, (2,), 0, h)))(KEYS, hi))


@pytest.mark.parametrize("shape", [(), (3,), (30,), (4, 5)])
def test_normal_equals_jax_random(shape):
    got = jax.jit(jax.vmap(lambda k: fastrng.normal(k, shape)))(KEYS)
    want = jax.jit(jax.vmap(lambda k: jax.random.normal(k, shape)))(KEYS)
    _same(got, want)
    assert got.shape == (64, *shape) and got.dtype == jnp.float32


def test_draw_rows_give_each_keys_uniform_and_normal_draws():
    """The world step's draws: three keys' uniforms and normals out of one threefry call,
    unbatched and vmapped over trials (each trial its own three keys)."""
    def rows(key):
        u0, u1, u2 = fastrng.draw_rows(jax.random.split(key, 3), 30)
        return (fastrng.uniform_of_bits(u0), fastrng.uniform_of_bits(u1, maxval=2 * jnp.pi),
                fastrng.normal_of_bits(u2))

    def direct(key):
        k0, k1, k2 = jax.random.split(key, 3)
        return (jax.random.uniform(k0, (30,)), jax.random.uniform(k1, (30,), maxval=2 * jnp.pi),
                jax.random.normal(k2, (30,)))

    for got, want in ((jax.jit(jax.vmap(rows))(KEYS), jax.jit(jax.vmap(direct))(KEYS)),
                      (jax.jit(rows)(KEYS[3]), jax.jit(direct)(KEYS[3]))):
        for a, b in zip(got, want, strict=True):
            _same(a, b)
    assert fastrng.draw_rows(KEYS[:5], 7).shape == (5, 7)


@pytest.mark.parametrize("shape", [(), (7,), (128,)])
def test_gumbel_equals_jax_random(shape):
    _same(jax.jit(jax.vmap(lambda k: fastrng.gumbel(k, shape)))(KEYS),
          jax.jit(jax.vmap(lambda k: jax.random.gumbel(k, shape)))(KEYS))


def test_categorical_equals_jax_random():
    logits = jnp.log(jnp.asarray([0.1, 0.0, 0.3, 0.05, 0.55]))  # a -inf: never drawn
    got = jax.jit(jax.vmap(lambda k: fastrng.categorical(k, logits)))(KEYS)
    _same(got, jax.jit(jax.vmap(lambda k: jax.random.categorical(k, logits)))(KEYS))
    assert set(np.asarray(got).tolist()) <= {0, 2, 3, 4} and len(set(np.asarray(got))) > 2


def test_unsupported_cases_fall_back_to_jax_random():
    k = jax.random.key(3, impl="rbg")
    _same(jax.random.key_data(fastrng.split(k, 3)), jax.random.key_data(jax.random.split(k, 3)))
    _same(fastrng.uniform(k, (4,)), jax.random.uniform(k, (4,)))
    kf = jax.random.key(3)
    with jax.enable_x64(True):
        _same(fastrng.uniform(kf, (4,), jnp.float64), jax.random.uniform(kf, (4,), jnp.float64))


def test_threefry_matches_the_published_known_answer():
    # Random123's known answers for threefry2x32_20 (Salmon et al. 2011, kat_vectors): the
    # zero counter and key, and the digits of pi (counter 243f6a88 85a308d3, key 13198a2e
    # 03707344).
    z = jnp.uint32(0)
    _same(jnp.stack(fastrng.threefry2x32(z, z, z, z)), np.array([0x6B200159, 0x99BA4EFE],
                                                                 np.uint32))
    _same(jnp.stack(fastrng.threefry2x32(jnp.uint32(0x13198A2E), jnp.uint32(0x03707344),
                                         jnp.uint32(0x243F6A88), jnp.uint32(0x85A308D3))),
          np.array([0xC4923A9C, 0x483DF7A0], np.uint32))


def test_fast_path_has_no_threefry_loop():
    # The point of the module: no loop is emitted (JAX's CPU threefry is a rolled loop).
    k = jax.random.key(0)

    def hlo(f):
        return jax.jit(f).lower(k).as_text()

    for f in (lambda k: fastrng.fold_in(k, 3), lambda k: fastrng.split(k, 4),
              lambda k: fastrng.uniform(k, (5,)), lambda k: fastrng.randint(k, (5,), 0, 9),
              lambda k: fastrng.normal(k, (5,)), lambda k: fastrng.gumbel(k, (5,))):
        assert "while" not in hlo(f)
    if jax.default_backend() == "cpu":
        assert "while" in hlo(lambda k: jax.random.uniform(k, (5,)))
