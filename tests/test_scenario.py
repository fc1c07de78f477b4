"""Scenario loading and validation (jaxplan.scenario) and the padded array form
(jaxplan.world.make_params / capacity_for)."""

from __future__ import annotations

import shutil

import jax.numpy as jnp
import numpy as np
import pytest

from jaxplan import configs, world
from jaxplan.errors import ConfigError
from jaxplan.scenario import load_scenario
from tests.conftest import (
    BASE_SCENARIO,
    MAP_DIR,
    SCENARIO_DIR,
    SHIPPED_SCENARIOS,
    hidden_box,
    set_field,
)

# --------------------------------------------------------------------------- shipped


def test_available_lists_the_five_shipped_scenarios():
    assert configs.available("scenarios") == sorted(SHIPPED_SCENARIOS)
    assert sorted(p.stem for p in SCENARIO_DIR.glob("*.toml")) == sorted(SHIPPED_SCENARIOS)


@pytest.mark.parametrize("name", SHIPPED_SCENARIOS)
def test_shipped_scenario_loads_and_summarises(name):
    s = load_scenario(name)
    assert s.name == name
    assert s.source == str(SCENARIO_DIR / f"{name}.toml")
    assert s.max_ticks == round(s.clock.cutoff / s.clock.dt)
    assert isinstance(s.max_ticks, int) and s.max_ticks > 0
    assert s.hidden.ndim == 2 and s.hidden.shape[1] == 4
    assert s.map.num_boxes > 0

    text = s.summary()
    lines = text.splitlines()
    assert lines[0].startswith(f"scenario {name}")
    assert f"map {s.map.name}:" in text
    assert f"{s.map.num_boxes} boxes" in text
    assert f"({s.max_ticks} ticks)" in text
    if s.movers.count:
        assert f"{s.movers.count} movers" in text
    else:
        assert "movers" not in text
    if len(s.hidden):
        assert f"{len(s.hidden)} hidden obstacles" in text
        assert f"sensing radius {s.sensing.radius:g}" in text
    else:
        assert "hidden" not in text
    if s.sensing.unknown:
        assert "unknown until sensed" in text
    if not (s.movers.count or len(s.hidden) or s.sensing.unknown):
        assert "environment: static" in text


def test_shipped_scenarios_have_the_documented_environments():
    by_name = {n: load_scenario(n) for n in SHIPPED_SCENARIOS}
    for n, s in by_name.items():
        assert s.map.name == n.split("-")[0]
        assert (s.movers.count > 0) == n.endswith("-dynamic")
        assert (len(s.hidden) > 0) == n.endswith("-partial")
        assert s.sensing.unknown == n.endswith("-unknown")


def test_name_and_path_load_the_same_scenario():
    a = load_scenario("office-partial")
    b = load_scenario(str(SCENARIO_DIR / "office-partial.toml"))
    np.testing.assert_array_equal(a.map.boxes, b.map.boxes)
    np.testing.assert_array_equal(a.hidden, b.hidden)
    assert (a.start, a.goal, a.robot, a.clock, a.movers, a.sensing) == (
        b.start, b.goal, b.robot, b.clock, b.movers, b.sensing)


def test_unmodified_copy_loads(base_text, write_scenario):
    """The edits below start from a text that itself loads (so each error is the edit's)."""
    s = load_scenario(str(write_scenario(base_text)))
    assert s.name == "office-dynamic" and s.movers.count == 30


def test_map_path_is_relative_to_the_scenario_file(base_text, tmp_path, write_scenario,
                                                   monkeypatch):
    (tmp_path / "maps").mkdir()
    shutil.copy(MAP_DIR / "office.toml", tmp_path / "maps" / "mine.toml")
    p = write_scenario(set_field(base_text, "scenario", "map", '"maps/mine.toml"'))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    s = load_scenario(str(p))
    assert s.map.source == str(tmp_path / "maps" / "mine.toml")
    np.testing.assert_array_equal(s.map.boxes, load_scenario("office-dynamic").map.boxes)

    # A bare file name ending in .toml is a path too, next to the scenario.
    shutil.copy(MAP_DIR / "office.toml", tmp_path / "office.toml")
    s2 = load_scenario(str(write_scenario(set_field(base_text, "scenario", "map",
                                                    '"office.toml"'), "v2.toml")))
    assert s2.map.source == str(tmp_path / "office.toml")


