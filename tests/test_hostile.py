"""Hostile but realistic input (issue 19): every case is one line on stderr, exit code 2, no
traceback, and nothing is run, compiled or written.

The CLI runs in-process (``cli.main(argv)``): every case fails before anything compiles.
Locks are held by a separate process (a real second writer).
"""

from __future__ import annotations

import os
import stat
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from jaxplan import cli, compile_options, limits
from tests.conftest import SCENARIO_DIR, set_field

OFFICE = (SCENARIO_DIR / "office-dynamic.toml").read_text()
MAP800 = (SCENARIO_DIR / "800-dynamic.toml").read_text()


@pytest.fixture(autouse=True)
def _no_compilation_cache(monkeypatch):
    def refuse():
        raise AssertionError("a hostile case got as far as setting up compilation")
    monkeypatch.setattr(compile_options, "enable_cache", refuse)


def _one_line_exit_2(capsys, argv, *fragments):
    rc = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in err and "Traceback" not in out
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert rc == 2, (rc, err)
    assert lines[0].startswith("jaxplan: error: "), err
    for f in fragments:
        assert f in lines[0], (f, lines[0])
    assert out == "", out
    return lines[0]


@pytest.fixture
def scenario_file(tmp_path):
    def write(text: str, name: str = "s.toml"):
        p = tmp_path / name
        p.write_text(text)
        return p
    return write


@pytest.fixture
def holder(tmp_path):
    """``holder(lock_file, shared=False)``: another process holding a flock on the file."""
    procs = []

    def hold(path, shared=False):
        code = textwrap.dedent(f"""
            import fcntl, sys, time
            f = open({str(path)!r}, "a")
            fcntl.flock(f, fcntl.{'LOCK_SH' if shared else 'LOCK_EX'})
            print("locked", flush=True)
            time.sleep(120)
        """)
        p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
        procs.append(p)
        assert p.stdout.readline().strip() == "locked"
        return p

    yield hold
    for p in procs:
        p.kill()
        p.wait()


# --------------------------------------------------------------------------- outputs


def test_run_out_device_is_refused_and_the_device_kept(capsys):
    _one_line_exit_2(capsys, ["run", "--trials", "2", "--out", "/dev/full"],
                     "/dev/full", "not a regular file")
    assert stat.S_ISCHR(os.stat("/dev/full").st_mode)


def test_run_out_existing_folder(capsys, tmp_path):
    _one_line_exit_2(capsys, ["run", "--trials", "2", "--out", tmp_path], "is a folder")
    assert list(tmp_path.iterdir()) == []  # no stray temporary file


def test_run_out_below_a_file(capsys, tmp_path):
    f = tmp_path / "f"
    f.write_text("x")
    _one_line_exit_2(capsys, ["run", "--trials", "2", "--out", f / "a.json"],
                     str(f / "a.json"), "not a folder")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f"]


def test_run_out_empty_path(capsys):
    _one_line_exit_2(capsys, ["run", "--trials", "2", "--out", ""], "expected a file path")


def test_run_out_in_a_read_only_folder(capsys, tmp_path):
    if os.geteuid() == 0:
        pytest.skip("root writes anywhere")
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    _one_line_exit_2(capsys, ["run", "--trials", "2", "--out", ro / "a.json"], "not writable")


def test_reproduce_out_existing_file(capsys, tmp_path):
    f = tmp_path / "f"
    f.write_text("x")
    _one_line_exit_2(capsys, ["reproduce", "--trials", "2", "--out", f], "is not a folder")
    assert f.read_text() == "x"


def test_reproduce_docs_is_a_file(capsys, tmp_path):
    f = tmp_path / "f"
    f.write_text("x")
    _one_line_exit_2(capsys, ["reproduce", "--out", tmp_path / "r", "--docs", f],
                     "is not a folder")


def test_sweep_out_is_a_folder(capsys, tmp_path):
    _one_line_exit_2(capsys, ["sweep", "--trials", "2", "--out", tmp_path], "is a folder")


def test_sweep_plot_is_a_device(capsys, tmp_path):
    _one_line_exit_2(capsys, ["sweep", "--trials", "2", "--out", tmp_path / "s.json",
                              "--plot", "/dev/null"], "not a regular file")


def test_render_out_is_a_folder(capsys, tmp_path):
    _one_line_exit_2(capsys, ["render", "-o", tmp_path], "is a folder")


def test_animate_out_is_a_device(capsys):
    _one_line_exit_2(capsys, ["animate", "-o", "/dev/null"], "not a regular file")


def test_tune_vicinity_out_is_a_folder(capsys, tmp_path):
    _one_line_exit_2(capsys, ["tune-vicinity", "--out", tmp_path], "is a folder")


def test_second_run_on_a_locked_out_is_refused(capsys, tmp_path, holder):
    out = tmp_path / "r.json"
    holder(tmp_path / "r.json.lock")
    _one_line_exit_2(capsys, ["run", "--trials", "2", "--out", out], "another jaxplan process")
    assert not out.exists()


