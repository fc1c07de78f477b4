"""Sweep results: the table, the four-panel plot and the resumable JSON file."""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import threading
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from jaxplan import report
from jaxplan.errors import ConfigError
from jaxplan.sweep.core import OBJECTIVE, SweepSpec

PANELS = (("success", "success rate [%]", 100.0), (OBJECTIVE, "time to goal [s]", 1.0),
          ("collision_checks", "collision checks", 1.0), ("contacts", "contacts [ticks]", 1.0))


def print_table(spec: SweepSpec, rows: list[dict], best: dict) -> None:
    t = Table(title=f"{spec.planner} on {spec.scenario}: {spec.param} sweep, "
                    f"{spec.trials} trials per value, seed {spec.seed}"
                    + (f", calibration {spec.calibration}" if spec.calibration else ""))
    for col in (spec.param, "S.R. %", "S.R. 95% CI", "time s (95% CI)", "C.C.", "N.N.",
                "contacts", "restarts"):
        t.add_column(col, justify="right")
    for r in rows:
        s, tm = r["success"], r[OBJECTIVE]
        mark = " *" if r["value"] == best["value"] else ""
        t.add_row(f"{r['value']:.4g}{mark}", f"{100 * s['mean']:.0f}",
                  f"{100 * s['lo']:.0f}-{100 * s['hi']:.0f}",
                  f"{tm['mean']:.2f} ({tm['lo']:.2f}-{tm['hi']:.2f})",
                  f"{r['collision_checks']['mean']:.0f}", f"{r['nn_lookups']['mean']:.0f}",
                  f"{r['contacts']['mean']:.1f}", f"{r['restarts']['mean']:.2f}")
    console = Console()
    if not console.is_terminal:
        console = Console(width=140)
    console.print(t)
    console.print(best_line(spec, best))


def best_line(spec: SweepSpec, best: dict) -> str:
    near = ", ".join(f"{v:.4g}" for v in best["near"])
    return (f"best {spec.param} = {best['value']:.4g} (mean time {best['mean']:.2f} s, "
            f"failures at the cutoff); 95 % bootstrap interval of the best value "
            f"[{best['lo']:.4g}, {best['hi']:.4g}]; values inside the best one's 95 % CI of the "
            f"mean: {near}")


def markdown(spec: SweepSpec, rows: list[dict], best: dict) -> str:
    """The table as Markdown (for docs)."""
    lines = [f"| {spec.param} | S.R. % (95 % CI) | time s (95 % CI) | C.C. | N.N. | contacts |",
             "|---|---|---|---|---|---|"]
    for r in rows:
        s, tm = r["success"], r[OBJECTIVE]
        v = f"**{r['value']:.4g}**" if r["value"] == best["value"] else f"{r['value']:.4g}"
        lines.append(f"| {v} | {100 * s['mean']:.0f} ({100 * s['lo']:.0f}-{100 * s['hi']:.0f}) "
                     f"| {tm['mean']:.2f} ({tm['lo']:.2f}-{tm['hi']:.2f}) "
                     f"| {r['collision_checks']['mean']:.0f} | {r['nn_lookups']['mean']:.0f} "
                     f"| {r['contacts']['mean']:.1f} |")
    return "\n".join(lines) + "\n"


