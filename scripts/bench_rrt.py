"""One-shot RRT queries per second: jaxplan's batched bidirectional RRTs against OMPL's RRTConnect.

    python scripts/bench_rrt.py [--maps office 800] [--batches 1 64 1024 4096] [--solves 64]
                                [--algorithms connect paper] [--seed 0] [--no-ompl] [--json OUT]
                                [--workers N] [--ompl-procs N] [--shorten taut converge greedy]
    python scripts/bench_rrt.py --lengths 64 [--maps office 800] [--seed 0] [--json OUT]

Both tools solve the same problem: the scenario's start and goal (``<map>-dynamic`` without
its movers), and the map's static boxes plus the four border boxes of
``jaxplan.world.border_boxes``, all inflated by the robot's half-size (the planner's view),
rounded once to float32 (jaxplan's dtype) so both tools see bit-identical geometry.

jaxplan, two rows per batch size: ``algorithm="connect"`` (``jaxplan.trees.connect``: RRT-Connect
like OMPL's, range 0.2 x the map's diagonal unless ``--connect-range``, no goal bias,
``--connect-capacity`` nodes per tree, both trees restarted when one fills up) and
``algorithm="paper"`` (``jaxplan.trees.rrt.grow``: the paper's bidirectional RRT, 1,024 nodes per
tree), each within a budget of collision checks and then shortcutting (``--shorten``:
``QueryConfig.shorten``, default ``taut`` (``jaxplan.taut``), ``converge``; ``greedy``: Algorithm 5;
both give rows in one run) (``jaxplan.query``), compiled per batch size; the compile is timed
on its own (``lower().compile()``, persistent cache off), then (after one untimed call for batches
below 1024) batch ``B`` is called
``max(1, ceil(solves / B))`` times (call ``r`` with key ``fold_in(key(seed), r)``) and
plans/s is queries / wall time (plan and shortcut both included). Every batch runs through
``jaxplan.query.runner.QueryRunner``: one contiguous chunk per thread (``--workers``, default
one per core), each chunk a compiled program that is a vmapped batch loop when the chunk
has at most the lane count (``--lanes``, ``--connect-lanes``) queries
(``query.solve_batch``: it pays for its slowest query), else that many lanes refilled with
new queries as theirs finish (``query.solve_stream``). Same per-query results either way.

OMPL (``pip install 'jaxplan[bench]'``): RealVectorStateSpace(2) on the map's rectangle,
RRTConnect with its default range, a Python ``StateValidityChecker`` (point in no box) and
a Python ``MotionValidator`` subclass with an exact float64 segment test (pure Python or
NumPy, whichever a short calibration finds faster on that map), ``solves`` solves timed
(``ss.solve`` only: ``simplifySolution`` is timed apart). A second run uses OMPL's default
discrete motion validation (states every 1 % of the space's extent) to count clipping paths.
The exact-validator run is repeated in ``--ompl-procs`` processes at once (default one per
core): OMPL on the whole machine, the like-for-like comparison for jaxplan's threads.

Every returned path is rechecked in NumPy float64 against the closed boxes with the exact
separating-axis test (no tolerance: the only error is float64 rounding of the cross
products, ~1e-13 units here). "clip" is the fraction of successful paths with a segment
touching a box (raw / shortcut). "checks/plan": segment tests per plan (jaxplan: RRT and
shortcutting; OMPL exact: ``checkMotion`` calls in ``solve``; OMPL discrete: state checks).

All figures are ratios against OMPL's exact-validator run in the same script run (one process,
and every core); on a shared machine only those are meaningful.

``--lengths N`` runs the path-length comparison instead: N random queries per map (start and
goal uniform, outside every inflated box), each solved by jaxplan's RRT-Connect (one vmapped
``query.solve_batch``) and OMPL's RRTConnect (exact validator), and measured against the exact
shortest path (:class:`jaxplan.query.visibility.Visibility`): jaxplan raw, + greedy
(Algorithm 5), + converge (``shortcut.converge``), + taut (the default: converge, then
``jaxplan.taut.pull``), all on the same raw paths, OMPL raw,
+ ``simplifySolution()``;
median and max of length / shortest, the shortcutters' checks and time per path.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import platform
import queue
import sys
import time

import numpy as np

from jaxplan.query import visibility
from jaxplan.scenario import load_scenario

SCENARIOS = {"office": "office-dynamic", "800": "800-dynamic"}


# --------------------------------------------------------------------------------------------
# The problem, in float64 NumPy (shared by both tools and the recheck)


def problem(map_name: str) -> dict:
    """Start, goal, bounds and the inflated boxes ``(K, 4)`` of one map (float32-exact)."""
    s = load_scenario(SCENARIOS[map_name])
    w, h = s.map.width, s.map.height
    boxes = s.map.walled_boxes(s.robot.size / 2)
    f32 = lambda a: np.asarray(np.asarray(a, np.float32), np.float64)  # noqa: E731
    return {"name": map_name, "start": f32(s.start), "goal": f32(s.goal),
            "bounds": f32([w, h]), "boxes": f32(boxes)}


def segments_clip(a: np.ndarray, b: np.ndarray, boxes: np.ndarray, chunk: int = 2048
                  ) -> np.ndarray:
    """``(S,)`` bool: closed segment ``a[i] -> b[i]`` (``(S, 2)`` float64) touches a box.

    Exact separating-axis test in float64: the bounding boxes overlap (exact comparisons)
    and the box's corners do not all lie strictly on one side of the segment's line.
    """
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    out = np.zeros(len(a), bool)
    lox, loy, hix, hiy = (boxes[:, k][None, :] for k in range(4))
    for i in range(0, len(a), chunk):
        p, q = a[i:i + chunk, :, None], b[i:i + chunk, :, None]
        x0, y0, x1, y1 = p[:, 0], p[:, 1], q[:, 0], q[:, 1]
        hit = ((np.minimum(x0, x1) <= hix) & (np.maximum(x0, x1) >= lox)
               & (np.minimum(y0, y1) <= hiy) & (np.maximum(y0, y1) >= loy))
        dx, dy = x1 - x0, y1 - y0
        f = [dx * (cy - y0) - dy * (cx - x0)
             for cx, cy in ((lox, loy), (lox, hiy), (hix, loy), (hix, hiy))]
        fmax = np.maximum(np.maximum(f[0], f[1]), np.maximum(f[2], f[3]))
        fmin = np.minimum(np.minimum(f[0], f[1]), np.minimum(f[2], f[3]))
        out[i:i + chunk] = np.any(hit & (fmax >= 0) & (fmin <= 0), axis=1)
    return out


def paths_clip(points: list[np.ndarray], boxes: np.ndarray) -> np.ndarray:
    """``(N,)`` bool: path ``n`` (``(L_n, 2)``) has a segment touching a box."""
    if not points:
        return np.zeros(0, bool)
    owner = np.concatenate([np.full(max(len(p) - 1, 0), n) for n, p in enumerate(points)])
    a = np.concatenate([p[:-1] for p in points])
    b = np.concatenate([p[1:] for p in points])
    bad = np.zeros(len(points), bool)
    if len(a):
        np.logical_or.at(bad, owner.astype(int), segments_clip(a, b, boxes))
    return bad


def lengths(points: list[np.ndarray]) -> np.ndarray:
    return np.array([np.sum(np.hypot(*np.diff(p, axis=0).T)) for p in points])


def quality(raw: list[np.ndarray], short: list[np.ndarray], ok: np.ndarray,
            boxes: np.ndarray) -> dict:
    """Success rate, mean lengths and clip fractions over the successful paths."""
    raw = [p for p, k in zip(raw, ok, strict=True) if k]
    short = [p for p, k in zip(short, ok, strict=True) if k]
    n = len(raw)
    nan = float("nan")
    return {"solves": int(len(ok)), "success": float(np.mean(ok)) if len(ok) else nan,
            "raw_length": float(np.mean(lengths(raw))) if n else nan,
            "short_length": float(np.mean(lengths(short))) if n else nan,
            "raw_points": float(np.mean([len(p) for p in raw])) if n else nan,
            "clip_raw": float(np.mean(paths_clip(raw, boxes))) if n else nan,
            "clip_short": float(np.mean(paths_clip(short, boxes))) if n else nan}


# --------------------------------------------------------------------------------------------
# jaxplan


def bench_jaxplan(pb: dict, batches: list[int], solves: int, seed: int, cfg, lanes: int,
                  workers: int) -> list[dict]:
    import jax
    import jax.numpy as jnp

    from jaxplan import validity
    from jaxplan.query import runner as query_runner

    boxes = jnp.asarray(pb["boxes"], jnp.float32)
    view = validity.make_view(boxes, jnp.ones(len(boxes), bool),
                              jnp.asarray(pb["bounds"], jnp.float32))
    base = jax.random.key(seed)
    rows = []
    for bsz in batches:
        starts = np.broadcast_to(np.asarray(pb["start"], np.float32), (bsz, 2))
        goals = np.broadcast_to(np.asarray(pb["goal"], np.float32), (bsz, 2))
        t0 = time.perf_counter()
        run = query_runner.QueryRunner(cfg, view, bsz, lanes=lanes, workers=workers)
        compile_s = time.perf_counter() - t0
        if bsz < 1024:  # one untimed call (for large batches it would double the run time)
            run(starts, goals, view, jax.random.fold_in(base, 10**6))
        reps = max(1, math.ceil(solves / bsz))
        t0 = time.perf_counter()
        outs = [run(starts, goals, view, jax.random.fold_in(base, r)) for r in range(reps)]
        wall = time.perf_counter() - t0
        out = jax.tree_util.tree_map(lambda *x: np.concatenate(x), *outs)
        ok = out.success
        raw = [np.asarray(p[:n], np.float64) for p, n in zip(out.raw.points, out.raw.length,
                                                            strict=True)]
        short = [np.asarray(p[:n], np.float64)
                 for p, n in zip(out.short.points, out.short.length, strict=True)]
        how = [f"{lanes} lanes, refilled"] if run.streamed else []
        if run.workers > 1:
            how.append(f"{run.workers} threads")
        tool = (f"jaxplan {cfg.algorithm}" + ("" if cfg.shorten == "taut" else
                                              f" + {cfg.shorten}")
                + (f" ({', '.join(how)})" if how else ""))
        row = {"tool": tool, "batch": bsz, "plans_per_s": reps * bsz / wall,
               "compile_s": compile_s, "wall_s": wall, "workers": run.workers,
               "checks": float(np.mean(out.counters.checks)),
               **quality(raw, short, ok, pb["boxes"])}
        rows.append(row)
        print(f"  {tool} {pb['name']} batch {bsz}: {row['plans_per_s']:.0f} plans/s, "
              f"compile {compile_s:.1f} s, success {row['success']:.3f}", file=sys.stderr)
    return rows


# --------------------------------------------------------------------------------------------
# OMPL


def _python_tests(boxes: np.ndarray):
    """Pure-Python exact point and segment tests (closed boxes), as a Python user writes them."""
    rows = [tuple(map(float, b)) for b in boxes]

    def point_free(x, y):
        for lx, ly, hx, hy in rows:  # noqa: SIM110 (a plain loop beats all() on a generator)
            if lx <= x <= hx and ly <= y <= hy:
                return False
        return True

    def segment_free(x0, y0, x1, y1):
        sx0, sx1 = (x0, x1) if x0 <= x1 else (x1, x0)
        sy0, sy1 = (y0, y1) if y0 <= y1 else (y1, y0)
        dx, dy = x1 - x0, y1 - y0
        for lx, ly, hx, hy in rows:
            if sx0 > hx or sx1 < lx or sy0 > hy or sy1 < ly:
                continue
            f1 = dx * (ly - y0) - dy * (lx - x0)
            f2 = dx * (hy - y0) - dy * (lx - x0)
            f3 = dx * (ly - y0) - dy * (hx - x0)
            f4 = dx * (hy - y0) - dy * (hx - x0)
            if max(f1, f2, f3, f4) >= 0 and min(f1, f2, f3, f4) <= 0:
                return False
        return True

    return point_free, segment_free


def _numpy_tests(boxes: np.ndarray):
    """NumPy exact point and segment tests (closed boxes, float64)."""
    lox, loy, hix, hiy = (np.ascontiguousarray(boxes[:, k]) for k in range(4))

    def point_free(x, y):
        return not np.any((lox <= x) & (x <= hix) & (loy <= y) & (y <= hiy))

    def segment_free(x0, y0, x1, y1):
        cand = ((min(x0, x1) <= hix) & (max(x0, x1) >= lox)
                & (min(y0, y1) <= hiy) & (max(y0, y1) >= loy))
        if not cand.any():
            return True
        ax, ay, bx, by = lox[cand] - x0, loy[cand] - y0, hix[cand] - x0, hiy[cand] - y0
        dx, dy = x1 - x0, y1 - y0
        f1, f2, f3, f4 = dx * ay - dy * ax, dx * by - dy * ax, dx * ay - dy * bx, dx * by - dy * bx
        fmax = np.maximum(np.maximum(f1, f2), np.maximum(f3, f4))
        fmin = np.minimum(np.minimum(f1, f2), np.minimum(f3, f4))
        return not np.any((fmax >= 0) & (fmin <= 0))

    return point_free, segment_free


def _calibrate(pb: dict, rng: np.random.Generator) -> tuple[str, dict]:
    """The faster of the pure-Python and NumPy segment tests on random segments."""
    w, h = pb["bounds"]
    a = rng.uniform(0, 1, (2000, 2)) * (w, h)
    b = a + rng.normal(0, 0.1 * max(w, h), a.shape)
    cost = {}
    for name, make in (("python", _python_tests), ("numpy", _numpy_tests)):
        _, seg = make(pb["boxes"])
        t0 = time.perf_counter()
        for p, q in zip(a, b, strict=True):
            seg(float(p[0]), float(p[1]), float(q[0]), float(q[1]))
        cost[name] = (time.perf_counter() - t0) / len(a) * 1e6
    return min(cost, key=cost.get), cost


def _ompl_setup(pb: dict, exact: bool, tests: str) -> dict:
    """OMPL's SimpleSetup with RRTConnect on the map, the scenario's start and goal, and the
    validity checkers (``calls``: state checks, motion checks so far)."""
    from ompl import base as ob
    from ompl import geometric as og

    point_free, segment_free = (_python_tests if tests == "python" else _numpy_tests)(pb["boxes"])

    calls = [0, 0]  # state checks, motion checks (counting costs ~0.1 us a call)

    class Validity(ob.StateValidityChecker):
        def isValid(self, s):
            calls[0] += 1
            return point_free(s[0], s[1])

    class ExactMotion(ob.MotionValidator):
        def checkMotion(self, s1, s2):
            calls[1] += 1
            return segment_free(s1[0], s1[1], s2[0], s2[1])

    space = ob.RealVectorStateSpace(2)
    bounds = ob.RealVectorBounds(2)
    for k in range(2):
        bounds.setLow(k, 0.0)
        bounds.setHigh(k, float(pb["bounds"][k]))
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)
    si = ss.getSpaceInformation()
    svc = Validity(si)
    ss.setStateValidityChecker(svc)
    mv = ExactMotion(si) if exact else None
    if exact:
        si.setMotionValidator(mv)
    start, goal = space.allocState(), space.allocState()
    for k in range(2):
        start[k], goal[k] = float(pb["start"][k]), float(pb["goal"][k])
    ss.setStartAndGoalStates(start, goal)
    planner = og.RRTConnect(si)
    ss.setPlanner(planner)
    ss.setup()
    return {"ss": ss, "si": si, "space": space, "planner": planner, "calls": calls,
            "keep": (svc, mv, start, goal)}


def bench_ompl(pb: dict, solves: int, seed: int, exact: bool, timeout: float,
               tests: str) -> dict:
    o = _ompl_setup(pb, exact, tests)
    ss, si, planner, calls = o["ss"], o["si"], o["planner"], o["calls"]

    ok, raw, short, plan_s, simp_s, checks = [], [], [], 0.0, 0.0, 0
    for _ in range(solves):
        ss.clear()
        calls[:] = [0, 0]
        t0 = time.perf_counter()
        ss.solve(timeout)
        plan_s += time.perf_counter() - t0
        checks += calls[1] if exact else calls[0]
        good = bool(ss.haveExactSolutionPath())
        ok.append(good)
        if not good:
            raw.append(np.array([pb["start"]]))
            short.append(raw[-1])
            continue
        raw.append(np.array([[s[0], s[1]] for s in ss.getSolutionPath().getStates()]))
        t0 = time.perf_counter()
        ss.simplifySolution()
        simp_s += time.perf_counter() - t0
        short.append(np.array([[s[0], s[1]] for s in ss.getSolutionPath().getStates()]))
    checker = f"exact MV ({tests})" if exact else "default discrete MV"
    row = {"tool": f"OMPL RRTConnect, {checker}", "batch": 1,
           "plans_per_s": solves / plan_s, "compile_s": 0.0, "wall_s": plan_s,
           "checks": checks / solves,
           "simplify_ms": 1e3 * simp_s / max(sum(ok), 1),
           "resolution": float(si.getStateValidityCheckingResolution()),
           "range": float(planner.getRange()),
           **quality(raw, short, np.array(ok), pb["boxes"])}
    print(f"  {row['tool']} {pb['name']}: {row['plans_per_s']:.0f} plans/s, "
          f"success {row['success']:.3f}, clip {row['clip_raw']:.2f}", file=sys.stderr)
    return row


def _ompl_worker(pb: dict, solves: int, seed: int, timeout: float, tests: str, barrier,
                 results) -> None:
    from ompl import util as ou

    ou.setLogLevel(ou.LOG_WARN)
    ou.RNG.setSeed(seed)
    barrier.wait()  # every process starts solving at once
    results.put(bench_ompl(pb, solves, seed, True, timeout, tests))


def bench_ompl_procs(pb: dict, solves: int, seed: int, timeout: float, tests: str,
                     procs: int) -> dict:
    """The exact-validator run in ``procs`` processes at once (OMPL on every core).

    Each process solves ``solves`` queries with its own OMPL seed; plans/s is the sum of the
    processes' rates (each over its own ``solve()`` time, as in the one-process row), the
    quality figures are their means.
    """
    import multiprocessing as mp

    ctx = mp.get_context("spawn")  # no fork of a process that runs XLA's threads
    barrier, results = ctx.Barrier(procs), ctx.Queue()
    workers = [ctx.Process(target=_ompl_worker, args=(pb, solves, seed + 1 + k, timeout, tests,
                                                      barrier, results)) for k in range(procs)]
    for w in workers:
        w.start()
    try:  # a child that dies would otherwise leave this waiting for ever
        got = [results.get(timeout=60 + 2 * solves * timeout) for _ in workers]
    except queue.Empty:
        for w in workers:
            w.terminate()
        sys.exit(f"bench_rrt: an OMPL process gave no result (exit codes "
                 f"{[w.exitcode for w in workers]})")
    for w in workers:
        w.join()
    row = {k: (float(np.mean([g[k] for g in got])) if isinstance(v, float) else v)
           for k, v in got[0].items()}
    row.update(tool=f"{got[0]['tool']}, {procs} processes", workers=procs,
               plans_per_s=float(sum(g["plans_per_s"] for g in got)),
               solves=int(sum(g["solves"] for g in got)))
    print(f"  {row['tool']} {pb['name']}: {row['plans_per_s']:.0f} plans/s", file=sys.stderr)
    return row


# --------------------------------------------------------------------------------------------
# Path length against the shortest path (--lengths N)


def reference(pb: dict) -> visibility.Visibility:
    """The exact shortest-path reference of one problem (:mod:`jaxplan.query.visibility`)."""
    w, h = pb["bounds"]
    return visibility.Visibility(pb["boxes"], w, h)


def random_queries(pb: dict, vis: visibility.Visibility, n: int, rng: np.random.Generator
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n`` start-goal pairs drawn uniformly in the map, both outside every (closed) inflated
    box and joined by some path; ``(starts, goals, shortest lengths)``, float32-exact."""
    w, h = pb["bounds"]
    out = []
    while len(out) < n:
        s, g = (np.asarray(np.asarray(rng.uniform(0, 1, 2) * (w, h), np.float32), np.float64)
                for _ in range(2))
        if paths_clip([s[None], g[None]], pb["boxes"]).any():
            continue
        ref = vis.shortest(s, g)
        if np.isfinite(ref) and ref > 0:
            out.append((s, g, ref))
    return tuple(np.array([o[k] for o in out]) for k in range(3))


