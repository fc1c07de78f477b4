"""World dynamics: moving obstacles, sensing, and what the planner is allowed to see.

Pure functions over :class:`WorldState`, written for one trial and vmapped over trials by the
caller. Modelling choices (see ``docs/scenarios.md``):

* Movers are squares that keep the speed drawn at reset and change heading unpredictably:
  ``random-turns`` draws a fresh uniform heading at exponentially distributed times (mean
  ``1 / turn_rate``); ``brownian`` lets the heading diffuse; both may be combined.
* Movers bounce off the map border and off static obstacles (hidden ones included: they are
  physically there) by a swept test of the mover's centre against the obstacles inflated by
  the mover's half-size, so they never tunnel through thin walls. They pass through each
  other and ignore the robot (unpredictable adversaries).
* Hidden obstacles become known, for good, once their distance to the robot's centre is at
  most the sensing radius.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp

from jaxplan import collision, fastrng
from jaxplan.world.types import WorldParams, WorldState

_PLACEMENT_TRIES = 64
_PLACEMENT_ROUNDS = 32
_STOP_MARGIN = 1e-2  # world units left between a bouncing mover and the obstacle


def _inflate(boxes: chex.Array, r: chex.Array) -> chex.Array:
    return boxes + jnp.stack([-r, -r, r, r])


def _placement_ok(p: WorldParams, q: chex.Array) -> chex.Array:
    """Whether a mover centred at ``q (2,)`` may start there."""
    h = p.mover_half
    inside = jnp.all((q >= h) & (q <= p.bounds - h))
    free = ~jnp.any(collision.point_in_boxes(q, _inflate(p.boxes, h), p.box_mask))
    # Keep a robot's length of clearance around the robot's start and the goal.
    keep = p.mover_half + 3.0 * p.robot_half
    far = (jnp.max(jnp.abs(q - p.start)) > keep) & (jnp.max(jnp.abs(q - p.goal)) > keep)
    return inside & free & far


def _place_movers(p: WorldParams, key: chex.Array) -> chex.Array:
    """Uniform rejection sampling of the movers' start centres, ``(M, 2)``."""
    m = p.mover_mask.shape[0]

    def draw(k):
        cand = jax.random.uniform(k, (m, _PLACEMENT_TRIES, 2)) * p.bounds
        ok = jax.vmap(jax.vmap(lambda q: _placement_ok(p, q)))(cand)
        first = jnp.argmax(ok, axis=1)
        return cand[jnp.arange(m), first], ok[jnp.arange(m), first]

    def body(carry):
        i, pos, done, k = carry
        k, sub = jax.random.split(k)
        new, ok = draw(sub)
        take = ~done & ok
        return i + 1, jnp.where(take[:, None], new, pos), done | ok, k

    def cond(carry):
        i, _, done, _ = carry
        return (i < _PLACEMENT_ROUNDS) & ~jnp.all(done)

    init = (0, jnp.zeros((m, 2), p.bounds.dtype), ~p.mover_mask, key)
    _, pos, _, _ = jax.lax.while_loop(cond, body, init)
    return pos


def reset(key: chex.Array, p: WorldParams) -> WorldState:
    """Initial state of one trial: the robot at the start, movers placed at random."""
    k_pos, k_head, k_speed = jax.random.split(key, 3)
    m = p.mover_mask.shape[0]
    lo, hi = p.mover_speed_range[0], p.mover_speed_range[1]
    state = WorldState(
        time=jnp.zeros((), p.dt.dtype),
        robot=p.start,
        mover_pos=_place_movers(p, k_pos),
        mover_heading=jax.random.uniform(k_head, (m,), maxval=2 * jnp.pi),
        mover_speed=lo + (hi - lo) * jax.random.uniform(k_speed, (m,)),
        sensed=jnp.zeros(p.box_mask.shape, bool),
    )
    return sense(p, state)


def sense(p: WorldParams, state: WorldState) -> WorldState:
    """Mark hidden obstacles within the sensing radius of the robot as known."""
    dist = jax.vmap(collision.point_box_distance, in_axes=(None, 0))(state.robot, p.boxes)
    seen = p.box_mask & p.box_hidden & (dist <= p.sensing_radius)
    return state._replace(sensed=state.sensed | seen)


def box_set_array(bs: collision.BoxSet) -> chex.Array:
    """The rows of a prepared box set as ``(B, 4)`` (padding rows are empty boxes)."""
    return jnp.stack([bs.lox, bs.loy, bs.hix, bs.hiy], axis=1)


