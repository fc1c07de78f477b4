"""Fixed-capacity paths and the multi-stage planner's path operators."""

from __future__ import annotations

from functools import partial
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp

from jaxplan import audit, compact, compile_options, fastrng, validity
from jaxplan.collision.distance import safe_norm


class Path(NamedTuple):
    """A polyline with a fixed capacity.

    ``points[0]`` is the robot's position, ``points[length - 1]`` the goal; rows at and after
    ``length`` are padding (their content is unspecified but finite).
    """

    points: chex.Array  # (P, 2)
    length: chex.Array  # () int32, number of valid points (>= 1)


# ---------------------------------------------------------------------------------------------
# Path operators. Everything below is a pure function of ONE path (the caller vmaps over
# trials); nothing is jitted here. Capacity is the static leading dimension P of
# ``points``; insertion and deletion are masked gathers, never scatters. All geometry goes
# through :mod:`jaxplan.validity`, and every function that tests segments returns the number
# of collision checks a sequential implementation would have made.
# ---------------------------------------------------------------------------------------------

FAIL_MODES = ("keep-first-if-free", "keep-first", "discard")


def check_path(path: Path) -> int:
    """The capacity ``P`` of ``path`` (``points (P, 2)``, ``length ()``), checked at trace
    time: the shapes (chex errors) and ``P >= 2`` (``ValueError``)."""
    chex.assert_rank(path.points, 2)
    chex.assert_axis_dimension(path.points, 1, 2)
    chex.assert_rank(path.length, 0)
    if path.points.shape[0] < 2:
        raise ValueError("a Path needs a capacity of at least 2")
    return path.points.shape[0]


def as_int32(x) -> chex.Array:
    """``x`` (a Python int or an array of any shape) as an int32 array of its shape: the
    dtype of every index, length and check count the path functions return."""
    return jnp.asarray(x, jnp.int32)


def _inside(view: validity.View, p: chex.Array) -> chex.Array:
    """Whether ``p (2,)`` lies in the closed map rectangle ``[0, W] x [0, H]`` (not a check)."""
    return jnp.all((p >= 0) & (p <= view.bounds))


def make_path(points: chex.Array, length, capacity: int) -> Path:
    """A :class:`Path` of static ``capacity`` from ``points (K, 2)`` of which ``length`` are valid.

    ``length`` (traced or not) is clipped to ``[1, K]``; rows from ``length`` on are filled with
    the last valid point. ``K`` must not exceed ``capacity`` (checked at trace time).
    """
    points = jnp.asarray(points)
    if not jnp.issubdtype(points.dtype, jnp.floating):
        points = points.astype(jnp.float32)
    chex.assert_rank(points, 2)
    chex.assert_axis_dimension(points, 1, 2)
    k = points.shape[0]
    if k < 1 or k > capacity:
        raise ValueError(f"make_path: {k} input rows do not fit capacity {capacity}")
    length = jnp.clip(as_int32(length), 1, k)
    idx = jnp.minimum(jnp.arange(capacity), length - 1)
    return Path(jnp.take(points, idx, axis=0), length)


def window(path: Path, w: int) -> Path:
    """The first ``min(w, P)`` points of ``path`` as a path of that capacity (a smaller working
    array for an operator that changes the head of the path; :func:`rejoin` puts it back)."""
    w = min(w, path.points.shape[0])
    return Path(path.points[:w], jnp.minimum(path.length, w))


def rejoin(head: Path, whole: Path) -> Path:
    """``head`` (the changed :func:`window` of ``whole``) then ``whole``'s points from ``w`` on,
    at ``whole``'s capacity."""
    p, w = whole.points.shape[0], head.points.shape[0]
    if w == p:
        return head
    extra = jnp.maximum(whole.length - w, 0)
    length = head.length + extra
    j = jnp.minimum(jnp.arange(p), length - 1)
    src = jnp.where(j < head.length, p + jnp.minimum(j, w - 1), j - head.length + w)
    pool = jnp.concatenate([whole.points, head.points], axis=0)
    return Path(jnp.take(pool, jnp.clip(src, 0, p + w - 1), axis=0), length)


