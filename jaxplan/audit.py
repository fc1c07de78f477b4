"""Trace-time audit of the geometry a traced function runs: what the cost model charges for.

Every planner is charged by :mod:`jaxplan.cost` for the segment checks and nearest-neighbour
lookups it reports. This module lets a tool see the geometry calls themselves while a
function is traced, to check the reports against them (the tests' instrumented recorder
does; so can a new planner's author). Inside :func:`observing`, each geometry kernel of
:mod:`jaxplan.validity`, :mod:`jaxplan.path` and :mod:`jaxplan.trees.rrt` calls the
observer with a tag and an amount (a traced int32 or bool) when it is traced:

* ``segment_free`` (1), ``segments_free`` (rows), ``segment_contact`` (1 when the segment is
  not a point), ``nn`` (1 per nearest-neighbour lookup);
* the vectorised path operators report the checks they charge and mute the kernels they
  call: ``first_collision``, ``first_hit``, ``arc``, ``mutate`` and ``advance`` (the motion
  rule's checks, not charged); ``segment_hits`` is muted (its result is what a charged check
  already found).

Nothing runs, and nothing is added to a program, when no observer is installed. Observers
are per thread. The amounts are traced values: an observer that wants numbers returns them
through a callback (``jax.debug.callback``) or the traced function's outputs. A function
traced once without an observer and cached by JAX is not traced again for one; trace anew
(a fresh function object) when observing.
"""

from __future__ import annotations

import contextlib
import functools
import threading
from collections.abc import Callable, Iterator
from typing import Any

Observer = Callable[[str, Any], None]
"""``observer(tag, amount)``, called at trace time."""

_local = threading.local()


def _state():
    if not hasattr(_local, "observers"):
        _local.observers, _local.muted = [], 0
    return _local


@contextlib.contextmanager
def observing(observer: Observer) -> Iterator[None]:
    """Call ``observer`` for every geometry call traced in this block (this thread)."""
    s = _state()
    s.observers.append(observer)
    try:
        yield
    finally:
        s.observers.remove(observer)


@contextlib.contextmanager
def muted() -> Iterator[None]:
    """No notes from the calls traced in this block (their caller reports for them)."""
    s = _state()
    s.muted += 1
    try:
        yield
    finally:
        s.muted -= 1


def note(tag: str, amount: Any) -> None:
    """Report ``amount`` of ``tag`` to the observers (``amount`` may be a thunk: evaluated
    only when someone observes)."""
    s = _state()
    if not s.observers or s.muted:
        return
    value = amount() if callable(amount) else amount
    for observer in list(s.observers):
        observer(tag, value)


def reported(tag: str | None):
    """Decorator: the function reports the checks it returns last as ``tag`` (None: nothing),
    and the kernels it calls are muted."""
    def wrap(fn):
        @functools.wraps(fn)
        def call(*args, **kwargs):
            if not _state().observers:
                return fn(*args, **kwargs)
            with muted():
                out = fn(*args, **kwargs)
            if tag is not None:
                note(tag, out[-1])
            return out
        return call
    return wrap


silent = reported(None)
"""Decorator: the kernels the function calls are muted (it reports nothing itself)."""