def lengths_jaxplan(pb: dict, starts, goals, seed: int, cfg) -> list[dict]:
    """RRT-Connect queries (``cfg`` with greedy shortcutting), then the shorteners timed on
    the same raw paths: ``path.post_process``, ``shortcut.converge`` and ``"taut"`` (converge
    then ``jaxplan.taut.pull``; with the keys the default query would give them)."""
    import jax
    import jax.numpy as jnp

    from jaxplan import path as path_ops
    from jaxplan import query, shortcut, validity

    boxes = jnp.asarray(pb["boxes"], jnp.float32)
    view = validity.make_view(boxes, jnp.ones(len(boxes), bool),
                              jnp.asarray(pb["bounds"], jnp.float32))
    key = jax.random.key(seed)
    q = len(starts)
    out = jax.jit(query.solve_batch, static_argnames="cfg")(
        jnp.asarray(starts, jnp.float32), jnp.asarray(goals, jnp.float32), view, key, cfg=cfg)
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.fold_in(key, i),
                                                 shortcut.KEY_TAG))(jnp.arange(q))
    progs = {"greedy": jax.vmap(lambda p, k: path_ops.post_process(p, view)),
             "converge": jax.vmap(lambda p, k: shortcut.converge(p, view, k, cfg.shortcut)),
             "taut": jax.vmap(lambda p, k: shortcut.shorten(p, view, k, mode="taut",
                                                            cfg=cfg.shortcut,
                                                            taut_cfg=cfg.taut))}
    ok = np.asarray(out.success)
    pts = lambda p: [np.asarray(x[:n], np.float64) for x, n in zip(  # noqa: E731
        np.asarray(p.points), np.asarray(p.length), strict=True)]
    rows = [{"tool": f"jaxplan {cfg.algorithm}, raw", "paths": pts(out.raw), "ok": ok}]
    for name, fn in progs.items():
        t0 = time.perf_counter()
        run = jax.jit(fn).lower(out.raw, keys).compile()
        compile_s = time.perf_counter() - t0
        run(out.raw, keys)[1].block_until_ready()
        t0 = time.perf_counter()
        short, checks = run(out.raw, keys)
        checks.block_until_ready()
        wall = time.perf_counter() - t0
        rows.append({"tool": f"jaxplan {cfg.algorithm} + {name}"
                             + {"greedy": " (Algorithm 5)", "converge": "",
                                "taut": " (default)"}[name],
                     "paths": pts(short), "ok": ok,
                     "checks": float(np.mean(np.asarray(checks)[ok])),
                     "ms_per_path": 1e3 * wall / q, "compile_s": compile_s})
    return rows