def test_start_and_goal_default_to_the_map_and_can_be_overridden(base_text, write_scenario):
    s = load_scenario(str(write_scenario(base_text)))
    assert (s.start, s.goal) == (s.map.start, s.map.goal)
    text = set_field(set_field(base_text, "scenario", "start", "[60.0, 540.0]"),
                     "scenario", "goal", "[560.0, 60.0]")
    s = load_scenario(str(write_scenario(text)))
    assert (s.start, s.goal) == ((60.0, 540.0), (560.0, 60.0))


def test_start_just_clear_of_an_inflated_wall_is_accepted(base_text, write_scenario):
    # Office wall [0, 475, 124, 476]; robot half-size 5: y = 481 touches, 482 is clear.
    s = load_scenario(str(write_scenario(set_field(base_text, "scenario", "start",
                                                   "[50.0, 482.0]"))))
    assert s.start == (50.0, 482.0)


# --------------------------------------------------------------------------- errors


def _expect(path, field, *fragments, file=None):
    """load_scenario(path) raises a one-line ConfigError naming file, field and problem."""
    with pytest.raises(ConfigError) as info:
        load_scenario(str(path))
    e = info.value
    msg = str(e)
    want_file = str(path) if file is None else str(file)
    assert e.file == want_file, msg
    assert msg.startswith(want_file + ": "), msg
    assert e.field == field, msg
    if field:
        assert f": {field}: " in msg, msg
    assert e.problem and e.problem in msg
    for frag in fragments:
        assert frag.lower() in e.problem.lower(), msg
    assert "\n" not in msg
    return e


def test_unknown_scenario_name():
    e = _expect("office-dynamc", "", "unknown scenario")
    for n in SHIPPED_SCENARIOS:
        assert n in e.problem  # lists the built-in names


def test_missing_scenario_file(tmp_path):
    _expect(tmp_path / "nope.toml", "", "no such scenario file")
    _expect("no/such/dir/file.toml", "", "no such scenario file")


def test_unknown_map_name(base_text, write_scenario):
    p = write_scenario(set_field(base_text, "scenario", "map", '"ofice"'))
    e = _expect(p, "scenario.map", "unknown map")
    assert "office" in e.problem and "800" in e.problem


def test_missing_map_file(base_text, write_scenario):
    p = write_scenario(set_field(base_text, "scenario", "map", '"maps/nope.toml"'))
    _expect(p, "scenario.map", "no such map file")


def test_error_inside_a_relative_map_file_names_the_map(base_text, tmp_path, write_scenario):
    bad = (MAP_DIR / "office.toml").read_text().replace("width = 800.0", "width = -800.0")
    (tmp_path / "bad-map.toml").write_text(bad)
    p = write_scenario(set_field(base_text, "scenario", "map", '"bad-map.toml"'))
    _expect(p, "map.width", "must be > 0", file=tmp_path / "bad-map.toml")


def test_error_inside_an_absolute_map_file_names_the_map(base_text, tmp_path, write_scenario):
    bad_map = tmp_path / "bad-map.toml"
    bad_map.write_text((MAP_DIR / "office.toml").read_text()
                       .replace("width = 800.0", "width = -800.0"))
    p = write_scenario(set_field(base_text, "scenario", "map", f'"{bad_map}"'))
    _expect(p, "map.width", "must be > 0", file=bad_map)


