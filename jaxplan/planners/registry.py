"""Planners by name: the built-ins, those registered at run time, and plug-ins.

A planner from another package is a *factory*, a callable taking no arguments and returning
a :class:`jaxplan.planners.base.Planner`. It becomes a name that ``jaxplan run --planner``,
an experiment file for ``reproduce`` and ``sweep`` accept in two ways:

* at run time, ``jaxplan.register_planner("straight", make_straight)`` (a Python session, a
  script, a test);
* installed, as an entry point of the group ``jaxplan.planners`` in the package's
  ``pyproject.toml``::

      [project.entry-points."jaxplan.planners"]
      straight = "my_package.straight:make_straight"

  The entry point is loaded the first time its name is asked for, so a broken plug-in only
  fails the runs that use it (one line naming the plug-in and its error).

Every planner, built in or not, runs under the same episode, cost model and records
(:mod:`jaxplan.episode`, :mod:`jaxplan.cost`): a plug-in charges its work through the
:class:`jaxplan.validity.View` it is given, as the built-ins do.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from importlib import metadata

from jaxplan.errors import ConfigError
from jaxplan.planners.base import Planner

ENTRY_POINT_GROUP = "jaxplan.planners"
NAME = re.compile(r"[a-z0-9][a-z0-9_.+-]{0,63}")
"""A planner name: lower case letters, digits and ``_ . + -``, at most 64 characters (it
becomes part of file names: reproduction cells, sweep journals)."""

Factory = Callable[[], Planner]
_registered: dict[str, Factory] = {}


def _builtins() -> dict[str, Factory]:
    from jaxplan.planners.drrt import make_drrt
    from jaxplan.planners.mprrt import make_mprrt
    from jaxplan.planners.multistage import MultiStageConfig, make_multistage
    from jaxplan.planners.rrt_epn import EPNConfig, make_rrt_epn
    from jaxplan.planners.rrtx import make_rrtx

    return {
        "multistage": lambda: make_multistage(MultiStageConfig()),
        "rrt-epn": lambda: make_rrt_epn(EPNConfig()),
        "drrt-noadv": lambda: make_drrt(advance=False),
        "drrt-adv": lambda: make_drrt(advance=True),
        "mprrt-noadv": lambda: make_mprrt(advance=False),
        "mprrt-adv": lambda: make_mprrt(advance=True),
        # the gradient navigator as the local search's third operator
        "multistage-grad": lambda: make_multistage(MultiStageConfig(navigator="grad"),
                                                   "multistage-grad"),
        # Otte & Frazzoli's RRTX (IJRR 2016): not one of the paper's planners
        "rrtx": make_rrtx,
    }


BUILTIN = ("multistage", "rrt-epn", "drrt-noadv", "drrt-adv", "mprrt-noadv", "mprrt-adv",
           "multistage-grad", "rrtx")


def _entry_points() -> dict[str, metadata.EntryPoint]:
    return {ep.name: ep for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)}


def register_planner(name: str, factory: Factory, *, replace: bool = False) -> None:
    """Make ``factory`` (no arguments -> :class:`Planner`) the planner called ``name``.

    A built-in name is refused; a name already registered (or a plug-in's) only with
    ``replace=True``. The factory is called when a run asks for the name."""
    if not isinstance(name, str) or not NAME.fullmatch(name):
        raise ConfigError("register_planner", "name",
                          f"{name!r} is not a planner name (lower case letters, digits and "
                          "'_.+-', starting with a letter or digit, at most 64 characters)")
    if not callable(factory):
        raise ConfigError("register_planner", name,
                          f"the factory must be callable, got {type(factory).__name__}")
    if name in BUILTIN:
        raise ConfigError("register_planner", name, "is a built-in planner's name")
    if not replace and (name in _registered or name in _entry_points()):
        raise ConfigError("register_planner", name,
                          "is already registered (pass replace=True to replace it)")
    _registered[name] = factory


def unregister_planner(name: str) -> None:
    """Forget a planner registered with :func:`register_planner` (no error if absent)."""
    _registered.pop(name, None)


def planner_names() -> tuple[str, ...]:
    """Every name a run accepts: the built-ins, then registered and installed plug-ins."""
    extra = sorted((set(_registered) | set(_entry_points())) - set(BUILTIN))
    return BUILTIN + tuple(extra)


def is_planner(name: str) -> bool:
    return name in BUILTIN or name in _registered or name in _entry_points()


def unknown(name: str) -> str:
    """The problem text for a name that is not a planner."""
    return f"unknown planner (available: {', '.join(planner_names())})"


def _load(name: str) -> Factory:
    if name in _registered:
        return _registered[name]
    ep = _entry_points().get(name)
    if ep is None:
        raise ConfigError(name, "", unknown(name))
    try:
        factory = ep.load()
    except Exception as e:  # a plug-in's import error, whatever it is
        raise ConfigError(name, "", f"the plug-in {ep.value!r} failed to load: "
                          f"{type(e).__name__}: {e}") from None
    if not callable(factory):
        raise ConfigError(name, "", f"the plug-in {ep.value!r} is not callable")
    return factory


# Static settings an experiment file may give a built-in planner (``[static.<planner>]``):
# name -> (the planners that take it, lowest, highest). They change the compiled program.
STATIC = {"tree_capacity": (("drrt-noadv", "drrt-adv", "mprrt-noadv", "mprrt-adv"), 64, 65536)}


def configured(name: str, static: tuple[tuple[str, float], ...] = ()) -> Planner:
    """The planner called ``name`` with the static settings ``static`` (:data:`STATIC`; none:
    :func:`get_planner`). ``tree_capacity``: nodes per tree of DRRT's and MP-RRT's trees."""
    if not static:
        return get_planner(name)
    import dataclasses

    from jaxplan.planners.drrt import make_drrt
    from jaxplan.planners.mprrt import make_mprrt
    from jaxplan.trees import rrt

    settings = dict(static)
    unknown_keys = set(settings) - set(STATIC)
    if unknown_keys or name not in STATIC["tree_capacity"][0]:
        raise ConfigError(name, "static", f"no static settings {sorted(settings)} for {name}")
    make = make_drrt if name.startswith("drrt") else make_mprrt
    cap = dataclasses.replace(rrt.PLANNER_RRT, capacity=int(settings["tree_capacity"]))
    return make(advance=name.endswith("-adv"), rrt=cap)


def get_planner(name: str) -> Planner:
    """The planner called ``name`` (see :func:`planner_names`), freshly built."""
    builtins = _builtins()
    if name in builtins:
        return builtins[name]()
    factory = _load(name)
    try:
        planner = factory()
    except ConfigError:
        raise
    except Exception as e:
        raise ConfigError(name, "", f"the planner's factory failed: {type(e).__name__}: {e}"
                          ) from None
    if not isinstance(planner, Planner):
        raise ConfigError(name, "", "the factory must return a jaxplan.planners.base.Planner,"
                          f" got {type(planner).__name__}")
    if planner.name != name:
        planner = planner._replace(name=name)
    return planner