def segment_ends(path: Path) -> tuple[chex.Array, chex.Array, chex.Array]:
    """``(a, b, valid)``: segment ``i`` runs ``a[i] -> b[i]``; ``valid[i]`` iff ``i < length-1``.

    Shapes ``(P-1, 2), (P-1, 2), (P-1,)``.
    """
    p = check_path(path)
    valid = jnp.arange(p - 1) < path.length - 1
    return path.points[:-1], path.points[1:], valid


def path_cost(path: Path) -> chex.Array:
    """Sum of the valid segments' lengths (the paper's evaluation). Differentiable."""
    a, b, valid = segment_ends(path)
    return jnp.sum(jnp.where(valid, safe_norm(b - a), 0.0))


@audit.silent
def segment_hits(path: Path, view: validity.View) -> chex.Array:
    """``(P-1,)`` bool: segment ``i`` is valid (``i < length - 1``) and not free.

    The vectorised test behind :func:`first_collision`; it reports no checks (the caller
    counts them, see :func:`first_hit`).
    """
    a, b, valid = segment_ends(path)
    return ~validity.segments_free(view, a, b) & valid


@audit.reported("first_hit")
def first_hit(hits: chex.Array, length) -> tuple[chex.Array, chex.Array]:
    """``(index, checks)`` of the first True in ``hits (P-1,)``, as :func:`first_collision`
    reports them: ``index`` -1 and ``checks = length - 1`` if there is none, else
    ``checks = index + 1`` (a sequential scan from the robot)."""
    chex.assert_rank(hits, 1)
    any_hit = jnp.any(hits)
    first = jnp.argmax(hits).astype(jnp.int32)
    return jnp.where(any_hit, first, -1), as_int32(jnp.where(any_hit, first + 1, length - 1))


@audit.reported("first_collision")
def first_collision(path: Path, view: validity.View
                    ) -> tuple[chex.Array, chex.Array, chex.Array]:
    """The first colliding segment counted from the robot.

    All segments are tested at once (vectorised), but the checks are counted as a sequential
    scan from the robot that stops at the first collision would count them.

    Returns:
      ``(index, obstacle, checks)``, int32 scalars: ``index`` of the first colliding segment
      (``-1`` if the path is free); ``obstacle`` the known-obstacle row it touches first
      along that segment (:func:`validity.segment_contact`; ``-1`` if free); ``checks`` is
      ``index + 1`` if colliding, else ``length - 1``.
    """
    a, b, _ = segment_ends(path)
    index, checks = first_hit(segment_hits(path, view), path.length)
    first = jnp.maximum(index, 0)
    _, box = validity.segment_contact(view, a[first], b[first])
    obstacle = jnp.where(index >= 0, box, -1).astype(jnp.int32)
    return index, obstacle, checks


# Keeping :func:`segment_hits` up to date through the operators. An accepted operator only
# creates segments it tested free, and every other segment keeps its end points, so its
# status in the same view is unchanged: the re-check after an operator needs no geometry.


def hits_after_arc(hits: chex.Array, first_col, accepted) -> chex.Array:
    """``hits (P-1,)`` after :func:`arc` with ``fail_mode="discard"``: an accepted arc
    replaces segment ``first_col`` by three free segments (the later ones shift by two)."""
    chex.assert_rank(hits, 1)
    s = jnp.arange(hits.shape[0])
    i = as_int32(first_col)
    shifted = jnp.where(s < i, hits, jnp.where(s <= i + 2, False,
                                               jnp.take(hits, jnp.maximum(s - 2, 0))))
    return jnp.where(accepted, shifted, hits)


