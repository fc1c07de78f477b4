"""Where a tick's time goes: per-stage CPU time of one closed-loop tick, one trial per
program and vmapped, optionally against an older source tree
(``python scripts/bench.py profile``)."""

from __future__ import annotations

import json
import subprocess
import sys
import time

from .common import BENCH, child_env, md_table, median_time, section


def stage_functions(planner, ecfg, wp, params):
    """``{stage: f(state, key) -> outputs}`` for one trial's tick, each stage fed with the
    inputs the earlier (untimed) stages produce. ``state`` is an EpisodeState. The planner's
    rows run prefixes of its public stages (``planner.stages``, composed by
    ``jaxplan.planners.base.run_stages``): each row adds one stage to the one above."""
    from jaxplan import episode
    from jaxplan.planners.base import run_stages

    budget = episode.budget(wp, params)

    def world_stage(s, key):
        obs = episode.observe(wp, s, key)
        return obs.world, obs.view

    def step_stage(s, key):
        obs = episode.observe(wp, s, key)
        return planner.step(params, s.planner, obs.view, obs.key, budget)

    def motion_stage(s, key):
        obs = episode.observe(wp, s, key)
        path, has_plan = planner.plan(s.planner)
        m = episode.move(ecfg, wp, obs.world.robot, path=path, has_plan=has_plan, view=obs.view)
        return planner.moved(params, s.planner, m.path), m.moved, m.checks

    def tick_stage(s, key):
        return episode.tick(planner, ecfg, wp, params=params, state=s, key=key)

    def prefix(k):
        def f(s, key):
            obs = episode.observe(wp, s, key)
            return run_stages(planner.stages[:k], params, s.planner, view=obs.view, key=obs.key,
                              budget=budget)
        return f

    stages = {"world step + view": world_stage}
    for k, stage in enumerate(planner.stages, 1):
        stages[f"planner: {'+ ' if k > 1 else ''}{stage.name}"] = prefix(k)
    stages.update({"planner.step (whole)": step_stage, "plan + motion + moved": motion_stage,
                   "whole tick": tick_stage})
    return stages


def _snapshots(planner, ecfg, wp, params, trials: int, chunk: int, n_chunks: int, seed=0):
    """Batched EpisodeStates of trials 0..trials-1 after ``chunk``, ``2 chunk``, ... ticks,
    with their keys: ``[(states, keys)]`` (only chunks where some trial is still running)."""
    import jax
    import numpy as np

    from jaxplan import episode
    from jaxplan.runtime import trial_keys

    keys = trial_keys(seed, np.arange(trials))
    init = jax.jit(jax.vmap(lambda k: episode.init(planner, wp, params, k)))
    run = jax.jit(jax.vmap(lambda s, k: episode.run(planner, ecfg, wp, params=params, state=s,
                                                    key=k, ticks=chunk)))
    state, out = init(keys), []
    for _ in range(n_chunks):
        state = run(state, keys)
        if not bool(np.all(np.asarray(state.done))):
            out.append((state, keys))
    return out


BRIEF_STAGES = ("world step + view", "planner.step (whole)", "plan + motion + moved",
                "whole tick")
ALL_MODES = ("one trial", "vmap(1)", "vmap(B)")
ALL_STAGES = ("planner.step (whole)", "whole tick")  # what `all` profiles


def _episodes_cpu(planner, ecfg, wp, params, trials: int, batch: int) -> dict:
    """CPU seconds per episode of trials 0..trials-1 run one after another with the batch-1
    program, and of trials 0..batch-1 as one vmapped batch (compilation excluded)."""
    import numpy as np

    from jaxplan.runtime import Runner, trial_keys

    runner = Runner(planner, ecfg)
    out = {}
    for name, n, b in (("episodes, one at a time", trials, 1),
                       (f"episodes, batch {batch}", batch, batch)):
        runner.warm(wp, params, b)
        ids = np.arange(n)
        keys = trial_keys(0, ids)
        t = time.process_time()
        for lo in range(0, n, b):
            runner.run(wp, params, keys[lo:lo + b], ids[lo:lo + b], batch=b, compact=False)
        out[name] = (time.process_time() - t) / n
    return out