def test_second_sweep_on_a_locked_out_is_refused(capsys, tmp_path, holder):
    out = tmp_path / "s.json"
    holder(tmp_path / "s.json.lock")
    _one_line_exit_2(capsys, ["sweep", "--trials", "2", "--values", "10,20", "--out", out],
                     "another jaxplan process")


def test_second_reproduce_on_a_locked_folder_is_refused(capsys, tmp_path, holder):
    out = tmp_path / "r"
    out.mkdir()
    holder(out / ".jaxplan.lock", shared=True)  # a shard is running
    _one_line_exit_2(capsys, ["reproduce", "--trials", "2", "--out", out],
                     "another jaxplan process")
    assert sorted(p.name for p in out.iterdir()) == [".jaxplan.lock"]


def test_the_same_shard_twice_is_refused(capsys, tmp_path, holder):
    out = tmp_path / "r"
    out.mkdir()
    holder(out / ".jaxplan-shard-1-of-3.lock")
    _one_line_exit_2(capsys, ["reproduce", "--trials", "2", "--out", out, "--shard", "1/3"],
                     "shard 1/3")


# --------------------------------------------------------------------------- numbers


@pytest.mark.parametrize(("argv", "fragment"), [
    (["run", "--seed", "9223372036854775808"], "--seed"),
    (["run", "--seed", "-1"], "--seed: must be >= 0, got -1"),
    (["run", "--seed", str(2**32)], "--seed: must be <= 4294967295, got 4294967296"),
    (["run", "--checks-per-second", "nan"], "--checks-per-second: must be finite"),
    (["run", "--checks-per-second", "inf"], "--checks-per-second: must be finite"),
    (["run", "--checks-per-second", "-5"], "--checks-per-second: must be > 0"),
    (["run", "--checks-per-second", "1e9"], "--checks-per-second: must be <= 100000"),
    (["run", "--trials", "10000000"], "--trials: must be <= 100000, got 10000000"),
    (["run", "--trials", "0"], "--trials: must be > 0, got 0"),
    (["run", "--trials", "abc"], "invalid int value"),
    (["run", "--batch", "0"], "--batch"),
    (["run", "--batch", "1000000"], "--batch"),
    (["run", "--workers", "100000"], "--workers"),
    (["run", "--planner", "rrt-star"], "unknown planner"),
    (["run", "--set", "vicinty=30"], "--set: expected NAME=VALUE with NAME one of vicinity"),
    (["run", "--set", "vicinity"], "--set: expected NAME=VALUE"),
    (["run", "--set", "vicinity=-1"], "--set: vicinity must be > 0, got -1"),
    (["run", "--set", "vicinity=abc"], "--set: vicinity: expected a number, got 'abc'"),
    (["run", "--planner", "rrt-epn", "--set", "offspring=2.5"],
     "--set: offspring must be an integer"),
    (["render", "--steps", "1000000000"], "--steps"),
    (["render", "--steps", "-1"], "--steps"),
    (["render", "--trial", "-1"], "--trial"),
    (["render", "--seed", str(2**40)], "--seed"),
    (["animate", "--fps", "0"], "--fps"),
    (["animate", "--trial", str(2**32)], "--trial"),
    (["reproduce", "--trials", "0"], "--trials"),
    (["reproduce", "--trials", "10000000"], "--trials"),
    (["reproduce", "--shard", "1/100000"], "--shard"),
    (["reproduce", "--shard", "3/3"], "--shard"),
    (["reproduce", "--shard", "a/b"], "--shard"),
    (["reproduce", "--coordinator", "127.0.0.1:1"], "--coordinator: only goes with --distributed"),
    (["reproduce", "--process-id", "0"], "--process-id: only goes with --distributed"),
    (["reproduce", "--distributed", "--shard", "0/2"], "--shard: give --shard or --distributed"),
    (["reproduce", "--distributed", "--num-processes", "0"], "--num-processes: must be > 0"),
    (["reproduce", "--distributed", "--num-processes", "2", "--process-id", "2"],
     "--process-id: must be <= 1, got 2"),
    (["reproduce", "--distributed", "--process-id", "-1"], "--process-id: must be >= 0"),
    (["tune-vicinity", "--seed", "-1"], "--seed"),
    (["tune-vicinity", "--lr", "nan"], "--lr"),
    (["sweep", "--values", ""], "--values: '': empty"),
    (["sweep", "--values", "10,,30"], "item 2 is empty"),
    (["sweep", "--values", "10,20,"], "item 3 is empty"),
    (["sweep", "--values", "1:60:100000000"], "num must be <= 1000"),
    (["sweep", "--values", "1:inf:3"], "finite"),
    (["sweep", "--values", "nan,10"], "finite"),
    (["sweep", "--values=-5,10"], "vicinity must be > 0, got -5"),
    (["sweep", "--values", "0"], "vicinity must be > 0"),
    (["sweep", "--param", "restart_after", "--values=-1,2"], "restart_after must be >= 0"),
    (["sweep", "--planner", "drrt-adv", "--param", "goal_bias", "--values", "0.5,1.5"],
     "goal_bias must be <= 1"),
    (["sweep", "--planner", "mprrt-adv", "--param", "forest_bias", "--values=-0.1"],
     "forest_bias must be >= 0"),
    (["sweep", "--param", "checks_per_second", "--values", "0,100"],
     "checks_per_second must be > 0"),
    (["sweep", "--param", "checks_per_second", "--values", "1e12"],
     "checks_per_second must be <= 100000"),
    (["sweep", "--trials", "100000", "--values", "1:60:100"], "limit is 200000"),
    (["sweep", "--seed", str(2**32)], "--seed"),
    (["sweep", "--values", "-5,10"], "expected one argument"),  # argparse: write --values=-5
])
def test_numeric_flags(capsys, tmp_path, argv, fragment):
    if argv[0] in ("run", "sweep", "animate", "tune-vicinity", "render"):
        argv = argv + (["-o" if argv[0] in ("render", "animate") else "--out",
                        tmp_path / ("x.gif" if argv[0] == "animate" else "x.json")])
    elif argv[0] == "reproduce":
        argv = argv + ["--out", tmp_path / "r"]
    _one_line_exit_2(capsys, argv, fragment)
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- scenarios