def hits_after_mutate(hits: chex.Array, first_col, accepted) -> chex.Array:
    """``hits (P-1,)`` after :func:`mutate`: an accepted move of point ``j`` frees the two
    segments ``j - 1`` and ``j`` that were tested (``j = first_col``, or 1 when it is 0)."""
    chex.assert_rank(hits, 1)
    s = jnp.arange(hits.shape[0])
    j = jnp.where(as_int32(first_col) == 0, 1, as_int32(first_col))
    return hits & ~(accepted & ((s == j - 1) | (s == j)))


def insert_points(path: Path, after, new: chex.Array, n) -> Path:
    """Insert the first ``n`` (0, 1 or 2) rows of ``new (2, 2)`` after index ``after``.

    The result holds ``points[:after+1] + new[:n] + points[after+1:length]``. It is a no-op
    when ``length + n`` would exceed the capacity or when ``after`` is not in
    ``[0, length - 1]`` (inserting after the last point appends past the goal; callers insert
    with ``after <= length - 2``).
    """
    p = check_path(path)
    chex.assert_shape(new, (2, 2))
    after, n = as_int32(after), jnp.clip(as_int32(n), 0, 2)
    ok = (path.length + n <= p) & (after >= 0) & (after < path.length)
    n = jnp.where(ok, n, 0)
    length = path.length + n
    j = jnp.minimum(jnp.arange(p), length - 1)  # padding repeats the last valid row
    k = j - after - 1  # position inside the inserted block
    src = jnp.where(j <= after, j, jnp.where(k < n, p + k, j - n))
    pool = jnp.concatenate([path.points, new.astype(path.points.dtype)], axis=0)
    return Path(jnp.take(pool, jnp.clip(src, 0, p + 1), axis=0), length)


def delete_point(path: Path, index) -> Path:
    """Remove ``points[index]``. No-op unless ``0 <= index < length`` and ``length >= 2``."""
    p = check_path(path)
    index = as_int32(index)
    ok = (index >= 0) & (index < path.length) & (path.length >= 2)
    length = jnp.where(ok, path.length - 1, path.length)
    j = jnp.minimum(jnp.arange(p), length - 1)
    src = jnp.where(ok & (j >= index), j + 1, j)
    return Path(jnp.take(path.points, jnp.clip(src, 0, p - 1), axis=0), length)


@audit.reported("arc")
def arc(path: Path, first_col, view: validity.View, *, key: chex.PRNGKey, vicinity,
        fail_mode: str = "discard"
        ) -> tuple[Path, chex.Array, chex.Array]:
    """The arc operator (the paper's Algorithm 3) on the colliding segment ``first_col``.

    Draws ``u = jax.random.uniform(key, (2,), minval=-1, maxval=1)`` (one draw: cheaper to
    compile than a split and two draws), ``dev = vicinity * u[0]`` (reparameterised:
    ``d dev / d vicinity = u[0]``) and the axis, x iff ``u[1] < 0`` (probability 1/2); with
    ``point1, point2`` the ends of segment ``first_col``, ``newPoint_i = point_i + dev e_axis``.
    The segments ``point1-newPoint1``, ``newPoint1-newPoint2``, ``newPoint2-point2`` are
    tested in this order; the checks are counted as a sequential test stopping at the first
    failure (1 to 3).

    If all three are free, both new points are inserted between ``point1`` and ``point2`` and
    the arc is ``accepted``. Otherwise ``fail_mode`` (static) reads the paper's "drop new
    point2":

    * ``"keep-first-if-free"``: insert ``newPoint1`` alone if ``point1-newPoint1``
      is free (it was checked first, so no extra check);
    * ``"keep-first"``: insert ``newPoint1`` regardless;
    * ``"discard"`` (default; chosen by measurement, see docs/planners.md): leave the path
      unchanged.

    ``accepted`` is True only when the whole arc was inserted; with the keep-first modes the
    path may change (length + 1) while ``accepted`` is False. Nothing changes and no check is
    made when ``first_col`` is not a segment (e.g. -1), a new point lies outside the map
    ``[0, W] x [0, H]``, or the capacity cannot take two more points.
    """
    if fail_mode not in FAIL_MODES:
        raise ValueError(f"arc: fail_mode must be one of {FAIL_MODES}, got {fail_mode!r}")
    p = check_path(path)
    dtype = path.points.dtype
    first_col = as_int32(first_col)
    u = fastrng.uniform(key, (2,), dtype, -1.0, 1.0)
    dev = jnp.asarray(vicinity, dtype) * u[0]
    along_x = u[1] < 0
    offset = dev * jnp.where(along_x, jnp.array([1.0, 0.0], dtype), jnp.array([0.0, 1.0], dtype))
    i = jnp.clip(first_col, 0, p - 2)
    point1, point2 = path.points[i], path.points[i + 1]
    new1, new2 = point1 + offset, point2 + offset
    possible = ((first_col >= 0) & (first_col <= path.length - 2) & (path.length + 2 <= p)
                & _inside(view, new1) & _inside(view, new2))
    free = validity.segments_free(view, jnp.stack([point1, new1, new2]),
                                  jnp.stack([new1, new2, point2]))
    s1, s12 = free[0], free[0] & free[1]
    full = possible & s12 & free[2]
    checks = jnp.where(possible, 1 + s1.astype(jnp.int32) + s12.astype(jnp.int32), 0)
    if fail_mode == "keep-first-if-free":
        one = possible & ~full & s1
    elif fail_mode == "keep-first":
        one = possible & ~full
    else:
        one = jnp.zeros((), bool)
    n = jnp.where(full, 2, jnp.where(one, 1, 0))
    out = insert_points(path, i, jnp.stack([new1, new2]), n)
    return out, full, as_int32(checks)