def profile(scenario_name: str = "office-dynamic", planners=("multistage", "mprrt-adv"),
            batch: int = 16, repeats: int = 3, chunk: int = 30, n_chunks: int = 4,
            single: int = 4, detail: bool = False, modes=ALL_MODES, episodes: int = 0,
            stages=BRIEF_STAGES) -> dict:
    """Per-stage CPU seconds per trial-tick: one trial per program (unbatched, ``single``
    trials x the snapshots), the same under a 1-lane vmap (what ``Runner`` compiles for
    batch 1) and vmapped over ``batch`` trials. ``detail``: also each planner stage
    (cumulative), else only ``stages``. ``episodes`` > 0: also whole episodes
    (:func:`_episodes_cpu`, in the ``vmap(B)`` column). Returns
    ``{planner: {stage: {mode: seconds}}}``."""
    import jax

    from jaxplan import world
    from jaxplan.experiment import episode_config
    from jaxplan.planners import get_planner
    from jaxplan.scenario import load_scenario

    scenario = load_scenario(scenario_name)
    ecfg = episode_config(scenario)
    wp = world.make_params(scenario)
    result, stages_wanted = {}, stages
    for name in planners:
        planner = get_planner(name)
        params = planner.default_params()
        snaps = _snapshots(planner, ecfg, wp, params, max(batch, single), chunk, n_chunks)
        stages = stage_functions(planner, ecfg, wp, params)
        if not detail:
            stages = {k: v for k, v in stages.items() if k in stages_wanted}
        ones = [(jax.tree.map(lambda a, i=i: a[i], s), k[i])
                for s, k in snaps for i in range(single)]
        ones1 = [(jax.tree.map(lambda a: a[None], s), k[None]) for s, k in ones]
        bat = [(jax.tree.map(lambda a: a[:batch], s), k[:batch]) for s, k in snaps]
        res = {}
        for stage, f in stages.items():
            row = {}
            for mode, fn, inputs, lanes in (
                    ("one trial", jax.jit(f), ones, 1),
                    ("vmap(1)", jax.jit(jax.vmap(f)), ones1, 1),
                    ("vmap(B)", jax.jit(jax.vmap(f)), bat, batch)):
                if mode not in modes:
                    continue
                def call(fn=fn, inputs=inputs):
                    for s, k in inputs:
                        jax.block_until_ready(fn(s, k))
                row[mode] = median_time(call, repeats, min_time=0.1,
                                      clock=time.process_time) / (len(inputs) * lanes)
            res[stage] = row
        if episodes:
            for k, v in _episodes_cpu(planner, ecfg, wp, params, episodes, batch).items():
                res[k] = {"vmap(B)": v}
        result[name] = res
    return dict(scenario=scenario_name, batch=batch, snapshots=len(snaps), single=single,
                result=result)


def profile_section(prof: dict, base: dict | None = None, command: str = "") -> dict:
    modes = list(dict.fromkeys(m for res in prof["result"].values() for row in res.values()
                               for m in row))
    rows = []
    for name, res in prof["result"].items():
        for stage, row in res.items():
            cells = [name, stage]
            for mode in modes:
                if mode not in row:
                    cells.append("")
                    continue
                v = row[mode]
                cell = f"{v * 1e6:.0f}"
                if base is not None:
                    b = base["result"][name][stage][mode]
                    cell = f"{b * 1e6:.0f} -> {v * 1e6:.0f} ({v / b:.2f}x)"
                cells.append(cell)
            rows.append(cells)
    table = md_table(["planner", "stage"] + [f"{m.replace('B', str(prof['batch']))} (CPU us)"
                                             for m in modes], rows)
    b = prof["batch"]
    notes = (f"{prof['scenario']}: CPU microseconds (`time.process_time`) per trial and tick, "
             f"median of the rounds, on episode states captured every 30 ticks of trials "
             f"0..{b - 1} (seed 0, {prof['snapshots']} snapshots; one-trial modes use "
             f"{prof['single']} trials of each). `+ stage` rows are cumulative (everything up "
             f"to that stage of `planner.step`). *one trial*: an unbatched program; "
             f"*vmap(1)*: the same under a 1-lane `vmap` (a vmapped `cond` runs both branches; "
             f"`Runner` now runs a batch of 1 unbatched, `runtime.vmap_trials`); *vmap({b})*: "
             f"the batched program's time "
             f"divided by {b}. `episodes` rows: CPU microseconds per whole episode (closed "
             f"loop to the goal or the cutoff), one at a time and as one batch of {b}.")
    if base is not None:
        notes += " Cells: before -> after (after / before), both measured in this run."
    return section(f"Profile: one tick by stage ({prof['scenario']})", command, table, notes,
                   dict(after=prof, before=base))


def profile_compare(args, src: str) -> tuple[dict, dict]:
    """Run the profile on ``src`` (before) and on this tree (after) in alternating
    subprocesses, ``args.rounds`` times each; keep each cell's best."""
    cmd = [sys.executable, str(BENCH), "profile", "--json", "--scenario", args.scenario,
           "--batch", str(args.batch), "--repeats", str(args.repeats),
           "--episodes", str(args.episodes), "--modes", *args.modes, "--stages", *args.stages,
           "--planners",
           *args.planners] + (["--detail"] if args.detail else [])
    best: dict[str, dict] = {}
    for _ in range(args.rounds):
        for tag, where in (("before", src), ("after", args.src)):
            out = subprocess.run(cmd, capture_output=True, text=True, env=child_env(where))
            if out.returncode:
                raise SystemExit(f"{tag} profile failed:\n{out.stderr[-3000:]}")
            got = json.loads(out.stdout.strip().splitlines()[-1])
            if tag not in best:
                best[tag] = got
                continue
            for name, res in got["result"].items():
                for stage, row in res.items():
                    for mode, v in row.items():
                        old = best[tag]["result"][name][stage]
                        old[mode] = min(old[mode], v)
    return best["after"], best["before"]
