"""``jax.random``'s threefry draws, bit for bit, as straight-line code for hot loops on CPU.

JAX lowers its threefry hash to a *rolled* 5-trip loop on CPU (to keep compile times down),
so every ``fold_in``, ``split`` and ``uniform`` inside a loop body is a nested loop of its own,
whose per-trip overhead dwarfs the hash (measured in :mod:`jaxplan.trees.connect`: RRT-Connect
iterations spend a third of their time in three such loops). The functions here compute the
same values with the 20 rounds unrolled into elementwise ``uint32`` arithmetic, which XLA
fuses with its neighbours:

* :func:`fold_in` equals ``jax.random.fold_in(key, i)``;
* :func:`split` equals ``jax.random.split(key, n)``;
* :func:`uniform` equals ``jax.random.uniform(key, shape, float32, minval, maxval)``;
* :func:`randint` equals ``jax.random.randint(key, shape, minval, maxval, int32)``;
* :func:`normal` equals ``jax.random.normal(key, shape, float32)``;
* :func:`gumbel` equals ``jax.random.gumbel(key, shape, float32)`` (the default "low" mode);
* :func:`categorical` equals ``jax.random.categorical(key, logits)`` for a 1-D ``logits``;
* :func:`draw_rows` is a different trade: several keys' ``jax.random.bits`` as one (rolled)
  threefry call, converted by :func:`uniform_of_bits` and :func:`normal_of_bits` into what
  ``jax.random.uniform`` and ``normal`` return. The world step draws its three per-mover
  arrays this way: 84 -> 41 thunks per tick, multistage 1.19x per episode one at a time
  (same-process A/B, 32 calibrated office-dynamic trials, 6 rounds, records equal), compile
  time within noise (RRT-EP/N's episode program 13.5 -> 13.9 s, 4 alternating rounds).

Where it is used (same-run A/B, office-dynamic or the query benchmark, records and results
equal in every case): RRT-Connect's iteration (:mod:`jaxplan.trees.connect`, 1.07-1.15x
plans/s at 64 lanes) and the replanning baselines' growth loop (:mod:`jaxplan.planners.replan`:
DRRT-noadv 1.13x, MP-RRT-adv 1.04-1.10x per episode, one at a time).

Where it is not, although it runs faster there: the unrolled hash makes programs slower to
compile. Measured with every remaining ``jax.random`` draw of the world step, the tick's keys,
the replanning sampler, the paper's RRT and RRT-EP/N's operators switched to these functions
(records equal, same-process A/B, one trial at a time): episodes 1.05-1.38x faster, but the
RRT-EP/N episode program took 53.9 s to compile against 28.0 s (same process, machine loaded;
the world step alone: +3-4 s on every planner's program), and a cold ``jaxplan reproduce
--trials 100`` compiled for 248 s against 139 s and took 610 s against 471 s in all (two runs
an hour apart). So the draws stay ``jax.random`` wherever
the compile costs more than the run saves; :func:`randint`, :func:`normal`, :func:`gumbel` and
:func:`categorical` are here, tested, for programs that run long enough to pay for it.

They implement the default threefry scheme of the installed JAX (``jax_threefry_partitionable``
True, JAX >= 0.5), checked by ``tests/test_fastrng.py`` against ``jax.random`` itself; under
any other configuration (the flag off, another PRNG, a non-float32 dtype) they call
``jax.random``, so they are never wrong, only sometimes not faster. Keys are typed JAX keys.
"""

from __future__ import annotations

import math

import chex
import jax
import jax.numpy as jnp
import numpy as np

_ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))
_PARITY = 0x1BD11BDA


def _rotl(v: chex.Array, r: int) -> chex.Array:
    return (v << jnp.uint32(r)) | (v >> jnp.uint32(32 - r))


