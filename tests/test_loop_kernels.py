"""Loop kernels (:func:`jaxplan.compile_options.enable_loop_kernels`): ``import jaxplan`` sets
the flag before JAX's backend starts, the flag reaches XLA, it respects an opt-out, the user's
own backend options and a backend already started, and no record depends on it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp

from jaxplan import compile_options
from jaxplan.compile_options import OPT_OUT, enable_loop_kernels

ROOT = Path(__file__).resolve().parents[1]
PLANNERS = ("multistage", "drrt-noadv")  # programs XLA now compiles whole, tick loop and all

CHILD = """
import json, sys
import jaxplan
from jaxplan import compile_options, experiment
from jaxplan.reproduce.config import load_calibration
from jaxplan.scenario import load_scenario
cal = load_calibration("paper")
sc = cal.scenario(load_scenario("office-dynamic"))
out = {p: experiment.run_trials(sc, p, 2, batch=1, workers=1, **cal.cost()) for p in %r}
print(json.dumps(dict(on=compile_options.loop_kernels_on(), records=out)))
"""


def _loop_is_one_kernel() -> bool:
    # A loop with a reduction over 1,024 elements: XLA's default threshold leaves it as
    # thunks, the loop-kernel threshold compiles it into one kernel (a "small call").
    f = jax.jit(lambda x: jax.lax.fori_loop(0, 10, lambda i, x: x + jnp.min(x), x))
    return 'xla_cpu_small_call="true"' in f.lower(jnp.ones(1024)).compile().as_text()


def test_importing_jaxplan_turned_loop_kernels_on_in_xla():
    assert compile_options.loop_kernels_on()
    assert _loop_is_one_kernel()


def test_enable_leaves_an_opt_out_user_options_and_a_started_backend(monkeypatch):
    monkeypatch.setattr(compile_options, "_FLAGS_BEFORE", compile_options._FLAGS_BEFORE)
    monkeypatch.setattr(compile_options, "_backend_started", lambda: False)
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    monkeypatch.setenv(OPT_OUT, "0")
    assert not enable_loop_kernels() and "XLA_FLAGS" not in os.environ
    monkeypatch.delenv(OPT_OUT)
    mine = "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=0"
    monkeypatch.setenv("XLA_FLAGS", mine)
    assert not enable_loop_kernels() and os.environ["XLA_FLAGS"] == mine
    other = "--xla_force_host_platform_device_count=2"
    monkeypatch.setenv("XLA_FLAGS", other)
    monkeypatch.setattr(compile_options, "_backend_started", lambda: True)
    assert not enable_loop_kernels() and os.environ["XLA_FLAGS"] == other
    monkeypatch.setattr(compile_options, "_backend_started", lambda: False)
    assert enable_loop_kernels() and compile_options.loop_kernels_on()
    assert os.environ["XLA_FLAGS"].startswith(other + " --xla_backend_extra_options=")
    assert enable_loop_kernels() and os.environ["XLA_FLAGS"].count("extra_options") == 1


def test_records_do_not_depend_on_loop_kernels():
    # The same trials in a process with XLA's default (thunk by thunk) and in this one.
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env.update({OPT_OUT: "0", "PYTHONPATH": str(ROOT)})
    run = subprocess.run([sys.executable, "-c", CHILD % (PLANNERS,)], capture_output=True,
                         text=True, env=env, cwd=ROOT, timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    off = json.loads(run.stdout.strip().splitlines()[-1])
    assert off["on"] is False
    from jaxplan import experiment
    from jaxplan.reproduce.config import load_calibration
    from jaxplan.scenario import load_scenario

    cal = load_calibration("paper")
    sc = cal.scenario(load_scenario("office-dynamic"))
    for p in PLANNERS:
        on = experiment.run_trials(sc, p, 2, batch=1, workers=1, **cal.cost())
        assert json.loads(json.dumps(on)) == off["records"][p], p


def test_environ_before_gives_subprocesses_the_users_flags(monkeypatch):
    monkeypatch.setattr(compile_options, "_FLAGS_BEFORE", compile_options._FLAGS_BEFORE)
    monkeypatch.setattr(compile_options, "_backend_started", lambda: False)
    other = "--xla_force_host_platform_device_count=2"
    for before in (None, other):
        if before is None:
            monkeypatch.delenv("XLA_FLAGS", raising=False)
        else:
            monkeypatch.setenv("XLA_FLAGS", before)
        assert enable_loop_kernels()
        env = compile_options.environ_before()
        assert env.get("XLA_FLAGS") == before