EDITS = [
    # (table, key, new TOML value or None to delete, field, problem fragment)
    ("scenario", "name", None, "scenario.name", "missing required field"),
    ("scenario", "map", None, "scenario.map", "missing required field"),
    ("movers", "count", None, "movers.count", "missing required field"),
    ("scenario", "name", "3", "scenario.name", "expected a string"),
    ("robot", "size", '"10"', "robot.size", "expected a number"),
    ("robot", "speed", "true", "robot.speed", "expected a number"),
    ("movers", "count", "30.0", "movers.count", "expected an integer"),
    ("movers", "count", '"30"', "movers.count", "expected an integer"),
    ("movers", "count", "-1", "movers.count", "must be >= 0"),
    ("movers", "model", '"teleport"', "movers.model", "must be one of"),
    ("scenario", "start", "[50.0]", "scenario.start", "list of 2"),
    ("scenario", "start", '[50.0, "x"]', "scenario.start[1]", "expected a number"),
    ("robot", "size", "-10.0", "robot.size", "must be > 0"),
    ("robot", "size", "0.0", "robot.size", "must be > 0"),
    ("robot", "speed", "0", "robot.speed", "must be > 0"),
    ("robot", "speed", "-150.0", "robot.speed", "must be > 0"),
    ("movers", "size", "0.0", "movers.size", "must be > 0"),
    ("movers", "size", "-2.0", "movers.size", "must be > 0"),
    ("movers", "speed_min", "-0.1", "movers.speed_min", "must be >= 0"),
    ("movers", "turn_interval", "0.0", "movers.turn_interval", "must be > 0"),
    ("clock", "dt", "0.0", "clock.dt", "must be > 0"),
    ("clock", "dt", "-0.05", "clock.dt", "must be > 0"),
    ("clock", "cutoff", "0.0", "clock.cutoff", "must be > 0"),
    ("sensing", "radius", "-1.0", "sensing.radius", "must be >= 0"),
    ("robot", "size", "nan", "robot.size", "finite"),
    ("robot", "speed", "inf", "robot.speed", "finite"),
    ("robot", "speed", "-inf", "robot.speed", "finite"),
    ("clock", "dt", "nan", "clock.dt", "finite"),
    ("clock", "cutoff", "inf", "clock.cutoff", "finite"),
    ("movers", "size", "inf", "movers.size", "finite"),
    ("movers", "speed_max", "nan", "movers.speed_max", "finite"),
    ("movers", "count", "nan", "movers.count", "expected an integer"),
    ("sensing", "radius", "nan", "sensing.radius", "finite"),
    ("scenario", "start", "[nan, 300.0]", "scenario.start[0]", "finite"),
    ("scenario", "goal", "[300.0, inf]", "scenario.goal[1]", "finite"),
    ("movers", "speed_max", "0.05", "movers.speed_max", "speed_min"),
    ("robot", "sped", "150.0", "robot.sped", "unknown key"),
    ("movers", "colour", '"red"', "movers.colour", "unknown key"),
    ("clock", "tick", "1", "clock.tick", "unknown key"),
    ("scenario", "nmae", '"x"', "scenario.nmae", "unknown key"),
    ("sensing", "radious", "60.0", "sensing.radious", "unknown key"),
    ("weather", "rain", "true", "weather", "unknown key"),
    ("scenario", "start", "[-10.0, 300.0]", "scenario.start", "outside the map"),
    ("scenario", "start", "[805.0, 300.0]", "scenario.start", "outside the map"),
    ("scenario", "start", "[3.0, 300.0]", "scenario.start", "outside the map"),  # margin
    ("scenario", "goal", "[400.0, 598.0]", "scenario.goal", "outside the map"),
    ("scenario", "goal", "[400.0, -1.0]", "scenario.goal", "outside the map"),
    # Office wall [0, 475, 124, 476]: 3 units above it the robot (half-size 5) overlaps it.
    ("scenario", "start", "[50.0, 479.0]", "scenario.start", "inside obstacle"),
    ("scenario", "start", "[50.0, 475.5]", "scenario.start", "inside obstacle"),
    ("scenario", "goal", "[50.0, 472.0]", "scenario.goal", "inside obstacle"),
    # Office wall [124, 350, 125, 475]: 4 units to its right.
    ("scenario", "goal", "[129.0, 400.0]", "scenario.goal", "inside obstacle"),
]


@pytest.mark.parametrize("table,key,value,field,problem", EDITS,
                         ids=[f"{f}={v}" for _, _, v, f, _ in EDITS])
def test_bad_field(base_text, write_scenario, table, key, value, field, problem):
    p = write_scenario(set_field(base_text, table, key, value))
    _expect(p, field, problem)


def test_start_inside_obstacle_grows_with_the_robot(base_text, write_scenario):
    """The inflation is the robot's half-size: at 8 units from a wall a 10-unit robot is
    fine, a 20-unit one is not."""
    text = set_field(base_text, "scenario", "start", "[50.0, 484.0]")
    assert load_scenario(str(write_scenario(text, "ok.toml"))).robot.size == 10.0
    _expect(write_scenario(set_field(text, "robot", "size", "20.0"), "big.toml"),
            "scenario.start", "inside obstacle")


def test_start_inside_hidden_obstacle(base_text, write_scenario):
    text = base_text + hidden_box((300.0, 300.0), (340.0, 340.0))
    assert len(load_scenario(str(write_scenario(text, "ok.toml"))).hidden) == 1
    for where in ("[320.0, 320.0]", "[343.0, 320.0]"):
        p = write_scenario(set_field(text, "scenario", "start", where), "bad.toml")
        _expect(p, "scenario.start", "inside obstacle")
    p = write_scenario(set_field(text, "scenario", "goal", "[320.0, 297.0]"), "bad.toml")
    _expect(p, "scenario.goal", "inside obstacle")


