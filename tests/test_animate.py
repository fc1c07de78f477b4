"""``jaxplan.animate``: the recorded trial is the one ``run`` records, and the GIF shows it
(one frame per drawn tick, the robot where the recording puts it, the same pixels as a full
redraw of each tick), on the small ``dynamic`` scenario of ``conftest.py``."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from jaxplan import animate, render

TRIAL = 1


@pytest.fixture(scope="module")
def dynamic(small):
    """``(scenario, frames)``: trial ``TRIAL`` of the small dynamic scenario, recorded."""
    sc = small.scenario("dynamic")
    return sc, animate.record(sc, "multistage", seed=0, trial=TRIAL)


def test_the_recording_is_the_trial_run_records(small, runner, dynamic):
    sc, frames = dynamic
    rec = small.records(runner, "dynamic")[TRIAL]
    n = len(frames["time"])
    assert n > 2 and rec["trial"] == TRIAL
    # frame 0 is the start, frame t the state after tick t; only the last one is done
    np.testing.assert_array_equal(frames["done"], np.arange(n) == n - 1)
    np.testing.assert_array_equal(frames["robot"][0], sc.start)
    assert float(frames["time"][-1]) == rec["time_s"]
    assert float(frames["travelled"][-1]) == rec["path_length"]
    steps = np.linalg.norm(np.diff(frames["robot"], axis=0), axis=1)
    assert steps.max() > 0


def test_frame_indices_stride_and_keep_the_last():
    assert animate.frame_indices(5, 300) == [0, 1, 2, 3, 4]
    assert animate.frame_indices(10, 4) == [0, 3, 6, 9]
    assert animate.frame_indices(11, 4) == [0, 3, 6, 9, 10]
    for n, m in ((197, 60), (992, 300), (1, 5)):
        idx = animate.frame_indices(n, m)
        assert idx[0] == 0 and idx[-1] == n - 1 and len(idx) <= m + 1
        assert len(set(np.diff(idx[:-1]))) <= 1


def _pixel(scenario, xy) -> np.ndarray:
    """Row, column of world point ``xy`` in a picture of ``render.figure_for(scenario)``."""
    fig, ax = render.figure_for(scenario)
    render.SceneArtists(ax, scenario)
    fig.canvas.draw()
    x, y = ax.transData.transform(np.asarray(xy, float))
    h = fig.canvas.get_width_height()[1]
    render.require_matplotlib().close(fig)
    return np.array([h - y, x])


def test_the_gif_has_a_frame_per_drawn_tick_showing_the_robot_where_it_was(dynamic,
                                                                         tmp_path):
    sc, frames = dynamic
    gif = tmp_path / "a.gif"
    n = animate.write_gif(sc, frames, gif, fps=10, max_frames=12)
    idx = animate.frame_indices(len(frames["time"]), 12)
    assert n == len(idx)
    robot = np.array(render.ROBOT) * 255
    with Image.open(gif) as img:
        assert img.n_frames == n and img.info["duration"] == 100
        pictures = []
        for k in range(n):
            img.seek(k)
            pictures.append(np.asarray(img.convert("RGB")).astype(int))
    assert not np.array_equal(pictures[0], pictures[-1])
    for k in (0, n // 2, n - 1):
        green = np.argwhere(np.abs(pictures[k] - robot).max(-1) < 30)
        assert len(green) > 4, k
        want = _pixel(sc, frames["robot"][idx[k]])
        np.testing.assert_allclose(green.mean(0), want, atol=1.5)


def _full_draw(scenario, f, title) -> np.ndarray:
    """Tick ``f`` drawn the slow way: a new figure with every artist, one full draw."""
    fig, ax = render.figure_for(scenario)
    overlay = animate.Overlay(ax)
    overlay.update(f)
    k = int(f["path_len"])
    render.draw_scene(ax, scenario, robot=f["robot"], movers=f["movers"], sensed=f["sensed"],
                      path=f["path"][:k] if k else None,
                      title=f"{title} t = {float(f['time']):.2f} s")
    fig.canvas.draw()
    out = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    render.require_matplotlib().close(fig)
    return out


def test_drawing_over_the_saved_map_gives_the_pixels_of_a_full_draw(dynamic):
    """The fast path (map drawn once, artists updated, background restored) against a new
    figure per tick; with a population and a forest added, and a hidden obstacle sensed
    half-way (the saved background must be redrawn then)."""
    sc, frames = dynamic
    frames = dict(frames)
    n = len(frames["time"])
    half = n // 2
    sensed = frames["sensed"].copy()
    sensed[half:] = True
    frames["sensed"] = sensed
    pts = np.stack([frames["robot"], frames["robot"] + 40.0], axis=1)  # (T, 2, 2)
    frames["population"] = (pts[:, None].repeat(2, 1), np.full((n, 2), 2, np.int32))
    frames["forest"] = frames["trees"][:1]  # the start tree again, in the forest's colour
    ticks = [0, 1, half - 1, half, n - 1]
    fast = [np.asarray(p) for p in animate.draw_frames(sc, frames, ticks, "T")]
    # the hidden box (the last obstacle): translucent until tick `half`, solid from then on
    assert not dynamic[1]["sensed"][half - 1, -1]
    row, col = _pixel(sc, sc.hidden[0].reshape(2, 2).mean(0)).round().astype(int)
    hidden = np.array(render.HIDDEN) * 255
    assert np.abs(fast[2][row, col] - hidden).max() > 30
    assert np.abs(fast[3][row, col] - hidden).max() < 2
    for t, got in zip(ticks, fast, strict=True):
        want = _full_draw(sc, animate.frame_at(frames, t), "T")
        np.testing.assert_array_equal(got, want, err_msg=f"tick {t}")