def lengths_ompl(pb: dict, starts, goals, timeout: float, tests: str) -> list[dict]:
    """OMPL RRTConnect (exact motion validator) on each query, then ``simplifySolution()``
    (``simplifyMax``: until no gain), timed and its checks counted."""
    o = _ompl_setup(pb, True, tests)
    ss, space, calls = o["ss"], o["space"], o["calls"]
    ok, raw, short, simp_s, checks, states = [], [], [], 0.0, 0, 0
    for s, g in zip(starts, goals, strict=True):
        a, b = space.allocState(), space.allocState()
        for k in range(2):
            a[k], b[k] = float(s[k]), float(g[k])
        ss.setStartAndGoalStates(a, b)
        ss.clear()
        ss.solve(timeout)
        good = bool(ss.haveExactSolutionPath())
        ok.append(good)
        if not good:
            raw.append(np.array([s]))
            short.append(raw[-1])
            continue
        raw.append(np.array([[x[0], x[1]] for x in ss.getSolutionPath().getStates()]))
        calls[:] = [0, 0]
        t0 = time.perf_counter()
        ss.simplifySolution()
        simp_s += time.perf_counter() - t0
        checks, states = checks + calls[1], states + calls[0]
        short.append(np.array([[x[0], x[1]] for x in ss.getSolutionPath().getStates()]))
    ok = np.array(ok)
    n = max(int(ok.sum()), 1)
    return [{"tool": "OMPL RRTConnect, raw", "paths": raw, "ok": ok},
            {"tool": "OMPL RRTConnect + simplifySolution", "paths": short, "ok": ok,
             "checks": checks / n, "state_checks": states / n, "ms_per_path": 1e3 * simp_s / n}]


