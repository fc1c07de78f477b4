"""Tables, progress bars and result files for the command line."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from jaxplan.stats import summarize


@contextlib.contextmanager
def progress_bar(total: int, label: str):
    """A rich progress bar over trials; yields ``advance(done, sim_time)``."""
    cols = [TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
            TextColumn("trials · simulated {task.fields[sim]:.1f} s"), TimeElapsedColumn()]
    with Progress(*cols, console=Console(stderr=True), transient=False) as p:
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
    """Write atomically (temporary file, fsync, rename): the file is complete or absent."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.chmod(tmp, 0o644)  # mkstemp makes it private; results are meant to be shared
    os.replace(tmp, path)


def write_json(path: Path, data: dict) -> None:
    """Write atomically: a crash never leaves a half-written file."""
    write_text(path, json.dumps(data, indent=1, default=float) + "\n")
