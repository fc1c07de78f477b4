"""jaxplan: JAX-vectorised batch dynamic path planning.

The Python API (README, "Python quick start")::

    import jaxplan
    scenario = jaxplan.load_scenario("office-dynamic")     # a name or a TOML path
    result = jaxplan.run(scenario, "multistage", trials=20, seed=0, calibration="paper")
    jaxplan.register_planner("straight", make_straight)    # a plug-in planner by name

Imported lazily: ``import jaxplan`` does not import JAX until one of these is used. With
``JAXPLAN_LOOP_KERNELS=1`` it sets one XLA flag for the process, loop kernels
(:func:`jaxplan.compile_options.enable_loop_kernels`: faster episodes, the same records,
longer compiles).
"""

__version__ = "0.1.0"

import os as _os  # noqa: E402

from jaxplan import compile_options as _compile_options  # noqa: E402 (no JAX import)

if _os.environ.get(_compile_options.OPT_IN) == "1":
    _compile_options.enable_loop_kernels()  # before JAX starts its backend (it reads flags once)

_EXPORTS = {
    "run": "jaxplan.api",
    "RunResult": "jaxplan.api",
    "load_scenario": "jaxplan.scenario",
    "get_planner": "jaxplan.planners.registry",
    "planner_names": "jaxplan.planners.registry",
    "register_planner": "jaxplan.planners.registry",
    "unregister_planner": "jaxplan.planners.registry",
}

__all__ = ["__version__", *sorted(_EXPORTS)]


def __getattr__(name):
    if name in _EXPORTS:
        import importlib

        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'jaxplan' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))
