"""What a tick executes: XLA's thunks (kernels, loop and branch steps) per tick, grouped by
stage and library function (``python scripts/bench.py thunks``).

On CPU a one-trial tick costs roughly a fixed fraction of a microsecond per thunk it
executes, whatever the thunk computes, so the thunk count is the profile to optimise. It is
also deterministic: the same trial gives the same count on any machine load, where wall
times here move by 15-30 % between runs.

Method: the tick's stages are wrapped in ``jax.named_scope`` through the episode hook, and
the library functions named in :data:`SCOPED` through a temporary wrapper (restored on
exit), so every HLO instruction's ``op_name`` carries the stage and function chain it came
from. One trial's episode program runs ``ticks`` ticks under ``jax.profiler.trace`` (host
tracer level 2, no Python tracer); the trace's thunk events are matched to the compiled
HLO's instructions by name and counted by that chain. Loop and conditional thunks are left
out (their bodies' thunks are counted).
"""

from __future__ import annotations

import collections
import contextlib
import functools
import glob
import gzip
import importlib
import json
import re
import tempfile
import time

from .common import md_table, section

# (module, functions) wrapped in a named scope; a function missing from a module is skipped.
SCOPED = (
    ("jaxplan.episode", ("observe", "move")),
    ("jaxplan.world", ("step", "move_robot", "all_obstacles")),
    ("jaxplan.path", ("advance", "arc", "mutate", "first_collision", "post_process")),
    ("jaxplan.validity", ("segment_contact", "segment_free", "segments_free")),
    ("jaxplan.trees.rrt", ("extend", "extend_pair", "nearest", "branch_to_root", "grow")),
    ("jaxplan.trees.treeops", ("near_changed", "component_roots", "compact_order", "reroot",
                               "route", "shortcut_route", "append_chain")),
    ("jaxplan.trees.forest", ("select", "largest_keys", "remap")),
    ("jaxplan.planners.replan", ("prune", "prune_needed", "grow", "plan_route",
                                 "connect_steps")),
    ("jaxplan.planners.multistage", ("local_search",)),
)
_LOOPS = ("while", "conditional", "cond", "call")


@contextlib.contextmanager
def scoped(spec=SCOPED):
    """Wrap the functions of ``spec`` in ``jax.named_scope("F_<name>")``; restore on exit."""
    import jax

    saved = []
    try:
        for mod_name, names in spec:
            mod = importlib.import_module(mod_name)
            for name in names:
                f = getattr(mod, name, None)
                if f is None:
                    continue

                def wrapped(*a, _f=f, _n=name, **k):
                    with jax.named_scope("F_" + _n):
                        return _f(*a, **k)

                saved.append((mod, name, f))
                setattr(mod, name, functools.wraps(f)(wrapped))
        yield
    finally:
        for mod, name, f in reversed(saved):
            setattr(mod, name, f)


def _stage_hook(name, fn):
    import jax

    def g(*a, **k):
        with jax.named_scope("S_" + name):
            return fn(*a, **k)
    return g


def chain(op_name: str) -> str:
    """``"stage: f > g"`` from an ``op_name`` (``"-"`` for outside any stage or function).

    A scope traced under ``vmap`` appears as ``vmap(S_grow)`` (nested: ``vmap(vmap(F_x))``):
    ``rrt.extend_pair``'s vmapped EXTENDs, the compacted stages' groups, every batched
    program's stages."""
    parts = [re.sub(r"^(?:vmap\()+(.*?)\)*$", r"\1", p) for p in op_name.split("/")]
    stages = [p[2:] for p in parts if p.startswith("S_")]
    funcs = [p[2:] for p in parts if p.startswith("F_")]
    return f"{stages[-1] if stages else '-'}: {' > '.join(funcs) if funcs else '-'}"


def count_thunks(scenario: str, planner_name: str, ticks: int, trial: int = 0) -> dict:
    """Thunks per tick by stage and function chain for one trial's first ``ticks`` ticks
    (fewer if it finishes), with the untraced wall time per tick of the same program."""
    import jax
    import jax.numpy as jnp

    from jaxplan import episode, experiment, world
    from jaxplan.planners import get_planner
    from jaxplan.reproduce.config import load_calibration
    from jaxplan.runtime import trial_keys
    from jaxplan.scenario import load_scenario

    cal = load_calibration("paper")
    sc = cal.scenario(load_scenario(scenario))
    planner = get_planner(planner_name)
    params = experiment.with_cost(planner.default_params(), **cal.cost())
    wp, cfg = world.make_params(sc), experiment.episode_config(sc)
    key = trial_keys(0, [trial])[0]

    def run(s, key):
        def body(c):
            s, i = c
            return episode.tick(planner, cfg, wp, params=params, state=s, key=key,
                                hook=_stage_hook), i + 1
        return jax.lax.while_loop(lambda c: ~c[0].done & (c[1] < ticks), body,
                                  (s, jnp.zeros((), jnp.int32)))[0]

    with scoped():
        s0 = jax.jit(lambda k: episode.init(planner, wp, params, k))(key)
        compiled = jax.jit(run).lower(s0, key).compile()
    names = {}
    for line in compiled.as_text().splitlines():
        m = re.match(r'\s*(?:ROOT )?%?([\w.\-]+) = .*?op_name="([^"]*)"', line)
        if m:
            names[m.group(1)] = m.group(2)
    n = int(compiled(s0, key).tick)  # warm; ticks actually run
    t0 = time.perf_counter()
    for _ in range(3):
        compiled(s0, key).tick.block_until_ready()
    wall_us = (time.perf_counter() - t0) / 3 / max(n, 1) * 1e6
    opts = jax.profiler.ProfileOptions()
    opts.python_tracer_level = 0
    opts.host_tracer_level = 2
    with tempfile.TemporaryDirectory() as d:
        with jax.profiler.trace(d, profiler_options=opts):
            compiled(s0, key).tick.block_until_ready()
        trace = glob.glob(f"{d}/**/*.trace.json.gz", recursive=True)[0]
        with gzip.open(trace) as f:
            events = json.load(f)["traceEvents"]
    counts = collections.Counter(
        chain(names[e["name"]]) for e in events
        if e.get("ph") == "X" and e.get("name") in names
        and not e["name"].startswith(_LOOPS))
    return dict(planner=planner_name, scenario=scenario, ticks=n, wall_us=wall_us,
                per_tick={k: v / max(n, 1) for k, v in counts.items()})


def thunks_section(results: list[dict], top: int, command: str) -> dict:
    """One table per planner: its thunks per tick, the largest groups first."""
    tables = []
    for r in results:
        total = sum(r["per_tick"].values())
        rows = [[k, f"{v:.1f}", f"{v / total:.1%}"]
                for k, v in sorted(r["per_tick"].items(), key=lambda kv: -kv[1])[:top]]
        tables.append(f"**{r['planner']}** ({r['scenario']}, {r['ticks']} ticks of trial 0): "
                      f"{total:.0f} thunks per tick; {r['wall_us']:.0f} us per tick untraced\n\n"
                      + md_table(["stage: functions", "thunks per tick", "share"], rows))
    notes = ("Counts of XLA's executed thunks (loop and branch steps left out), from "
             "`jax.profiler.trace`, grouped by the tick stage and the chain of library "
             "functions they were traced in (`scripts/benchmarks/thunks.py`); `-` is code "
             "outside any named stage or function. The counts are deterministic; the "
             "microseconds are one run's and vary with the machine's load.")
    return section("Profile: XLA thunks per tick", command, "\n\n".join(tables), notes,
                   results)
