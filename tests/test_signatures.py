"""The library's calling convention (issue 28): a function that takes more than five arguments
takes the ones past its data by keyword only, so a call names what it passes.

The exceptions are the functions JAX calls positionally: ``jax.vmap`` maps only positional
arguments (its ``in_axes``), and ``jax.jit`` with ``static_argnames`` or a ``functools.partial``
of the leading arguments hands the rest over by position. Each is listed with its caller.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "jaxplan"

# module:function -> why it keeps more than five positional parameters
POSITIONAL = {
    "episode:move": "episode.tick's hooks wrap each phase as fn(*args) (tests/conftest.py)",
    "query.solve:solve_batch": "jax.jit(solve_batch, static_argnames='cfg') in query.runner",
    "query.solve:solve_stream": "functools.partial(solve_stream, lanes=...) jitted, query.runner",
    "runtime.slots:_lockstep": "partial(_lockstep, planner, cfg, ticks, axis) is Runner.advance",
    "tuning.relax:round_attempt": "jax.vmap(round_attempt, in_axes=...) in relax.problem_terms",
    "tuning.relax:repair_survival": "jax.vmap(repair_survival, in_axes=...) in problem_terms",
    "tuning.relax:problem_terms": "jax.vmap(problem_terms, in_axes=...) in problem_costs",
}


def _functions():
    for f in sorted(ROOT.rglob("*.py")):
        mod = ".".join(f.relative_to(ROOT).with_suffix("").parts)
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                pos = [a.arg for a in node.args.posonlyargs + node.args.args
                       if a.arg not in ("self", "cls")]
                yield f"{mod}:{node.name}", pos


def test_long_signatures_take_keywords():
    long = {name: pos for name, pos in _functions() if len(pos) > 5}
    unexplained = sorted(set(long) - set(POSITIONAL))
    assert not unexplained, f"more than five positional parameters: {unexplained}"


def test_the_exceptions_are_still_needed():
    """An exception whose function no longer takes more than five positional parameters (or no
    longer exists) is dropped from the list."""
    long = {name for name, pos in _functions() if len(pos) > 5}
    assert set(POSITIONAL) <= long, sorted(set(POSITIONAL) - long)
