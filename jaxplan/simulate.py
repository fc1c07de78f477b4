"""Run the world alone (no planner) for pictures and checks."""

from __future__ import annotations

from functools import partial

import jax
import numpy as np

from jaxplan import world
from jaxplan.scenario import Scenario


@partial(jax.jit, static_argnames="steps")
def _rollout(params: world.WorldParams, key: jax.Array, steps: int):
    k_reset, k_run = jax.random.split(key)
    state = world.reset(k_reset, params)

    def body(s, k):
        s = world.step(params, s, k)
        return s, s

    _, states = jax.lax.scan(body, state, jax.random.split(k_run, steps))
    return jax.tree.map(lambda a, b: jax.numpy.concatenate([a[None], b]), state, states)


def simulate_world(scenario: Scenario, seed: int = 0, trial: int = 0, steps: int = 0
                   ) -> world.WorldState:
    """States of one trial for ticks ``0..steps`` (leading axis ``steps + 1``), as NumPy."""
    key = jax.random.fold_in(jax.random.key(seed), trial)
    states = _rollout(world.make_params(scenario), key, steps)
    return jax.tree.map(np.asarray, states)
