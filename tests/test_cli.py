"""The command line (jaxplan.cli): render and info, and one-line errors with exit code 2."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from jaxplan import cli
from jaxplan.scenario import load_scenario
from tests.conftest import ROOT, SHIPPED_SCENARIOS, set_field


def _run(capsys, *argv):
    rc = cli.main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def _assert_one_line_error(rc, out, err, *fragments):
    assert rc == 2
    assert "Traceback" not in err and "Traceback" not in out
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("jaxplan: error: ")
    for frag in fragments:
        assert frag in lines[0]
    assert out == ""  # nothing (e.g. a summary) before the error


def _png(path):
    with Image.open(path) as img:
        assert img.format == "PNG"
        img.load()
        return np.asarray(img.convert("RGB"))


@pytest.fixture(scope="module")
def office():
    return load_scenario("office-dynamic")


def test_render_writes_a_png_and_prints_the_summary(capsys, tmp_path, office):
    out_png = tmp_path / "tmp.png"
    rc, out, err = _run(capsys, "render", "--scenario", "office-dynamic", "-o", str(out_png))
    assert rc == 0, err
    assert office.summary() in out
    assert f"wrote {out_png}" in out
    img = _png(out_png)
    h, w, _ = img.shape
    assert w >= 200 and h >= 150
    assert abs(w / h - office.map.width / office.map.height) < 0.05
    # Not a blank canvas: background, black walls and green robot are all there.
    colours = {tuple(c) for c in img.reshape(-1, 3)[:: max(1, img.size // 300000)]}
    assert len(colours) > 3
    assert (img.reshape(-1, 3) == 0).all(-1).any()  # walls
    green = (img[..., 1] > 150) & (img[..., 0] < 60) & (img[..., 2] < 60)
    assert green.any()  # the robot


def test_render_with_steps_draws_a_later_frame(capsys, tmp_path):
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    assert _run(capsys, "render", "--scenario", "office-dynamic", "-o", str(a))[0] == 0
    rc, out, err = _run(capsys, "render", "--scenario", "office-dynamic", "--steps", "5",
                        "-o", str(b))
    assert rc == 0, err
    assert f"wrote {b}" in out
    ia, ib = _png(a), _png(b)
    assert ia.shape == ib.shape
    assert not np.array_equal(ia, ib)  # movers moved (and traces/title were drawn)
    # Same seed and steps, same picture; another seed, another one.
    c = tmp_path / "c.png"
    assert _run(capsys, "render", "--steps", "5", "-o", str(c))[0] == 0  # default scenario
    np.testing.assert_array_equal(_png(c), ib)
    d = tmp_path / "d.png"
    assert _run(capsys, "render", "--steps", "5", "--seed", "1", "-o", str(d))[0] == 0
    assert not np.array_equal(_png(d), ib)


def test_render_a_scenario_file(capsys, tmp_path, base_text, write_scenario):
    p = write_scenario(set_field(base_text, "scenario", "name", '"my-variant"'))
    out_png = tmp_path / "v.png"
    rc, out, err = _run(capsys, "render", "--scenario", str(p), "-o", str(out_png))
    assert rc == 0, err
    assert out.startswith("scenario my-variant")
    _png(out_png)


def test_unknown_scenario_is_one_line_exit_2(capsys, tmp_path):
    out_png = tmp_path / "x.png"
    rc, out, err = _run(capsys, "render", "--scenario", "no-such-scenario", "-o", str(out_png))
    _assert_one_line_error(rc, out, err, "no-such-scenario", "unknown scenario")
    assert not out_png.exists()


def test_bad_field_in_scenario_file_is_one_line_exit_2(capsys, tmp_path, base_text,
                                                       write_scenario):
    p = write_scenario(set_field(base_text, "robot", "size", '"big"'))
    out_png = tmp_path / "x.png"
    rc, out, err = _run(capsys, "render", "--scenario", str(p), "-o", str(out_png))
    _assert_one_line_error(rc, out, err, str(p), "robot.size", "expected a number")
    assert not out_png.exists()


def test_bad_scenario_file_in_info_is_one_line_exit_2(capsys, base_text, write_scenario):
    p = write_scenario(set_field(base_text, "movers", "speed_max", "nan"))
    rc, out, err = _run(capsys, "info", "--scenario", str(p))
    _assert_one_line_error(rc, out, err, str(p), "movers.speed_max", "finite")


def test_negative_steps_is_one_line_exit_2(capsys, tmp_path):
    out_png = tmp_path / "x.png"
    rc, out, err = _run(capsys, "render", "--steps", "-1", "-o", str(out_png))
    _assert_one_line_error(rc, out, err, "--steps", "-1")
    assert not out_png.exists()


def test_missing_output_folders_are_created(capsys, tmp_path):
    target = tmp_path / "no" / "such" / "x.png"
    rc, out, err = _run(capsys, "render", "-o", str(target))
    assert rc == 0 and target.is_file()


def test_unwritable_output_is_one_line_exit_2(capsys, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    rc, out, err = _run(capsys, "render", "-o", str(blocker / "x.png"))
    assert rc == 2 and len(err.splitlines()) == 1 and "Traceback" not in err
    assert str(blocker / "x.png") in err


def test_info_lists_all_scenarios(capsys):
    rc, out, err = _run(capsys, "info")
    assert rc == 0 and err == ""
    heads = [ln for ln in out.splitlines() if ln.startswith("scenario ")]
    assert [h.split()[1].rstrip(":") for h in heads] == sorted(SHIPPED_SCENARIOS)
    for name in SHIPPED_SCENARIOS:
        assert load_scenario(name).summary() in out
    from jaxplan.planners import PLANNERS

    assert out.splitlines()[-1] == "planners: " + ", ".join(PLANNERS)
    assert {"multistage", "rrt-epn", "drrt-adv", "mprrt-noadv", "multistage-grad"} <= set(PLANNERS)


def test_info_one_scenario(capsys):
    rc, out, _ = _run(capsys, "info", "--scenario", "office-partial")
    assert rc == 0
    assert out.strip() == load_scenario("office-partial").summary()


def test_module_entry_point_error_is_one_line(tmp_path):
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    env.pop("JAXPLAN_CONFIG_DIR", None)
    proc = subprocess.run(
        [sys.executable, "-m", "jaxplan", "render", "--scenario", "office-dynamc",
         "-o", str(tmp_path / "x.png")],
        capture_output=True, text=True, cwd=ROOT, env=env, timeout=120)
    assert proc.returncode == 2
    assert proc.stdout == ""
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("jaxplan: error: office-dynamc: unknown scenario")
    assert "Traceback" not in proc.stderr


def test_plain_progress_ends_with_the_final_count(capsys):
    """Off a terminal, progress lines come at most every PLAIN_INTERVAL_S; the final state is
    printed when the work ends, even inside the interval (issue 29, item 7)."""
    from jaxplan import report

    with report.progress_bar(5, "job") as advance:
        for done in range(1, 6):
            advance(done, 0.5 * done)
    lines = capsys.readouterr().err.splitlines()
    assert lines[0].startswith("job: 0/5 trials")
    assert lines[-1].startswith("job: 5/5 trials · simulated 2.5 s")
    assert len(lines) == 2  # the start and the end; the rest fell inside the interval