def plot(spec: SweepSpec, rows: list[dict], best: dict, path: Path,
         marks: dict[str, float] | None = None) -> None:
    """Success rate, time, collision checks and contacts against the parameter, 95 % CIs.

    ``marks``: vertical lines to draw, label -> value (e.g. a gradient-tuned value)."""
    from jaxplan.render import require_matplotlib

    plt = require_matplotlib()
    x = np.array([r["value"] for r in rows])
    fig, axes = plt.subplots(1, 4, figsize=(14, 3.4), dpi=100)
    for ax, (key, label, scale) in zip(axes, PANELS, strict=True):
        y = np.array([r[key]["mean"] for r in rows]) * scale
        lo = np.array([r[key]["lo"] for r in rows]) * scale
        hi = np.array([r[key]["hi"] for r in rows]) * scale
        ax.fill_between(x, np.nan_to_num(lo, nan=y[0]), np.nan_to_num(hi, nan=y[0]),
                        alpha=0.25, color="#3b75af", lw=0)
        ax.plot(x, y, "o-", color="#3b75af", ms=3)
        ax.axvline(best["value"], color="k", ls=":", lw=1,
                   label=f"grid best {best['value']:.4g}")
        for (name, v), c in zip((marks or {}).items(), ("#d62728", "#2ca02c"), strict=False):
            ax.axvline(v, color=c, ls="--", lw=1, label=f"{name} {v:.3g}")
        ax.set_xlabel(spec.param)
        ax.set_title(label, fontsize=10)
        ax.grid(alpha=0.3)
    axes[1].axvspan(best["lo"], best["hi"], color="k", alpha=0.07, lw=0)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"{spec.planner} on {spec.scenario}: {spec.trials} trials per value "
                 f"(95 % CIs; shaded: bootstrap interval of the best value)", fontsize=10)
    fig.tight_layout()
    from jaxplan import outputs

    with outputs.atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", metadata={"Software": None})
    plt.close(fig)


CALIBRATION_FIELDS = ("calibration", "robot_speed", "checks_per_second", "nn_weight",
                      "check_price_per_box")


def spec_dict(spec: SweepSpec) -> dict:
    """The spec as written to the file and hashed: the calibration fields only where set, so
    an uncalibrated sweep's file and fingerprint are those written before they existed."""
    d = dataclasses.asdict(spec)
    return {k: v for k, v in d.items() if not (k in CALIBRATION_FIELDS and v is None)}


def fingerprint(spec: SweepSpec) -> str:
    """A hash of the sweep's spec: every item and journal line carries it."""
    return hashlib.sha256(json.dumps(spec_dict(spec), sort_keys=True).encode()
                          ).hexdigest()[:16]


def record_sha(rec: dict) -> str:
    """A trial record's checksum, as a sweep file keeps it per item (``item_sha256``)."""
    return hashlib.sha256(json.dumps(rec, sort_keys=True).encode()).hexdigest()[:16]


def _canonical(rec: dict) -> dict:
    """A record's fields in :data:`~jaxplan.runtime.RECORD_FIELDS` order, however it was
    built or read back (so a resumed sweep's file is byte-identical)."""
    from jaxplan.runtime import RECORD_FIELDS

    if isinstance(rec, dict) and set(RECORD_FIELDS) <= set(rec):
        return {k: rec[k] for k in (*RECORD_FIELDS, *sorted(set(rec) - set(RECORD_FIELDS)))}
    return rec


def write(path: Path, spec: SweepSpec, done: dict[int, dict], complete: bool,
          extra: dict | None = None) -> None:
    """The sweep file (atomically): the spec and its fingerprint, every finished item's record
    (by item index) with a checksum per item, and, when complete, the summary rows and the
    best value."""
    items = {str(k): _canonical(v) for k, v in sorted(dict(done).items())}
    data = dict(spec=spec_dict(spec), fingerprint=fingerprint(spec),
                complete=complete, items=items,
                item_sha256={k: record_sha(v) for k, v in items.items()})
    report.write_json(path, dict(data, **(extra or {})))


JOURNAL_SUFFIX = ".items.jsonl"  # the journal's name: the sweep file's with this appended


def journal_path(path: Path) -> Path:
    path = Path(path)
    return path.with_name(path.name + JOURNAL_SUFFIX)


def _keep(out: dict, bad: list, i, *, rec, why: str | None, sha) -> None:
    """Item ``i``'s record into ``out`` if it is valid (``why`` None) and matches its
    checksum ``sha``; else the reason into ``bad``."""
    if why is None and sha != record_sha(rec):
        why = f"item {i} does not match its checksum"
    if why is None:
        out[i] = rec
    else:
        bad.append(why)