def length_rows(rows: list[dict], ref: np.ndarray, boxes: np.ndarray) -> list[dict]:
    """Length / shortest over each tool's successful queries: median, max, mean; clip."""
    out = []
    for r in rows:
        ok = r["ok"]
        paths = [p for p, k in zip(r["paths"], ok, strict=True) if k]
        ratio = lengths(paths) / ref[ok] if paths else np.array([np.nan])
        out.append({k: v for k, v in r.items() if k not in ("paths", "ok")}
                   | {"success": float(np.mean(ok)), "solved": int(ok.sum()),
                      "median": float(np.median(ratio)), "max": float(np.max(ratio)),
                      "mean": float(np.mean(ratio)), "min": float(np.min(ratio)),
                      "clip": float(np.mean(paths_clip(paths, boxes))) if paths else np.nan})
    return out


def lengths_table(results: dict) -> str:
    lines = []
    for name, res in results.items():
        lines += [f"\nmap `{name}`: {res['queries']} random queries, shortest path "
                  f"{res['ref_median']:.0f} (median)\n",
                  "| method | success | length / shortest: median | max | mean | min | clip | "
                  "shortcut checks/path | shortcut ms/path |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for r in res["rows"]:
            lines.append(
                f"| {r['tool']} | {r['success']:.3f} | {r['median']:.3f} | {r['max']:.3f} | "
                f"{r['mean']:.3f} | {r['min']:.4f} | {_fmt(r['clip'], '.2f')} | "
                f"{_fmt(r.get('checks'), ',.0f')} | {_fmt(r.get('ms_per_path'), '.2f')} |")
    return "\n".join(lines)


def run_lengths(args) -> None:
    import jax

    from jaxplan import query

    cfg = query.QueryConfig(shorten="greedy")  # raw and greedy; converge run on the same raw
    rng = np.random.default_rng(args.seed)
    results = {}
    for name in args.maps:
        pb = problem(name)
        t0 = time.perf_counter()
        vis = reference(pb)
        starts, goals, ref = random_queries(pb, vis, args.lengths, rng)
        print(f"  {name}: visibility graph of {len(vis.nodes)} corners, {args.lengths} "
              f"queries: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
        rows = lengths_jaxplan(pb, starts, goals, args.seed, cfg)
        if not args.no_ompl:
            tests, _ = _calibrate(pb, rng)
            rows += lengths_ompl(pb, starts, goals, args.ompl_timeout, tests)
        results[name] = {"queries": args.lengths, "ref_median": float(np.median(ref)),
                         "rows": length_rows(rows, ref, pb["boxes"])}
    table = lengths_table(results)
    print(table)
    print(f"\n{platform.node()}: {os.cpu_count()} CPUs, jax {jax.__version__}", file=sys.stderr)
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"kind": "lengths", "title": "Path length against the shortest path "
                       "(scripts/bench_rrt.py --lengths)",
                       "command": "python scripts/bench_rrt.py " + " ".join(sys.argv[1:]),
                       "table": table.strip(), "notes": LENGTHS_NOTES,
                       "meta": {"seed": args.seed, "queries": args.lengths,
                                "cpus": os.cpu_count(), "jax": jax.__version__,
                                "config": dataclasses.asdict(cfg)}, "maps": results}, f,
                      indent=1)


