"""The public seams of a tick: planner stages, the episode's phases and hook, the audit.

Everything here is traced, never compiled: a hook or an audit observer runs at trace time,
so comparing jaxprs shows what it adds to a program (nothing, when it only looks).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import pytest

from jaxplan import audit, episode, experiment, runtime
from jaxplan import path as P
from jaxplan.planners import PLANNERS, get_planner
from jaxplan.planners.base import run_stages

STAGES = {
    "multistage": ("check", "rrt", "search", "shorten"),
    "multistage-grad": ("check", "rrt", "search", "shorten"),
    "rrt-epn": ("validate", "rrt", "evolve", "restart"),
    "drrt-noadv": ("invalidate", "prune", "grow", "plan"),
    "drrt-adv": ("invalidate", "prune", "grow", "plan"),
    "mprrt-noadv": ("invalidate", "prune", "grow", "plan"),
    "mprrt-adv": ("invalidate", "prune", "grow", "plan"),
    "rrtx": ("update", "grow", "plan"),
}


def _setup(small, name):
    planner = get_planner(name)
    sc = small.scenario("dynamic")
    wp, params = small.params("dynamic"), planner.default_params()
    key = runtime.trial_keys(0, [1])[0]
    state = jax.eval_shape(lambda k: episode.init(planner, wp, params, k), key)
    return planner, experiment.episode_config(sc), wp, params, key, state


def test_every_planner_names_its_stages():
    assert {name: tuple(s.name for s in get_planner(name).stages) for name in PLANNERS} \
        == STAGES


@pytest.mark.parametrize("name", ["multistage", "rrt-epn", "mprrt-adv"])
def test_a_looking_hook_sees_every_phase_and_stage_in_order_and_adds_nothing(small, name):
    """With a hook, the tick runs ``run_stages(planner.stages)``; without one, ``planner.step``:
    equal programs, so ``step`` is the stages' composition and a hook that only looks adds
    nothing."""
    planner, cfg, wp, params, key, state = _setup(small, name)
    seen = []

    def hook(stage, fn):
        seen.append(stage)
        return fn

    plain = jax.make_jaxpr(lambda s, k: episode.tick(planner, cfg, wp, params=params, state=s,
                                                     key=k))(state, key)
    hooked = jax.make_jaxpr(lambda s, k: episode.tick(planner, cfg, wp, params=params, state=s,
                                                      key=k, hook=hook))(
        state, key)
    assert seen == ["observe", *STAGES[name], "move"]
    assert str(hooked) == str(plain)
    # A prefix of the stages is a smaller program; no stages leave the state as it was.
    obs = jax.eval_shape(lambda s, k: episode.observe(wp, s, k), state, key)
    budget = episode.budget(wp, params)
    first = jax.make_jaxpr(lambda ps, v, k: run_stages(planner.stages[:1], params, ps, view=v,
                                                       key=k,
                                                       budget=budget).state)(state.planner,
                                                                             obs.view,
                                                                      obs.key)
    assert 0 < len(first.eqns) < len(plain.eqns)
    assert run_stages((), params, state.planner, view=obs.view, key=obs.key, budget=budget).state \
        is state.planner


def test_the_audit_reports_the_checks_an_operator_charges_and_mutes_its_kernels(small):
    wp = small.params("wall")
    planner = get_planner("multistage")
    state = jax.eval_shape(lambda k: episode.init(planner, wp, planner.default_params(), k),
                           runtime.trial_keys(0, [0])[0])
    view = jax.eval_shape(lambda w: episode.view_of(wp, w), state.world)
    path = P.make_path(jnp.asarray([[20.0, 20.0], [180.0, 180.0]]), 2, 8)
    notes, charged = [], []

    def first_collision(p, v):
        out = P.first_collision(p, v)
        charged.append(out[-1])
        return out

    with audit.observing(lambda tag, amount: notes.append((tag, amount))):
        observed = jax.make_jaxpr(first_collision)(path, view)
    assert [t for t, _ in notes] == ["first_collision"]  # its segment tests are muted
    assert notes[0][1] is charged[0]
    with audit.observing(lambda tag, amount: notes.append((tag, amount))):
        jax.make_jaxpr(P.segment_hits)(path, view)  # silent: what it finds, callers charge
        with audit.muted():
            jax.make_jaxpr(P.first_collision)(path, view)
        jax.make_jaxpr(lambda p, v: P.arc(p, 0, v, key=jax.random.key(0), vicinity=10.0))(path,
                                                                                          view)
    assert [t for t, _ in notes] == ["first_collision", "arc"]
    assert str(jax.make_jaxpr(first_collision)(path, view)) == str(observed)  # nothing added
