"""Loop kernels (:func:`jaxplan.compile_options.enable_loop_kernels`): off by default;
``JAXPLAN_LOOP_KERNELS=1`` sets the flag before JAX's backend starts and the flag reaches XLA;
``enable_loop_kernels`` respects the user's own backend options and a backend already started;
the planners' two forms of their row writes give the same results; on the built-in office
scenario the records are the same with and without loop kernels."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from jaxplan import compile_options
from jaxplan.compile_options import OPT_IN, enable_loop_kernels

ROOT = Path(__file__).resolve().parents[1]
PLANNERS = ("multistage", "drrt-noadv")  # programs XLA compiles whole, tick loop and all

CHILD = """
import json, sys
import jaxplan
import jax, jax.numpy as jnp
from jaxplan import compile_options, experiment
from jaxplan.reproduce.config import load_calibration
from jaxplan.scenario import load_scenario
# A loop with a reduction over 1,024 elements: XLA's default threshold leaves it as thunks,
# the loop-kernel threshold compiles it into one kernel (a "small call").
f = jax.jit(lambda x: jax.lax.fori_loop(0, 10, lambda i, x: x + jnp.min(x), x))
one = 'xla_cpu_small_call="true"' in f.lower(jnp.ones(1024)).compile().as_text()
cal = load_calibration("paper")
sc = cal.scenario(load_scenario("office-dynamic"))
out = {p: experiment.run_trials(sc, p, 2, batch=1, workers=1, **cal.cost()) for p in %r}
print(json.dumps(dict(on=compile_options.loop_kernels_on(), one_kernel=one, records=out)))
"""


@pytest.fixture
def clean_flags(monkeypatch):
    monkeypatch.setattr(compile_options, "_FLAGS_BEFORE", compile_options._FLAGS_BEFORE)
    monkeypatch.setattr(compile_options, "_backend_started", lambda: False)
    monkeypatch.setenv("XLA_FLAGS", "")  # restored (or removed) after the test, whatever it sets
    return monkeypatch


def test_enable_leaves_user_options_and_a_started_backend(clean_flags):
    mine = "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=0"
    clean_flags.setenv("XLA_FLAGS", mine)
    assert not enable_loop_kernels() and os.environ["XLA_FLAGS"] == mine
    other = "--xla_force_host_platform_device_count=2"
    clean_flags.setenv("XLA_FLAGS", other)
    clean_flags.setattr(compile_options, "_backend_started", lambda: True)
    assert not enable_loop_kernels() and os.environ["XLA_FLAGS"] == other
    clean_flags.setattr(compile_options, "_backend_started", lambda: False)
    assert enable_loop_kernels() and compile_options.loop_kernels_on()
    assert os.environ["XLA_FLAGS"].startswith(other + " --xla_backend_extra_options=")
    assert enable_loop_kernels() and os.environ["XLA_FLAGS"].count("extra_options") == 1


def test_environ_before_gives_subprocesses_the_users_flags(clean_flags):
    other = "--xla_force_host_platform_device_count=2"
    for before in (None, other):
        if before is None:
            clean_flags.delenv("XLA_FLAGS", raising=False)
        else:
            clean_flags.setenv("XLA_FLAGS", before)
        assert enable_loop_kernels()
        assert compile_options.environ_before().get("XLA_FLAGS") == before


def test_the_two_forms_of_the_forest_and_tree_writes_agree(monkeypatch):
    # Each site's loop-kernel form (traced here without the flag: the same arithmetic) against
    # its scatter form, on random inputs, for one trial and under vmap.
    import jax

    from jaxplan.trees import forest as F
    from jaxplan.trees import treeops as T
    from jaxplan.trees.rrt import Tree

    rng = np.random.default_rng(5)
    n, t = 64, 2
    keys = np.full((4, 2 * n), -1, np.int32)  # distinct keys >= 0, fewer and more than 64
    for row, c in zip(keys, (0, 10, 64, 90), strict=True):
        row[rng.permutation(2 * n)[:c]] = rng.permutation(10**6)[:c]
    up = rng.integers(0, n, (t, n)).astype(np.int32)
    in_use = rng.random((t, n)) < 0.6
    nodes = rng.random((n, 2)).astype(np.float32)
    parent = np.concatenate([[-1], rng.integers(0, n - 1, n - 1)]).astype(np.int32)
    tree = Tree(nodes, parent, np.int32(40))
    keep = rng.random(n) < 0.5
    keep[0] = True

    def run(on):
        monkeypatch.setattr(compile_options, "loop_kernels_on", lambda: on)
        return (jax.jit(jax.vmap(lambda k: F.largest_keys(k, 25)))(keys),
                jax.jit(lambda k: F.largest_keys(k, 25))(keys[1]),
                jax.jit(F._sizes_alone if on else F._sizes_batched)(up, in_use),
                jax.jit(lambda tr, k: T.compact_order(tr, k))(tree, keep))  # a fresh trace

    for a, b in zip(jax.tree.leaves(run(True)), jax.tree.leaves(run(False)), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_records_on_office_do_not_depend_on_loop_kernels():
    # The same trials in a process with loop kernels (whose flag must reach XLA) and in this
    # one, with XLA's default (thunk by thunk).
    assert not compile_options.loop_kernels_on() or os.environ.get(OPT_IN) == "1"
    env = {k: v for k, v in compile_options.environ_before().items() if k != "XLA_FLAGS"}
    env.update({OPT_IN: "1", "PYTHONPATH": str(ROOT)})
    run = subprocess.run([sys.executable, "-c", CHILD % (PLANNERS,)], capture_output=True,
                         text=True, env=env, cwd=ROOT, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    got = json.loads(run.stdout.strip().splitlines()[-1])
    assert got["on"] is True and got["one_kernel"] is True
    from jaxplan import experiment
    from jaxplan.reproduce.config import load_calibration
    from jaxplan.scenario import load_scenario

    cal = load_calibration("paper")
    sc = cal.scenario(load_scenario("office-dynamic"))
    for p in PLANNERS:
        here = experiment.run_trials(sc, p, 2, batch=1, workers=1, **cal.cost())
        assert json.loads(json.dumps(here)) == got["records"][p], p


def test_extend_pair_forms_agree_at_every_working_size(monkeypatch):
    # With loop kernels an EXTEND looks up only the smallest working size holding its tree
    # (rrt.lookup_sizes); its results equal XLA's default form's for counts below, at and just
    # past each size: EXTEND pairs one trial and vmapped, single EXTENDs without a mask.
    import jax
    import jax.numpy as jnp

    from jaxplan import validity
    from jaxplan.trees import rrt

    n = 512
    assert rrt.lookup_sizes(n) == (128, 256, 512) and rrt.lookup_sizes(100) == (100,)
    rng = np.random.default_rng(11)
    view = validity.make_view(jnp.array([[40.0, 40.0, 60.0, 60.0], [0.0, 0.0, 5.0, 5.0]]),
                              jnp.array([True, True]), jnp.array([100.0, 100.0]))
    counts = np.array([[1, 1], [100, 3], [128, 128], [129, 60], [300, 257], [511, 512]])
    nodes = (rng.random((len(counts), 2, n, 2)) * 100).astype(np.float32)
    parent = rng.integers(-1, n, (len(counts), 2, n)).astype(np.int32)
    mask = rng.random((len(counts), 2, n)) < 0.7
    mask[:, :, 0] = True
    q = (rng.random((len(counts), 2)) * 100).astype(np.float32)
    pairs = rrt.Tree(nodes, parent, counts.astype(np.int32))
    cfg = rrt.RRTConfig(capacity=n, max_step=15.0)

    def run(on):
        monkeypatch.setattr(compile_options, "loop_kernels_on", lambda: on)
        ext = lambda p, m, x: rrt.extend_pair(p, view, x, cfg=cfg, mask=m)  # noqa: E731
        alone = [jax.jit(ext)(jax.tree.map(lambda a, i=i: a[i], pairs), mask[i], q[i])
                 for i in range(len(counts))]
        one = lambda t, x: rrt.extend(t, view, x, cfg=cfg)  # noqa: E731 (no mask)
        first = jax.tree.map(lambda a: a[:, 0], pairs)
        return alone, jax.jit(jax.vmap(ext))(pairs, mask, q), jax.jit(jax.vmap(one))(first, q)

    got, want = run(True), run(False)
    for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    statuses = np.asarray(want[1][1])
    assert len(set(statuses.ravel().tolist())) >= 2  # not every EXTEND the same outcome