@audit.reported("mutate")
def mutate(path: Path, first_col, view: validity.View, key: chex.PRNGKey, vicinity
           ) -> tuple[Path, chex.Array, chex.Array]:
    """The mutation operator (the paper's Algorithm 4) around the colliding segment.

    Moves one point by ``vicinity * U(-1, 1)`` independently in x and y (one ``uniform`` of
    shape ``(2,)`` from ``key``). The point is ``path[first_col]`` (the start of the colliding
    segment, as in the paper) except when ``first_col == 0``: ``path[0]`` is the robot and
    cannot move, so ``path[1]`` is mutated instead, unless it is the goal (then nothing
    happens). The move is accepted only if the moved point is in the map and the segments
    before and after it are both free (tested in this order: 1 or 2 checks). Otherwise the
    path is unchanged. No check is made when there is nothing to mutate (``first_col`` not a
    segment, the candidate is the goal) or the moved point leaves the map.
    """
    p = check_path(path)
    dtype = path.points.dtype
    first_col = as_int32(first_col)
    idx = jnp.where(first_col == 0, 1, first_col)
    possible = (first_col >= 0) & (first_col <= path.length - 2) & (idx <= path.length - 2)
    j = jnp.clip(idx, 1, p - 2)
    delta = jnp.asarray(vicinity, dtype) * fastrng.uniform(key, (2,), dtype, -1.0, 1.0)
    moved = path.points[j] + delta
    possible &= _inside(view, moved)
    free = validity.segments_free(view, jnp.stack([path.points[j - 1], moved]),
                                  jnp.stack([moved, path.points[j + 1]]))
    accepted = possible & free[0] & free[1]
    checks = jnp.where(possible, 1 + free[0].astype(jnp.int32), 0)
    rows = (jnp.arange(p) == j)[:, None] & accepted
    return Path(jnp.where(rows, moved, path.points), path.length), accepted, as_int32(checks)


