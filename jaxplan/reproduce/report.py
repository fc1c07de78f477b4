"""The outputs of ``jaxplan reproduce``, from the cell files alone: the tables (Markdown and
CSV, with the published figures beside ours), the plots, ``reproduction.md`` (calibration,
ours/published per cell, the claims tested paired and unpaired) and ``reproduction-cells.csv``
(one row per table x planner x metric). Nothing here depends on the machine or the run, so the
outputs are byte-identical for identical results.
"""

from __future__ import annotations

import json
from pathlib import Path

from jaxplan.outputs import write_bytes, write_text
from jaxplan.report import write_json
from jaxplan.reproduce import analysis, predictions, shape
from jaxplan.reproduce.cells import BadCell, cell_path, read_cell_end
from jaxplan.reproduce.config import Experiment

CELLS_CSV = "reproduction-cells.csv"
"""The per-cell figures with their intervals, beside ``reproduction.md``."""
PROVENANCE_JSON = "provenance.json"
"""What made the tables (under ``tables/``): :func:`provenance_of`."""


def _results(exp: Experiment, out: Path, ends: dict | None = None
             ) -> tuple[dict, dict, list[str]]:
    """``(tables, sweep, missing)``: the records of every cell; ``ends`` (if given) receives
    each complete cell's closing record by cell key."""
    tables, sweep, missing = {}, {}, []

    def load(cell):
        p = cell_path(out, cell)
        if not p.exists():
            missing.append(cell.key)
            return []
        try:
            end, records = read_cell_end(p, exp, cell)
        except BadCell as e:
            missing.append(f"{cell.key} ({e})")
            return []
        if ends is not None:
            ends[cell.key] = (cell, end)
        return records

    for t in exp.tables:
        tables[t.name] = {p: load(exp.table_cell(t, p)) for p in exp.planners}
    if exp.sweep:
        for m in exp.sweep.movers:
            sweep[m] = {p: load(exp.sweep_cell(m, p)) for p in exp.planners}
    return tables, sweep, sorted(set(missing))



def write_outputs(exp: Experiment, out: Path, docs: Path | None = None) -> list[Path]:
    """Tables, plots, ``reproduction.md`` and ``reproduction-cells.csv`` from the cell files
    (all cells must exist).

    Everything written here depends only on the cell files, so it is byte-identical for
    identical results. With ``docs``, ``reproduction.md``, ``reproduction-cells.csv`` and the
    figures also go there.
    """
    out = Path(out)
    ends: dict = {}
    tables, sweep, missing = _results(exp, out, ends)
    if missing:
        raise FileNotFoundError(f"{len(missing)} cells have no complete results yet (first: "
                                f"{missing[0]}); run with --resume to finish them")
    written = []
    tdir, fdir = out / "tables", out / "plots"
    tdir.mkdir(parents=True, exist_ok=True)
    md_tables = []
    for t in exp.tables:
        rows = analysis.table_rows(t, tables[t.name])
        md = analysis.markdown(t, rows)
        for ext, text in (("md", md), ("csv", analysis.csv_text(rows))):
            write_text(tdir / f"{t.name}.{ext}", text)
            written.append(tdir / f"{t.name}.{ext}")
        md_tables.append((t, md, rows))
    summaries = analysis.sweep_summaries(exp, sweep) if exp.sweep else {}
    figs = _plots(exp, summaries, md_tables, tables, fdir)
    verdicts = analysis.claims(exp, tables)
    cal = exp.calibration
    cost_md = analysis.cost_markdown(analysis.cost_rows(exp, tables),
                                     cal.value("checks_per_second") if cal else None)
    cells_csv = analysis.cells_csv(analysis.cell_rows([(t, rows) for t, _, rows in md_tables]))
    prov = provenance_of(exp, ends)
    write_json(tdir / PROVENANCE_JSON, prov)
    written.append(tdir / PROVENANCE_JSON)
    prov_md = provenance_markdown(prov)
    def shape_md(figdir):
        return shape.markdown(exp, tables, figdir, set(figs), analysis.LABELS)

    pred_md = ""
    if docs is not None and (Path(docs) / predictions.CSV_NAME).exists():
        pred_md = predictions.beside(predictions.read(Path(docs) / predictions.CSV_NAME),
                                     tables, sweep, exp)

    write_text(out / "reproduction.md",
               _report(exp, md_tables, summaries, claims=verdicts, figdir="plots", cost_md=cost_md,
                       prov_md=prov_md, shape_md=shape_md("plots"), pred_md=pred_md))
    write_text(out / CELLS_CSV, cells_csv)
    written += [out / "reproduction.md", out / CELLS_CSV]
    if docs is not None:
        docs = Path(docs)
        fig_dir = docs / "figures" / "reproduction"
        fig_dir.mkdir(parents=True, exist_ok=True)
        for name in figs:
            write_bytes(fig_dir / name, (fdir / name).read_bytes())
        write_text(docs / "reproduction.md",
                   _report(exp, md_tables, summaries, claims=verdicts,
                           figdir="figures/reproduction", cost_md=cost_md, prov_md=prov_md,
                           shape_md=shape_md("figures/reproduction"), pred_md=pred_md))
        write_text(docs / CELLS_CSV, cells_csv)
        written += [docs / "reproduction.md", docs / CELLS_CSV]
    return written



