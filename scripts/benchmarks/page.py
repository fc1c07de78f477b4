"""``docs/benchmarks.md``: sections read from ``scripts/bench_rrt.py --json`` output, and the
page itself (machine line, every section, the accelerator note)."""

from __future__ import annotations

import json
from pathlib import Path

from .common import DOCS, TARGETS, machine_line, md_table, met, section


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
                                f"({met(x >= TARGETS['rrt_vs_ompl'])}{also})")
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


def reproduce_section(path: str) -> dict:
    """A section from ``jaxplan reproduce``'s ``timing.json``: the run's wall time, its
    compilation and peak memory against the targets, and the time per planner (summed over
    its cells)."""
    got = json.loads(Path(path).read_text())
    per = {}
    for key, c in got.get("cells", {}).items():
        p = per.setdefault(key.rsplit("/", 1)[-1], [0, 0.0, 0.0])
        p[0] += 1
        p[1] += c["wall_s"]
        p[2] += c["compile_s"]
    total = sum(p[1] for p in per.values()) or 1.0
    rows = [[name, n, f"{w:.1f}", f"{c:.1f}", f"{w - c:.1f}", f"{w / total:.0%}"]
            for name, (n, w, c) in sorted(per.items(), key=lambda kv: -kv[1][1])]
    table = md_table(["planner", "cells", "wall s", "compile s", "run s", "share of wall"],
                     rows)
    wall, comp, rss = got["wall_s"], got["compile_s"], got.get("peak_rss_mib")
    verdicts = [f"wall {wall:.1f} s of at most {TARGETS['reproduce_wall_s']:.0f} s "
                f"({met(wall <= TARGETS['reproduce_wall_s'])})",
                f"compilation {comp:.1f} s ({comp / wall:.0%}) of at most "
                f"{TARGETS['reproduce_compile_s']:.0f} s "
                f"({met(comp <= TARGETS['reproduce_compile_s'])})"]
    if rss:
        verdicts.append(f"peak RSS {rss:.0f} MiB of at most 2 GB "
                        f"({met(rss * 2 ** 20 <= TARGETS['memory_bytes'])})")
    notes = (f"{got.get('cells_run', len(got.get('cells', {})))} cells; the run's own "
             f"`timing.json` (commit {got.get('commit', '?')}, load {got.get('load', 0):.1f} "
             "at its end), rendered here: it is one run, not a median. Wall time is "
             "`reproduce`'s loop over the cells (the tables and plots after it are not "
             "counted); compilation is the time the cells' programs took to compile, inside "
             "it. Targets: " + "; ".join(verdicts) + ".")
    return section("Full reproduction, cold", got.get(
        "command", "JAXPLAN_CACHE_DIR=$(mktemp -d) jaxplan reproduce --trials 100"),
        table, notes, got)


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
    "every core (multi-stage; \"2 threads x batch 32\" against \"default\" in Episodes "
    "above) or loses (the other planners). A GPU "
    "launches kernels at a higher fixed cost and runs the lanes of one kernel in "
    "parallel, so there the batched program is the only sensible mode, and a batch pays for "
    "its slowest lane's rounds in every kernel: compaction (`jaxplan.compact`) and refilling "
    "freed slots matter more than here. The collision kernel is a dense segment x box test "
    "and would scale with the device's arithmetic throughput.")