def _item_problem(spec: SweepSpec, i: int, rec) -> str | None:
    """Why ``rec`` is not a valid record of item ``i`` of ``spec`` (None: it is)."""
    from jaxplan.runtime import record_problem

    if not 0 <= i < len(spec.values) * spec.trials:
        return f"item {i} is not an item of this sweep"
    if not isinstance(rec, dict):
        return f"item {i} is not a record ({type(rec).__name__})"
    why = record_problem(rec)
    if why is not None:
        return f"item {i}: {why}"
    if rec["trial"] != i % spec.trials or rec["seed"] != spec.seed:
        return f"item {i} is trial {rec['trial']} of seed {rec['seed']}, expected trial " \
               f"{i % spec.trials} of seed {spec.seed}"
    return None


class Journal(dict):
    """The finished items of a running sweep, each appended to ``<out>.items.jsonl`` as it
    finishes (one JSON line with its index, value, trial, seed, the sweep's fingerprint and a
    checksum of the record; flushed and fsynced), so a kill at any moment loses only the
    items still running. Raw results set by the runner become trial records here."""

    def __init__(self, out: Path, spec: SweepSpec, done: dict[int, dict],
                 contents: str | None = None):
        """``contents``: the SHA-256 of the scenario's files
        (:func:`jaxplan.scenario.contents_sha256`), kept in the journal's first line."""
        super().__init__(done)
        self.spec, self.path = spec, journal_path(out)
        self.fp = fingerprint(spec)
        self._lock = threading.Lock()
        self._items = spec.items()
        # Start from what resume kept (rewritten atomically: no torn line to append after).
        head = dict(sweep=spec_dict(spec), fingerprint=self.fp)
        if contents is not None:
            head["scenario_sha256"] = contents
        lines = [head]
        lines += [self._line(i, rec) for i, rec in sorted(self.items())]
        from jaxplan import outputs

        outputs.write_text(self.path, "".join(json.dumps(x, sort_keys=True) + "\n"
                                              for x in lines))
        try:
            self._f = open(self.path, "a")  # noqa: SIM115
        except OSError as e:
            raise ConfigError(str(self.path), "", f"cannot write: {e.strerror or e}") from None

    def _line(self, i: int, rec: dict) -> dict:
        v, t = self._items[i]
        return dict(item=i, value=self.spec.values[v], trial=t, seed=self.spec.seed,
                    fingerprint=self.fp, record=rec, sha256=record_sha(rec))

    def _append(self, obj: dict) -> None:
        self._f.write(json.dumps(obj, sort_keys=True) + "\n")
        self._f.flush()
        os.fsync(self._f.fileno())

    def __setitem__(self, i, raw) -> None:
        from jaxplan.runtime import trial_record

        i = int(i)
        rec = raw if "trial" in raw else trial_record(self._items[i][1], self.spec.seed, raw)
        with self._lock:
            super().__setitem__(i, rec)
            if not self._f.closed:
                self._append(self._line(i, rec))

    def close(self) -> None:
        with self._lock:
            self._f.close()

    def remove(self) -> None:
        """The sweep file is complete: the journal is no longer needed."""
        self.close()
        with contextlib.suppress(OSError):
            self.path.unlink()


def _changed(path: Path, had, contents: str | None, problems: list[str]) -> bool:
    """Whether ``path`` recorded a scenario contents hash ``had`` other than ``contents``."""
    if contents is None or had is None or had == contents:
        return False
    problems.append(f"{path}: the scenario's files changed since its items ran; they run "
                    "again")
    return True


def _read_file(path: Path, spec: SweepSpec, problems: list[str], contents: str | None = None
               ) -> dict[int, dict]:
    """Valid items of the sweep file; refuses another sweep's file."""
    try:
        data = json.loads(Path(path).read_text())
        old = data["spec"]
        raw_items = data["items"]
        sums = data.get("item_sha256", {})
        if not isinstance(raw_items, dict) or not isinstance(sums, dict):
            raise TypeError("items is not a table")
        old = dict(old, values=tuple(old["values"]))
    except (OSError, ValueError, KeyError, TypeError, UnicodeDecodeError) as e:
        problems.append(f"{path}: unreadable ({type(e).__name__}: {str(e)[:60]}); its items "
                        "run again")
        return {}
    want = spec_dict(spec)
    if old != want:
        diff = [k for k in {**want, **old} if old.get(k) != want.get(k)]
        raise ConfigError(path, "spec", "was written by a different sweep (differs in "
                          f"{', '.join(diff) or 'fields'}); use another --out")
    had = (data.get("provenance") or {}).get("scenario_sha256") \
        if isinstance(data.get("provenance"), dict) else None
    if _changed(path, had, contents, problems):
        return {}
    out, bad = {}, []
    for k, rec in raw_items.items():
        try:
            i = int(k)
        except ValueError:
            bad.append(f"item {k!r} is not an item index")
            continue
        _keep(out, bad, i, rec=rec, why=_item_problem(spec, i, rec), sha=sums.get(k))
    if bad:
        problems.append(f"{path}: {len(bad)} items are corrupt (first: {bad[0]}); they run "
                        "again")
    return out