LENGTHS_NOTES = (
    "The same random queries for every method (start and goal uniform in the map, outside "
    "every inflated box, seeded); length / shortest over each method's successful queries, "
    "where shortest is the exact Euclidean shortest path among the inflated boxes "
    "(`Visibility`: a visibility graph on the box corners, boxes grown by 1e-6 of the map's "
    "size so touching boxes leave no gap; min >= 1 is the sanity check). jaxplan: "
    "`query.solve_batch` with RRT-Connect, then on the same raw paths `path.post_process` "
    "(Algorithm 5), `shortcut.converge`, and taut (converge, then `jaxplan.taut.pull`) with the "
    "keys the default query gives them (taut's result is the default query's); checks = "
    "segment checks of the shortening (converge's include its greedy pass, taut's "
    "converge's); ms/path = one vmapped batch of all the queries, after "
    "compilation, / queries (a vmapped loop runs to its slowest path). OMPL: RRTConnect with "
    "the exact Python motion validator, then `simplifySolution()` (no time limit: "
    "`simplifyMax`, until no gain), its `checkMotion` calls counted and its wall time per "
    "path. clip = paths meeting a box under the exact float64 recheck.")


# --------------------------------------------------------------------------------------------
# Report


def _fmt(v, spec):
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def ompl_refs(rows: list[dict]) -> tuple[dict | None, dict | None]:
    """The OMPL exact-validator rows: one process (the baseline), every core (or None)."""
    exact = [r for r in rows if r["tool"].startswith("OMPL") and "exact" in r["tool"]]
    one = next((r for r in exact if r.get("workers", 1) == 1), None)
    return one, next((r for r in exact if r.get("workers", 1) > 1), None)