def _plots(exp, summaries, md_tables, tables, fdir) -> dict:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return {}
    fdir.mkdir(parents=True, exist_ok=True)
    names = {analysis.table_plot(t, rows, fdir): t.name for t, _, rows in md_tables}
    names.update({shape.ecdf_plot(t, tables[t.name], fdir, analysis.LABELS): t.name
                  for t, _, _ in md_tables})
    if exp.sweep:
        names.update({n: exp.sweep.name for n in analysis.sweep_plots(exp, summaries, fdir)})
    return names


def _sweep_md(exp, summaries) -> str:
    movers = sorted(summaries)
    head = "| Algorithm | " + " | ".join(f"{m} obstacles" for m in movers) + " |\n"
    head += "|---|" + "---|" * len(movers) + "\n"
    rows = []
    for p in exp.planners:
        cells = []
        for m in movers:
            s = summaries[m][p]
            cells.append(f"{s['time_s']['mean']:.2f} s, {100 * s['success_rate']['mean']:.0f} %")
        rows.append(f"| {analysis.LABELS.get(p, p)} | " + " | ".join(cells) + " |\n")
    return head + "".join(rows)


DIFFERENCES = """\
Why our figures differ from the published ones (docs/planners.md, docs/scenarios.md):

- **The time model** (`jaxplan.cost`, docs/planners.md "The fidelity model"). The paper ran
  in real time on a 2009 PC; we simulate. Every planner gets the same budget of time units per
  simulated second and pays for every check (`1 + check_price_per_box x` the known obstacles
  units, when the calibration sets a price), every nearest-neighbour scan (`nn_weight` per
  node) and the validation its original does; an overrun keeps it busy. The robot's speed, the
  budget and `nn_weight` were fit on the dynamic office table alone, the check price on the
  table the calibration names for it (Calibration, above); everything else is validation.
- **The baselines as published.** DRRT validates every edge whenever the known obstacles
  changed (Ferguson et al.'s InvalidateNodes); MP-RRT every node and edge of its trees and
  forest (PruneAndPrepend), every tick or, where the experiment sets
  `validate_unchanged = 0`, on the ticks whose known obstacles changed (Planner parameters,
  above), and CONNECTs toward forest roots; both smooth a new solution greedily inside the tree
  (docs/planners.md gives the evidence for each choice).
- **RRT-EP/N is rebuilt from the thesis's words.** No code or parameters were published: the
  population, the cost weights, the operators' constants and the offspring per tick are ours
  (docs/planners.md, chosen on seed 1000). Nothing of it was fitted to the tables: its rows
  are validation only.
- **RRTX is not in the paper** (Otte & Frazzoli 2016, docs/planners.md): an extra row of every
  table under the same cost and time model, charged by the same rules, with nothing published
  beside it and no part in the calibration.
- **What the model does not reach** (read off the outcomes, after the model was frozen: an
  explanation, not a change). DRRT stays too fast on both dynamic maps and on partial-800: it
  regrows only while its solution is broken, repairs within a tick or two after a mover cuts
  it, and its trimmed trees are cheap to validate. A check price near the 2.5x that the
  published rates suggest for the 800 map would slow it, but the fit keeps beta at 0.001,
  because MP-RRT, which validates its trees and forest (hundreds of nodes a tick), starves
  first (docs/planners.md, "The fidelity model", 5). In the unknown office the multi-stage
  planner and RRT-EP/N are slower than published, with every trial restarting its RRT at
  least once: not explained further here.
- **The unit of a collision check.** Ours is one segment against the whole known obstacle set.
  The paper's multi-stage planner reports 20 checks per nearest-neighbour lookup on the
  dynamic office map, ours about 4: their unit was finer (per obstacle or per discretisation
  step). Absolute counts are not comparable; ratios between planners are.
- **Maps measured off renders** (IoU 1.000 for office, 0.996 for 800), with the 800 map in 400
  boxes where the paper's framework used 1,588.
- **Parameters the paper does not state:** the movers' motion model, the sensing radius, the
  time step, the vicinity (50 units), the DRRT waypoint vicinity (20 units); the robot plans as
  the paper's point, and contacts are measured with its 10-unit square.
"""