@pytest.mark.parametrize(("text", "fragment"), [
    (set_field(set_field(OFFICE, "clock", "dt", "5.0"), "clock", "cutoff", "1.0"),
     "clock.dt: must be <= cutoff (1 s), got 5"),
    (set_field(MAP800, "movers", "size", "2000.0"), "movers.size: a mover of size 2000"),
    (set_field(OFFICE, "movers", "size", "590.0"), "fit on only"),
    (set_field(OFFICE, "movers", "speed_max", "1e9"), "movers.speed_max: must be <= 10"),
    (set_field(OFFICE, "movers", "speed_min", "20.0"), "movers.speed_min: must be <= 10"),
    (set_field(OFFICE, "robot", "speed", "1e9"), "robot.speed: must be <= 100000"),
    (set_field(OFFICE, "movers", "count", "10001"), "movers.count: must be <= 10000"),
    (set_field(OFFICE, "clock", "cutoff", "1e9"), "too many"),
])
def test_scenario_cross_field_rules(capsys, tmp_path, scenario_file, text, fragment):
    p = scenario_file(text)
    _one_line_exit_2(capsys, ["run", "--scenario", p, "--trials", "2"], str(p), fragment)


def test_render_steps_times_movers_is_bounded(capsys, tmp_path, scenario_file):
    p = scenario_file(set_field(OFFICE, "movers", "count", "1000"))
    _one_line_exit_2(capsys, ["render", "--scenario", p, "--steps", "100000", "-o",
                              tmp_path / "x.png"], "--steps", "limit is 10000000")


def test_the_largest_mover_count_is_accepted():
    from jaxplan.scenario import parse_scenario

    text = set_field(OFFICE, "movers", "count", str(limits.MAX_MOVERS))
    import tomllib

    sc = parse_scenario(tomllib.loads(text), "office-max.toml", SCENARIO_DIR)
    assert sc.movers.count == limits.MAX_MOVERS


def _bitmap_scenario(tmp_path, pgm: bytes) -> str:
    (tmp_path / "noise.pgm").write_bytes(pgm)
    (tmp_path / "noise-map.toml").write_text(textwrap.dedent("""\
        [map]
        name = "noise"
        width = 4000.0
        height = 4000.0
        start = [1.0, 1.0]
        goal = [3999.0, 3999.0]

        [[bitmap]]
        file = "noise.pgm"
        origin = [0.0, 0.0]
        resolution = 1.0
        """))
    p = tmp_path / "noise.toml"
    p.write_text('[scenario]\nname = "noise"\nmap = "noise-map.toml"\n')
    return str(p)


def test_a_4000_pixel_noise_bitmap_is_refused_quickly(capsys, tmp_path):
    rng = np.random.default_rng(0)
    pixels = (rng.random((4000, 4000)) < 0.5).astype(np.uint8) * 255
    p = _bitmap_scenario(tmp_path, b"P5\n4000 4000\n255\n" + pixels.tobytes())
    _one_line_exit_2(capsys, ["info", "--scenario", p], "bitmap[0]", "runs of occupied pixels",
                     f"more than {limits.MAX_BITMAP_RUNS}")


def test_a_bitmap_over_the_pixel_limit_is_refused_from_its_header(capsys, tmp_path):
    p = _bitmap_scenario(tmp_path, b"P5\n5000 5000\n255\n")
    _one_line_exit_2(capsys, ["info", "--scenario", p], "noise.pgm", "pixels (limit)")


def test_experiment_seed_out_of_range(capsys, tmp_path):
    p = tmp_path / "e.toml"
    p.write_text(textwrap.dedent(f"""\
        [experiment]
        trials = 2
        seed = {2**32}
        planners = ["multistage"]

        [[table]]
        name = "t"
        scenario = "office-dynamic"
        environment = "dynamic"
        """))
    _one_line_exit_2(capsys, ["reproduce", "--experiment", p, "--out", tmp_path / "r"],
                     "experiment.seed")