def test_unknown_top_level_table(base_text, write_scenario):
    _expect(write_scenario(base_text + "\n[planner]\nkind = \"rrt\"\n"), "planner",
            "unknown key")


def test_unknown_key_in_hidden_table(base_text, write_scenario):
    text = base_text + hidden_box((300.0, 300.0), (340.0, 340.0)) + "size = 3\n"
    _expect(write_scenario(text), "hidden[0].size", "unknown key")


@pytest.mark.parametrize("lo,hi,field", [
    ((300.0, 300.0), (300.0, 340.0), "hidden[0].max"),  # zero width
    ((300.0, 300.0), (340.0, 290.0), "hidden[0].max"),  # negative height
    ((300.0, 300.0), (299.0, 299.0), "hidden[0].max"),
])
def test_hidden_box_max_must_exceed_min(base_text, write_scenario, lo, hi, field):
    _expect(write_scenario(base_text + hidden_box(lo, hi)), field, "must exceed min")


def test_second_hidden_box_is_named_by_index(base_text, write_scenario):
    text = (base_text + hidden_box((300.0, 300.0), (340.0, 340.0))
            + hidden_box((400.0, 300.0), (390.0, 340.0)))
    _expect(write_scenario(text), "hidden[1].max", "must exceed min")


def test_hidden_box_outside_map(base_text, write_scenario):
    _expect(write_scenario(base_text + hidden_box((900.0, 100.0), (950.0, 150.0))),
            "hidden[0].min", "outside the map")


def test_hidden_min_must_be_two_finite_numbers(base_text, write_scenario):
    text = base_text + "\n[[hidden]]\nmin = [300.0, nan]\nmax = [340.0, 340.0]\n"
    _expect(write_scenario(text), "hidden[0].min[1]", "finite")
    text = base_text + "\n[[hidden]]\nmax = [340.0, 340.0]\n"
    _expect(write_scenario(text), "hidden[0].min", "missing required field")


@pytest.mark.parametrize("edit", [
    lambda t: t.replace('name = "office-dynamic"', 'name = "office-dynamic'),
    lambda t: t + "\n[robot\n",
    lambda t: t + "\nspeed = = 3\n",
    lambda t: t + "\n[robot]\nsize = 4.0\n",  # duplicate table
])
def test_invalid_toml(base_text, write_scenario, edit):
    p = write_scenario(edit(base_text))
    _expect(p, "", "invalid toml")


def test_non_utf8_scenario_file(tmp_path):
    p = tmp_path / "latin1.toml"
    p.write_bytes(BASE_SCENARIO.read_bytes().replace(b"map office", b"map \xe9office"))
    _expect(p, "", "utf-8")


def test_error_message_is_the_cli_format(base_text, write_scenario):
    p = write_scenario(set_field(base_text, "robot", "size", '"big"'))
    with pytest.raises(ConfigError) as info:
        load_scenario(str(p))
    assert str(info.value) == f"{p}: robot.size: expected a number, got string 'big'"


# --------------------------------------------------------------------------- make_params


def _check_same_values(a: world.WorldParams, b: world.WorldParams, skip=()):
    for name in world.WorldParams._fields:
        if name not in skip:
            np.testing.assert_array_equal(np.asarray(getattr(a, name)),
                                          np.asarray(getattr(b, name)), err_msg=name)


