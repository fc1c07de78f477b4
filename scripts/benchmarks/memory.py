"""Peak RSS of a 1,000-trial batch against one trial, each in a fresh subprocess
(``python scripts/bench.py memory``; the child is ``scripts/bench.py _memory-child``)."""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import time

from .common import BENCH, TARGETS, child_env, md_table, met, section


def memory_child(scenario_name: str, planner_name: str, trials: int, ticks: int) -> None:
    """Run ``ticks`` ticks of a ``trials``-slot batch; print peak RSS (bytes) as JSON."""
    import jax

    from jaxplan import world
    from jaxplan.experiment import episode_config
    from jaxplan.planners import get_planner
    from jaxplan.runtime import NO_STOP, Runner, trial_keys
    from jaxplan.scenario import load_scenario

    # No persistent compilation cache: the peak always includes compiling the programs (with
    # a warm cache it did not: 370 MiB for one slot against 690-764 MiB when compiling).
    jax.config.update("jax_enable_compilation_cache", False)
    scenario = load_scenario(scenario_name)
    planner = get_planner(planner_name)
    runner = Runner(planner, episode_config(scenario), chunk_ticks=ticks)
    wp = world.make_params(scenario)
    params = planner.default_params()
    keys = trial_keys(0, range(trials))
    runner.warm(wp, params, trials)  # compile first: its peak is not the batch's
    before = rss()
    state = runner.start(wp, params, keys)
    t = time.perf_counter()
    state = jax.block_until_ready(runner.advance(wp, params, state, keys,
                                              jax.numpy.int32(NO_STOP)))
    wall = time.perf_counter() - t
    peak = rss("VmHWM") or resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    print(json.dumps(dict(peak=peak, before=before, after=rss(), wall=wall,
                          ticks=int(state.tick.max()))))


def rss(field: str = "VmRSS") -> int:
    """This process's resident set size in bytes from ``/proc/self/status``: ``VmRSS`` now, or
    ``VmHWM``, its peak (0 where /proc is missing).

    The peak is read there, not from ``getrusage``: Linux carries ``ru_maxrss`` over
    ``fork`` + ``exec``, so a child started by a big parent reports at least the parent's
    size (a child of a 1.5 GB process: ``ru_maxrss`` 1513 MiB, ``VmHWM`` 13.7 MB).
    """
    try:
        with open("/proc/self/status") as f:
            return next(int(ln.split()[1]) * 1024 for ln in f if ln.startswith(field))
    except (OSError, StopIteration):
        return 0


def bench_memory(trials: int = 1000, ticks: int = 20,
                 planners=("multistage", "mprrt-adv"), scenario: str = "office-dynamic") -> dict:
    """Peak RSS of a ``trials``-slot batch running ``ticks`` ticks, against a 1-slot batch."""
    data, rows = [], []
    for p in planners:
        got = {}
        for n in (1, trials):
            cmd = [sys.executable, str(BENCH), "_memory-child", scenario, p, str(n), str(ticks)]
            out = subprocess.run(cmd, capture_output=True, text=True, check=True,
                                 env=child_env(None))
            got[n] = json.loads(out.stdout.strip().splitlines()[-1])
        d = dict(planner=p, scenario=scenario, trials=trials, peak=got[trials]["peak"],
                 base=got[1]["peak"], wall=got[trials]["wall"],
                 grew=got[trials]["after"] - got[trials]["before"],
                 grew1=got[1]["after"] - got[1]["before"])
        data.append(d)
        rows.append([p, scenario, f"{d['base'] / 2**20:.0f} MiB", f"{d['peak'] / 2**20:.0f} MiB",
                     f"{d['peak'] / d['base']:.2f}x", f"{d['grew1'] / 2**20:.1f} MiB",
                     f"{d['grew'] / 2**20:.1f} MiB",
                     met(d["peak"] <= TARGETS["memory_bytes"])])
    table = md_table(["planner", "scenario", "peak RSS, 1 trial (baseline)",
                      f"peak RSS, {trials} trials", "ratio", "RSS growth of the run, 1 trial",
                      f"RSS growth of the run, {trials} trials", "<= 2 GB"], rows)
    notes = (f"Peak resident memory (`VmHWM` of `/proc/self/status`; `ru_maxrss` would "
             f"include the parent's peak, which Linux carries over fork + exec) of a fresh "
             f"process that compiles the vmapped episode program for the batch, initialises it "
             f"and runs {ticks} ticks of every slot (the state and the program's buffers do not "
             f"grow with further ticks); the baseline is the same process with one slot. "
             f"The peak includes compilation (done first; no persistent compilation cache, "
             f"whose hits would leave it out); *RSS growth* is the resident memory "
             f"the batch's state and buffers added after it (`VmRSS` before `init`, after the "
             f"run). "
             f"Target: <= 2 GB for a 1,000-trial batch.")
    cmd = (f"python scripts/bench.py memory --trials {trials} --ticks {ticks} --planners "
           f"{' '.join(planners)}")
    return section(f"Memory: a {trials}-trial batch", cmd, table, notes, data)
