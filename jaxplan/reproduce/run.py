"""Running an experiment's cells: the output folder's lock, the progress display, the cells
of this host's shard that have no result yet, and the run's timings beside them
(``timing.json``, with :func:`machine`: the host's record, the one thing here that depends on
where it ran).
"""

from __future__ import annotations

import contextlib
import functools
import os
import platform
import subprocess
import time
from pathlib import Path

from jaxplan.errors import ConfigError
from jaxplan.reproduce import cells
from jaxplan.reproduce.cells import CellRunner, cell_path, cell_problem, mark, prepare, shard_of
from jaxplan.reproduce.config import Experiment


@contextlib.contextmanager
def lock_folder(out: Path, shard: tuple[int, int] = (0, 1)):
    """Refuse a second concurrent writer of ``out`` (one line, exit code 2).

    One host's run takes ``out/.jaxplan.lock`` exclusively; a shard ``I/N`` takes it shared
    (the other shards may run beside it) and ``out/.jaxplan-shard-I-of-N.lock`` exclusively.
    (``flock``: on a shared file system this needs its lock support.)"""
    from jaxplan import outputs

    out = Path(out)
    if shard[1] == 1:
        with outputs.lock(out / ".jaxplan.lock", what=str(out)):
            yield
        return
    with outputs.lock(out / ".jaxplan.lock", shared=True, what=str(out)), \
            outputs.lock(out / f".jaxplan-shard-{shard[0]}-of-{shard[1]}.lock",
                         what=f"{out} (shard {shard[0]}/{shard[1]})"):
        yield


@contextlib.contextmanager
def _progress(cells: int, trials: int, enabled: bool):
    """A rich progress display over cells and trials, with an ETA; yields a callback."""
    if not enabled:
        yield lambda **kw: None
        return
    from rich.console import Console

    if not Console(stderr=True).is_terminal:  # a log file or a pipe: plain lines
        from jaxplan.report import plain_progress

        with plain_progress("reproduce", "trials") as line:
            state = dict(cells=0, base=0, done=0, label="")

            def plain(cell=None, done=None, finished=False, label=None):
                if label:
                    state["label"] = label
                if done is not None:
                    state["done"] = done
                if finished:
                    state.update(cells=state["cells"] + 1, base=state["base"] + trials, done=0)
                line(state["base"] + state["done"], cells * trials,
                     f" ({state['cells']} of {cells} cells done; {state['label']})",
                     force=bool(label))

            yield plain
        return
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    cols = [TextColumn("{task.description:<28}"), BarColumn(), MofNCompleteColumn(),
            TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn()]
    with Progress(*cols, console=Console(stderr=True)) as p:
        tc = p.add_task("cells", total=cells)
        tt = p.add_task("trials", total=cells * trials)
        base = {"trials": 0}

        def update(cell=None, done=None, finished=False, label=None):
            if label:
                p.update(tc, description=f"cells ({label})")
            if done is not None:
                p.update(tt, completed=base["trials"] + done)
            if finished:
                base["trials"] += trials
                p.update(tt, completed=base["trials"])
                p.advance(tc)

        yield update


def finished_cells(out: Path, cells: list | None = None) -> list[Path]:
    """The cell files in ``out``: of ``cells`` (a shard's), or every ``cells/**/*.jsonl``."""
    out = Path(out)
    if cells is not None:
        return [p for p in (cell_path(out, c) for c in cells) if p.is_file()]
    return sorted(p for p in (out / "cells").glob("**/*.jsonl") if p.is_file())


def check_overwrite(out: Path, resume: bool, overwrite: bool, cells: list | None = None,
                    log=print) -> None:
    """A fresh run (neither ``resume`` nor ``overwrite``) into a folder that holds finished
    cells is refused (one line): they would be replaced. ``overwrite`` replaces them, said
    in one line. ``cells``: only these cells' files count (a shard's; the other shards may
    be writing theirs)."""
    if resume and overwrite:
        raise ConfigError("command line", "--overwrite", "give --resume or --overwrite, "
                          "not both")
    if resume:
        return
    found = finished_cells(out, cells)
    if found and not overwrite:
        raise ConfigError(str(out), "", f"holds {len(found)} finished cells of a reproduction "
                          "(e.g. " + str(found[0].relative_to(out)) + "); continue it with "
                          "--resume, or replace them with --overwrite")
    if found:
        log(f"{out}: replacing {len(found)} finished cells (--overwrite)")