def threefry2x32(k1: chex.Array, k2: chex.Array, x1: chex.Array, x2: chex.Array
                 ) -> tuple[chex.Array, chex.Array]:
    """The Threefry-2x32 hash (20 rounds, Salmon et al. 2011) of the counter words
    ``(x1, x2)`` under the key words ``(k1, k2)``, elementwise over broadcast ``uint32``
    arrays: what JAX's ``threefry2x32`` primitive computes."""
    ks = (k1, k2, k1 ^ k2 ^ jnp.uint32(_PARITY))
    x1, x2 = x1 + ks[0], x2 + ks[1]
    for j in range(5):
        for r in _ROTATIONS[j % 2]:
            x1 = x1 + x2
            x2 = x1 ^ _rotl(x2, r)
        x1 = x1 + ks[(j + 1) % 3]
        x2 = x2 + ks[(j + 2) % 3] + jnp.uint32(j + 1)
    return x1, x2


def _supported(key: chex.Array) -> bool:
    return (jax.config.jax_threefry_partitionable
            and jax.random.key_impl(key) == "threefry2x32" and key.shape == ())


def _words(key: chex.Array) -> tuple[chex.Array, chex.Array]:
    d = jax.random.key_data(key)
    return d[0], d[1]


def _wrap(k1: chex.Array, k2: chex.Array) -> chex.Array:
    return jax.random.wrap_key_data(jnp.stack([k1, k2], -1), impl="threefry2x32")


def fold_in(key: chex.Array, i: chex.Array) -> chex.Array:
    """``jax.random.fold_in(key, i)`` for a scalar typed key and a 32-bit integer ``i``."""
    if not _supported(key):
        return jax.random.fold_in(key, i)
    k1, k2 = _words(key)
    return _wrap(*threefry2x32(k1, k2, jnp.uint32(0), jnp.asarray(i, dtype=jnp.uint32)))


def _counters(n: int) -> chex.Array:
    if n >= 2 ** 32:
        raise ValueError(f"at most 2^32 - 1 draws per call, got {n}")
    return jnp.arange(n, dtype=jnp.uint32)


def split(key: chex.Array, num: int = 2) -> chex.Array:
    """``jax.random.split(key, num)``: ``(num,)`` typed keys."""
    if not _supported(key):
        return jax.random.split(key, num)
    k1, k2 = _words(key)
    return _wrap(*threefry2x32(k1, k2, jnp.uint32(0), _counters(num)))


def uniform(key: chex.Array, shape: tuple[int, ...] = (), dtype=jnp.float32,
            minval: float | chex.Array = 0.0, maxval: float | chex.Array = 1.0) -> chex.Array:
    """``jax.random.uniform(key, shape, dtype, minval, maxval)`` (float32)."""
    shape = tuple(shape)
    if not _supported(key) or jnp.dtype(dtype) != jnp.float32:
        return jax.random.uniform(key, shape, dtype, minval, maxval)
    return uniform_of_bits(_bits(key, math.prod(shape)), minval, maxval).reshape(shape)


def uniform_of_bits(bits: chex.Array, minval: float | chex.Array = 0.0,
                    maxval: float | chex.Array = 1.0) -> chex.Array:
    """The float32 uniforms ``jax.random.uniform`` makes of its 32-bit words ``bits``
    (elementwise): :func:`uniform` and :func:`draw_rows` share it."""
    mant = bits >> jnp.uint32(32 - 23) | jnp.uint32(0x3F800000)
    floats = jax.lax.bitcast_convert_type(mant, jnp.float32) - jnp.float32(1.0)
    lo = jnp.asarray(minval, jnp.float32)
    hi = jnp.asarray(maxval, jnp.float32)
    return jnp.maximum(lo, floats * (hi - lo) + lo)


def normal_of_bits(bits: chex.Array) -> chex.Array:
    """The float32 normals ``jax.random.normal`` makes of its 32-bit words ``bits``
    (elementwise): ``sqrt(2) erfinv(u)`` of a uniform ``u`` on ``(-1, 1)``."""
    lo = np.nextafter(np.float32(-1.0), np.float32(0.0), dtype=np.float32)
    return jax.lax.mul(np.float32(np.sqrt(2)), jax.lax.erf_inv(uniform_of_bits(bits, lo, 1.0)))


