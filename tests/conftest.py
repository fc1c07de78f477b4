"""Shared fixtures: the shipped configs and scenario TOML variants written to ``tmp_path``."""

from __future__ import annotations

import collections
import contextlib
import functools
import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxplan  # noqa: F401  (before any computation: with JAXPLAN_LOOP_KERNELS=1 its flag must reach XLA)

ROOT = Path(__file__).resolve().parents[1]
SCENARIO_DIR = ROOT / "configs" / "scenarios"
MAP_DIR = ROOT / "configs" / "maps"
SHIPPED_SCENARIOS = ("800-dynamic", "800-partial", "office-dynamic", "office-partial",
                     "office-unknown")
BASE_SCENARIO = SCENARIO_DIR / "office-dynamic.toml"


def set_field(text: str, table: str, key: str, value: str | None) -> str:
    """``text`` with ``key = value`` in ``[table]`` (replaced, added, or removed if None).

    ``value`` is TOML source (``'"10"'``, ``"nan"``, ``"[1.0, 2.0]"``). A missing table is
    appended. Raises if asked to remove a key that is not there, so edits never silently
    do nothing.
    """
    lines = text.splitlines()
    header = re.compile(r"^\s*\[")
    try:
        start = next(i for i, ln in enumerate(lines) if ln.strip() == f"[{table}]")
    except StopIteration:
        if value is None:
            raise AssertionError(f"no table [{table}] to remove {key} from") from None
        return text.rstrip("\n") + f"\n\n[{table}]\n{key} = {value}\n"
    end = next((i for i in range(start + 1, len(lines)) if header.match(lines[i])), len(lines))
    pat = re.compile(rf"^\s*{re.escape(key)}\s*=")
    hit = [i for i in range(start + 1, end) if pat.match(lines[i])]
    if hit:
        if value is None:
            del lines[hit[0]]
        else:
            lines[hit[0]] = f"{key} = {value}"
    elif value is None:
        raise AssertionError(f"[{table}] has no key {key}")
    else:
        lines.insert(start + 1, f"{key} = {value}")
    return "\n".join(lines) + "\n"


def hidden_box(lo, hi) -> str:
    """A ``[[hidden]]`` table to append to a scenario's text."""
    return f"\n[[hidden]]\nmin = [{lo[0]!r}, {lo[1]!r}]\nmax = [{hi[0]!r}, {hi[1]!r}]\n"


@pytest.fixture
def base_text() -> str:
    """The text of the shipped ``office-dynamic`` scenario."""
    return BASE_SCENARIO.read_text()


@pytest.fixture
def write_scenario(tmp_path):
    """``write_scenario(text, name="variant.toml") -> Path`` of the file written."""

    def write(text: str, name: str = "variant.toml") -> Path:
        p = tmp_path / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
        return p

    return write


# ---------------------------------------------------------------------------------------------
# Small closed-loop scenarios and the compiled programs test_planner, test_episode and
# test_experiment share. Compilation dominates those tests (a vmapped episode chunk takes
# 10-20 s to compile), so each program is built once per session: one Runner (chunk 200,
# used at batch sizes 8, 7 and 1 by every file) and one unbatched tick recorder.

SMALL_MAP = """\
[map]
name = "small"
width = 200.0
height = 200.0
start = [20.0, 20.0]
goal = [180.0, 180.0]

[[box]]
min = [60.0, 0.0]
max = [70.0, 140.0]

[[box]]
min = [130.0, 60.0]
max = [140.0, 200.0]
"""
# A wall leaving an 8-unit gap along the bottom border: too narrow for the 10-unit robot.
BORDER_MAP = """\
[map]
name = "border"
width = 200.0
height = 200.0
start = [20.0, 6.0]
goal = [180.0, 6.0]

[[box]]
min = [100.0, 8.0]
max = [110.0, 200.0]
"""
SMALL_CUTOFF = 20.0  # seconds: 400 ticks of 0.05 s, two Runner chunks of 200
# A hidden wall across the whole map: once sensed, start and goal are disconnected and every
# path's first collision is this one obstacle (row 2 of the known obstacles).
SMALL_WALL = ((0.0, 95.0), (200.0, 105.0))
SMALL_SCENARIOS = {
    "static": dict(),
    # The hidden box in the far corner makes the padded shapes (3 boxes, 3 movers) the
    # scenario's own, so the CLI (which does not pad) shares the session's programs.
    "dynamic": dict(movers=3, hidden=[((186.0, 4.0), (196.0, 14.0))]),
    "wall": dict(hidden=[SMALL_WALL]),
    "contact": dict(hidden=[SMALL_WALL], radius=0.0),  # driven into: sensed only when inside
    "near": dict(start=(150.0, 20.0), goal=(185.0, 40.0)),  # a few ticks (for animations)
    "border": dict(map_file="border-map.toml"),
    "edge": dict(start=(20.0, 5.0)),  # the robot's square touches the bottom border
}