def _move_one(p: WorldParams, bs: collision.BoxSet, pos: chex.Array, heading: chex.Array,
              speed: chex.Array) -> tuple[chex.Array, chex.Array]:
    """One mover's swept move with reflection; returns (new centre, new heading)."""
    v = speed * jnp.stack([jnp.cos(heading), jnp.sin(heading)])
    target = pos + v * p.dt
    t, idx = collision.segment_first_contact_set(pos, target, bs)
    hit = idx >= 0
    # Which face was hit: the axis whose slab was entered last.
    box = box_set_array(bs)[jnp.maximum(idx, 0)]
    d = target - pos
    near = jnp.where(d > 0, box[:2], box[2:])
    t_axis = jnp.where(d == 0, -jnp.inf, (near - pos) / jnp.where(d == 0, 1.0, d))
    axis = jnp.arange(2) == jnp.argmax(t_axis)
    flip_box = hit & axis
    # Stop at the contact, backed off the hit face by a small margin along its normal, so
    # the mover never touches an obstacle and its next (reflected) move starts free.
    contact = pos + t * d
    backed = jnp.where(axis, near - jnp.sign(d) * _STOP_MARGIN, contact)
    new = jnp.where(hit, backed, target)
    # Map border: reflect the axis that would leave [h, size - h].
    h = p.mover_half
    out = (new < h) | (new > p.bounds - h)
    new = jnp.clip(new, h, p.bounds - h)
    # Invariant: a mover is never on or in an obstacle. Should the backed-off or clipped
    # point not be free (a corner of another box within the margin), stay put.
    free = ~jnp.any(collision.point_in_boxes(new, box_set_array(bs)))
    new = jnp.where(free, new, pos)
    flip = flip_box | out
    v = jnp.where(flip, -v, v)
    return new, jnp.where(jnp.any(flip), jnp.arctan2(v[1], v[0]), heading)


def step(p: WorldParams, state: WorldState, key: chex.Array) -> WorldState:
    """Advance the world by one tick of ``p.dt``: turn, move and bounce the movers, sense."""
    m = state.mover_heading.shape[0]
    # The draws of jax.random.uniform(k_turn, (m,)), uniform(k_new, (m,), maxval=2 pi) and
    # normal(k_noise, (m,)) for (k_turn, k_new, k_noise) = split(key, 3), as one threefry call.
    u_turn, u_new, u_noise = fastrng.draw_rows(jax.random.split(key, 3), m)
    turn = fastrng.uniform_of_bits(u_turn) < 1.0 - jnp.exp(-p.turn_rate * p.dt)
    heading = jnp.where(turn, fastrng.uniform_of_bits(u_new, maxval=2 * jnp.pi),
                        state.mover_heading)
    heading = heading + p.heading_noise * jnp.sqrt(p.dt) * fastrng.normal_of_bits(u_noise)
    bs = collision.prepare_boxes(_inflate(p.boxes, p.mover_half), p.box_mask)
    pos, heading = jax.vmap(_move_one, in_axes=(None, None, 0, 0, 0))(
        p, bs, state.mover_pos, heading, state.mover_speed)
    pos = jnp.where(p.mover_mask[:, None], pos, state.mover_pos)
    heading = jnp.mod(heading, 2 * jnp.pi)
    return state._replace(time=state.time + p.dt, mover_pos=pos, mover_heading=heading)


def move_robot(p: WorldParams, state: WorldState, robot: chex.Array) -> WorldState:
    """Put the robot at ``robot (2,)`` and update what it senses."""
    chex.assert_shape(robot, (2,))
    return sense(p, state._replace(robot=robot))


def mover_boxes(p: WorldParams, state: WorldState) -> chex.Array:
    """The movers as raw boxes, ``(M, 4)``."""
    h = p.mover_half
    return jnp.concatenate([state.mover_pos - h, state.mover_pos + h], axis=1)


BORDER_ROWS = 4  # the map border as four thin boxes just outside the map


def border_boxes(p: WorldParams) -> chex.Array:
    """The map's border as four boxes of unit thickness outside ``[0, W] x [0, H]``, ``(4, 4)``.

    Inflated like every obstacle, they keep the robot's square inside the map.
    """
    w, h = p.bounds[0], p.bounds[1]
    z, t = jnp.zeros_like(w), jnp.ones_like(w)
    return jnp.stack([jnp.stack([-t, -t, w + t, z]), jnp.stack([-t, h, w + t, h + t]),
                      jnp.stack([-t, -t, z, h + t]), jnp.stack([w, -t, w + t, h + t])])


def known_obstacles(p: WorldParams, state: WorldState) -> tuple[chex.Array, chex.Array]:
    """What the planner may see, inflated by ``p.plan_margin`` (Minkowski sum; 0 for the
    paper's point robot, the robot's half-size for a square one).

    Returns ``(boxes (B + M + 4, 4), mask (B + M + 4,))``: static obstacles that are not
    hidden or have been sensed, then the movers (always visible), then the map border.
    """
    known = p.box_mask & (~p.box_hidden | state.sensed)
    boxes = jnp.concatenate([p.boxes, mover_boxes(p, state), border_boxes(p)], axis=0)
    mask = jnp.concatenate([known, p.mover_mask, jnp.ones(BORDER_ROWS, bool)])
    return _inflate(boxes, p.plan_margin), mask


def all_obstacles(p: WorldParams, state: WorldState) -> tuple[chex.Array, chex.Array]:
    """Every obstacle, known or not, inflated by the robot's half-size (contacts: the robot's
    square against the true obstacles, whatever shape it plans for)."""
    boxes = jnp.concatenate([p.boxes, mover_boxes(p, state), border_boxes(p)], axis=0)
    mask = jnp.concatenate([p.box_mask, p.mover_mask, jnp.ones(BORDER_ROWS, bool)])
    return _inflate(boxes, p.robot_half), mask