def _params_md(exp) -> str:
    """The planner parameters the experiment file sets (``params``), one line per scope."""
    def line(planner, settings, where):
        values = ", ".join(f"`{name} = {value:.10g}`" for name, value in settings)
        return f"- {analysis.LABELS.get(planner, planner)} {where}: {values}\n"

    rows = [line(p, st, "(every table and the sweep)") for p, st in exp.params]
    rows += [line(p, st, f"on `{t.name}`") for t in exp.tables for p, st in t.params]
    return ("Set by the experiment file's `params`, in place of the planners' defaults; a "
            "table's own win name by name (docs/experiments.md):\n\n" + "".join(rows))


def _verdict(ok: bool) -> str:
    return "holds" if ok else "does not hold"


def provenance_of(exp: Experiment, ends: dict) -> dict:
    """What made the tables, from the cells' closing records: each distinct provenance
    (versions, commit, platform: :func:`jaxplan.reproduce.run.provenance`) with the cells it
    made, the sha256 of each scenario's files, and the calibration's table and fitted values."""
    made: dict[str, dict] = {}
    scenarios: dict[str, str] = {}
    for key in sorted(ends):
        cell, end = ends[key]
        p = end.get("provenance")  # older cells: none
        tag = json.dumps(p, sort_keys=True)
        made.setdefault(tag, {"provenance": p, "cells": []})["cells"].append(key)
        if "contents" in end:
            scenarios[cell.scenario] = end["contents"]
    cal = exp.calibration
    return {"experiment": exp.name, "fingerprint": exp.fingerprint(),
            "calibration": None if cal is None else {
                "table": cal.table, "parameters": dict(cal.parameters)},
            "scenario_sha256": dict(sorted(scenarios.items())),
            "made_by": [made[t] for t in sorted(made)]}


def provenance_markdown(prov: dict) -> str:
    """The provenance as a short section (``tables/provenance.json`` holds it whole)."""
    fields = ("jaxplan", "commit", "python", "jax", "jaxlib", "numpy", "backend", "platform",
              "cpu")
    lines = [f"Experiment fingerprint `{prov['fingerprint']}`. Written whole to "
             f"`tables/{PROVENANCE_JSON}`.\n\n", "| made | " + " | ".join(fields) + " |\n",
             "|---|" + "---|" * len(fields) + "\n"]
    for m in prov["made_by"]:
        p = m["provenance"] or {}
        lines.append(f"| {len(m['cells'])} cells | "
                     + " | ".join(str(p.get(f, "-")) for f in fields) + " |\n")
    lines.append("\n| scenario | sha256 of its files |\n|---|---|\n")
    lines += [f"| {name} | `{h}` |\n" for name, h in prov["scenario_sha256"].items()]
    return "".join(lines)


