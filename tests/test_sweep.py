"""Parameter sweeps: grid parsing, the per-slot-parameter batch, resume, the best value."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxplan import cli, compile_options, experiment, runtime, stats, sweep
from jaxplan.errors import ConfigError
from jaxplan.planners import get_planner
from jaxplan.sweep import report as sweep_report

VALUES = (8.0, 50.0)
TRIALS = 3


def test_parse_values_linspace_and_lists():
    v = sweep.parse_values("2:60:15")
    assert len(v) == 15 and v[0] == 2.0 and v[-1] == 60.0
    np.testing.assert_allclose(np.diff(v), (60 - 2) / 14)
    assert sweep.parse_values("10, 20,50") == (10.0, 20.0, 50.0)
    assert sweep.parse_values("5:5:1") == (5.0,)
    for bad in ("", "1:2", "1:2:0", "a,b", "1:x:3", "1:2:3:4", "nan,1"):
        with pytest.raises(ConfigError, match="--values"):
            sweep.parse_values(bad)


def test_unknown_parameter_names_the_available_ones():
    with pytest.raises(ConfigError, match="goal_bias.*multistage.*vicinity, restart_after"):
        sweep.stacked_params("multistage", "goal_bias", (0.1,), 2)
    assert "goal_bias" in sweep.param_names("drrt-adv")
    assert "checks_per_second" in sweep.param_names("multistage")


def test_stacked_params_are_value_major():
    p = sweep.stacked_params("multistage", "vicinity", (1.0, 2.0, 3.0), 2)
    np.testing.assert_array_equal(p.vicinity, [1, 1, 2, 2, 3, 3])
    default = experiment.get_planner("multistage").default_params()
    np.testing.assert_array_equal(p.restart_after, np.full(6, float(default.restart_after)))
    spec = sweep.SweepSpec("s", "multistage", "vicinity", (1.0, 2.0, 3.0), 2)
    assert spec.items() == [(0, 0), (0, 1), (1, 0), (1, 1), (2, 0), (2, 1)]


def _spec(small):
    return sweep.SweepSpec(small.scenario("dynamic").name, "multistage", "vicinity", VALUES,
                           TRIALS)


@pytest.fixture(scope="module")
def threaded(small, runner):
    """The sweep through one-trial programs (the session's shared runner)."""
    done = sweep.run_sweep(_spec(small), small.scenario("dynamic"), batch=1,
                           capacity=small.capacity, runner=runner)
    return sweep.records_by_value(_spec(small), done)


def test_a_sweep_value_gives_the_records_of_a_run_with_that_value(small, runner, threaded):
    sc = small.scenario("dynamic")
    for value, recs in zip(VALUES, threaded, strict=True):
        params = runner.planner.default_params()._replace(vicinity=np.float32(value))
        ref = experiment.run_trials(sc, "multistage", TRIALS, params=params,
                                    capacity=small.capacity, runner=runner, batch=1)
        assert recs == ref
    assert threaded[0] != threaded[1]  # the value matters (else the check above is empty)


def test_the_vmapped_grid_equals_the_threaded_one_and_resumes(small, threaded):
    """One vmapped program over (value, trial) slots, refilled as slots finish, gives the
    same records; a resumed sweep runs only the missing items."""
    spec, sc = _spec(small), small.scenario("dynamic")
    runner = runtime.Runner(experiment.get_planner("multistage"),
                               experiment.episode_config(sc), per_slot_params=True)
    done = sweep.run_sweep(spec, sc, batch=4, capacity=small.capacity, runner=runner)
    assert sweep.records_by_value(spec, done) == threaded
    partial = {i: done[i] for i in (0, 4)}
    seen = []
    again = sweep.run_sweep(spec, sc, batch=4, capacity=small.capacity, runner=runner,
                            done=dict(partial), progress=seen.append)
    assert sweep.records_by_value(spec, again) == threaded
    assert seen and seen[-1] == len(spec.items()) and min(seen) >= 2


def test_best_value_and_its_interval_on_synthetic_records():
    spec = sweep.SweepSpec("s", "p", "vicinity", (1.0, 2.0, 3.0, 4.0), 40)
    rng = np.random.default_rng(0)
    noise = rng.normal(0, 0.2, 40)  # shared by all values, as common random numbers are
    mean = {1.0: 12.0, 2.0: 9.0, 3.0: 9.05, 4.0: 11.0}
    recs = [[{"time_s": mean[v] + n + rng.normal(0, 0.3)} for n in noise] for v in spec.values]
    best = sweep.best_value(spec, recs)
    assert best["value"] in (2.0, 3.0)
    assert best["lo"] == 2.0 and best["hi"] == 3.0  # 2 and 3 are indistinguishable
    assert 1.0 not in best["near"] and 4.0 not in best["near"]
    clear = [[{"time_s": mean[v] + n} for n in noise] for v in spec.values]
    b = sweep.best_value(spec, clear)
    assert (b["value"], b["lo"], b["hi"]) == (2.0, 2.0, 2.0)


def test_sweep_count_intervals_stay_in_range():
    """Skewed counts (mostly 0, a few large) get intervals inside [min, max], never below 0,
    where a t interval of the same values goes negative."""
    spec = sweep.SweepSpec("s", "p", "vicinity", (1.0,), 12)
    counts = [0] * 10 + [5000, 9000]
    recs = [[{"success": True, "time_s": 5.0 + i, "collision_checks": c, "nn_lookups": c,
              "contacts": c, "restarts": 0} for i, c in enumerate(counts)]]
    row = sweep.summarize(spec, recs)[0]
    assert stats.mean_ci(counts)["lo"] < 0
    for k in ("collision_checks", "nn_lookups", "contacts"):
        assert 0 <= row[k]["lo"] <= row[k]["mean"] <= row[k]["hi"] <= max(counts), row[k]
    assert row["time_s"]["lo"] < row["time_s"]["mean"] < row["time_s"]["hi"]


def test_cli_sweep_table_file_plot_resume_and_refusal(small, runner, threaded, tmp_path,
                                                      capsys, monkeypatch):
    pytest.importorskip("matplotlib")
    real = runtime.Runner
    monkeypatch.setattr(experiment, "Runner", lambda p, c, **kw: runner if not kw else
                        real(p, c, **kw))
    monkeypatch.setattr(compile_options, "enable_cache", lambda: None)
    out = tmp_path / "s.json"
    spec = _spec(small)
    sweep_report.write(out, spec, {0: threaded[0][0]}, complete=False)  # an interrupted run
    argv = ["sweep", "--scenario", str(small.paths["dynamic"]), "--values", "8,50",
            "--trials", str(TRIALS), "--out", str(out)]
    assert cli.main(argv + ["--resume"]) == 0
    stdout = capsys.readouterr().out
    assert "resuming: 1 of 6" in stdout and "best vicinity" in stdout
    data = json.loads(out.read_text())
    assert data["complete"] and len(data["items"]) == 6
    assert [data["items"][str(i)] for i in range(6)] == threaded[0] + threaded[1]
    assert out.with_suffix(".png").stat().st_size > 1000
    assert data["best"]["value"] in VALUES
    # A different sweep is refused; bad input is one line with exit code 2.
    for extra, frag in ((["--values", "8,51", "--resume"], "different sweep"),
                        (["--param", "nope"], "not a parameter"),
                        (["--param", "restart_after"], "give the values"),
                        (["--values", "1:2"], "--values"),
                        (["--trials", "0"], "--trials")):
        rc = cli.main(["sweep", "--scenario", str(small.paths["dynamic"]), "--out", str(out),
                       "--trials", str(TRIALS), *extra])
        err = capsys.readouterr().err
        assert rc == 2 and frag in err and len(err.strip().splitlines()) == 1, err


def _fake(spec):
    return {i: runtime.trial_record(t, spec.seed, dict(
        success=True, time_s=1.0 + i, collision_checks=1, nn_lookups=1, contacts=0,
        path_length=1.0, restarts=0, waited_ticks=0, motion_checks=0, nn_scanned=3,
        validation_checks=0, cost_units=1.0, busy_ticks=0))
        for i, (_, t) in enumerate(spec.items())}


def test_resume_drops_corrupt_items_and_says_so(tmp_path):
    spec = sweep.SweepSpec("s", "multistage", "vicinity", VALUES, TRIALS)
    out, done = tmp_path / "s.json", _fake(spec)
    sweep_report.write(out, spec, done, complete=True)
    assert sweep_report.load_done(out, spec, log=pytest.fail) == done
    data = json.loads(out.read_text())
    data["items"]["2"] = "oops"  # an item replaced by a string
    data["items"]["3"]["time_s"] = 99.0  # an edited number
    out.write_text(json.dumps(data))
    logged = []
    got = sweep_report.load_done(out, spec, log=logged.append)
    assert sorted(got) == [0, 1, 4, 5] and len(logged) == 1
    assert "2 items are corrupt (first: item 2 is not a record (str)); they run again" in logged[0]
    out.write_text(out.read_text()[:100])  # a truncated file
    logged = []
    assert sweep_report.load_done(out, spec, log=logged.append) == {}
    assert len(logged) == 1 and "unreadable" in logged[0] and "run again" in logged[0]


def test_items_of_a_changed_scenario_run_again(tmp_path):
    """The sweep file and the journal keep the scenario's contents hash (issue 29, item 3):
    resumed with other contents, their items run again (said in one line each); without a
    hash (an older sweep) or with the same one, they are kept."""
    spec = sweep.SweepSpec("s", "multistage", "vicinity", VALUES, TRIALS)
    out, done = tmp_path / "s.json", _fake(spec)
    sweep_report.write(out, spec, {0: done[0]}, complete=False,
                       extra=dict(provenance=dict(scenario_sha256="aaa")))
    sweep_report.Journal(out, spec, {1: done[1]}, "aaa").close()
    assert sorted(sweep_report.load_done(out, spec, log=pytest.fail, contents="aaa")) == [0, 1]
    assert sorted(sweep_report.load_done(out, spec, log=pytest.fail)) == [0, 1]
    logged = []
    assert sweep_report.load_done(out, spec, log=logged.append, contents="bbb") == {}
    assert len(logged) == 2 and all("scenario's files changed" in m for m in logged)
    sweep_report.write(out, spec, {0: done[0]}, complete=False)  # no hash: kept
    sweep_report.Journal(out, spec, {1: done[1]}).close()
    assert sorted(sweep_report.load_done(out, spec, log=pytest.fail, contents="bbb")) == [0, 1]


def test_the_journal_keeps_every_finished_item_and_skips_a_torn_line(tmp_path):
    spec = sweep.SweepSpec("s", "multistage", "vicinity", VALUES, TRIALS)
    out, done = tmp_path / "s.json", _fake(spec)
    j = sweep_report.Journal(out, spec, {0: done[0]})
    j[1] = done[1]
    raw = {k: v for k, v in done[2].items() if k not in ("trial", "seed")}
    j[2] = raw  # raw results from the runner become records
    assert j[2] == done[2]
    j.close()
    path = sweep_report.journal_path(out)
    assert len(path.read_text().splitlines()) == 4  # header + 3 items, on disk
    path.write_bytes(path.read_bytes() + b'{"item": 3, "rec')  # killed mid-line
    logged = []
    assert sweep_report.load_done(out, spec, log=logged.append) == {i: done[i] for i in range(3)}
    assert logged == [f"{path}: 1 lines are incomplete or corrupt (first: line 5 was cut off); "
                      "those items run again"]
    other = sweep.SweepSpec("s", "multistage", "vicinity", (1.0,), TRIALS)
    with pytest.raises(ConfigError, match="different sweep"):
        sweep_report.load_done(out, other)


def test_calibration_enters_the_spec_fingerprint_and_the_runner(small, tmp_path):
    from jaxplan.reproduce.config import load_calibration

    plain = sweep.SweepSpec("s", "multistage", "vicinity", VALUES, TRIALS)
    # An uncalibrated spec hashes as before the calibration fields existed (old files resume).
    old = dict(scenario="s", planner="multistage", param="vicinity", values=VALUES,
               trials=TRIALS, seed=0)
    assert sweep_report.fingerprint(plain) == sweep_report.hashlib.sha256(
        json.dumps(old, sort_keys=True).encode()).hexdigest()[:16]
    cal = load_calibration("paper")
    spec = sweep.calibrated_spec(plain, "paper", cal)
    assert (spec.calibration, spec.robot_speed) == ("paper", cal.value("robot_speed"))
    assert spec.cost() == cal.cost()
    assert spec.checks_per_second == cal.value("checks_per_second")
    assert spec.check_price_per_box == cal.value("check_price_per_box")
    assert sweep_report.fingerprint(spec) != sweep_report.fingerprint(plain)
    # resume never mixes calibrated and uncalibrated items, from the file or the journal
    out = tmp_path / "s.json"
    sweep_report.write(out, plain, _fake(plain), complete=False)
    with pytest.raises(ConfigError, match="different sweep.*calibration"):
        sweep_report.load_done(out, spec)
    sweep_report.Journal(tmp_path / "c.json", spec, {0: _fake(spec)[0]}).close()
    with pytest.raises(ConfigError, match="different sweep"):
        sweep_report.load_done(tmp_path / "c.json", plain)
    assert sweep_report.load_done(tmp_path / "c.json", spec) == {0: _fake(spec)[0]}
    # a swept cost field wins over the calibration's
    p = sweep.stacked_params("multistage", "checks_per_second", (100.0, 200.0), 1, spec.cost())
    np.testing.assert_array_equal(p.checks_per_second, [100.0, 200.0])
    np.testing.assert_allclose(p.nn_weight, [cal.value("nn_weight")] * 2)

    class Recorder:  # the runner's inputs, no episode run
        per_slot_params, seen, prices = False, [], []

        def warm(self, wp, params, n):
            pass

        def run(self, wp, params, keys, rows, *, progress, batch, out):
            self.prices.append(float(wp.check_price_per_box))
            self.seen.append((float(wp.robot_speed), float(params.checks_per_second),
                              float(params.nn_weight), float(params.vicinity)))
            for i in rows:
                out[int(i)] = _fake(spec)[int(i)]

    rec = Recorder()
    sweep.run_sweep(spec, small.scenario("dynamic"), batch=1, workers=1, runner=rec)
    np.testing.assert_allclose([s[:3] for s in rec.seen],
                               [(cal.value("robot_speed"), cal.value("checks_per_second"),
                                 cal.value("nn_weight"))] * len(VALUES) * TRIALS,
                               rtol=1e-6)
    assert sorted({s[3] for s in rec.seen}) == list(VALUES)
    # The calibration's check price reaches the world (jaxplan.cost.check_price).
    np.testing.assert_allclose(rec.prices, cal.value("check_price_per_box"), rtol=1e-6)


@pytest.mark.parametrize("name, frag", [("nope", "unknown experiment"),
                                        ("configs/scenarios/office-dynamic.toml", "experiment")])
def test_cli_sweep_bad_calibration_is_one_line(tmp_path, capsys, name, frag):
    rc = cli.main(["sweep", "--calibration", name, "--values", "10", "--trials", "1",
                   "--out", str(tmp_path / "x.json")])
    err = capsys.readouterr().err
    assert rc == 2 and frag in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "x.json").exists()


def test_set_params_sets_traced_parameters_at_the_boundary():
    """``jaxplan run --set NAME=VALUE`` (CLI parity with a one-value sweep): the value lands in
    the planner's params with the parameter's dtype; the other fields keep their defaults."""
    from jaxplan.planners.params import set_params

    p = set_params("multistage", ["vicinity=30", "restart_after=2.5"])
    assert float(p.vicinity) == 30.0 and float(p.restart_after) == 2.5
    default = get_planner("multistage").default_params()
    # The same abstract value (dtype, weak type) as the default: the same compiled program.
    assert [jax.typeof(x) for x in p] == [jax.typeof(x) for x in default]
    q = set_params("rrt-epn", ["offspring=4"])
    assert int(q.offspring) == 4 and q.offspring.dtype == jnp.int32
    assert float(q.vicinity) == float(get_planner("rrt-epn").default_params().vicinity)
