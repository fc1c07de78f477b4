"""Shared pieces of ``scripts/bench.py``: paths, targets, timing, the machine line and the
markdown a section is made of. A section is a dict (:func:`section`) that
``benchmarks.page.write_docs`` renders into ``docs/benchmarks.md``."""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs" / "benchmarks.md"
BENCH = ROOT / "scripts" / "bench.py"  # the entry point the subprocesses re-execute
TARGETS = {
    "collision_rate": 4e9,  # tests/s at 100k x 64 (issue 17: not slower than 4 G)
    "collision_vs_shapely": 40.0,
    "batched_vs_single": 50.0,
    "memory_bytes": 2 * 1024 ** 3,
    "rrt_vs_ompl": 10.0,  # plans/s at batch 1024 against OMPL with the exact Python validator
    "reproduce_wall_s": 180.0,  # cold `jaxplan reproduce --trials 100`, compilation included
    "reproduce_compile_s": 20.0,  # its compilation
    "null_lane_us": 2.0,  # the null planner's batched tick per trial at 128 lanes (issue 28)
}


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


def median_spread(xs) -> tuple[float, float, float]:
    """``(median, min, max)`` of repeated measurements."""
    import statistics

    return statistics.median(xs), min(xs), max(xs)


def fmt_ms(xs) -> str:
    """A median with its spread (min-max over the repeats), in milliseconds."""
    m, lo, hi = median_spread(xs)
    return f"{1e3 * m:.1f} ({1e3 * lo:.1f}-{1e3 * hi:.1f})"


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


def met(ok: bool) -> str:
    """A target's verdict: ``"met"`` or ``"missed"``."""
    return "met" if ok else "missed"


def child_env(src: str | None) -> dict:
    """The environment of a benchmark subprocess: this one's, with ``JAXPLAN_CONFIG_DIR``
    defaulting to the repository's ``configs/`` and ``src`` (a folder holding a ``jaxplan``
    package), where given, first on ``PYTHONPATH``. ``XLA_FLAGS`` is the user's: each child's
    ``jaxplan`` sets its own (an older checkout has no loop kernels,
    :func:`jaxplan.compile_options.environ_before`)."""
    from jaxplan import compile_options

    env = compile_options.environ_before()
    env["JAXPLAN_CONFIG_DIR"] = env.get("JAXPLAN_CONFIG_DIR", str(ROOT / "configs"))
    if src:
        env["PYTHONPATH"] = os.pathsep.join([src] + [p for p in [env.get("PYTHONPATH")] if p])
    return env