def reproduce(exp: Experiment, out: Path, resume: bool = False, *, shard: tuple[int, int] = (0, 1),
              progress: bool = True, make_runner=None, log=print, overwrite: bool = False
              ) -> dict:
    """Run the cells of this host's shard that have no result file yet; returns timings.

    Without ``resume``, a folder holding finished cells is refused unless ``overwrite``
    (:func:`check_overwrite`)."""
    out = Path(out)
    ours = shard_of(exp.cells(), *shard)
    check_overwrite(out, resume, overwrite, ours if shard[1] > 1 else None, log)
    prepare(exp, out, resume, ours if shard[1] > 1 else None)
    todo = []
    for c in ours:
        problem = cell_problem(cell_path(out, c), exp, c)
        if problem is not None:
            todo.append(c)
            if problem != "missing":  # incomplete or corrupt: never used
                log(f"{cell_path(out, c)}: {problem}; running the cell again")
    mark(exp, out)
    log(f"{exp.name}: {len(ours)} cells x {exp.trials} trials on this host; "
        f"{len(ours) - len(todo)} already done")
    runner = CellRunner(exp, make_runner)
    t0 = time.perf_counter()
    per_cell = {}
    with _progress(len(todo), exp.trials, progress) as update:
        for c in todo:
            update(label=c.key)
            t, compiled = time.perf_counter(), runner.compile_s
            records = runner.run(c, progress=lambda n, _t: update(done=n))
            cells.write_cell(cell_path(out, c), exp, c, records)
            per_cell[c.key] = dict(wall_s=round(time.perf_counter() - t, 2),
                                   compile_s=round(runner.compile_s - compiled, 2))
            update(finished=True)
    wall = time.perf_counter() - t0
    return dict(cells_run=len(todo), wall_s=wall, compile_s=runner.compile_s,
                peak_rss_mib=peak_rss_mib(), cells=per_cell)


def peak_rss_mib() -> float | None:
    """This process's peak resident memory so far, MiB (``VmHWM``; None where there is no
    ``/proc``)."""
    with contextlib.suppress(OSError):
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return round(int(line.split()[1]) / 1024, 1)
    return None


def machine() -> dict:
    """CPU model, cores, load, devices, library versions and commit of this run (the one home
    of this record: timing.json and scripts/bench.py's pages)."""
    import jax

    cpu = platform.processor() or platform.machine()
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    commit = "unknown"
    with contextlib.suppress(OSError, subprocess.SubprocessError):
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                                text=True, timeout=10, cwd=Path(__file__).parent
                                ).stdout.strip() or "unknown"
    import jaxlib
    import numpy as np

    from jaxplan import __version__, compile_options

    return dict(cpu=cpu, cores=os.cpu_count(), load=os.getloadavg()[0],
                devices=[str(d) for d in jax.devices()], backend=jax.default_backend(),
                jax=jax.__version__, jaxlib=jaxlib.__version__, numpy=np.__version__,
                python=platform.python_version(), commit=commit, jaxplan=__version__,
                platform=platform.platform(), loop_kernels=compile_options.loop_kernels_on())


def provenance() -> dict:
    """:func:`machine` without the load: what made a result, the same on every run on this
    machine (outputs that must be byte-identical when resumed can carry it). Taken once per
    process (a fresh copy each call)."""
    return dict(_provenance())


@functools.cache
def _provenance() -> dict:
    out = machine()
    del out["load"]
    return out


def timing_path(out: Path, shard: tuple[int, int] = (0, 1)) -> Path:
    """``timing.json``, or for shard ``I/N`` ``timing-shard-I-of-N.json`` (what it ran)."""
    name = "timing.json" if shard[1] == 1 else f"timing-shard-{shard[0]}-of-{shard[1]}.json"
    return Path(out) / name


def write_timing(out: Path, timing: dict, shard: tuple[int, int] = (0, 1)) -> None:
    """The run's timings (per cell run: ``cells``) and the machine, beside the cells."""
    from jaxplan.report import write_json

    write_json(timing_path(out, shard), timing | machine())