@pytest.mark.parametrize("name", ["office-dynamic", "office-partial", "office-unknown"])
def test_make_params_pads_and_masks(name):
    s = load_scenario(name)
    n_static, n_hidden = s.map.num_boxes, len(s.hidden)
    n = n_static + n_hidden
    exact = world.make_params(s)
    assert exact.boxes.shape == (n, 4) and exact.mover_mask.shape == (s.movers.count,)

    cap = world.Capacity(boxes=n + 7, movers=s.movers.count + 5)
    p = world.make_params(s, cap)
    assert p.boxes.shape == (cap.boxes, 4) and p.boxes.dtype == jnp.float32
    assert p.box_mask.shape == p.box_hidden.shape == (cap.boxes,)
    assert p.mover_mask.shape == (cap.movers,)
    mask, hidden = np.asarray(p.box_mask), np.asarray(p.box_hidden)
    np.testing.assert_array_equal(mask, np.arange(cap.boxes) < n)
    assert not hidden[~mask].any()  # padding is never "hidden"
    np.testing.assert_array_equal(np.asarray(p.boxes)[:n],
                                  np.concatenate([s.map.boxes, s.hidden]).astype(np.float32))
    want_hidden = np.zeros(n, bool)
    want_hidden[n_static:] = True
    if s.sensing.unknown:
        want_hidden[:] = True
    np.testing.assert_array_equal(hidden[:n], want_hidden)
    np.testing.assert_array_equal(np.asarray(p.mover_mask), np.arange(cap.movers)
                                  < s.movers.count)

    # The real rows and every scalar are those of the unpadded form.
    np.testing.assert_array_equal(np.asarray(p.boxes)[:n], np.asarray(exact.boxes))
    np.testing.assert_array_equal(hidden[:n], np.asarray(exact.box_hidden))
    _check_same_values(p, exact, skip=("boxes", "box_mask", "box_hidden", "mover_mask"))

    # Padding never shows up among the obstacles, even with every sensed flag set.
    state = world.WorldState(
        time=jnp.zeros(()), robot=p.start, mover_pos=jnp.zeros((cap.movers, 2)),
        mover_heading=jnp.zeros(cap.movers), mover_speed=jnp.zeros(cap.movers),
        sensed=jnp.ones(cap.boxes, bool))
    for fn in (world.known_obstacles, world.all_obstacles):
        _, m = fn(p, state)
        m = np.asarray(m)
        assert not m[n:cap.boxes].any()
        assert not m[cap.boxes + s.movers.count:cap.boxes + cap.movers].any()
        assert m[cap.boxes + cap.movers:].all()  # the map border


def test_make_params_scalars_follow_the_scenario(base_text, write_scenario):
    text = set_field(set_field(base_text, "robot", "speed", "200.0"), "movers", "speed_max",
                     "0.5")
    text = set_field(set_field(text, "movers", "size", "6.0"), "robot", "size", "8.0")
    s = load_scenario(str(write_scenario(text)))
    p = world.make_params(s)
    np.testing.assert_allclose(np.asarray(p.mover_speed_range), [0.1 * 200.0, 0.5 * 200.0])
    assert float(p.robot_half) == 4.0 and float(p.mover_half) == 3.0
    assert float(p.robot_speed) == 200.0 and float(p.dt) == np.float32(s.clock.dt)
    np.testing.assert_array_equal(np.asarray(p.bounds), [s.map.width, s.map.height])
    assert float(p.turn_rate) == 1.0 / s.movers.turn_interval
    assert float(p.heading_noise) == 0.0  # random-turns model: no diffusion
    b = load_scenario(str(write_scenario(set_field(text, "movers", "model", '"brownian"'),
                                         "b.toml")))
    pb = world.make_params(b)
    assert float(pb.turn_rate) == 0.0 and float(pb.heading_noise) == b.movers.heading_noise


def test_make_params_rejects_a_too_small_capacity():
    s = load_scenario("office-partial")
    n = s.map.num_boxes + len(s.hidden)
    with pytest.raises(ValueError, match="capacity"):
        world.make_params(s, world.Capacity(boxes=n - 1, movers=0))
    d = load_scenario("office-dynamic")
    with pytest.raises(ValueError, match="capacity"):
        world.make_params(d, world.Capacity(boxes=d.map.num_boxes, movers=d.movers.count - 1))


def test_capacity_for_fits_several_scenarios_and_is_tight():
    scen = [load_scenario(n) for n in SHIPPED_SCENARIOS]
    cap = world.capacity_for(*scen)
    shapes = set()
    for s in scen:
        p = world.make_params(s, cap)
        shapes.add(tuple((k, np.shape(v)) for k, v in zip(p._fields, p, strict=True)))
        assert int(np.asarray(p.box_mask).sum()) == s.map.num_boxes + len(s.hidden)
        assert int(np.asarray(p.mover_mask).sum()) == s.movers.count
    assert len(shapes) == 1  # one compiled program serves them all
    # Tight: one row fewer of either kind does not fit the largest scenario.
    big_boxes = max(scen, key=lambda s: s.map.num_boxes + len(s.hidden))
    big_movers = max(scen, key=lambda s: s.movers.count)
    with pytest.raises(ValueError):
        world.make_params(big_boxes, cap._replace(boxes=cap.boxes - 1))
    with pytest.raises(ValueError):
        world.make_params(big_movers, cap._replace(movers=cap.movers - 1))
    # And a subset needs no more than the whole set.
    sub = world.capacity_for(scen[2], scen[3])
    assert sub.boxes <= cap.boxes and sub.movers <= cap.movers
    assert sub == world.Capacity(
        boxes=max(s.map.num_boxes + len(s.hidden) for s in scen[2:4]),
        movers=max(s.movers.count for s in scen[2:4]))
