"""The distributions' shape beside the paper's (jaxplan.reproduce.shape): the ECDF ends at the
success rate, the baselines' failures are pooled as the paper's success rates imply, and the
section names every table's figure."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import fisher_exact

from jaxplan.reproduce import shape
from jaxplan.reproduce.config import load_experiment


def _recs(n, fail=(), seed=0):
    rng = np.random.default_rng(seed)
    return [dict(trial=i, seed=0, success=i not in fail, time_s=float(rng.gamma(2, 3)),
                 collision_checks=1000, nn_lookups=100, contacts=0, path_length=1.0, restarts=0,
                 waited_ticks=0, motion_checks=0, nn_scanned=1000, validation_checks=500,
                 cost_units=1000.0, busy_ticks=0) for i in range(n)]


def test_ecdf_is_sorted_and_ends_at_the_success_rate():
    recs = _recs(10, fail=(2, 7))
    t, f = shape.ecdf(recs)
    assert len(t) == 8 and np.all(np.diff(t) >= 0)
    assert f[-1] == pytest.approx(0.8) and np.all(np.diff(f) > 0)


def test_pooled_failures_read_the_published_success_rates():
    exp = load_experiment("paper")
    fails = iter([(3,), (), (5, 9), (), (1,), (), (), (), (4,), (), (), (), (0,), (), (), (),
                  (), (), (), ()])
    tables = {t.name: {p: _recs(100, next(fails)) if p in shape.PAPER_BASELINES
                       else _recs(100) for p in exp.planners} for t in exp.tables}
    rows = {r["which"]: r for r in shape.pooled_failures(exp, tables)}
    whole = rows["all tables"]
    # The published baselines fail 18 of 2,000 runs (S.R. below 100 % in 12 of 20 cells).
    assert (whole["ours"], whole["ours_n"], whole["paper"], whole["paper_n"]) == (6, 2000, 18,
                                                                                  2000)
    assert whole["p"] == pytest.approx(fisher_exact([[6, 1994], [18, 1982]])[1])
    assert whole["p"] == pytest.approx(0.022, abs=0.001)
    # Fitted: dynamic-office (3 of ours, 8 of theirs) and dynamic-800 (beta; 1 of ours, 1).
    held = rows["tables not fitted"]
    assert exp.calibration.fitted_tables == ("dynamic-office", "dynamic-800")
    assert (held["ours"], held["ours_n"], held["paper"], held["paper_n"]) == (2, 1200, 9, 1200)
    md = shape.markdown(exp, tables, "figs", {f"{t.name}-ecdf.png" for t in exp.tables}, {})
    assert "| all tables | 6 of 2,000 | 18 of 2,000 |" in md
    for t in exp.tables:
        assert f"(figs/{t.name}-ecdf.png)" in md
    assert md.count("| dynamic-office | ") == 6  # one spread row per published planner