def table(results: dict) -> str:
    lines = []
    for name, res in results.items():
        ref, ref_all = ompl_refs(res["rows"])
        lines += [f"\nmap `{name}` ({len(res['problem']['boxes'])} inflated boxes, start "
                  f"{tuple(res['problem']['start'])}, goal {tuple(res['problem']['goal'])})\n",
                  "| tool | batch | plans/s | ratio vs OMPL (exact MV) | the same, OMPL on every "
                  "core | success | raw length | short length | clip (raw / short) | "
                  "checks/plan | compile s |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for r in res["rows"]:
            ratio = r["plans_per_s"] / ref["plans_per_s"] if ref else float("nan")
            ratio_all = r["plans_per_s"] / ref_all["plans_per_s"] if ref_all else float("nan")
            lines.append(
                f"| {r['tool']} | {r['batch']} | {r['plans_per_s']:,.0f} | {_fmt(ratio, '.1f')} | "
                f"{_fmt(ratio_all, '.1f')} | "
                f"{r['success']:.3f} ({r['solves']}) | {_fmt(r['raw_length'], '.1f')} | "
                f"{_fmt(r['short_length'], '.1f')} | {_fmt(r['clip_raw'], '.2f')} / "
                f"{_fmt(r['clip_short'], '.2f')} | {r['checks']:,.0f} | "
                f"{_fmt(r['compile_s'], '.1f')} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", nargs="+", default=["office", "800"], choices=sorted(SCENARIOS))
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 64, 1024, 4096])
    ap.add_argument("--solves", type=int, default=64,
                    help="queries per batch size at least, and OMPL solves per run")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-ompl", action="store_true", help="skip OMPL")
    ap.add_argument("--ompl-timeout", type=float, default=1.0, help="seconds per OMPL solve")
    ap.add_argument("--algorithms", nargs="+", default=["connect", "paper"],
                    choices=["connect", "paper"], help="jaxplan query algorithms")
    ap.add_argument("--capacity", type=int, default=None, help="paper: nodes per tree")
    ap.add_argument("--connect-capacity", type=int, default=None,
                    help="connect: nodes per tree")
    ap.add_argument("--max-checks", type=int, default=None, help="jaxplan check budget")
    ap.add_argument("--lanes", type=int, default=32,
                    help="paper: batches larger than this per thread run as refilled lanes "
                         "(query.solve_stream; jaxplan.query.runner.LANES_PAPER)")
    ap.add_argument("--connect-lanes", type=int, default=48,
                    help="connect: the same (per thread; jaxplan.query.runner.LANES)")
    ap.add_argument("--connect-range", type=float, default=None,
                    help="connect: EXTEND step as a fraction of the map's diagonal "
                         "(default 0.2, OMPL's)")
    ap.add_argument("--workers", type=int, default=None,
                    help="jaxplan: threads, each running a contiguous chunk of the batch "
                         "(jaxplan.query.runner; default: one per core)")
    ap.add_argument("--ompl-procs", type=int, default=None,
                    help="OMPL: also run the exact-validator solves in this many processes at "
                         "once (default: one per core; 1: skip)")
    ap.add_argument("--json", metavar="OUT", help="write the figures as JSON")
    ap.add_argument("--shorten", nargs="+", default=["taut"],
                    choices=["taut", "converge", "greedy"],
                    help="jaxplan query shortening (QueryConfig.shorten; default taut)")
    ap.add_argument("--lengths", type=int, metavar="N", default=None,
                    help="instead: path length against the exact shortest path on N random "
                         "queries per map (jaxplan raw / greedy / converge, OMPL raw / "
                         "simplifySolution)")
    args = ap.parse_args()
    from jaxplan.runtime.threads import default_workers

    for flag in ("workers", "ompl_procs"):
        v = getattr(args, flag)
        if v is not None and v < 1:
            ap.error(f"--{flag.replace('_', '-')} must be >= 1, got {v}")
        setattr(args, flag, v or default_workers())

    if not args.no_ompl:
        try:
            import ompl.base  # noqa: F401
            from ompl import util as ou
        except ImportError:
            sys.exit("bench_rrt: OMPL is not installed (pip install 'jaxplan[bench]', "
                     "i.e. the `ompl` wheel), or pass --no-ompl")
        ou.setLogLevel(ou.LOG_WARN)
        ou.RNG.setSeed(args.seed + 1)  # OMPL needs a nonzero seed

    import jax

    jax.config.update("jax_enable_compilation_cache", False)
    if args.lengths is not None:
        if args.lengths < 1:
            ap.error(f"--lengths must be >= 1, got {args.lengths}")
        return run_lengths(args)
    from jaxplan import query
    from jaxplan.trees import connect, rrt

    d = query.QueryConfig()
    cfgs = {alg + ("" if sh == d.shorten else f"+{sh}"): (query.QueryConfig(
        algorithm=alg,
        rrt=rrt.RRTConfig(capacity=args.capacity or d.rrt.capacity,
                          path_capacity=d.rrt.path_capacity),
        connect=connect.ConnectConfig(
            capacity=args.connect_capacity or d.connect.capacity,
            range_fraction=args.connect_range or d.connect.range_fraction,
            path_capacity=d.connect.path_capacity),
        max_checks=args.max_checks or d.max_checks, shorten=sh),
        args.connect_lanes if alg == "connect" else args.lanes)
        for alg in args.algorithms for sh in args.shorten}
    for cfg, _ in cfgs.values():
        print(f"jaxplan {cfg}", file=sys.stderr)
    results = {}
    rng = np.random.default_rng(args.seed)
    for name in args.maps:
        pb = problem(name)
        rows = []
        if not args.no_ompl:
            tests, cost = _calibrate(pb, rng)
            print(f"  {name}: segment test us/call {cost} -> {tests}", file=sys.stderr)
            rows.append(bench_ompl(pb, args.solves, args.seed, True, args.ompl_timeout, tests))
            if args.ompl_procs > 1:
                rows.append(bench_ompl_procs(pb, args.solves, args.seed, args.ompl_timeout,
                                             tests, args.ompl_procs))
            rows.append(bench_ompl(pb, args.solves, args.seed, False, args.ompl_timeout, tests))
        for cfg, lanes in cfgs.values():
            rows += bench_jaxplan(pb, args.batches, args.solves, args.seed, cfg, lanes,
                                  args.workers)
        results[name] = {"problem": {k: v.tolist() if isinstance(v, np.ndarray) else v
                                     for k, v in pb.items()}, "rows": rows}
    print(table(results))
    print(f"\n{platform.node()}: {os.cpu_count()} CPUs, jax {jax.__version__}, "
          f"{jax.devices()[0].platform}; jaxplan plans/s include shortcutting, OMPL's only "
          "solve(); clip = exact float64 recheck, closed boxes, no tolerance")
    if args.json:
        meta = {"cpus": os.cpu_count(), "jax": jax.__version__, "seed": args.seed,
                "workers": args.workers, "ompl_procs": args.ompl_procs,
                "solves": args.solves, "batches": args.batches,
                "jaxplan_config": {alg: {**dataclasses.asdict(cfg), "lanes": lanes}
                                   for alg, (cfg, lanes) in cfgs.items()}}
        for res in results.values():
            res["problem"].pop("boxes")
        with open(args.json, "w") as f:
            json.dump({"meta": meta, "maps": results}, f, indent=1)


if __name__ == "__main__":
    main()
