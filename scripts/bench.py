"""jaxplan's benchmarks: every figure beside a baseline measured in the same run.

    python scripts/bench.py collision [--repeats 3] [--big]   # kernel vs NumPy slab, shapely
    python scripts/bench.py episodes [--scenario S] [--planner P] [--batches 16 64] [--single 8]
    python scripts/bench.py memory [--trials 1000]            # peak RSS of a 1,000-trial batch
    python scripts/bench.py profile [--planners ...] [--batch 16] [--baseline-src DIR]
    python scripts/bench.py all [--write-docs] [--rrt-json FILE]   # everything

``--write-docs`` writes ``docs/benchmarks.md``: the machine (CPU model, cores, jax/jaxlib,
commit), every figure with its baseline and ratio, and the command that produced it.
``--rrt-json FILE`` adds a section rendered from ``scripts/bench_rrt.py --json`` output (a
list of row dicts, or a dict with ``rows`` and optional ``title``/``command``/``notes``).

``profile`` times the pieces of one closed-loop tick (world step, each planner stage, the
motion rule, the whole tick) on episode states captured after 20-120 ticks, run one trial per
program (as ``jaxplan run`` does by default) and vmapped over a batch. With ``--baseline-src
DIR`` (a copy of an older ``jaxplan`` package's parent folder) it runs the same profile on
both source trees in alternating subprocesses and prints after/before ratios: the before/after
figures of an optimisation, on the same machine in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs" / "benchmarks.md"
TARGETS = {
    "collision_rate": 4e9,  # tests/s at 100k x 64 (issue 17: not slower than 4 G)
    "collision_vs_shapely": 40.0,
    "batched_vs_single": 50.0,
    "memory_bytes": 2 * 1024 ** 3,
    "rrt_vs_ompl": 10.0,  # plans/s at batch 1024 against OMPL with the exact Python validator
}


# ---------------------------------------------------------------------------------------------
# Shared helpers


def round_times(fn, repeats: int, min_time: float = 0.2, clock=time.perf_counter
                ) -> list[float]:
    """Seconds per call of ``fn`` in each of ``repeats`` rounds of enough calls to fill
    ``min_time`` seconds (after one warm-up call). ``clock``: wall (default) or
    ``time.process_time`` (CPU seconds of this process, all threads: less sensitive to other
    jobs on a shared machine). Report their median and spread (:func:`median_spread`)."""
    fn()
    t = clock()
    fn()
    once = max(clock() - t, 1e-6)
    n = max(1, int(min_time / once))
    out = []
    for _ in range(repeats):
        t = clock()
        for _ in range(n):
            fn()
        out.append((clock() - t) / n)
    return out


def median_time(fn, repeats: int, min_time: float = 0.2, clock=time.perf_counter) -> float:
    """The median of :func:`round_times`."""
    return median_spread(round_times(fn, repeats, min_time, clock))[0]


def machine() -> dict:
    from jaxplan.reproduce import machine as run_machine

    return run_machine()


def machine_line(m: dict) -> str:
    return (f"{m['cpu']}, {m['cores']} cores (load {m['load']:.1f} at start), "
            f"jax {m['jax']}, jaxlib {m['jaxlib']}, backend {m['backend']}, "
            f"numpy {m['numpy']}, Python {m['python']}, commit {m['commit']}")


def md_table(head: list[str], rows: list[list]) -> str:
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def section(title: str, command: str, table: str, notes: str = "", data=None) -> dict:
    return dict(title=title, command=command, table=table, notes=notes, data=data)


def print_section(s: dict) -> None:
    print(f"\n## {s['title']}\n\n`{s['command']}`\n\n{s['table']}")
    if s["notes"]:
        print(f"\n{s['notes']}")
    sys.stdout.flush()


# ---------------------------------------------------------------------------------------------
# Collision kernel

COLLISION_SIZES = [(4096, 64), (100_000, 64), (4096, 1500)]
COLLISION_BIG = [(1_000_000, 64), (100_000, 400)]


def make_problem(n_seg: int, n_box: int, seed: int = 0):
    """Random segments (length ~ N(0, 40) per axis) and boxes (1-60 units) in an 800 x 600 map,
    float32: ``p0, p1 (S, 2)``, ``boxes (B, 4)``."""
    import numpy as np

    rng = np.random.default_rng(seed)
    scale = np.array([800.0, 600.0])
    p0 = rng.uniform(0, 1, (n_seg, 2)) * scale
    p1 = np.clip(p0 + rng.normal(0, 40, (n_seg, 2)), 0, scale)
    lo = rng.uniform(0, 1, (n_box, 2)) * scale
    boxes = np.concatenate([lo, lo + rng.uniform(1, 60, (n_box, 2))], 1)
    return p0.astype(np.float32), p1.astype(np.float32), boxes.astype(np.float32)


def numpy_slab(p0, p1, boxes, chunk: int = 2048):
    """Branchless float32 slab test (reciprocal direction, NaN-ignoring fmin/fmax), chunked
    over segments to stay in cache. Misses some exact touches; it is the speed baseline."""
    import numpy as np

    out = np.empty(len(p0), bool)
    lox, loy, hix, hiy = (boxes[None, :, k] for k in range(4))
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = (np.float32(1.0) / (p1 - p0)).astype(np.float32)
        for s in range(0, len(p0), chunk):
            ax, ay = p0[s:s + chunk, 0, None], p0[s:s + chunk, 1, None]
            rx, ry = inv[s:s + chunk, 0, None], inv[s:s + chunk, 1, None]
            x1, x2 = (lox - ax) * rx, (hix - ax) * rx
            y1, y2 = (loy - ay) * ry, (hiy - ay) * ry
            tmin = np.fmax(np.fmax(np.fmin(x1, x2), np.fmin(y1, y2)), np.float32(0))
            tmax = np.fmin(np.fmin(np.fmax(x1, x2), np.fmax(y1, y2)), np.float32(1))
            out[s:s + chunk] = (tmin <= tmax).any(-1)
    return out


def bench_collision(repeats: int = 3, big: bool = False) -> dict:
    """Tests/s (one segment against one box) of the jitted any-hit kernel, NumPy and shapely."""
    import jax
    import jax.numpy as jnp
    import numpy as np
    import shapely

    from jaxplan import collision, compile_options

    f = jax.jit(collision.segments_hit_any, compiler_options=compile_options.cpu())
    plain = jax.jit(collision.segments_hit_any)  # the default compile, for comparison
    data, rows = [], []
    for n_seg, n_box in COLLISION_SIZES + (COLLISION_BIG if big else []):
        p0, p1, boxes = make_problem(n_seg, n_box)
        jp0, jp1, jb = jnp.asarray(p0), jnp.asarray(p1), jnp.asarray(boxes)
        mask = jnp.ones(n_box, bool)
        r_jax = round_times(lambda: f(jp0, jp1, jb, mask).block_until_ready(),  # noqa: B023
                            repeats)
        t_jax, lo_jax, hi_jax = median_spread(r_jax)
        t_plain = median_time(lambda: plain(jp0, jp1, jb, mask).block_until_ready(),  # noqa: B023
                            repeats)
        t_np = median_time(lambda: numpy_slab(p0, p1, boxes), max(1, repeats // 2))  # noqa: B023
        k = max(1, min(n_seg, 1_000_000 // n_box))  # shapely subsample: ~1 M tests
        lines = shapely.linestrings(np.stack([p0[:k], p1[:k]], 1))
        polys = shapely.box(boxes[:, 0], boxes[:, 1], boxes[:, 2], boxes[:, 3])
        t_sh = median_time(lambda: shapely.intersects(lines[:, None], polys[None, :]).any(1),  # noqa: B023
                         1, min_time=0.0)
        got = np.asarray(f(jp0, jp1, jb, mask))
        same = bool(np.array_equal(got, np.asarray(plain(jp0, jp1, jb, mask))))
        agree = float(np.mean(got == numpy_slab(p0, p1, boxes)))
        sh = shapely.intersects(lines[:, None], polys[None, :]).any(1)
        missed = int(np.sum(sh & ~got[:k]))  # shapely hits jaxplan calls free: must be 0
        tests = n_seg * n_box
        d = dict(size=f"{n_seg} x {n_box}", jax=tests / t_jax, jax_default=tests / t_plain,
                 jax_spread=(tests / hi_jax, tests / lo_jax),
                 numpy=tests / t_np, shapely=k * n_box / t_sh, agree=agree, missed=missed,
                 same_flags=same)
        data.append(d)
        rows.append([d["size"], f"{d['jax'] / 1e9:.2f} G ({tests / hi_jax / 1e9:.2f}-"
                     f"{tests / lo_jax / 1e9:.2f})",
                     f"{d['jax_default'] / 1e9:.2f} G ({'same' if same else 'DIFFERENT'} "
                     "flags)", f"{d['numpy'] / 1e6:.0f} M",
                     f"{d['shapely'] / 1e6:.1f} M", f"{d['jax'] / d['numpy']:.1f}x",
                     f"{d['jax'] / d['shapely']:.0f}x", f"{agree:.5f}", missed])
    table = md_table(["segments x boxes", "jaxplan (tests/s): median (min-max)",
                      "default compile", "NumPy slab",
                      "shapely",
                      "jaxplan / NumPy", "jaxplan / shapely", "agreement with NumPy",
                      "shapely hits jaxplan missed"], rows)
    main = next(d for d in data if d["size"] == "100000 x 64")
    ok_rate = main["jax"] >= TARGETS["collision_rate"]
    ok_sh = main["jax"] / main["shapely"] >= TARGETS["collision_vs_shapely"]
    notes = (f"Medians over {repeats} rounds (the jaxplan column with its spread). "
             f"One test = one segment against one box (`collision.segments_hit_any`, jitted "
             f"with `compile_options.cpu()`, float32; *default compile*: plain `jax.jit`, its "
             f"flags compared with the first). Targets at 100k x 64: >= 4 G tests/s "
             f"({_met(ok_rate)}: "
             f"{main['jax'] / 1e9:.2f} G) and >= 40x shapely ({_met(ok_sh)}: "
             f"{main['jax'] / main['shapely']:.0f}x). shapely (`shapely.intersects` on geometry "
             f"arrays) runs on a subsample of ~1 M tests; the NumPy slab test is branchless "
             f"float32 and misses some exact touches (hence agreement < 1).")
    cmd = f"python scripts/bench.py collision --repeats {repeats}" + (" --big" if big else "")
    return section("Collision kernel", cmd, table, notes, data)


def _met(ok: bool) -> str:
    return "met" if ok else "missed"


# ---------------------------------------------------------------------------------------------
# Episodes: batched against one at a time


def median_spread(xs) -> tuple[float, float, float]:
    """``(median, min, max)`` of repeated measurements."""
    import statistics

    return statistics.median(xs), min(xs), max(xs)


def fmt_ms(xs) -> str:
    """A median with its spread (min-max over the repeats), in milliseconds."""
    m, lo, hi = median_spread(xs)
    return f"{1e3 * m:.1f} ({1e3 * lo:.1f}-{1e3 * hi:.1f})"


EPISODE_TARGETS = {"multistage": 20.0}  # batched vs one at a time per episode; others 10x
EPISODE_TRIALS = {"multistage": 64, "rrt-epn": 32}  # trials per mode; the baselines' are long


def bench_episodes(scenario_name: str = "office-dynamic", planners=None, trials=None,
                   batch: int = 32, repeats: int = 3, seed: int = 0) -> dict:
    """Seconds per episode of the same trials one at a time (the baseline: the batch-1
    program, one thread), as ``jaxplan run`` runs them by default (``run_trials`` with no
    ``batch`` or ``workers``) and as one vmapped program of ``batch`` slots per core
    (refilled); medians over ``repeats`` rounds, records compared with the baseline's."""
    import numpy as np

    from jaxplan import world
    from jaxplan.experiment import episode_config, run_trials
    from jaxplan.planners import PLANNERS, get_planner
    from jaxplan.runtime import Runner, schedule
    from jaxplan.scenario import load_scenario

    scenario = load_scenario(scenario_name)
    wp = world.make_params(scenario)
    cores = os.cpu_count() or 1
    planners = planners or [p for p in PLANNERS if p != "multistage-grad"]
    data = []
    for name in planners:
        n = trials or EPISODE_TRIALS.get(name, 16)
        planner = get_planner(name)
        runner = Runner(planner, episode_config(scenario))
        params = planner.default_params()
        per = max(1, min(batch, n // cores))
        auto, groups, threads = schedule(n, planner=name)
        modes = [("one at a time (baseline)", 1, 1),
                 (f"default (batch {auto} x {threads} threads)", None, None),
                 (f"{cores} threads x batch {per}, refilled", per, cores)]
        compile_s = {b: runner.warm(wp, params, b) for b in sorted({1, auto, per})}
        times = {m: [] for m, _, _ in modes}
        recs = {}
        for _ in range(repeats):
            for mode, b, w in modes:
                t = time.perf_counter()
                recs[mode] = run_trials(scenario, name, n, seed=seed, batch=b, workers=w,
                                        runner=runner)
                times[mode].append((time.perf_counter() - t) / n)
        base = median_spread(times[modes[0][0]])[0]
        for mode, b, _ in modes:
            data.append(dict(planner=name, mode=mode, trials=n, times=times[mode],
                             compile=compile_s[b or auto],
                             ratio=base / median_spread(times[mode])[0],
                             same=recs[mode] == recs[modes[0][0]],
                             ticks=float(np.mean([r["time_s"] for r in recs[mode]]))
                             / scenario.clock.dt))
    rows = [[d["planner"], d["mode"], d["trials"], f"{d['compile']:.1f}",
             fmt_ms(d["times"]), f"{d['ratio']:.2f}x", "yes" if d["same"] else "NO"]
            for d in data]
    table = md_table(["planner", "mode", "trials", "compile s",
                      "ms per episode: median (min-max)", "vs one at a time",
                      "records equal"], rows)
    met = []
    for name in planners:
        best = max(d["ratio"] for d in data if d["planner"] == name)
        target = EPISODE_TARGETS.get(name, 10.0)
        met.append(f"{name} {best:.2f}x of {target:.0f}x ({_met(best >= target)})")
    notes = (f"{scenario_name}, seed {seed}, the planners' default parameters; wall time "
             f"after compilation, per episode, median and spread (min-max) over {repeats} "
             f"rounds, each round running every mode on the same trials (0..n-1). *one at a "
             f"time*: the batch-1 program, one thread, trial after trial. *default*: "
             f"`run_trials` with no `batch` or `workers` (what `jaxplan run` does). *N threads "
             f"x batch B, refilled*: one vmapped program of B slots per thread over a "
             f"contiguous share of the trials, a finished trial's slot refilled with the next "
             f"(`episode.run_lockstep`: the batch leaves its loop once 1/8 of its slots are "
             f"free). Targets (batched against one at a time): " + "; ".join(met) + ".")
    cmd = (f"python scripts/bench.py episodes --scenario {scenario_name} --batch {batch} "
           f"--repeats {repeats}")
    return section(f"Episodes: batched vs one at a time ({scenario_name})", cmd, table, notes,
                   data)


# ---------------------------------------------------------------------------------------------
# Memory: peak RSS of a 1,000-trial batch, in a subprocess


def _memory_child(scenario_name: str, planner_name: str, trials: int, ticks: int) -> None:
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
            cmd = [sys.executable, __file__, "_memory-child", scenario, p, str(n), str(ticks)]
            out = subprocess.run(cmd, capture_output=True, text=True, check=True,
                                 env=_child_env(None))
            got[n] = json.loads(out.stdout.strip().splitlines()[-1])
        d = dict(planner=p, scenario=scenario, trials=trials, peak=got[trials]["peak"],
                 base=got[1]["peak"], wall=got[trials]["wall"],
                 grew=got[trials]["after"] - got[trials]["before"],
                 grew1=got[1]["after"] - got[1]["before"])
        data.append(d)
        rows.append([p, scenario, f"{d['base'] / 2**20:.0f} MiB", f"{d['peak'] / 2**20:.0f} MiB",
                     f"{d['peak'] / d['base']:.2f}x", f"{d['grew1'] / 2**20:.1f} MiB",
                     f"{d['grew'] / 2**20:.1f} MiB",
                     _met(d["peak"] <= TARGETS["memory_bytes"])])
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


def _child_env(src: str | None) -> dict:
    env = dict(os.environ)
    env["JAXPLAN_CONFIG_DIR"] = env.get("JAXPLAN_CONFIG_DIR", str(ROOT / "configs"))
    if src:
        env["PYTHONPATH"] = os.pathsep.join([src] + [p for p in [env.get("PYTHONPATH")] if p])
    return env


# ---------------------------------------------------------------------------------------------
# Profile: where a tick's time goes


def _stages(planner, ecfg, wp, params):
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
        m = episode.move(ecfg, wp, obs.world.robot, path, has_plan, obs.view)
        return planner.moved(params, s.planner, m.path), m.moved, m.checks

    def tick_stage(s, key):
        return episode.tick(planner, ecfg, wp, params, s, key)

    def prefix(k):
        def f(s, key):
            obs = episode.observe(wp, s, key)
            return run_stages(planner.stages[:k], params, s.planner, obs.view, obs.key,
                              budget)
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
    run = jax.jit(jax.vmap(lambda s, k: episode.run(planner, ecfg, wp, params, s, k, chunk)))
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
        stages = _stages(planner, ecfg, wp, params)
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
    cmd = [sys.executable, __file__, "profile", "--json", "--scenario", args.scenario,
           "--batch", str(args.batch), "--repeats", str(args.repeats),
           "--episodes", str(args.episodes), "--modes", *args.modes, "--stages", *args.stages,
           "--planners",
           *args.planners] + (["--detail"] if args.detail else [])
    best: dict[str, dict] = {}
    for _ in range(args.rounds):
        for tag, where in (("before", src), ("after", args.src)):
            out = subprocess.run(cmd, capture_output=True, text=True, env=_child_env(where))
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


# ---------------------------------------------------------------------------------------------
# docs/benchmarks.md


def rrt_section(path: str) -> dict:
    """A section from ``scripts/bench_rrt.py --json`` output: a list of row dicts, or a dict
    with ``rows`` (and optional ``title``, ``command``, ``notes``)."""
    got = json.loads(Path(path).read_text())
    if isinstance(got, dict) and "maps" in got:  # bench_rrt.py's own format
        return _rrt_maps_section(path, got)
    meta = got if isinstance(got, dict) else {}
    rows = got.get("rows", []) if isinstance(got, dict) else got
    if isinstance(rows, dict):
        rows = [rows]
    head = list(dict.fromkeys(k for r in rows for k in r))
    fmt = lambda v: f"{v:.4g}" if isinstance(v, float) else str(v)  # noqa: E731
    table = md_table(head, [[fmt(r.get(k, "")) for k in head] for r in rows]) if rows else ""
    return section(meta.get("title", "RRT (scripts/bench_rrt.py)"),
                   meta.get("command", f"python scripts/bench_rrt.py --json > {path}"),
                   table, meta.get("notes", ""), got)


RRT_COLUMNS = ("map", "tool", "batch", "plans/s", "vs OMPL (exact MV)",
               "vs OMPL on every core", "success", "solved/s vs OMPL", "raw length",
               "short length", "clip raw / short", "checks/plan")


def _rrt_maps_section(path: str, got: dict) -> dict:
    """``bench_rrt.py --json``'s ``{"meta", "maps": {map: {"problem", "rows"}}}``: one table,
    every plans/s beside OMPL's with its exact Python motion validator on the same map."""
    rows, verdicts = [], []
    for name, m in got["maps"].items():
        exact = [r for r in m["rows"] if "exact" in r["tool"]]
        one = next((r for r in exact if r.get("workers", 1) == 1), None)
        every = next((r for r in exact if r.get("workers", 1) > 1), None)
        base = one["plans_per_s"] if one else None
        solved = one["plans_per_s"] * one["success"] if one else None
        for r in m["rows"]:
            ratio = f"{r['plans_per_s'] / base:.1f}x" if base else "-"
            r_all = f"{r['plans_per_s'] / every['plans_per_s']:.1f}x" if every else "-"
            s_ratio = f"{r['plans_per_s'] * r['success'] / solved:.1f}x" if solved else "-"
            if base and r["batch"] == 1024 and r["tool"].startswith("jaxplan"):
                x = r["plans_per_s"] / base
                also = (f"; {r['plans_per_s'] / every['plans_per_s']:.1f}x OMPL on "
                        f"{every['workers']} processes" if every else "")
                verdicts.append(f"{name}, {r['tool'].split(' (')[0]}: {x:.1f}x "
                                f"({_met(x >= TARGETS['rrt_vs_ompl'])}{also})")
            rows.append([name, r["tool"], str(r["batch"]), f"{r['plans_per_s']:.0f}", ratio,
                         r_all, f"{r['success']:.3f}", s_ratio, f"{r['raw_length']:.0f}",
                         f"{r['short_length']:.0f}",
                         f"{r['clip_raw']:.2f} / {r['clip_short']:.2f}",
                         f"{r['checks']:.0f}"])
    notes = ("Same start, goal and inflated float32 boxes for both tools; jaxplan's plans/s "
             "include shortcutting (`shortcut.converge`, the query default; rows marked + greedy: "
             "`path.post_process`), OMPL's only `solve()`; clip = the "
             "fraction of returned paths that meet an obstacle under an exact float64 recheck "
             "(closed boxes, no tolerance); solved/s = plans/s x success, against OMPL's. "
             "jaxplan's rows with threads split the batch into one contiguous chunk per thread "
             "(`jaxplan.query.runner`, the same per-query results); *OMPL on every core* is "
             "the exact-validator run in that many processes at once (the sum of their "
             "plans/s). The target is against OMPL in one process, as the issue states it; "
             "the every-core column is the like-for-like use of the machine. "
             "Targets: >= 10x OMPL at batch 1024 (" + "; ".join(verdicts) + "), goal 13,000 "
             "plans/s. Configuration: " + json.dumps(got.get("meta", {}).get("jaxplan_config",
                                                                              "")))
    return section("RRT queries against OMPL (scripts/bench_rrt.py)",
                   f"python scripts/bench_rrt.py --json {path}",
                   md_table(list(RRT_COLUMNS), rows), notes, got)


def lengths_section(path: str) -> dict:
    """A section from ``scripts/bench_rrt.py --lengths N --json`` output (which holds its own
    table, command and notes)."""
    got = json.loads(Path(path).read_text())
    return section(got["title"], got["command"], got["table"], got["notes"], got)


def write_docs(sections: list[dict], mach: dict, command: str, wall: float,
               path: Path = DOCS) -> None:
    parts = [
        "# Benchmarks",
        "",
        f"Written by `{command}` ({wall:.0f} s). Every figure stands beside a baseline "
        "measured in the same run, and the ratios are what to compare: the machine is shared "
        "with other jobs, so absolute figures vary from run to run.",
        "",
        f"**Machine:** {machine_line(mach)}.",
    ]
    for s in sections:
        parts += ["", f"## {s['title']}", "", f"`{s['command']}`", "", s["table"]]
        if s["notes"]:
            parts += ["", s["notes"]]
    parts += ["", "## Where an accelerator would change the picture", "", ACCELERATOR]
    path.write_text("\n".join(parts) + "\n")


ACCELERATOR = (
    "Not measured: no accelerator is lent to this project. On this CPU a batched tick is "
    "dominated by the number of small XLA kernels it launches (the local search's rounds, "
    "each a few dozen kernels on a handful of lanes), not by geometry (counted with "
    "`jax.profiler`), which is why a vmapped batch gains little over one-trial programs on "
    "every core (multi-stage 1.5x) or loses (the other planners; Episodes above). A GPU "
    "launches kernels at a higher fixed cost and runs the lanes of one kernel in "
    "parallel, so there the batched program is the only sensible mode, and a batch pays for "
    "its slowest lane's rounds in every kernel: compaction (`jaxplan.compact`) and refilling "
    "freed slots matter more than here. The collision kernel is a dense segment x box test "
    "and would scale with the device's arithmetic throughput.")


# ---------------------------------------------------------------------------------------------
# Command line


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("collision", help="kernel throughput vs NumPy and shapely")
    c.add_argument("--repeats", type=int, default=3)
    c.add_argument("--big", action="store_true", help="also 1M x 64 and 100k x 400")
    e = sub.add_parser("episodes", help="batched vs one-at-a-time episodes")
    e.add_argument("--scenario", default="office-dynamic")
    e.add_argument("--planners", nargs="+", default=None, help="default: all but -grad")
    e.add_argument("--trials", type=int, default=None,
                   help="trials per mode (default: 64 multistage, 32 rrt-epn, 16 the others)")
    e.add_argument("--batch", type=int, default=32, help="slots per thread, batched mode")
    e.add_argument("--repeats", type=int, default=3)
    m = sub.add_parser("memory", help="peak RSS of a large batch (subprocess)")
    m.add_argument("--trials", type=int, default=1000)
    m.add_argument("--ticks", type=int, default=20)
    m.add_argument("--planners", nargs="+", default=["multistage", "mprrt-adv"])
    p = sub.add_parser("profile", help="per-stage timings of one tick")
    p.add_argument("--scenario", default="office-dynamic")
    p.add_argument("--planners", nargs="+", default=["multistage", "mprrt-adv"])
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--detail", action="store_true", help="every planner stage")
    p.add_argument("--stages", nargs="+", default=list(BRIEF_STAGES))
    p.add_argument("--modes", nargs="+", default=list(ALL_MODES), choices=ALL_MODES)
    p.add_argument("--episodes", type=int, default=0,
                   help="also time this many whole episodes one at a time, and a batch")
    p.add_argument("--baseline-src", help="folder holding an older jaxplan package: "
                   "print before -> after for each cell")
    p.add_argument("--src", help="with --baseline-src: the folder of the jaxplan package to "
                   "compare (default: the one this Python imports)")
    p.add_argument("--rounds", type=int, default=2, help="with --baseline-src: alternations")
    p.add_argument("--json", action="store_true", help="print the result as one JSON line")
    a = sub.add_parser("all", help="every benchmark (26 min at load 10 on 2 cores)")
    a.add_argument("--write-docs", action="store_true", help=f"write {DOCS.relative_to(ROOT)}")
    a.add_argument("--rrt-json", help="add scripts/bench_rrt.py --json output as a section")
    a.add_argument("--lengths-json",
                   help="add scripts/bench_rrt.py --lengths N --json output as a section")
    a.add_argument("--big", action="store_true", help="bigger collision sizes")
    ch = sub.add_parser("_memory-child")
    ch.add_argument("scenario")
    ch.add_argument("planner")
    ch.add_argument("trials", type=int)
    ch.add_argument("ticks", type=int)
    args = ap.parse_args(argv)

    if args.cmd == "_memory-child":
        _memory_child(args.scenario, args.planner, args.trials, args.ticks)
        return
    t0 = time.perf_counter()
    mach = machine()
    if not getattr(args, "json", False):
        print(machine_line(mach))
    if args.cmd == "collision":
        print_section(bench_collision(args.repeats, args.big))
    elif args.cmd == "episodes":
        print_section(bench_episodes(args.scenario, args.planners, args.trials, args.batch,
                                     args.repeats))
    elif args.cmd == "memory":
        print_section(bench_memory(args.trials, args.ticks, args.planners))
    elif args.cmd == "profile":
        cmd = "python scripts/bench.py " + " ".join(sys.argv[1:] if argv is None else argv)
        kw = dict(detail=args.detail, modes=args.modes, episodes=args.episodes,
                  stages=args.stages)
        if args.json:
            print(json.dumps(profile(args.scenario, args.planners, args.batch, args.repeats,
                                     **kw)))
        elif args.baseline_src:
            after, before = profile_compare(args, args.baseline_src)
            print_section(profile_section(after, before, cmd))
        else:
            print_section(profile_section(
                profile(args.scenario, args.planners, args.batch, args.repeats, **kw), None,
                cmd))
    elif args.cmd == "all":
        sections = []
        for make in (lambda: bench_collision(3, args.big),
                     lambda: bench_episodes("office-dynamic"),
                     lambda: bench_memory(1000, 20, ("multistage", "mprrt-adv")),
                     lambda: profile_section(
                         profile("office-dynamic", ("multistage", "mprrt-adv"), 16, 3,
                                 modes=("vmap(1)", "vmap(B)"), stages=ALL_STAGES),
                         None, "python scripts/bench.py profile --planners multistage "
                         "mprrt-adv --repeats 3 --modes 'vmap(1)' 'vmap(B)' --stages "
                         "'planner.step (whole)' 'whole tick'")):
            s = make()
            print_section(s)
            sections.append(s)
        if args.rrt_json:
            s = rrt_section(args.rrt_json)
            print_section(s)
            sections.append(s)
        if args.lengths_json:
            s = lengths_section(args.lengths_json)
            print_section(s)
            sections.append(s)
        wall = time.perf_counter() - t0
        print(f"\nall: {wall:.0f} s")
        if args.write_docs:
            cmd = "python scripts/bench.py " + " ".join(sys.argv[1:] if argv is None else argv)
            write_docs(sections, mach, cmd, wall)
            print(f"wrote {DOCS.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