def small_scenario_text(name: str, movers: int = 0, hidden=(), radius: float = 60.0,
                        start=None, goal=None, map_file: str = "small.toml") -> str:
    text = f'[scenario]\nname = "{name}"\nmap = "{map_file}"\n'
    for key, p in (("start", start), ("goal", goal)):
        if p is not None:
            text += f"{key} = [{p[0]!r}, {p[1]!r}]\n"
    text += f"\n[clock]\ndt = 0.05\ncutoff = {SMALL_CUTOFF!r}\n\n[sensing]\nradius = {radius!r}\n"
    if movers:
        text += f"\n[movers]\ncount = {movers}\n"
    for lo, hi in hidden:
        text += hidden_box(lo, hi)
    return text


class Small:
    """The small scenarios on disk, loaded and padded to one shared capacity."""

    def __init__(self, folder: Path):
        from jaxplan import world

        self.folder = folder
        (folder / "small.toml").write_text(SMALL_MAP)
        (folder / "border-map.toml").write_text(BORDER_MAP)
        self.paths = {}
        for name, kw in SMALL_SCENARIOS.items():
            self.paths[name] = folder / f"{name}.toml"
            self.paths[name].write_text(small_scenario_text(name, **kw))
        self.capacity = world.Capacity(boxes=3, movers=3)
        self._scenarios: dict = {}
        self._records: dict = {}

    def scenario(self, name: str):
        from jaxplan.scenario import load_scenario

        if name not in self._scenarios:
            self._scenarios[name] = load_scenario(str(self.paths[name]))
        return self._scenarios[name]

    def params(self, name: str):
        """The scenario's WorldParams padded to the shared capacity (one object per name)."""
        from jaxplan import world

        if ("params", name) not in self._scenarios:
            self._scenarios[("params", name)] = world.make_params(self.scenario(name),
                                                                  self.capacity)
        return self._scenarios[("params", name)]

    def records(self, runner, name: str, trials: int = 8, seed: int = 0, batch: int = 8,
                params=None, first_trial: int = 0, compact: bool = False) -> list[dict]:
        """``run_trials`` records through the shared runner (cached per argument set)."""
        from jaxplan import experiment

        key = (id(runner), name, trials, seed, batch, None if params is None else
               tuple(float(v) for v in params), first_trial, compact)
        if key not in self._records:
            self._records[key] = experiment.run_trials(
                self.scenario(name), "multistage", trials, seed=seed, first_trial=first_trial,
                batch=batch, params=params, capacity=self.capacity, runner=runner,
                compact=compact)
        return self._records[key]


@pytest.fixture(scope="session")
def small(tmp_path_factory) -> Small:
    return Small(tmp_path_factory.mktemp("small"))


@pytest.fixture(scope="session")
def runner(small):
    """The multistage Runner every closed-loop test shares (chunk 200, as run_trials uses)."""
    from jaxplan import experiment, runtime
    from jaxplan.planners import get_planner

    sc = small.scenario("dynamic")
    return runtime.Runner(get_planner("multistage"),
                             experiment.episode_config(sc), chunk_ticks=200)


@pytest.fixture(scope="session")
def recorder(runner):
    """An unbatched tick-by-tick recorder of the runner's planner and episode configuration."""
    return Recorder(runner.planner, runner.cfg)


RECORDED = (("static", 4, None), ("dynamic", 8, None), ("wall", 2, 60), ("contact", 2, 60))


