"""The robustness study's parts (jaxplan.reproduce.robustness): the design, the levels, the
paired Holm-corrected claims on synthetic records, and the resumable cell files."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from jaxplan.reproduce import robustness as R
from jaxplan.reproduce.config import load_experiment


def test_holm_matches_the_step_down_rule():
    p = [0.01, 0.04, 0.03, 0.005]
    # sorted: 0.005 (x4) 0.02, 0.01 (x3) 0.03, 0.03 (x2) 0.06, 0.04 (x1) 0.06 (monotone)
    assert R.holm(p) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert R.holm([0.5]) == [0.5]


def test_the_fractional_factorial_is_a_resolution_five_half_fraction():
    d = np.asarray(R.design())
    assert d.shape == (16, 5)
    assert np.all(d[:, 4] == np.prod(d[:, :4], axis=1))  # E = ABCD
    assert len({tuple(r) for r in d}) == 16
    assert np.all(d.sum(axis=0) == 0)  # balanced
    # Main effects and two-factor interactions are mutually orthogonal (resolution V).
    cols = [d[:, i] for i in range(5)] + [d[:, i] * d[:, j]
                                         for i, j in itertools.combinations(range(5), 2)]
    gram = np.asarray([[int(a @ b) for b in cols] for a in cols])
    assert np.array_equal(gram, 16 * np.eye(len(cols), dtype=int))
    names = {lv.name for lv in R.factorial_levels(("dynamic-office",))}
    assert len(names) == 16


def test_levels_have_unique_names_and_change_what_they_say():
    exp = load_experiment("paper")
    levels = R.levels()
    assert levels[0].name == "base"
    assert len({lv.name for lv in levels}) == len(levels)
    by = {lv.name: lv for lv in levels}
    sc = R.scenario_for(by["dt-0.02"], exp, "office-dynamic", None)
    assert sc.clock.dt == 0.02 and sc.max_ticks == 15000
    sc = R.scenario_for(by["brownian"], exp, "office-dynamic", 50)
    assert sc.movers.model == "brownian" and sc.movers.count == 50
    assert R.scenario_for(by["speed-300"], exp, "office-dynamic", None).robot.speed == 300.0
    base_cost = R.cost_for(levels[0], exp)
    assert R.cost_for(by["budget-x2"], exp)["checks_per_second"] == pytest.approx(
        2 * base_cost["checks_per_second"])
    assert R.cost_for(by["nn-0"], exp)["nn_weight"] == 0.0
    # A change of beta keeps the office's budget and lookup price at its price as fitted.
    beta = dict(exp.calibration.parameters).get("check_price_per_box", 0.0)
    for name, b in (("beta-0", 0.0), ("beta-x2.5", 2.5 * beta)):
        c = R.cost_for(by[name], exp)
        assert R.scenario_for(by[name], exp, "800-dynamic", None).check_price_per_box == \
            pytest.approx(b)
        assert R.fitted_table_known(exp) == 66  # 32 boxes, 30 movers, 4 walls
        office_price = 1 + 66 * b
        fitted_price = 1 + 66 * beta
        assert c["checks_per_second"] / office_price == pytest.approx(
            base_cost["checks_per_second"] / fitted_price)
    # Only the planners a level re-runs are rebuilt, and only in the way it says.
    assert R.planner_for(by["nosmooth"], "drrt-adv", exp).name == "drrt-adv"
    assert R.cells_of(by["sensing-30"], exp) and all(
        k.split("/")[0] in ("partial-office", "partial-800", "unknown-office")
        for k, *_ in R.cells_of(by["sensing-30"], exp))


def _recs(times, checks, nn, ok=None):
    ok = [True] * len(times) if ok is None else ok
    rows = zip(times, checks, nn, ok, strict=True)
    return [dict(trial=i, success=s, time_s=float(t), collision_checks=int(c),
                 nn_lookups=int(n)) for i, (t, c, n, s) in enumerate(rows)]


def test_claims_hold_on_a_clear_margin_and_fail_where_a_baseline_is_faster():
    exp = load_experiment("paper")
    rng = np.random.default_rng(0)
    n = 40

    def cell(mean, checks):
        t = mean * (1 + 0.1 * rng.standard_normal(n)).clip(0.5)
        return _recs(t, checks * np.ones(n), checks / 10 * np.ones(n))

    def tables(drrt_adv_mean):
        out = {}
        for t in exp.tables:
            out[t.name] = {"multistage": cell(6.0, 1000)}
            for b in R.PAPER_BASELINES:
                mean = drrt_adv_mean if b == "drrt-adv" else 20.0
                # partial tables: a smaller margin than the dynamic ones
                mean = mean if t.environment == "dynamic" else mean * 0.6
                out[t.name][b] = cell(mean, 5000)
        return out

    good = R.claims(exp, tables(20.0), {})
    assert good["C1 time"]["holds"] and good["C1 checks"]["holds"]
    assert good["C3 partial"]["holds"] and good["C2 lookups"]["holds"]
    lo, hi = good["C1 time"]["effect"][1:]
    assert lo <= good["C1 time"]["effect"][0] <= hi
    bad = R.claims(exp, tables(3.0), {})
    assert not bad["C1 time"]["holds"]
    assert "drrt-adv" in bad["C1 time"]["worst"]
    assert bad["C1 time"]["passed"] == bad["C1 time"]["pairs"] - 2  # both dynamic tables


def test_a_cell_file_counts_only_when_complete_and_of_its_level(tmp_path):
    p = tmp_path / "lv" / "a.jsonl"
    assert R.read_cell(p, "f1") is None
    p.parent.mkdir()
    p.write_text('{"trial": 0}\n{"end": "f1"}\n')
    assert R.read_cell(p, "f1") == [{"trial": 0}]
    assert R.read_cell(p, "f2") is None  # another level's or an older model's
    p.write_text('{"trial": 0}\n')
    assert R.read_cell(p, "f1") is None  # no closing line: incomplete
    p.write_text('{"trial": 0}\n{"en')
    assert R.read_cell(p, "f1") is None  # cut mid-line


def test_the_command_refuses_bad_input_in_one_line(tmp_path, capsys):
    from jaxplan import cli

    assert cli.main(["robustness", "--levels", "budget-x3", "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "budget-x3" in err and "not a level" in err and "Traceback" not in err
    assert cli.main(["robustness", "--trials", "1", "--out", str(tmp_path / "r")]) == 2
    assert "--trials" in capsys.readouterr().err
    bare = tmp_path / "bare.toml"
    from pathlib import Path

    text = Path(load_experiment("paper").file).read_text()
    bare.write_text(text.split("\n# Written by scripts/calibrate.py")[0] + "\n")
    assert cli.main(["robustness", "--experiment", str(bare), "--out", str(tmp_path / "r")]) == 2
    assert "calibration" in capsys.readouterr().err