def _report(exp, md_tables, summaries, *, claims, figdir, cost_md="", prov_md="",
            shape_md="", pred_md="") -> str:
    out = [f"# Reproduction: {exp.name}\n\n",
           "Made by `jaxplan reproduce` from the cell files alone (trial records under "
           "`cells/`); rerun it to check. ", f"{exp.trials} trials per cell, seed {exp.seed}. "
           "Success rates with Wilson 95 % intervals; collision checks and NN lookups with BCa "
           "bootstrap 95 % intervals of the mean (fixed resampling seed); times with t "
           "intervals, over the successful trials, as the paper reports them. Every cell's "
           f"figures with their intervals are in `{CELLS_CSV}`.\n\n"]
    if exp.calibration is not None:
        out += ["## Calibration\n\n", analysis.calibration_markdown(exp), "\n"]
    if exp.params or any(t.params for t in exp.tables):
        out += ["## Planner parameters\n\n", _params_md(exp), "\n"]
    out.append("## Tables\n\n")
    for t, md, _ in md_tables:
        out += [md, "\n", f"![{t.title}]({figdir}/{t.name}.png)\n\n"]
    if exp.sweep:
        out += [f"## {exp.sweep.title}\n\nMean time to goal and success rate "
                f"(`{exp.sweep.scenario}` with the given number of moving obstacles):\n\n",
                _sweep_md(exp, summaries), "\n",
                f"![time]({figdir}/{exp.sweep.name}-time.png)\n",
                f"![success]({figdir}/{exp.sweep.name}-success.png)\n\n"]
    rows = [(t, r) for t, _, r in md_tables]
    out += ["## Ours against the published figures\n\n",
            "Ours / published, per table and planner (time: mean time to goal; S.R.: success "
            "rate; C.C., N.N.: mean collision checks and nearest-neighbour lookups, counted in "
            "our units, see *Where we differ*):\n\n",
            analysis.ratio_markdown(rows, exp.calibration.fitted_tables
                                    if exp.calibration else ()), "\n",
            "**Order of the planners by mean time**, per table, for the pairs whose published "
            f"95 % intervals (mean ± 1.96 std / sqrt({analysis.PUBLISHED_TRIALS})) do not "
            "overlap:\n\n",
            analysis.orderings_markdown(rows), "\n"]
    if exp.sweep:
        sw = analysis.sweep_comparison_markdown(analysis.sweep_comparison(exp, summaries))
        out += [f"**{exp.sweep.title}**: the thesis gives its sweep only as figures, which "
                "RESULTS.md states in words; ours beside what can be compared:\n\n",
                sw or "No published sweep figures in the experiment file.\n", "\n"]
    if pred_md:
        out += ["## Predictions beside outcomes\n\n", "Each held-out cell's prediction "
                "(docs/predictions.md: the frozen model on other seeds, committed before this "
                "run) beside what this run gave:\n\n", pred_md, "\n"]
    if shape_md:
        out += ["## The shape of the distributions\n\n", shape_md, "\n"]
    out.append("## The paper's claims\n\n")
    for c in claims:
        out += [f"### {c['claim']}: unpaired **{_verdict(c['holds'])}**, paired "
                f"**{_verdict(c['holds_paired'])}**\n\n",
                f"Criterion: {c['criterion']}.\n\n"] + [f"- {e}\n" for e in c["evidence"]] + ["\n"]
    if cost_md:
        out += ["## Where the compute went\n\n", "Per cell, from the records' cost breakdown "
                "(`jaxplan.cost`): time units spent per simulated second of the trial, the share "
                "of collision checks spent validating what the planner had, seconds the planner "
                "was busy paying for an overrun, seconds the robot waited, and the path length "
                "driven (means over all trials).\n\n", cost_md, "\n"]
    out += ["## Where we differ, and why\n\n", DIFFERENCES]
    if prov_md:
        out += ["\n## Provenance\n\n", prov_md]
    return "".join(out)