@pytest.fixture(scope="session")
def recorded(small, recorder):
    """``{name: (WorldParams, [recorded trial, ...])}``: static and dynamic trials to the end;
    wall and contact (blocked for good: the robot waits behind, or inside, the hidden wall)
    for their first 60 ticks."""
    out = {}
    for name, trials, ticks in RECORDED:
        wp = small.params(name)
        out[name] = (wp, [recorder.trial(wp, i, max_ticks=ticks) for i in range(trials)])
    return out


# ---------------------------------------------------------------------------------------------
# The recorder: one trial at a time, tick by tick, through one jitted (unbatched) tick that
# also returns what the tick used (the planner's view, the path the robot followed) and, when
# switched on, counts the planner's geometry calls (jaxplan.audit's notes, tagged with the
# planner stage they were traced in by jaxplan.episode.tick's hook) with host callbacks
# (unbatched, so loops run exactly their trip counts and every callback is a real call).


class _Instr:
    flag = None  # the traced on/off switch of the tick being traced
    stage: str = "outside"  # trace-time context: the planner stage (or episode phase) traced
    counts: collections.Counter = collections.Counter()


def _report(tag, value):
    _Instr.counts[tag] += int(value)


def _emit(tag: str, value) -> None:
    """jaxplan.audit's observer: count ``value`` as ``<stage>.<tag>`` when switched on."""
    name = f"{_Instr.stage}.{tag}"
    jax.lax.cond(_Instr.flag, lambda v: jax.debug.callback(functools.partial(_report, name), v),
                 lambda v: None, jnp.asarray(value, jnp.int32))


@contextlib.contextmanager
def _stage(name):
    old, _Instr.stage = _Instr.stage, name
    try:
        yield
    finally:
        _Instr.stage = old


def _staged(real, name):
    def f(*a, **k):
        with _stage(name):
            return real(*a, **k)
    return f


