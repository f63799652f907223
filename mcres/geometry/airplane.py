"""Dubins airplane paths in pure JAX: 2-D Dubins words with climb (SPEC 6).

Conventions as in :mod:`mcres.geometry.dubins`; a 3-D pose is ``(x, y, z, heading)`` with ``z``
up, metres and radians.

Dubins airplane (Owen, Beard & McLain, "Implementing Dubins Airplane Paths on Fixed-wing
UAVs", Handbook of Unmanned Aerial Vehicles, Springer, 2014). With ``dz = z1 - z0``,
``gamma`` the maximum climb angle and ``L`` the shortest 2-D Dubins length of the horizontal
projection at the minimum radius ``R``, the three cases of :data:`CASES` are

* ``low`` (0): ``|dz| <= L tan(gamma)``. The 2-D path is flown at the constant flight-path
  angle ``atan(dz / L)``; the 3-D length is ``sqrt(L^2 + dz^2)``.
* ``high`` (2): ``|dz| >= (L + 2 pi R) tan(gamma)``. ``k = floor((|dz| / tan(gamma) - L) /
  (2 pi R))`` full helix turns are flown at the start when climbing (at the end when
  descending) and the radius is widened to ``R' >= R`` so that
  ``L(R') + 2 pi k R' = |dz| / tan(gamma)``; the whole path is flown at ``gamma``.
* ``medium`` (1): in between. An extra arc of radius ``R`` is flown before the 2-D path when
  climbing (after it when descending), turning against the path's first (last) turn, its
  angle chosen so that the horizontal length is ``|dz| / tan(gamma)``; the rest is the
  shortest 2-D Dubins path from (or to) the end of that arc.

In the medium and high cases the 3-D length is ``|dz| / sin(gamma)``. The 3-D length
therefore depends only on ``L``, ``dz`` and ``gamma`` (:func:`airplane_path_length` needs no
root find). The geometry (widened radius, helix turns, extra arc) is found by a scan and a
fixed number of bisection steps and serves sampling and plotting. The horizontal length of
these families can jump (the Dubins distance is discontinuous near coincident poses), so
where the first family misses the target the extra arc is tried turning with the path's
turn, and in the high case ``k`` turns at radius ``R`` plus an extra arc; where all miss
(about 1% of medium cases, nearly all with q1 within a few radii of q0) ``ok`` is False and
the path returned is the shortest of its family that is at least as long horizontally, so
it is still flyable, at a shallower flight-path angle than ``gamma``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

from .dubins import (
    TWO_PI,
    _float_dtype,
    _mod2pi,
    _propagate,
    _residual_tol,
    _sample_chain,
    _tiny,
    _turn_table,
    dubins_path,
    path_length,
)

#: The three Dubins airplane altitude cases, in the order of the ``case`` index.
CASES = ("low", "medium", "high")


# Bisection settings for the airplane root finds: a coarse scan picks the first sign change,
# then a fixed number of halvings narrows it (jit/vmap safe, no data-dependent loop).
_SCAN_POINTS = 16


_BISECT_STEPS = 60


class AirplanePath(NamedTuple):
    """A Dubins airplane path (see the module docstring for the cases).

    length: 3-D path length in metres.
    length_2d: shortest 2-D Dubins length of the horizontal projection at the minimum radius,
        metres.
    case: int32 index into :data:`CASES` (0 low, 1 medium, 2 high).
    word: int32 index into :data:`WORDS` of the 2-D Dubins part actually flown (after the
        extra arc when climbing, before it when descending).
    segments: ``[..., 3]`` horizontal lengths in metres of that Dubins part.
    radius: turn radius in metres of the helix and the Dubins part (widened in the high
        case; the extra arc is always flown at the minimum radius, which equals it then).
    helix_turns: int32 number of full helix turns (high case, else 0), flown at the start
        when climbing and at the end when descending.
    ok: bool, False where the root find failed (no bracket, or the residual stayed large);
        the geometry is then still a flyable path ending on q1, horizontally longer than
        ``|dz| / tan(gamma)``; ``length`` keeps the formula.
    dz: ``z1 - z0`` in metres.
    climb_angle: flight-path angle in radians flown along the whole path (signed, + climbing).
    horizontal_length: total horizontal length in metres of the flown geometry.
    extra_arc: horizontal length in metres of the extra arc (medium case, and the high case
        where widening the radius failed; else 0).
    extra_turn: int32 turn direction of the extra arc (+1 left, -1 right, 0 none).
    """

    length: jnp.ndarray
    length_2d: jnp.ndarray
    case: jnp.ndarray
    word: jnp.ndarray
    segments: jnp.ndarray
    radius: jnp.ndarray
    helix_turns: jnp.ndarray
    ok: jnp.ndarray
    dz: jnp.ndarray
    climb_angle: jnp.ndarray
    horizontal_length: jnp.ndarray
    extra_arc: jnp.ndarray
    extra_turn: jnp.ndarray


# Dubins airplane


def _scan_bisect(fn, lo, hi, target, dt):
    """Solve ``fn(x) = target`` for ``x`` in ``[lo, hi]`` with a fixed number of steps.

    ``fn`` maps ``x [...]`` to ``(g [...], aux)``, aux a pytree of ``[...]``-led arrays. The
    first ``_SCAN_POINTS + 1`` steps walk an even grid from ``lo`` to ``hi`` and stop at the
    first point where ``g >= target`` (so a function that is not monotone still gets a valid
    bracket); the remaining ``_BISECT_STEPS`` keep ``g(a) < target <= g(b)``. One loop with one
    call of ``fn`` per step keeps the compiled program small.

    Returns ``b`` (never below the target where a bracket was found, so a jump in ``fn``
    leaves a feasible, if longer, answer; ``hi`` where none was), ``g(b) - target``, ``aux``
    at ``b`` and whether a bracket was found.
    """
    span = hi - lo

    def body(i, carry):
        a, b, g_b, aux_b, found = carry
        scanning = i <= _SCAN_POINTS
        grid_x = lo + span * (jnp.asarray(i, dt) / _SCAN_POINTS)
        x = jnp.where(scanning, grid_x, 0.5 * (a + b))
        g, aux = fn(x)
        hit = g >= target
        # While scanning, follow the grid until the first hit, then freeze; afterwards,
        # halve the bracket of lanes that found one.
        take_b = jnp.where(scanning, ~found, found & hit)
        new_a = jnp.where(scanning, jnp.where(found | hit, a, x), jnp.where(found & ~hit, x, a))
        new_b = jnp.where(take_b, x, b)
        new_g = jnp.where(take_b, g, g_b)
        def keep(u, v):
            return jnp.where(take_b.reshape(take_b.shape + (1,) * (u.ndim - take_b.ndim)), u, v)

        new_aux = jax.tree_util.tree_map(keep, aux, aux_b)
        new_found = jnp.where(scanning, found | hit, found)
        return new_a, new_b, new_g, new_aux, new_found

    aux0 = jax.tree_util.tree_map(
        lambda s: jnp.zeros(s.shape, s.dtype), jax.eval_shape(lambda x: fn(x)[1], lo)
    )
    init = (lo, lo, jnp.full_like(target, -jnp.inf), aux0, jnp.zeros_like(target, dtype=bool))
    steps = _SCAN_POINTS + 1 + _BISECT_STEPS
    _, b, g_b, aux_b, found = lax.fori_loop(0, steps, body, init)
    return b, g_b - target, aux_b, found


def _detour_ends(p0, p1, r, climb, s_turn, phi):
    """Start and end poses ``[..., m, 3]`` of the Dubins part of a medium-case path.

    The extra arc (radius ``r``, turn ``s_turn``, angle ``phi [..., m]``) runs from ``p0`` when
    climbing and into ``p1`` when descending; the Dubins part covers the rest.
    """
    rr = r[..., None]
    anchor = jnp.where(climb[..., None], p0, p1)
    sign = jnp.where(climb, 1.0, -1.0).astype(r.dtype)
    qx, qy, qh = _propagate(
        anchor[..., None, 0],
        anchor[..., None, 1],
        anchor[..., None, 2],
        s_turn[..., None],
        sign[..., None] * rr * phi,
        rr,
    )
    qi = jnp.stack([qx, qy, qh], axis=-1)
    up = climb[..., None, None]
    start = jnp.where(up, qi, p0[..., None, :])
    end = jnp.where(up, p1[..., None, :], qi)
    return start, end


def _prep3d(q0, q1, radius, max_climb):
    dt = _float_dtype(q0, q1)
    q0 = jnp.asarray(q0, dt)
    q1 = jnp.asarray(q1, dt)
    r = jnp.asarray(radius, dt)
    gamma = jnp.asarray(max_climb, dt)
    lead = jnp.broadcast_shapes(q0.shape[:-1], q1.shape[:-1], r.shape, gamma.shape)
    q0 = jnp.broadcast_to(q0, lead + (4,))
    q1 = jnp.broadcast_to(q1, lead + (4,))
    r = jnp.broadcast_to(r, lead)
    gamma = jnp.broadcast_to(gamma, lead)
    p0 = jnp.stack([q0[..., 0], q0[..., 1], q0[..., 3]], axis=-1)
    p1 = jnp.stack([q1[..., 0], q1[..., 1], q1[..., 3]], axis=-1)
    dz = q1[..., 2] - q0[..., 2]
    tan_g = jnp.maximum(jnp.tan(gamma), jnp.asarray(_tiny(dt), dt))
    sin_g = jnp.maximum(jnp.sin(gamma), jnp.asarray(_tiny(dt), dt))
    return p0, p1, dz, r, tan_g, sin_g, dt


def _length_from_2d(length_2d, dz, tan_g, sin_g):
    adz = jnp.abs(dz)
    low = adz <= length_2d * tan_g
    return jnp.where(low, jnp.hypot(length_2d, dz), adz / sin_g), low


def airplane_path_length(q0, q1, radius, max_climb):
    """3-D Dubins airplane path length in metres (see the module docstring).

    ``q0``, ``q1``: poses ``[..., 4]`` (x, y, z in metres, heading in radians); ``radius``:
    minimum turn radius in metres; ``max_climb``: maximum climb angle in radians, in
    ``(0, pi/4]``; both broadcastable. Needs no root find: ``sqrt(L^2 + dz^2)`` in the low
    case, ``|dz| / sin(max_climb)`` otherwise.
    """
    p0, p1, dz, r, tan_g, sin_g, _ = _prep3d(q0, q1, radius, max_climb)
    return _length_from_2d(path_length(p0, p1, r), dz, tan_g, sin_g)[0]


class _RootProblems(NamedTuple):
    """The three root finds of each lane, stacked on a last axis of size 3 (see
    :func:`_root_problems`), and lane quantities the later steps reuse.

    widen: bool, ``x`` is the widened radius (else the extra arc's angle).
    helix_turns: number of helix turns ``k`` (float).
    extra_turn: int32 turn direction of the extra arc.
    lo, hi: bracket of ``x`` (metres for a radius, radians for an angle).
    target: horizontal length to reach, metres.
    r_min: the minimum radius ``[..., 1]``, metres.
    k: helix turns per lane ``[...]`` (float; 0 outside the high case).
    zero: zeros ``[...]`` in the radius' dtype.
    """

    widen: jnp.ndarray
    helix_turns: jnp.ndarray
    extra_turn: jnp.ndarray
    lo: jnp.ndarray
    hi: jnp.ndarray
    target: jnp.ndarray
    r_min: jnp.ndarray
    k: jnp.ndarray
    zero: jnp.ndarray


class _Solution(NamedTuple):
    """The root find chosen in each lane (see :func:`_solve_root_problems`).

    converged: bool ``[..., 3]``, which of the three problems converged.
    extra_turn: int32 turn direction of the chosen problem's extra arc.
    radius: turn radius in metres of the helix and the Dubins part.
    phi: angle in radians of the extra arc.
    word: int32 index into :data:`WORDS` of the Dubins part.
    segments: ``[..., 3]`` horizontal lengths in metres of the Dubins part.
    """

    converged: jnp.ndarray
    extra_turn: jnp.ndarray
    radius: jnp.ndarray
    phi: jnp.ndarray
    word: jnp.ndarray
    segments: jnp.ndarray


def _root_problems(base, low, high, climb, h_target, r):
    """Set up the three root finds of each lane for the horizontal length."""
    big_l = base.length
    turns = _turn_table()
    # Three root finds per lane, solved together along a new last axis of size 3; the first
    # that converges is used. The horizontal length is written
    # g(x) = 2 pi k rad + R phi + L2(start, end, rad): k helix turns at radius rad, an extra
    # arc of angle phi (radius R) at the start (climb) or end (descent), and the shortest
    # Dubins path between the remaining poses.
    #   high, problem 0 (Owen et al.): x = rad >= R widened, phi = 0; g(R) <= target by the
    #     choice of k, and g >= target once 2 pi k rad = target.
    #   high, problems 1 and 2 (where the widening jumps over the target): rad = R, x = phi;
    #     g runs from L + 2 pi k R <= target to L + 2 pi (k + 1) R > target.
    #   medium, problems 0, 1 (and 2 = 1): k = 0, rad = R, x = phi.
    # In problem 0 of the medium case and problem 1 of the high case the extra arc turns
    # against the path's first (climb) or last (descent) turn, which lengthens the path from
    # phi = 0 on; in the others it turns with it. With rad = R, flying further along the
    # extra arc and then the shortest path is one of the paths open to a smaller phi, so
    # g(phi) is nondecreasing; it can still jump (the Dubins distance is discontinuous where
    # a path's arc shrinks to nothing), most often for nearby poses, where some horizontal
    # lengths are not reached by any of these families.
    # Low lanes get the target L at phi = 0, whose root is phi = 0 (cheap, finite).
    k = jnp.maximum(jnp.floor((h_target - big_l) / (TWO_PI * r)), 1.0)
    k = jnp.where(high, k, jnp.zeros_like(k))
    first_turn = turns[base.word, 0]
    last_turn = turns[base.word, 2]
    s_with = jnp.where(climb, first_turn, last_turn)
    target = jnp.where(low, big_l, h_target)
    zero = jnp.zeros_like(r)
    hi_r = jnp.maximum(target / (TWO_PI * jnp.maximum(k, 1.0)), r)

    no = jnp.zeros_like(high)
    widen_p = jnp.stack([high, no, no], axis=-1)
    k_p = jnp.stack([k, k, k], axis=-1)
    s_p = jnp.stack([-s_with, jnp.where(high, -s_with, s_with), s_with], axis=-1)
    lo_p = jnp.stack([jnp.where(high, r, zero), zero, zero], axis=-1)
    two_pi = zero + TWO_PI
    hi_p = jnp.stack([jnp.where(high, hi_r, two_pi), two_pi, two_pi], axis=-1)
    tgt_p = jnp.stack([target, target, target], axis=-1)
    r_p = r[..., None]
    return _RootProblems(widen=widen_p, helix_turns=k_p, extra_turn=s_p, lo=lo_p, hi=hi_p,
                         target=tgt_p, r_min=r_p, k=k, zero=zero)


def _solve_root_problems(p0, p1, climb, high, r, prob, dt):
    """Solve the three root finds together and take, per lane, the first that converged."""
    tol = _residual_tol(dt)
    widen_p, k_p, s_p, r_p = prob.widen, prob.helix_turns, prob.extra_turn, prob.r_min

    def horizontal_of(x):
        """g(x) for x ``[..., 3]``, and the Dubins part (word, segments) it uses."""
        rad = jnp.where(widen_p, x, r_p)
        phi = jnp.where(widen_p, jnp.zeros_like(x), x)
        start, end = _detour_ends(
            p0[..., None, :], p1[..., None, :], r_p, climb[..., None], s_p, phi[..., None]
        )
        part = dubins_path(start[..., 0, :], end[..., 0, :], rad)
        g = TWO_PI * k_p * rad + r_p * phi + part.length
        return g, (part.word, part.segments)

    x_p, res_p, (word_p, seg_p), found_p = _scan_bisect(
        horizontal_of, prob.lo, prob.hi, prob.target, dt
    )
    ok_p = found_p & (jnp.abs(res_p) <= tol * (prob.target + r_p))
    # The first problem that converged, else problem 0 (whose answer is still feasible).
    choice = jnp.where(ok_p[..., 0], 0, jnp.where(ok_p[..., 1], 1, jnp.where(ok_p[..., 2], 2, 0)))

    def pick(v):
        """The chosen problem's entry of ``v`` (problem axis right after the lead axes)."""
        ax = choice.ndim
        idx = choice.reshape(choice.shape + (1,) * (v.ndim - ax))
        return jnp.take_along_axis(v, idx, axis=ax).squeeze(ax)

    x_sel = pick(x_p)
    widen = high & (choice == 0)
    s_turn = pick(s_p)
    rad = jnp.where(widen, x_sel, r)
    phi = jnp.where(widen, prob.zero, x_sel)
    dp_word = pick(word_p)
    dp_seg = pick(seg_p)
    return _Solution(converged=ok_p, extra_turn=s_turn, radius=rad, phi=phi, word=dp_word,
                     segments=dp_seg)


def _assemble(base, length, low, medium, dz, r, prob, sol):
    """The :class:`AirplanePath`: the shortest 2-D path in low lanes, else the chosen root
    find's helix turns, extra arc and Dubins part."""
    big_l, k, zero, rad, phi = base.length, prob.k, prob.zero, sol.radius, sol.phi
    dp_len = jnp.sum(sol.segments, axis=-1)
    has_arc = (~low) & (phi > 0)

    case = jnp.where(low, 0, jnp.where(medium, 1, 2)).astype(jnp.int32)
    word = jnp.where(low, base.word, sol.word)
    segments = jnp.where(low[..., None], base.segments, sol.segments)
    radius_used = jnp.where(low, r, rad)
    extra_arc = jnp.where(has_arc, r * phi, zero)
    horizontal = jnp.where(low, big_l, TWO_PI * k * rad + extra_arc + dp_len)
    ok = jnp.where(low, True, jnp.any(sol.converged, axis=-1))
    ok = ok & jnp.isfinite(length) & jnp.isfinite(horizontal)
    return AirplanePath(
        length=length,
        length_2d=big_l,
        case=case,
        word=word,
        segments=segments,
        radius=radius_used,
        helix_turns=k.astype(jnp.int32),
        ok=ok,
        dz=dz,
        climb_angle=jnp.arctan2(dz, horizontal),
        horizontal_length=horizontal,
        extra_arc=extra_arc,
        extra_turn=jnp.where(has_arc, sol.extra_turn, 0).astype(jnp.int32),
    )


def airplane_path(q0, q1, radius, max_climb):
    """The Dubins airplane path from ``q0`` to ``q1`` as an :class:`AirplanePath`.

    ``q0``, ``q1``: poses ``[..., 4]`` (x, y, z in metres, heading in radians); ``radius``:
    minimum turn radius in metres; ``max_climb``: maximum climb angle in radians, in
    ``(0, pi/4]``; both broadcastable to the leading shape.
    """
    p0, p1, dz, r, tan_g, sin_g, dt = _prep3d(q0, q1, radius, max_climb)
    base = dubins_path(p0, p1, r)
    big_l = base.length
    length, low = _length_from_2d(big_l, dz, tan_g, sin_g)
    adz = jnp.abs(dz)
    h_target = adz / tan_g
    high = (~low) & (adz >= (big_l + TWO_PI * r) * tan_g)
    medium = (~low) & (~high)
    climb = dz > 0
    prob = _root_problems(base, low, high, climb, h_target, r)
    sol = _solve_root_problems(p0, p1, climb, high, r, prob, dt)
    return _assemble(base, length, low, medium, dz, r, prob, sol)


def sample_airplane_path(q0, path, n):
    """``n`` poses ``[..., n, 4]`` (x, y, z in metres, heading in radians in ``[0, 2 pi)``)
    evenly spaced along an :class:`AirplanePath` flown from ``q0``: helix turns, extra arc
    and Dubins part in flight order, at a constant flight-path angle. ``n`` is a static int.
    """
    dt = _float_dtype(q0, path.segments)
    q0 = jnp.asarray(q0, dt)
    lead = jnp.broadcast_shapes(q0.shape[:-1], jnp.shape(path.length))
    q0 = jnp.broadcast_to(q0, lead + (4,))
    segs = jnp.broadcast_to(jnp.asarray(path.segments, dt), lead + (3,))
    r = jnp.broadcast_to(jnp.asarray(path.radius, dt), lead)
    word = jnp.broadcast_to(path.word, lead)
    climb = jnp.broadcast_to(path.dz, lead) > 0
    wt = _turn_table()[word]
    helix = TWO_PI * jnp.broadcast_to(path.helix_turns, lead).astype(dt) * r
    extra = jnp.broadcast_to(jnp.asarray(path.extra_arc, dt), lead)
    eturn = jnp.broadcast_to(path.extra_turn, lead)
    zero = jnp.zeros_like(helix)
    # Flight order: [start helix, start extra arc, Dubins x3, end extra arc, end helix].
    # The helix shares its circle with the extra arc where there is one, else with the first
    # (climb) or last (descent) arc of the Dubins part; a full turn returns to the same pose
    # either way.
    h_start = jnp.where(eturn != 0, eturn, wt[..., 0])
    h_end = jnp.where(eturn != 0, eturn, wt[..., 2])
    turns = jnp.stack(
        [h_start, eturn, wt[..., 0], wt[..., 1], wt[..., 2], eturn, h_end], axis=-1
    )
    lens = jnp.stack(
        [
            jnp.where(climb, helix, zero),
            jnp.where(climb, extra, zero),
            segs[..., 0],
            segs[..., 1],
            segs[..., 2],
            jnp.where(climb, zero, extra),
            jnp.where(climb, zero, helix),
        ],
        axis=-1,
    )
    x, y, h, s = _sample_chain(q0[..., 0], q0[..., 1], q0[..., 3], turns, lens, r, n)
    total = jnp.sum(lens, axis=-1)[..., None]
    frac = jnp.where(
        total > 0, s / jnp.where(total > 0, total, 1.0), jnp.linspace(0.0, 1.0, n, dtype=dt)
    )
    dz = jnp.broadcast_to(jnp.asarray(path.dz, dt), lead)
    z = q0[..., 2:3] + dz[..., None] * frac
    return jnp.stack([x, y, z, _mod2pi(h, _tiny(dt))], axis=-1)