def _read_journal(path: Path, spec: SweepSpec, problems: list[str],
                  contents: str | None = None) -> dict[int, dict]:
    """Valid items of the journal (a line cut off by a kill, or damaged, is skipped)."""
    try:
        lines = path.read_bytes().split(b"\n")
    except OSError as e:
        problems.append(f"{path}: unreadable ({e.strerror or e}); its items run again")
        return {}
    fp, out, bad = fingerprint(spec), {}, []
    torn = lines[-1] != b""  # the last line has no newline: cut off by a kill
    for n, line in enumerate(lines[:-1]):
        try:
            obj = json.loads(line)
        except ValueError:
            bad.append(f"line {n + 1} is not JSON")
            continue
        if n == 0 and isinstance(obj, dict) and "sweep" in obj:
            if obj.get("fingerprint") != fp:
                raise ConfigError(path, "fingerprint", "was written by a different sweep; "
                                  "use another --out")
            if _changed(path, obj.get("scenario_sha256"), contents, problems):
                return {}
            continue
        if not isinstance(obj, dict) or obj.get("fingerprint") != fp:
            bad.append(f"line {n + 1} is not an item of this sweep")
            continue
        i, rec = obj.get("item"), obj.get("record")
        why = (_item_problem(spec, i, rec) if isinstance(i, int) and not isinstance(i, bool)
               else f"line {n + 1} has no item index")
        _keep(out, bad, i, rec=rec, why=why, sha=obj.get("sha256"))
    if torn:
        bad.append(f"line {len(lines)} was cut off")
    if bad:
        problems.append(f"{path}: {len(bad)} lines are incomplete or corrupt (first: {bad[0]}); "
                        "those items run again")
    return out


def check_overwrite(path: Path, resume: bool, overwrite: bool, log=print) -> None:
    """A fresh sweep (neither ``resume`` nor ``overwrite``) whose ``--out`` holds finished
    items (the sweep file, or its journal ``<out>.items.jsonl``) is refused (one line): they
    would be replaced. ``overwrite`` replaces them, said in one line."""
    if resume and overwrite:
        raise ConfigError("command line", "--overwrite", "give --resume or --overwrite, "
                          "not both")
    path = Path(path)
    found = [p for p in (path, journal_path(path)) if p.is_file()]
    if resume or not found:
        return
    if not overwrite:
        raise ConfigError(str(found[0]), "", "holds a sweep's finished items; continue it "
                          "with --resume, or replace them with --overwrite")
    log(f"{path}: replacing the finished items (--overwrite)")


def load_done(path: Path, spec: SweepSpec, log=None, contents: str | None = None
              ) -> dict[int, dict]:
    """Finished items of an earlier run of the same sweep (resume): the valid items of the
    sweep file and of its journal (``<out>.items.jsonl``). An incomplete or corrupt item is
    dropped (it runs again) and said in one line through ``log``; another sweep's file is
    refused. With ``contents`` (the scenario's files' SHA-256), the items of a file or
    journal that recorded another run again (the scenario changed under the same name;
    files without the hash are kept)."""
    path, problems = Path(path), []
    done = _read_file(path, spec, problems, contents) if path.exists() else {}
    jp = journal_path(path)
    if jp.exists():
        done.update(_read_journal(jp, spec, problems, contents))
    for p in problems:
        (log or print)(p)
    return done