class Recorder:
    """Runs single trials tick by tick; see :meth:`trial`.

    Per tick ``t`` (the ``t``-th call of ``episode.tick``) the arrays hold the state after the
    tick (``robot``, ``movers``, ``sensed``, the planner's ``path`` / ``path_len`` /
    ``has_path`` / ``checks`` / ``nn`` / ``restarts`` / ``blocked_by`` / ``blocked_for``, the
    metrics) and what the tick used: ``robot_prev``, the known obstacles ``boxes`` / ``mask``
    (inflated, the planner's view), the path handed to the motion rule ``plan`` /
    ``plan_len`` with the ``distance`` allowed and the ``moved`` distance and ``after_len``.
    ``counts`` (when instrumented) holds one Counter per tick of ``stage.call`` tags: stages
    ``check``, ``rrt``, ``search``, ``shorten`` (multistage's four ``planner.stages``), calls
    ``nn`` (rrt.nearest),
    ``segment_contact`` (non-degenerate), ``segment_free``, ``segments_free`` (rows) and the
    checks reported by ``first_collision``, ``first_hit`` (the local search's re-check),
    ``arc`` and ``mutate`` (whose own calls are muted).
    """

    def __init__(self, planner, cfg):
        from jaxplan import episode

        self.planner, self.cfg = planner, cfg
        self.traces = 0
        self._init = jax.jit(lambda wp, params, key: episode.init(planner, wp, params, key))
        self._tick = jax.jit(self._tick_aux)
        self._cache: dict = {}

    def _tick_aux(self, wp, params, state, key, instrument):
        from jaxplan import audit, episode

        self.traces += 1
        aux = {}

        def hook(name, fn):
            """The tick's phases and the planner's stages (jaxplan.episode.tick's hook)."""
            if name == "observe":
                def observe(*a):
                    obs = fn(*a)
                    aux["boxes"], aux["mask"] = obs.boxes, obs.mask
                    return obs
                return observe
            if name == "move":
                def move(*a):
                    with audit.muted():  # the motion rule's checks are not the planner's
                        m = fn(*a)
                    aux["plan"], aux["plan_len"], aux["distance"] = (m.plan.points,
                                                                     m.plan.length, m.distance)
                    aux["moved"], aux["after_len"] = m.moved, m.path.length
                    return m
                return move
            return _staged(fn, name)

        _Instr.flag = instrument
        with audit.observing(_emit):
            new = episode.tick(self.planner, self.cfg, wp, params=params, state=state, key=key,
                               hook=hook)
        _Instr.flag = None
        ps, m, w = new.planner, new.metrics, new.world
        out = dict(robot_prev=state.world.robot, robot=w.robot, movers=w.mover_pos,
                   sensed=w.sensed, time=w.time, tick=new.tick, done=new.done,
                   path=ps.path.points, path_len=ps.path.length, has_path=ps.has_path,
                   checks=ps.counters.checks, nn=ps.counters.nn, restarts=ps.restarts,
                   blocked_by=ps.blocked_by, blocked_for=ps.blocked_for,
                   success=m.success, time_to_goal=m.time_to_goal, path_length=m.path_length,
                   contacts=m.contacts, waited=m.waited, motion_checks=m.motion_checks, **aux)
        return new, out

    def trial(self, wp, trial: int, seed: int = 0, params=None, instrument: bool = False,
              max_ticks: int | None = None) -> dict:
        """Record one trial (cached): ``dict`` of per-tick arrays plus ``record`` (its
        ``run_trials``-style record, built here from the final state), ``finished`` (done
        within ``max_ticks``), ``initial`` (checks, nn and restarts before the first tick)
        and ``counts`` (instrumented only)."""
        from jaxplan import runtime

        params = self.planner.default_params() if params is None else params
        key = (id(wp), trial, seed, tuple(float(v) for v in params), instrument, max_ticks)
        if key in self._cache:
            return self._cache[key][1]
        k = runtime.trial_keys(seed, [trial])[0]
        state = self._init(wp, params, k)
        ticks, counts = [], []
        flag = jnp.asarray(instrument)
        initial = jax.device_get((state.planner.counters, state.planner.restarts))
        for _ in range(max_ticks or self.cfg.max_ticks):
            if bool(state.done):
                break
            if instrument:
                jax.effects_barrier()
                _Instr.counts = collections.Counter()
            state, out = self._tick(wp, params, state, k, flag)
            out = jax.device_get(out)
            if instrument:
                jax.effects_barrier()
                counts.append(_Instr.counts)
            ticks.append(out)
        rec = {name: np.stack([t[name] for t in ticks]) for name in ticks[0]}
        final = jax.device_get(state)
        s, m = self.planner.stats(final.planner), final.metrics
        rec["record"] = dict(
            trial=trial, seed=seed, success=bool(m.success), time_s=float(m.time_to_goal),
            collision_checks=int(s.counters.checks), nn_lookups=int(s.counters.nn),
            contacts=int(m.contacts), path_length=float(m.path_length),
            restarts=int(s.restarts), waited_ticks=int(m.waited),
            motion_checks=int(m.motion_checks), nn_scanned=int(s.counters.scanned),
            validation_checks=int(s.validation), cost_units=round(float(m.spent), 3),
            busy_ticks=int(m.busy), clearance_evals=int(s.counters.clearance),
            gap_queries=int(s.counters.gap))
        rec["finished"] = bool(final.done)
        rec["initial"] = dict(checks=int(initial[0].checks), nn=int(initial[0].nn),
                              restarts=int(initial[1]))
        rec["counts"] = counts
        self._cache[key] = (wp, rec)  # keep wp alive so its id stays unique
        return rec


@jax.jit
def _segments_hit_rows(a, b, boxes, mask):
    from jaxplan import collision

    return jax.vmap(lambda p, q, bx, m: collision.segments_hit_any(p[None], q[None], bx, m)[0])(
        a, b, boxes, mask)


def segments_hit(a, b, boxes, mask, rows: int = 4096) -> np.ndarray:
    """Row ``i``: does segment ``a[i] -> b[i]`` touch any unmasked box of ``boxes[i]``?

    ``a, b (N, 2)``, ``boxes (N, K, 4)``, ``mask (N, K)``; evaluated with
    :func:`jaxplan.collision.segments_hit_any` in padded blocks of ``rows`` (one compile per K).
    """
    a, b = np.asarray(a, np.float32), np.asarray(b, np.float32)
    boxes, mask = np.asarray(boxes, np.float32), np.asarray(mask, bool)
    out = []
    for i in range(0, len(a), rows):
        n = min(rows, len(a) - i)
        block = [np.concatenate([x[i:i + n], np.repeat(x[:1], rows - n, 0)])
                 for x in (a, b, boxes, mask)]
        out.append(np.asarray(_segments_hit_rows(*block))[:n])
    return np.concatenate(out) if out else np.zeros(0, bool)
