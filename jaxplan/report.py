"""Tables, progress bars and result files for the command line."""

from __future__ import annotations

import contextlib
import json
from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from jaxplan.stats import summarize

PLAIN_INTERVAL_S = 10.0
"""When stderr is not a terminal (a log file, a pipe), progress is one plain line at the start
and then at most every this many seconds, so a long run never looks hung."""


@contextlib.contextmanager
def plain_progress(label: str, unit: str = "trials"):
    """Plain progress lines on stderr; yields ``line(done, total, extra="")``.

    Lines come at most every :data:`PLAIN_INTERVAL_S`; when the work ends normally, the last
    state is printed too if it was not (so a log always ends with the final count)."""
    import sys
    import time

    t0, last = time.perf_counter(), [-PLAIN_INTERVAL_S]
    latest: list = [None, False]  # the last call's arguments, and whether it was printed

    def line(done: int, total: int, extra: str = "", force: bool = False) -> None:
        now = time.perf_counter() - t0
        latest[0] = (done, total, extra)
        latest[1] = force or now - last[0] >= PLAIN_INTERVAL_S
        if latest[1]:
            last[0] = now
            print(f"{label}: {done}/{total} {unit}{extra}, {now:.0f} s", file=sys.stderr,
                  flush=True)

    yield line
    if latest[0] is not None and not latest[1]:
        line(*latest[0], force=True)


@contextlib.contextmanager
def progress_bar(total: int, label: str, unit: str = "trials", sim: bool = True):
    """A rich progress bar over trials (or other ``unit``s); yields ``advance(done, sim_time)``
    (``sim``: show the simulated time).

    Not on a terminal: plain lines (see :data:`PLAIN_INTERVAL_S`)."""
    console = Console(stderr=True)
    if not console.is_terminal:
        with plain_progress(label, unit) as line:
            def plain(done: int, sim_time: float) -> None:
                line(done, total, f" · simulated {sim_time:.1f} s" if sim else "")

            line(0, total, force=True)
            yield plain
            return
    cols = [TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
            TextColumn(f"{unit} · simulated {{task.fields[sim]:.1f}} s" if sim else unit),
            TimeElapsedColumn()]
    with Progress(*cols, console=console, transient=False) as p:
        task = p.add_task(label, total=total, sim=0.0)

        def advance(done: int, sim_time: float) -> None:
            p.update(task, completed=done, sim=sim_time)

        yield advance


def summary_row(name: str, records: list[dict]) -> dict:
    s = summarize(records)
    s["algorithm"] = name
    return s


def _fmt_mean(d: dict, digits: int = 0) -> str:
    return f"{d['mean']:.{digits}f}" if d["n"] else "-"


def print_table(title: str, rows: list[dict]) -> None:
    """The paper's columns (S.R., C.C., N.N., Time ± std) plus contacts and path length."""
    t = Table(title=title)
    for col in ("Algorithm", "S.R. %", "S.R. 95% CI", "C.C.", "N.N.", "Time s (± std)",
                "Contacts", "Path length", "Restarts"):
        t.add_column(col, justify="left" if col == "Algorithm" else "right")
    for r in rows:
        sr = r["success_rate"]
        tm = r["time_s"]
        time_s = f"{tm['mean']:.2f} ± {tm['std']:.2f}" if tm["n"] > 1 else (
            f"{tm['mean']:.2f}" if tm["n"] else "-")
        t.add_row(r["algorithm"], f"{100 * sr['mean']:.0f}",
                  f"{100 * sr['lo']:.0f}-{100 * sr['hi']:.0f}",
                  _fmt_mean(r["collision_checks"]), _fmt_mean(r["nn_lookups"]), time_s,
                  _fmt_mean(r["contacts"], 1), _fmt_mean(r["path_length"], 0),
                  _fmt_mean(r["restarts"], 2))
    console = Console()
    if not console.is_terminal:  # files and pipes: do not squeeze the table into 80 columns
        console = Console(width=140)
    console.print(t)


def write_text(path: Path, text: str) -> None:
    """Write atomically (temporary file beside it, fsync, rename): the file is complete or
    absent, and a failed write leaves no temporary file (see :mod:`jaxplan.outputs`)."""
    from jaxplan import outputs

    outputs.write_text(path, text)


def write_json(path: Path, data: dict) -> None:
    """Write atomically: a crash never leaves a half-written file."""
    write_text(path, json.dumps(data, indent=1, default=float) + "\n")


def read_run(path: str | Path) -> dict:
    """A ``jaxplan run --out`` file read back, every trial record checked field by field
    (:func:`jaxplan.runtime.record_problem`): the dict as written (``trials``: the records,
    ``complete``: whether every trial finished), or a one-line
    :class:`~jaxplan.errors.ConfigError` naming the file and the first bad record."""
    from jaxplan.errors import ConfigError
    from jaxplan.runtime.records import record_problem

    try:
        data = json.loads(Path(path).read_text())
    except OSError as e:
        raise ConfigError(str(path), "", f"cannot read: {e.strerror or e}") from None
    except (ValueError, UnicodeDecodeError) as e:
        raise ConfigError(str(path), "", f"not a JSON file ({e})") from None
    trials = data.get("trials") if isinstance(data, dict) else None
    if not isinstance(trials, list):
        raise ConfigError(str(path), "trials", "missing: not the output of jaxplan run")
    for i, rec in enumerate(trials):
        why = record_problem(rec)
        if why is not None:
            raise ConfigError(str(path), f"trials[{i}]", why)
    return data
