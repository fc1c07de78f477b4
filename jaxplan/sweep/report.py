"""Sweep results: the table, the four-panel plot and the resumable JSON file."""

from __future__ import annotations

import dataclasses
import json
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
                    f"{spec.trials} trials per value, seed {spec.seed}")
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
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, metadata={"Software": None})
    plt.close(fig)


def write(path: Path, spec: SweepSpec, done: dict[int, dict], complete: bool,
          extra: dict | None = None) -> None:
    """The sweep file: the spec, every finished item's record (by item index), and, when
    complete, the summary rows and the best value."""
    data = dict(spec=dataclasses.asdict(spec), complete=complete,
                items={str(k): v for k, v in sorted(dict(done).items())})
    report.write_json(path, dict(data, **(extra or {})))


def load_done(path: Path, spec: SweepSpec) -> dict[int, dict]:
    """Finished items of an earlier run of the same sweep (resume); refuses another spec."""
    try:
        data = json.loads(Path(path).read_text())
        old = data["spec"]
        items = {int(k): v for k, v in data["items"].items()}
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise ConfigError(path, "", f"cannot resume from this file ({e})") from None
    old["values"] = tuple(old["values"])
    if old != dataclasses.asdict(spec):
        diff = [k for k in old if old[k] != dataclasses.asdict(spec).get(k)]
        raise ConfigError(path, "spec", "was written by a different sweep (differs in "
                          f"{', '.join(diff) or 'fields'}); use another --out")
    return items