def draw_rows(keys: chex.Array, n: int) -> chex.Array:
    """``(K, n) uint32``: row ``i`` is ``jax.random.bits(keys[i], (n,), uint32)``, the words
    ``jax.random.uniform(keys[i], (n,))`` and ``normal`` are made of, for ``K`` typed keys.

    One threefry call for all rows, lowered by JAX as usual (its rolled loop: compiles like
    one draw), where ``K`` separate draws are ``K`` loops in a row. Convert the rows with
    :func:`uniform_of_bits` and :func:`normal_of_bits`. Unlike the unrolled functions here
    it works under any threefry configuration (it is ``jax.random.bits`` itself, vmapped)."""
    return jax.vmap(lambda k: jax.random.bits(k, (n,), jnp.uint32))(keys)


def _bits(key: chex.Array, n: int) -> chex.Array:
    """``n`` 32-bit random words of a scalar key: ``jax.random.bits(key, (n,), uint32)``."""
    k1, k2 = _words(key)
    b1, b2 = threefry2x32(k1, k2, jnp.uint32(0), _counters(n))
    return b1 ^ b2


def randint(key: chex.Array, shape: tuple[int, ...], minval, maxval,
            dtype=jnp.int32) -> chex.Array:
    """``jax.random.randint(key, shape, minval, maxval, dtype)`` (int32): JAX's two words
    per value reduced modulo the span (``minval`` when ``maxval <= minval``)."""
    shape = tuple(shape)
    if not _supported(key) or jnp.dtype(dtype) != jnp.int32:
        return jax.random.randint(key, shape, minval, maxval, dtype)
    lo = jnp.asarray(minval, jnp.int32)
    hi = jnp.asarray(maxval, jnp.int32)
    n = math.prod(shape)
    k_high, k_low = split(key)
    high, low = (_bits(k, n).reshape(shape) for k in (k_high, k_low))
    span = jnp.where(hi <= lo, jnp.uint32(1), (hi - lo).astype(jnp.uint32))
    mult = jnp.uint32(2 ** 16) % span  # 2^32 mod span, without overflow
    mult = (mult * mult) % span
    offset = ((high % span) * mult + low % span) % span
    return lo + offset.astype(jnp.int32)


def normal(key: chex.Array, shape: tuple[int, ...] = (), dtype=jnp.float32) -> chex.Array:
    """``jax.random.normal(key, shape, dtype)`` (float32): ``sqrt(2) erfinv(u)`` of a uniform
    ``u`` on ``(-1, 1)``, as JAX draws it."""
    shape = tuple(shape)
    if not _supported(key) or jnp.dtype(dtype) != jnp.float32:
        return jax.random.normal(key, shape, dtype)
    return normal_of_bits(_bits(key, math.prod(shape))).reshape(shape)


def gumbel(key: chex.Array, shape: tuple[int, ...] = (), dtype=jnp.float32) -> chex.Array:
    """``jax.random.gumbel(key, shape, dtype)`` (float32, the default low-range mode):
    ``-log(-log(u))`` of a uniform ``u`` on ``[tiny, 1)``."""
    shape = tuple(shape)
    if (not _supported(key) or jnp.dtype(dtype) != jnp.float32
            or jax.config.jax_high_dynamic_range_gumbel):
        return jax.random.gumbel(key, shape, dtype)
    u = uniform(key, shape, jnp.float32, jnp.finfo(jnp.float32).tiny, 1.0)
    return -jnp.log(-jnp.log(u))


def categorical(key: chex.Array, logits: chex.Array) -> chex.Array:
    """``jax.random.categorical(key, logits)`` for 1-D float32 ``logits``: the Gumbel-max
    index, ``() int32``."""
    logits = jnp.asarray(logits)
    if not _supported(key) or logits.ndim != 1 or logits.dtype != jnp.float32:
        return jax.random.categorical(key, logits)
    return jnp.argmax(gumbel(key, logits.shape, logits.dtype) + logits, axis=-1)