def post_process(path: Path, view: validity.View, differentiable: bool = False
                 ) -> tuple[Path, chex.Array]:
    """The greedy shortcut heuristic (the paper's Algorithm 5), exactly::

        i = 0
        while i < length - 2:
            if segment path[i] -> path[i+2] is free: delete path[i+1]   # and re-test i
            else: i += 1

    Each test is one check. Every iteration lowers ``length - 2 - i`` by one, so the loop runs
    exactly ``max(length - 2, 0)`` times: a ``while_loop`` with that per-trial trip count (under
    ``vmap`` a batch pays for its longest path, not for the capacity). With
    ``differentiable=True`` it is a ``fori_loop`` of static ``P - 2`` masked steps instead,
    which reverse-mode differentiation needs. The path never gets longer (triangle inequality)
    and every segment it creates was tested free.
    """
    p = check_path(path)
    if p < 3:
        return path, as_int32(0)

    def body(state):
        pth, i, checks = state
        active = i < pth.length - 2
        k = jnp.clip(i, 0, p - 3)
        free = validity.segment_free(view, pth.points[k], pth.points[k + 2])
        shortcut = active & free
        pth = delete_point(pth, jnp.where(shortcut, k + 1, -1))
        return pth, i + (active & ~free), checks + active

    init = (path, as_int32(0), as_int32(0))
    if differentiable:
        out, _, checks = jax.lax.fori_loop(0, p - 2, lambda _, st: body(st), init)
    else:
        out, _, checks = jax.lax.while_loop(lambda st: st[1] < st[0].length - 2, body, init)
    return out, checks


@audit.reported("advance")
def advance(path: Path, view: validity.View, distance, max_segments: int = 4
            ) -> tuple[Path, chex.Array, chex.Array]:
    """Move the robot (``path[0]``) up to ``distance`` along the path.

    At most ``max_segments`` (static) segments are visited. Before traversing a segment the
    robot checks it (1 check) and stops at its start if it is not free, so it never moves into
    a segment known to collide. Reached points are removed, so ``path[0]`` is always the
    robot's position; a partly traversed segment leaves the robot on it. Reaching the goal
    leaves ``length == 1`` with ``points[0]`` the goal.

    Returns ``(path, moved, checks)``: the distance actually moved and the checks made (the
    caller reports them separately from the planner's).
    """
    distance = jnp.asarray(distance, path.points.dtype)
    if not compile_options.loop_kernels_on():
        return _advance(path, view, distance, max_segments=max_segments, apart=False)
    # With loop kernels a vmapped advance loop became one kernel, where LLVM fused the
    # partial step's product and sum into one multiply-add that XLA's default code (and the
    # one-trial kernel) rounds apart: a robot position differed in its last bit between a
    # trial run alone and in a batch. Under vmap the loop keeps XLA's default code.
    return compact.per_trial(partial(_advance, max_segments=max_segments, apart=False),
                             partial(_advance, max_segments=max_segments, apart=True)
                             )(path, view, distance)


def _advance(path: Path, view: validity.View, distance: chex.Array, *, max_segments: int,
             apart: bool) -> tuple[Path, chex.Array, chex.Array]:
    """:func:`advance`; ``apart``: its loop is kept out of loop kernels."""
    p = check_path(path)
    dtype = path.points.dtype

    def body(_, state):
        pth, left, moved, checks, stopped = state
        active = ~stopped & (pth.length >= 2) & (left > 0)
        a, b = pth.points[0], pth.points[1]
        free = validity.segment_free(view, a, b)
        go = active & free
        seg = safe_norm(b - a)
        whole = go & (left >= seg)
        part = go & ~whole
        t = jnp.where(part, left / jnp.where(seg > 0, seg, 1.0), 0.0)
        head = jnp.where(part, a + t * (b - a), a)
        if apart:
            head = compile_options.outside_loop_kernels(head)
        pts = jnp.where((jnp.arange(p) == 0)[:, None], head, pth.points)
        pth = delete_point(Path(pts, pth.length), jnp.where(whole, 0, -1))
        step = jnp.where(whole, seg, jnp.where(part, left, 0.0))
        return (pth, left - step, moved + step, checks + active,
                stopped | (active & ~free) | part)

    left = jnp.maximum(jnp.asarray(distance, dtype), 0.0)
    state = (path, left, jnp.zeros((), dtype), as_int32(0), jnp.zeros((), bool))
    out, _, moved, checks, _ = jax.lax.fori_loop(0, max_segments, body, state)
    return out, moved, checks
