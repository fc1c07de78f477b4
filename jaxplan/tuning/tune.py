"""Gradient-based tuning of the vicinity on the relaxed objective (optax Adam on log v).

Everything is pure; :func:`tune_vicinity` jits its whole loop (a ``lax.scan`` over the steps)
once, at this outer boundary.
"""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp
import optax

from jaxplan.tuning.relax import objective
from jaxplan.tuning.types import CostModel, Noise, RepairSet, TuneTrace


class TuneState(NamedTuple):
    log_v: chex.Array  # () log of the vicinity
    opt: optax.OptState  # Adam's moments (pytree of () arrays) and step count


def value_and_grad(vicinity, data: RepairSet, noise: Noise, model: CostModel,
                   restart_ticks: int) -> tuple[chex.Array, chex.Array]:
    """``(J(v), dJ/dv)`` of the relaxed objective (pathwise, ``jax.value_and_grad``)."""
    return jax.value_and_grad(objective)(vicinity, data, noise, model, restart_ticks)


def _check_range(init: float, lo: float, hi: float, steps: int, lr: float) -> None:
    if not 0 < lo < hi:
        raise ValueError(f"tune_vicinity: need 0 < lo < hi, got lo={lo}, hi={hi}")
    if not lo <= init <= hi:
        raise ValueError(f"tune_vicinity: init {init} is outside [{lo}, {hi}]")
    if steps < 0:
        raise ValueError(f"tune_vicinity: steps must be >= 0, got {steps}")
    if not lr > 0:
        raise ValueError(f"tune_vicinity: lr must be > 0, got {lr}")


@partial(jax.jit, static_argnames=("restart_ticks", "steps"))
def _tune(data, noise, model, *, init, lo, hi, lr, restart_ticks: int, steps: int):
    opt = optax.adam(optax.cosine_decay_schedule(lr, max(steps, 1), alpha=0.05))
    bounds = jnp.log(lo), jnp.log(hi)

    def vg(log_v):
        return value_and_grad(jnp.exp(log_v), data, noise, model, restart_ticks)

    def body(st: TuneState, _):
        j, g = vg(st.log_v)
        v = jnp.exp(st.log_v)
        upd, opt_state = opt.update(g * v, st.opt)  # d J / d log v = v dJ/dv
        log_v = jnp.clip(optax.apply_updates(st.log_v, upd), *bounds)
        return TuneState(log_v, opt_state), (v, j, g)

    # steps + 1 evaluations in one scan (the last update is discarded): a single copy of the
    # objective's gradient in the compiled program.
    log_v0 = jnp.log(init)
    _, (vs, js, gs) = jax.lax.scan(body, TuneState(log_v0, opt.init(log_v0)), None,
                                   length=steps + 1)
    return TuneTrace(vs, js, gs)


def tune_vicinity(data: RepairSet, noise: Noise, model: CostModel, *, restart_ticks: int,
                  steps: int = 60, lr: float = 0.1, init: float = 50.0, lo: float = 2.0,
                  hi: float = 120.0) -> TuneTrace:
    """Adam on ``log v``, ``v`` clipped to ``[lo, hi]``.

    The learning rate starts at ``lr`` (log units: Adam's first steps change ``v`` by about
    ``lr * 100`` %) and decays along a cosine to 5 % of it at the last step, so the last
    iterate settles even though the sample-average gradient is noisy.

    Returns the :class:`TuneTrace` of ``steps + 1`` rows: row ``t`` holds ``v_t``, ``J(v_t)``
    and ``dJ/dv(v_t)``; the last row is the final value. Raises ``ValueError`` for bad ranges.
    """
    _check_range(init, lo, hi, steps, lr)
    dtype = data.points.dtype
    f = lambda x: jnp.asarray(x, dtype)  # noqa: E731
    return _tune(data, noise, model, init=f(init), lo=f(lo), hi=f(hi), lr=f(lr),
                 restart_ticks=restart_ticks, steps=steps)


@partial(jax.jit, static_argnames=("restart_ticks",))
def objective_at(vicinities, data: RepairSet, noise: Noise, model: CostModel,
                 restart_ticks: int) -> tuple[chex.Array, chex.Array]:
    """``(J (V,), dJ/dv (V,))`` at each of ``vicinities (V,)`` (``lax.map``: one at a time)."""
    return jax.lax.map(lambda v: value_and_grad(v, data, noise, model, restart_ticks),
                       vicinities)


@partial(jax.jit, static_argnames=("restart_ticks", "pairs"))
def es_gradient(vicinity, data: RepairSet, noise: Noise, *, model: CostModel, restart_ticks: int,
                key: chex.PRNGKey, pairs: int = 8, sigma: float = 0.1
                ) -> tuple[chex.Array, chex.Array]:
    """Evolution-strategies estimate of the *unrelaxed* objective's gradient at ``vicinity``.

    The unrelaxed objective is the same cost with the hard free test (temperature 0), which
    is piecewise constant in ``v`` for fixed draws. ES differentiates its log-normal smoothing
    ``E_e[J_hard(v exp(sigma e))]``, ``e ~ N(0, 1)``, with ``pairs`` antithetic pairs (common
    random numbers inside a pair): ``mean((J+ - J-) e) / (2 sigma v)``. Returns
    ``(estimate, standard error)``, seconds per unit.
    """
    hard = model._replace(temperature=jnp.zeros_like(model.temperature))
    eps = jax.random.normal(key, (pairs,), data.points.dtype)
    vs = vicinity * jnp.exp(sigma * jnp.concatenate([eps, -eps]))  # (2 pairs,) antithetic
    js = jax.lax.map(lambda v: objective(v, data, noise, hard, restart_ticks), vs)
    terms = (js[:pairs] - js[pairs:]) * eps / (2 * sigma * vicinity)
    return jnp.mean(terms), jnp.std(terms) / jnp.sqrt(jnp.maximum(pairs - 1, 1))
