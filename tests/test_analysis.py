"""Statistics and outputs of ``jaxplan reproduce`` on synthetic records (nothing compiles):
paired and unpaired claim tests, count intervals that stay in range, ours/published per cell,
the target count, planner orderings, the sweep comparison, the cells CSV and the
``[calibration]`` table."""

from __future__ import annotations

import csv
import io
import math

import numpy as np
import pytest

from jaxplan import cli
from jaxplan.errors import ConfigError
from jaxplan.reproduce import analysis, write_outputs
from jaxplan.reproduce import config as rconfig
from jaxplan.reproduce.cells import cell_path, write_cell
from jaxplan.reproduce.config import Experiment, Published, Table, load_experiment
from jaxplan.stats import count_ci, mean_ci, summarize
from tests.conftest import ROOT

PAPER = ROOT / "configs" / "experiments" / "paper.toml"


def _recs(times, checks=None, nn=None, success=None, trials=None):
    n = len(times)
    checks = [1000] * n if checks is None else checks
    nn = [100] * n if nn is None else nn
    success = [True] * n if success is None else success
    trials = range(n) if trials is None else trials
    return [dict(trial=int(i), seed=0, success=bool(s), time_s=float(t),
                 collision_checks=int(c), nn_lookups=int(k), contacts=0, path_length=1.0,
                 restarts=0, waited_ticks=0, motion_checks=0, nn_scanned=10 * int(k),
                 validation_checks=int(c) // 2, cost_units=float(c), busy_ticks=0)
            for i, t, c, k, s in zip(trials, times, checks, nn, success, strict=True)]


# ---------------------------------------------------------------------------------------------
# Paired tests


WORLDS = np.array([5.0, 9.0, 14.0, 20.0, 27.0, 33.0, 41.0, 50.0])  # trial difficulty


def test_a_paired_shift_is_found_where_the_unpaired_test_at_small_n_misses_it():
    ms = _recs(WORLDS)
    other = _recs(WORLDS + 1.0 + 0.01 * np.arange(8))  # the same worlds, one second slower
    c = analysis.compare(ms, other, "time_s", None)
    assert c["n_paired"] == 8
    assert c["p_paired"] == pytest.approx(1 / 2 ** 8)  # all 8 differences negative: exact
    assert c["holds_paired"]
    assert c["p"] > 0.3 and not c["holds"]  # the worlds' spread hides the shift unpaired
    assert c["ratio"] > 1 and c["ratio_paired"] > 1
    # Matching is by the `trial` field, not the order of the records.
    shuffled = [other[i] for i in (3, 0, 7, 5, 1, 6, 2, 4)]
    assert analysis.compare(ms, shuffled, "time_s", None) == c
    # Misaligned by one trial the pairs are wrong and the paired test no longer sees it.
    shifted = _recs(np.roll(WORLDS + 1.0, 1))
    assert not analysis.compare(ms, shifted, "time_s", None)["holds_paired"]


def test_counts_pair_over_all_trials_and_times_over_those_both_completed():
    a = _recs([1, 2, 3, 4, 5], checks=[10, 20, 30, 40, 50], success=[1, 0, 1, 1, 1],
              trials=[0, 1, 2, 3, 4])
    b = _recs([6, 7, 8, 9], checks=[11, 21, 31, 41], success=[1, 1, 0, 1], trials=[4, 3, 1, 0])
    ta, tb = analysis.matched(a, b, "time_s")
    assert ta.tolist() == [1, 4, 5] and tb.tolist() == [9, 7, 6]  # trials 0, 3, 4
    ca, cb = analysis.matched(a, b, "collision_checks")
    assert ca.tolist() == [10, 20, 40, 50] and cb.tolist() == [41, 31, 21, 11]  # 0, 1, 3, 4


def test_paired_tests_with_too_few_or_equal_pairs_do_not_crash():
    one = analysis.compare(_recs([1.0]), _recs([2.0]), "time_s", None)
    assert math.isnan(one["p_paired"]) and math.isnan(one["p"]) and not one["holds_paired"]
    same = analysis.compare(_recs(WORLDS), _recs(WORLDS), "time_s", None)
    assert same["p_paired"] == 1.0 and not same["holds_paired"]
    none = analysis.spread(_recs([1.0], success=[0]), _recs([2.0]))
    assert none["n_paired"] == 0 and not none["holds_paired"] and not none["holds"]


def test_the_paired_spread_test_compares_matched_deviations_from_the_median():
    e = np.array([-6, -5, -4, -3, -2, -1, 1, 2, 3, 4, 5, 6], float)
    steady, erratic = _recs(20 + 0.1 * e), _recs(20 + 3.0 * e)
    s = analysis.spread(steady, erratic)
    assert s["n_paired"] == 12 and s["p_paired"] == pytest.approx(1 / 2 ** 12)
    assert s["holds_paired"] and s["holds"]
    assert s["std_paired"] < s["std_other_paired"]
    r = analysis.spread(erratic, steady)
    assert not r["holds_paired"] and not r["holds"] and r["p_paired"] > 0.99


def _exp(planners=("multistage", "drrt-adv"), envs=("dynamic", "partial"), pub=()):
    tables = tuple(Table(f"t-{e}", f"T {e}", "office-dynamic", e, published=pub) for e in envs)
    return Experiment(name="x", trials=8, seed=0, planners=planners, tables=tables, sweep=None)


def test_claim_verdicts_paired_and_unpaired():
    exp = _exp()
    n = len(WORLDS)

    def results(slower):
        return {t.name: {
            "multistage": _recs(WORLDS, checks=[1000] * n, nn=[100] * n),
            "drrt-adv": _recs(WORLDS * slower(t) + 0.5, checks=[5000 + i for i in range(n)],
                              nn=[900 + i for i in range(n)])} for t in exp.tables}

    cl = analysis.claims(exp, results(lambda t: 1.3 if t.environment == "dynamic" else 1.1))
    assert [c["holds"] for c in cl] == [False, True, False, False]  # times: n = 8 unpaired
    # Paired, every world is slower (and, scaled by 1.3 or 1.1, further from the median).
    assert [c["holds_paired"] for c in cl] == [True, True, True, True]
    assert all("Mann-Whitney p = " in e and "Wilcoxon p = " in e for e in cl[0]["evidence"])
    assert "Wilcoxon on |t - median|" in cl[3]["evidence"][0]
    assert "(paired)" in cl[2]["evidence"][-1] and "(unpaired)" in cl[2]["evidence"][-2]
    # The margin: partial no smaller than dynamic fails claim 3 paired as well.
    cl = analysis.claims(exp, results(lambda t: 1.3))
    assert cl[2]["holds_paired"] is False and cl[0]["holds_paired"] is True


def test_rrt_epn_has_its_own_claim_and_is_not_a_paper_baseline():
    exp = _exp(planners=("multistage", "rrt-epn", "drrt-adv"))
    n = len(WORLDS)

    def results(epn_checks):
        return {t.name: {
            "multistage": _recs(WORLDS, checks=[1000] * n),
            "rrt-epn": _recs(WORLDS + 0.5 + 0.01 * np.arange(n), checks=epn_checks),
            "drrt-adv": _recs(WORLDS * 1.3 + 1.0, checks=[5000 + i for i in range(n)])}
            for t in exp.tables}

    cl = analysis.claims(exp, results([4000 + i for i in range(n)]))
    assert len(cl) == 5 and cl[4]["claim"].startswith("5. (thesis) RRT-EP/N")
    assert cl[4]["holds_paired"] is True
    assert not any("rrt-epn" in e for c in cl[:4] for e in c["evidence"])
    # Checks only 1.2x multi-stage's are not "far more": the claim fails.
    assert analysis.claims(exp, results([1200 + i for i in range(n)]))[4]["holds_paired"] is False


# ---------------------------------------------------------------------------------------------
# Count intervals


def test_count_intervals_stay_in_range_on_skewed_counts():
    rng = np.random.default_rng(3)
    few = [0.0, 0.0, 0.0, 12000.0]  # four trials, one expensive: the t interval goes below 0
    assert mean_ci(few)["lo"] < 0
    for x in (few, np.round(rng.lognormal(2, 2.5, 30)), [0, 0, 0, 0, 0, 0, 0, 1],
              np.r_[np.zeros(50), rng.pareto(1.1, 50) * 1000]):
        d = count_ci(x)
        assert 0 <= min(x) <= d["lo"] <= d["mean"] <= d["hi"] <= max(x), d
        assert d["lo"] < d["hi"]
        assert count_ci(x) == d  # a fixed resampling seed: the same interval every time
    d = summarize(_recs([1, 2, 3, 4], checks=few, nn=few))
    assert d["collision_checks"]["lo"] >= 0 and d["nn_lookups"]["lo"] >= 0
    assert d["collision_checks"] == count_ci(few)
    assert d["time_s"] == mean_ci([1, 2, 3, 4])  # times keep their t interval


def test_count_intervals_cover_about_95_percent():
    rng = np.random.default_rng(7)
    hits = 0
    for _ in range(100):
        x = rng.poisson(3.0, 40)
        d = count_ci(x, resamples=999)
        hits += d["lo"] <= 3.0 <= d["hi"]
    assert 88 <= hits <= 100


def test_count_intervals_of_fewer_than_two_or_equal_values():
    assert all(math.isnan(count_ci([5.0])[k]) for k in ("lo", "hi", "std"))
    assert count_ci([5.0])["mean"] == 5.0
    assert count_ci([])["n"] == 0 and math.isnan(count_ci([])["mean"])
    assert (count_ci([7, 7, 7])["lo"], count_ci([7, 7, 7])["hi"]) == (7.0, 7.0)
    d = count_ci([0, 3])
    assert 0 <= d["lo"] <= d["hi"] <= 3


# ---------------------------------------------------------------------------------------------
# Ours against the published figures


def _row(planner, time, time_std=1.0, paper_time=None, paper_std=None, paper_success=None):
    return dict(planner=planner, trials=100, success=100.0, success_lo=96.0, success_hi=100.0,
                checks=2000.0, checks_lo=1800.0, checks_hi=2200.0, nn=100.0, nn_lo=90.0,
                nn_hi=110.0, time=time, time_std=time_std, time_lo=time - 0.5,
                time_hi=time + 0.5, contacts=0.0, path_length=1.0,
                paper_success=paper_success, paper_checks=None if paper_time is None else 4000,
                paper_nn=None if paper_time is None else 50, paper_time=paper_time,
                paper_time_std=paper_std)


def test_time_target_counts_the_25_percent_band_or_the_published_interval():
    t = Table("t", "T", "office-dynamic", "dynamic")
    rows = [_row("multistage", 12.0, paper_time=10.0, paper_std=1.0),  # +20 %: near
            _row("drrt-noadv", 13.0, paper_time=10.0, paper_std=20.0),  # +30 %, inside
            _row("drrt-adv", 13.0, paper_time=10.0, paper_std=1.0),  # +30 %, outside: no
            _row("mprrt-adv", 7.6, paper_time=10.0, paper_std=1.0),  # -24 %: near
            _row("mprrt-noadv", 5.0)]  # nothing published: not counted
    assert analysis.time_target(13.0, 10.0, 20.0) == dict(near=False, inside=True, within=True)
    assert analysis.time_target(13.0, 10.0, None) == dict(near=False, inside=False,
                                                          within=False)
    assert analysis.time_target(5.0, None, None) is None
    assert analysis.time_target(math.nan, 10.0, 1.0)["within"] is False  # no success: a miss
    assert analysis.target_count([(t, rows)]) == (3, 4)
    assert analysis.published_interval(10.0, 20.0) == pytest.approx((10 - 3.92, 10 + 3.92))
    md = analysis.ratio_markdown([(t, rows)])
    assert "**3 of 4 published mean times within target**" in md
    lines = md.splitlines()
    assert "| t | Multi-stage | 1.20 | - | 0.50 | 2.00 | ±25 % |" in lines
    assert "| t | DRRT-noadv | 1.30 | - | 0.50 | 2.00 | in the 95 % interval |" in lines
    assert "| t | DRRT-adv | 1.30 | - | 0.50 | 2.00 | no |" in lines
    assert "| t | MP-RRT-noadv | - | - | - | - | - |" in lines


def test_orderings_check_only_pairs_the_paper_separates():
    rows = [_row("multistage", 8.0, paper_time=6.0, paper_std=1.0),  # [5.80, 6.20]
            _row("drrt-noadv", 14.0, paper_time=20.0, paper_std=20.0),  # [16.08, 23.92]
            _row("drrt-adv", 12.0, paper_time=23.0, paper_std=30.0),  # overlaps drrt-noadv
            _row("mprrt-adv", 7.0, paper_time=9.0, paper_std=1.0),  # [8.80, 9.20]
            _row("mprrt-noadv", 30.0)]  # nothing published
    o = analysis.orderings(rows)
    pairs = lambda k: [(f, s) for f, s, *_ in o[k]]  # noqa: E731
    assert pairs("matching") == [("multistage", "drrt-noadv"), ("multistage", "drrt-adv"),
                                 ("mprrt-adv", "drrt-noadv"), ("mprrt-adv", "drrt-adv")]
    assert pairs("mismatching") == [("multistage", "mprrt-adv")]
    assert (o["unseparated"], o["untimed"]) == (1, 0)
    md = analysis.orderings_markdown([(Table("t", "T", "s", "dynamic"), rows)])
    assert "4 of 5 separated pairs in the published order (1 pairs not separated" in md
    assert "mismatching: Multi-stage < MP-RRT-adv: published 6.00 vs 9.00 s, ours 8.00 vs " \
           "7.00 s" in md
    rows[3] = _row("mprrt-adv", math.nan, paper_time=9.0, paper_std=1.0)  # no success
    o = analysis.orderings(rows)
    assert (len(o["matching"]), len(o["mismatching"]), o["untimed"]) == (2, 0, 3)


def test_sweep_comparison_uses_only_the_stated_figures():
    exp = load_experiment(str(PAPER))
    figs = exp.sweep.published
    assert {(f.planner, f.metric, f.movers, f.low, f.high) for f in figs} == {
        ("multistage", "time", (10, 20, 30, 40, 50), 6.0, 7.0),
        ("drrt-noadv", "time", (50,), 48.0, 50.0), ("mprrt-noadv", "time", (50,), 48.0, 50.0),
        ("drrt-adv", "success", (50,), 74.0, 74.0), ("mprrt-adv", "success", (50,), 66.0, 66.0)}
    summaries = {m: {p: summarize(_recs([6.5 + 0.01 * m, 6.6 + 0.01 * m, 7.4],
                                        success=[1, 1, p != "drrt-adv"]))
                     for p in exp.planners} for m in exp.sweep.movers}
    rows = analysis.sweep_comparison(exp, summaries)
    assert len(rows) == 5 + 4
    ms10 = next(r for r in rows if r["planner"] == "multistage" and r["movers"] == 10)
    assert ms10["ours"] == pytest.approx(np.mean([6.6, 6.7, 7.4]))
    assert ms10["ratio"] == pytest.approx(ms10["ours"] / 6.5) and ms10["overlap"]
    drrt = next(r for r in rows if r["planner"] == "drrt-adv")
    assert drrt["ours"] == pytest.approx(200 / 3) and drrt["ratio"] == pytest.approx(
        200 / 3 / 74)
    assert drrt["overlap"]  # Wilson interval of 2 of 3 covers 74 %
    noadv = next(r for r in rows if r["planner"] == "drrt-noadv")
    assert not noadv["overlap"] and noadv["ratio"] == pytest.approx(noadv["ours"] / 49)
    md = analysis.sweep_comparison_markdown(rows)
    assert "| DRRT-adv | success | 50 | 67 (" in md and "| about 74 % | 0.90 | yes |" in md


def test_cells_csv_has_one_row_per_table_planner_and_metric():
    pub = (("multistage", Published(99, 23502, 1122, 6.62, 0.7)),)
    exp = _exp(planners=("multistage", "drrt-adv"), envs=("dynamic", "partial", "unknown"),
               pub=pub)
    rng = np.random.default_rng(0)
    tables = []
    for t in exp.tables:
        res = {p: _recs(rng.gamma(2, 4, 10), checks=rng.poisson(3, 10) * 1000,
                        nn=rng.poisson(1, 10)) for p in exp.planners}
        tables.append((t, analysis.table_rows(t, res)))
    text = analysis.cells_csv(analysis.cell_rows(tables))
    assert text == analysis.cells_csv(analysis.cell_rows(tables))
    rows = list(csv.DictReader(io.StringIO(text)))
    assert text.splitlines()[0] == ("table,planner,metric,ours,ours_lo,ours_hi,ours_std,"
                                    "ours_max,published,published_std")
    assert len(rows) == 3 * 2 * 4
    assert [(r["table"], r["planner"], r["metric"]) for r in rows[:5]] == [
        ("t-dynamic", "multistage", m) for m in ("success", "checks", "nn", "time")] + [
        ("t-dynamic", "drrt-adv", "success")]
    for r in rows:
        lo, mean, hi = float(r["ours_lo"]), float(r["ours"]), float(r["ours_hi"])
        assert lo <= mean <= hi
        if r["metric"] in ("checks", "nn", "success"):
            assert lo >= 0
        if r["planner"] == "drrt-adv":
            assert r["published"] == "" and r["published_std"] == ""
        else:
            assert r["published"] != ""
            assert (r["published_std"] != "") == (r["metric"] == "time")
    ms_time = rows[3]
    assert (ms_time["published"], ms_time["published_std"]) == ("6.62", "0.7")
    # Times carry our std and worst time (over the successful trials); the others do not.
    for r in rows:
        assert (r["ours_std"] != "") == (r["metric"] == "time") == (r["ours_max"] != "")
        if r["metric"] == "time":
            assert float(r["ours_max"]) >= float(r["ours"]) and float(r["ours_std"]) > 0


# ---------------------------------------------------------------------------------------------
# The [calibration] table


CALIBRATION = """
[calibration]
table = "dynamic-office"
seed = 1000
trials = 40
command = "python scripts/calibrate.py --table dynamic-office"

[calibration.parameters]
robot_speed = 190.0
checks_per_second = 9000
nn_weight = 0.05

[calibration.residuals]
multistage = 0.01
drrt-adv = -0.2
"""


def _uncalibrated() -> str:
    """The shipped experiment without its own calibration (written by scripts/calibrate.py)."""
    return PAPER.read_text().split("\n# Written by scripts/calibrate.py")[0].rstrip("\n") + "\n"


@pytest.fixture
def calibrated(tmp_path):
    p = tmp_path / "paper.toml"
    p.write_text(_uncalibrated() + CALIBRATION)
    return p


def test_the_calibration_table_is_parsed_reported_and_fingerprinted(calibrated):
    exp = load_experiment(str(calibrated))
    c = exp.calibration
    assert c == rconfig.Calibration(
        table="dynamic-office", seed=1000, trials=40,
        command="python scripts/calibrate.py --table dynamic-office",
        parameters=(("robot_speed", 190.0), ("checks_per_second", 9000.0),
                    ("nn_weight", 0.05)),
        residuals=(("multistage", 0.01), ("drrt-adv", -0.2)))
    assert isinstance(c.parameters[1][1], float)
    bare = calibrated.parent / "bare.toml"
    # Without the calibration and without the shipped [params.*] tables.
    bare.write_text("\n".join(line for line in _uncalibrated().splitlines()
                               if not line.startswith(("[params.", "validate_unchanged")))
                    + "\n")
    plain = load_experiment(str(bare))
    assert plain.calibration is None
    assert exp.fingerprint() != plain.fingerprint()
    changed = calibrated.read_text().replace("nn_weight = 0.05", "nn_weight = 0.06")
    calibrated.write_text(changed)
    assert load_experiment(str(calibrated)).fingerprint() != exp.fingerprint()
    # Where there is no calibration (and no params) the fingerprint is the one older folders
    # carry: the experiment's fields before those existed.
    d = rconfig.dataclasses.asdict(rconfig.dataclasses.replace(plain, file=""))
    del d["calibration"], d["sweep"]["published"], d["params"]
    for t in d["tables"]:
        del t["params"]
    assert plain.fingerprint() == rconfig.hashlib.sha256(
        rconfig.json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]
    md = analysis.calibration_markdown(exp)
    for part in ("`dynamic-office` (Dynamic environment, map 1 (office))",
                 "seed: 1000 (the reported trials use seed 0)", "40",
                 "`python scripts/calibrate.py --table dynamic-office`",
                 "| `robot_speed` | 190 |", "| `nn_weight` | 0.05 |",
                 f"| DRRT-adv | -0.200 | {math.exp(-0.2):.3f} |",
                 "The other tables (`dynamic-800`, `partial-office`, `partial-800`, "
                 "`unknown-office`) and the sweep (`movers-office`) are validation: nothing "
                 "was fitted on them."):
        assert part in md, part
    assert analysis.calibration_markdown(plain) == ""


def test_an_empty_calibration_table_says_what_is_not_stated(tmp_path):
    p = tmp_path / "paper.toml"
    p.write_text(_uncalibrated() + "\n[calibration]\n")
    exp = load_experiment(str(p))
    assert exp.calibration == rconfig.Calibration()
    md = analysis.calibration_markdown(exp)
    assert "fitted on: not stated" in md and "does not name the table" in md


@pytest.mark.parametrize(("edit", "fragment"), [
    (("seed = 1000", "seed = 0"), "calibration.seed: must differ from experiment.seed (0)"),
    (("seed = 1000", "seed = -1"), "calibration.seed: must be >= 0"),
    (('table = "dynamic-office"', 'table = "office"'),
     "calibration.table: 'office' is not a [[table]] of this experiment"),
    (("trials = 40", "trials = 0"), "calibration.trials: must be >= 1"),
    (("trials = 40", "trails = 40"), "calibration.trails: unknown key"),
    (("nn_weight = 0.05", 'nn_weight = "0.05"'),
     "calibration.parameters.nn_weight: expected a number"),
    (("nn_weight = 0.05", "nn_weight = nan"), "calibration.parameters.nn_weight: must be finite"),
    (("drrt-adv = -0.2", "drrt = -0.2"), "calibration.residuals.drrt: not one of"),
    (("command = ", "command = 3 #"), "calibration.command: expected a string"),
    (("[calibration.parameters]\n", "[calibration.parameters]\nx = [1]\n"),
     "calibration.parameters.x: not one of the calibrated quantities"),
    (("nn_weight = 0.05", "nn_weight = -0.05"), "calibration.parameters.nn_weight: must be >= 0"),
])
def test_bad_calibration_tables_are_one_line_exit_2(calibrated, capsys, edit, fragment):
    text = calibrated.read_text()
    assert edit[0] in text
    calibrated.write_text(text.replace(edit[0], edit[1], 1))
    with pytest.raises(ConfigError) as e:
        load_experiment(str(calibrated))
    assert str(e.value).startswith(f"{calibrated}: calibration.")
    rc = cli.main(["reproduce", "--experiment", str(calibrated), "--out",
                   str(calibrated.parent)])
    _, err = capsys.readouterr()
    assert rc == 2 and len(err.splitlines()) == 1 and "Traceback" not in err
    assert str(calibrated) in err and fragment in err, err


@pytest.mark.parametrize(("edit", "fragment"), [
    ('planner = "drrt-adv", metric = "success", movers = [50]',
     'planner = "rrt", metric = "success", movers = [50]'),
    ('planner = "drrt-adv", metric = "success", movers = [50]',
     'planner = "drrt-adv", metric = "success", movers = [55]'),
    ('planner = "drrt-adv", metric = "success", movers = [50], low = 74',
     'planner = "drrt-adv", metric = "speed", movers = [50], low = 74'),
    ("low = 74, high = 74", "low = 74, high = 70"),
    ("low = 74, high = 74", "low = 74, high = 140"),
])
def test_bad_published_sweep_figures(tmp_path, edit, fragment):
    p = tmp_path / "paper.toml"
    text = PAPER.read_text()
    assert edit in text
    p.write_text(text.replace(edit, fragment))
    with pytest.raises(ConfigError, match=r"sweep\.published\[3\]\.(planner|movers|metric|high)"):
        load_experiment(str(p))


# ---------------------------------------------------------------------------------------------
# The outputs


def test_outputs_carry_the_cells_csv_ratios_calibration_and_paired_verdicts(calibrated,
                                                                           tmp_path,
                                                                           monkeypatch):
    from jaxplan.reproduce import report

    monkeypatch.setattr(report, "_plots", lambda *a: {})  # matplotlib is tested elsewhere
    exp = load_experiment(str(calibrated), trials=6)
    rng = np.random.default_rng(1)
    out, docs = tmp_path / "out", tmp_path / "docs"
    for c in exp.cells():
        base = 7.0 if c.planner == "multistage" else 20.0
        write_cell(cell_path(out, c), exp, c, _recs(base + rng.gamma(2, 1, 6),
                                                    checks=rng.poisson(5, 6) * 100,
                                                    nn=rng.poisson(2, 6) * 10,
                                                    success=rng.random(6) < 0.9))
    written = write_outputs(exp, out, docs)
    assert out / "reproduction-cells.csv" in written and docs / "reproduction-cells.csv" in written
    text = (docs / "reproduction-cells.csv").read_text()
    assert text == (out / "reproduction-cells.csv").read_text()
    assert len(text.splitlines()) == 1 + len(exp.tables) * len(exp.planners) * 4 == 141
    md = (docs / "reproduction.md").read_text()
    for part in ("## Calibration", "`dynamic-office`", "are validation: nothing was fitted",
                 "## Ours against the published figures", "published mean times within target",
                 "separated pairs in the published order", "| Multi-stage | time | 10 |",
                 "about 66 %", "unpaired **", "paired **", "Wilcoxon p = "):
        assert part in md, part
    assert md.index("## Calibration") < md.index("## Tables")
    # The cost breakdown: one row per table x planner; 50 % of the checks validate (_recs).
    assert "## Where the compute went" in md and "Budget: 9,000 time units" in md
    section = md[md.index("## Where the compute went"):md.index("## Where we differ")]
    cost = [line for line in section.splitlines() if line.startswith("| dynamic-office | ")]
    assert len(cost) == len(exp.planners) and all("| 50 % |" in line for line in cost), cost
    assert all(float(r["ours_lo"]) >= 0 for r in csv.DictReader(io.StringIO(text))
               if r["metric"] in ("checks", "nn") and r["ours_lo"])
    before = {p: p.read_bytes() for p in written}
    write_outputs(exp, out, docs)
    assert {p: p.read_bytes() for p in written} == before  # byte-identical reruns


def test_the_calibration_is_applied_to_every_cell(calibrated):
    from jaxplan.reproduce.cells import scenario_of

    exp = load_experiment(str(calibrated))
    for cell in exp.cells():
        assert scenario_of(cell, exp.calibration).robot.speed == 190.0
        assert scenario_of(cell).robot.speed == 150.0
    assert exp.calibration.value("checks_per_second") == 9000.0
    assert exp.calibration.value("absent") is None
