"""The ``jaxplan`` command line.

Every input error (unknown scenario, bad field, unreadable file) is reported as one line on
stderr, ``file: field: problem``, with exit code 2 and no traceback.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from jaxplan.errors import ConfigError

DEFAULT_SCENARIO = "office-dynamic"


def _scenario_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenario", default=DEFAULT_SCENARIO,
                   help="built-in scenario name or path to a scenario TOML "
                        f"(default: {DEFAULT_SCENARIO})")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="jaxplan", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    r = sub.add_parser("render", help="draw a scenario (map, start, goal, robot, obstacles)")
    _scenario_arg(r)
    r.add_argument("-o", "--out", type=Path, default=None,
                   help="output PNG (default: <scenario>.png)")
    r.add_argument("--steps", type=int, default=0,
                   help="simulate N ticks and draw the movers' traces (default 0)")
    r.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    r.add_argument("--trial", type=int, default=0, help="trial index within the seed")

    i = sub.add_parser("info", help="list the built-in maps and scenarios with box counts")
    i.add_argument("--scenario", default=None, help="only this scenario")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.command == "render":
            return _render(args)
        if args.command == "info":
            return _info(args)
    except ConfigError as e:
        print(f"jaxplan: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("jaxplan: interrupted", file=sys.stderr)
        return 130
    return 0


def _render(args) -> int:
    from jaxplan.scenario import load_scenario

    if args.steps < 0:
        raise ConfigError("--steps", "", f"must be >= 0, got {args.steps}")
    scenario = load_scenario(args.scenario)
    from jaxplan import render  # import matplotlib only once the input is valid

    render.require_matplotlib()
    print(scenario.summary())
    from jaxplan.simulate import simulate_world

    frames = simulate_world(scenario, seed=args.seed, trial=args.trial, steps=args.steps)
    out = args.out or Path(f"{scenario.name}.png")
    fig, ax = render.figure_for(scenario)
    title = f"{scenario.name}" + (f" after {args.steps} ticks "
                                  f"({args.steps * scenario.clock.dt:g} s)" if args.steps else "")
    render.draw_scene(ax, scenario, robot=frames.robot[-1], movers=frames.mover_pos[-1],
                      sensed=frames.sensed[-1],
                      traces=frames.mover_pos if args.steps else None, title=title)
    fig.savefig(out)
    print(f"wrote {out}")
    return 0


def _info(args) -> int:
    from jaxplan import configs
    from jaxplan.scenario import load_scenario

    names = [args.scenario] if args.scenario else configs.available("scenarios")
    for n in names:
        print(load_scenario(n).summary())
    return 0


if __name__ == "__main__":
    sys.exit(main())
