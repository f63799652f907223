"""Dubins car and Dubins airplane paths in pure JAX, batched over any leading shape.

Units and conventions
---------------------
* Lengths, coordinates and radii are in metres; angles are in radians.
* A 2-D pose is an array whose last axis is ``(x, y, heading)``; a 3-D pose (airplane) is
  ``(x, y, z, heading)`` with ``z`` up. Headings are measured counter-clockwise from +x and
  may be given in any range; they are normalised to ``[0, 2 pi)`` internally.
* ``L`` is a left (counter-clockwise) turn, ``R`` a right (clockwise) turn, ``S`` a straight.
  A path is one of the six words in :data:`WORDS`; its ``segments`` are the three segment
  lengths in metres (an arc's length is ``radius * angle``).
* Every function works in the floating dtype of the poses, is jit- and vmap-safe (no Python
  control flow on traced values, fixed-iteration root finding) and never returns NaN for
  finite inputs with ``radius > 0``: infeasible words have length ``+inf``.
* Angles within ``tiny`` (1e-9 rad in float64, 1e-5 in float32) of 0 or 2 pi count as 0,
  and circle centres closer than ``tiny`` radii as coincident: identical poses give length
  0, and a pose ``tiny`` radii behind another counts as coincident with it rather than as a
  full loop away.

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

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

#: The six Dubins words, in the order of the ``word`` index.
WORDS = ("LSL", "RSR", "LSR", "RSL", "RLR", "LRL")
#: The three Dubins airplane altitude cases, in the order of the ``case`` index.
CASES = ("low", "medium", "high")

TWO_PI = 2.0 * math.pi

# Turn direction of each segment of each word: +1 left (counter-clockwise), -1 right, 0 straight.
_TURNS = ((1, 0, 1), (-1, 0, -1), (1, 0, -1), (-1, 0, 1), (-1, 1, -1), (1, -1, 1))

# Bisection settings for the airplane root finds: a coarse scan picks the first sign change,
# then a fixed number of halvings narrows it (jit/vmap safe, no data-dependent loop).
_SCAN_POINTS = 16
_BISECT_STEPS = 60


class DubinsPath(NamedTuple):
    """A 2-D Dubins path.

    word: int32 index into :data:`WORDS`.
    segments: ``[..., 3]`` segment lengths in metres (arcs as arc length, 0 for an
        infeasible word requested explicitly).
    length: total length in metres (``+inf`` for an infeasible word requested explicitly).
    """

    word: jnp.ndarray
    segments: jnp.ndarray
    length: jnp.ndarray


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


# ----------------------------------------------------------------------------------------------
# helpers


def _float_dtype(*xs):
    """The floating dtype to work in: that of the poses, or the default float for integers."""
    dt = jnp.result_type(*xs)
    if not jnp.issubdtype(dt, jnp.floating):
        dt = jnp.result_type(float)
    return dt


def _tiny(dt):
    """Angle (radians) and normalised-distance tolerance below which a quantity counts as 0.

    float32 carries about 7 digits, so its threshold must sit well above its rounding noise.
    """
    bits = jnp.finfo(dt).bits
    if bits >= 64:
        return 1e-9
    if bits >= 32:
        return 1e-5
    return 1e-2


def _residual_tol(dt):
    """Relative residual (of the horizontal length) accepted from a root find."""
    return 1e-8 if jnp.finfo(dt).bits >= 64 else 1e-3


def _mod2pi(a, tiny):
    """``a`` reduced to ``[0, 2 pi)``; values within ``tiny`` of 0 or 2 pi become exactly 0.

    Rounding can turn an angle that is 0 in exact arithmetic into -1e-16, which a plain mod
    would send to 2 pi - 1e-16 (a spurious full loop).
    """
    a = jnp.where(jnp.abs(a) < tiny, jnp.zeros_like(a), a)
    m = jnp.mod(a, TWO_PI)
    return jnp.where(m >= TWO_PI - tiny, jnp.zeros_like(m), m)


def _turn_table():
    return jnp.asarray(_TURNS, dtype=jnp.int32)


def _prep2d(q0, q1, radius):
    dt = _float_dtype(q0, q1)
    q0 = jnp.asarray(q0, dt)
    q1 = jnp.asarray(q1, dt)
    r = jnp.asarray(radius, dt)
    lead = jnp.broadcast_shapes(q0.shape[:-1], q1.shape[:-1], r.shape)
    q0 = jnp.broadcast_to(q0, lead + (3,))
    q1 = jnp.broadcast_to(q1, lead + (3,))
    r = jnp.broadcast_to(r, lead)
    return q0, q1, r, dt


def _word_params(q0, q1, r, dt):
    """Normalised segment parameters ``(t, p, q)`` of the six words and their feasibility.

    Standard formulation (Shkel & Lumelsky 2001, as in A. Walker's dubins library): positions
    divided by the radius, the frame rotated so that q1 lies on the +x axis at distance ``d``;
    ``alpha``, ``beta`` are the headings in that frame. Arcs ``t``, ``q`` (and ``p`` for CCC)
    are angles in radians, the straight ``p`` of CSC is in radius units.
    Returns ``tpq [..., 6, 3]`` and ``feasible [..., 6]``.

    Like transcendental calls are stacked into one call each: XLA then emits the expansion
    of atan2, acos or the angle reduction once, which keeps compile times low.
    """
    tiny = _tiny(dt)
    rs = jnp.where(r > 0, r, jnp.asarray(tiny, dt))
    dx = q1[..., 0] - q0[..., 0]
    dy = q1[..., 1] - q0[..., 1]
    d = jnp.sqrt(dx * dx + dy * dy) / rs
    theta = jnp.arctan2(dy, dx)
    ab = _mod2pi(jnp.stack([q0[..., 2] - theta, q1[..., 2] - theta], axis=-1), tiny)
    alpha, beta = ab[..., 0], ab[..., 1]
    sin_ab, cos_ab = jnp.sin(ab), jnp.cos(ab)
    sa, sb, ca, cb = sin_ab[..., 0], sin_ab[..., 1], cos_ab[..., 0], cos_ab[..., 1]

    # Vectors between the turning circles' centres (radius units, rotated frame): left circle
    # of q0 to left circle of q1 (ll), right to right (rr), left to right (lr), right to left
    # (rl). Taking the norms of these vectors, rather than the textbook squared-norm
    # polynomials, keeps a nearly zero centre distance accurate.
    ll_x, ll_y = d + sa - sb, cb - ca
    rr_x, rr_y = d - sa + sb, ca - cb
    lr_x, lr_y = d + sa + sb, -ca - cb
    rl_x, rl_y = d - sa - sb, ca + cb
    sq = jnp.stack(
        [
            ll_x * ll_x + ll_y * ll_y,
            rr_x * rr_x + rr_y * rr_y,
            lr_x * lr_x + lr_y * lr_y - 4.0,
            rl_x * rl_x + rl_y * rl_y - 4.0,
        ],
        axis=-1,
    )
    roots = jnp.sqrt(jnp.maximum(sq, 0.0))
    d_ll, d_rr, p_lr, p_rl = (roots[..., i] for i in range(4))
    two = jnp.full_like(d, 2.0)
    ang = jnp.arctan2(
        jnp.stack([ll_y, rr_y, lr_y, rl_y, two, two], axis=-1),
        jnp.stack([ll_x, rr_x, lr_x, rl_x, p_lr, p_rl], axis=-1),
    )
    psi_ll, psi_rr = ang[..., 0], ang[..., 1]
    # Inner tangents (LSR, RSL) need centre distance >= 2; CCC words need the middle circle
    # at distance 2 from both end circles, so centre distance <= 4. A slack of `tiny`
    # accepts tangent circles that rounding pushed just outside.
    ok_lsr = sq[..., 2] >= -tiny
    ok_rsl = sq[..., 3] >= -tiny
    cos_mid = jnp.stack([1.0 - sq[..., 1] / 8.0, 1.0 - sq[..., 0] / 8.0], axis=-1)
    ok_rlr = cos_mid[..., 0] >= -1.0 - tiny
    ok_lrl = cos_mid[..., 1] >= -1.0 - tiny
    acos_mid = jnp.arccos(jnp.clip(cos_mid, -1.0, 1.0))
    # Middle arc 2 pi - acos, in [pi, 2 pi]; it is 0 (not a full loop) when the end circles
    # coincide.
    p_mid = jnp.where(acos_mid < tiny, jnp.zeros_like(acos_mid), TWO_PI - acos_mid)
    p_rlr, p_lrl = p_mid[..., 0], p_mid[..., 1]

    # Below this centre distance the direction of the centre vector is rounding noise; any
    # direction gives a valid path then, and the one with no first arc is the shortest.
    same_centre = tiny * (1.0 + d)
    lsl_dir = jnp.where(d_ll < same_centre, alpha, psi_ll)
    rsr_dir = jnp.where(d_rr < same_centre, alpha, psi_rr)
    lsr_dir = ang[..., 2] + ang[..., 4]
    rsl_dir = ang[..., 3] - ang[..., 5]
    arcs = _mod2pi(
        jnp.stack(
            [
                lsl_dir - alpha,
                beta - lsl_dir,
                alpha - rsr_dir,
                rsr_dir - beta,
                lsr_dir - alpha,
                lsr_dir - beta,
                alpha - rsl_dir,
                beta - rsl_dir,
                alpha - psi_rr + 0.5 * p_rlr,
                psi_rr - beta + 0.5 * p_rlr,
                psi_ll - alpha + 0.5 * p_lrl,
                beta - psi_ll + 0.5 * p_lrl,
            ],
            axis=-1,
        ),
        tiny,
    )
    middle = jnp.stack([d_ll, d_rr, p_lr, p_rl, p_rlr, p_lrl], axis=-1)
    tpq = jnp.stack([arcs[..., 0::2], middle, arcs[..., 1::2]], axis=-1)
    true = jnp.ones_like(d, dtype=bool)
    feasible = jnp.stack([true, true, ok_lsr, ok_rsl, ok_rlr, ok_lrl], axis=-1)
    return tpq, feasible


def _all_words(q0, q1, radius):
    """Segments in metres ``[..., 6, 3]``, lengths ``[..., 6]`` (inf if infeasible), feasible."""
    q0, q1, r, dt = _prep2d(q0, q1, radius)
    tpq, feasible = _word_params(q0, q1, r, dt)
    seg = r[..., None, None] * tpq
    lengths = jnp.where(feasible, jnp.sum(seg, axis=-1), jnp.asarray(jnp.inf, dt))
    return seg, lengths, feasible


# ----------------------------------------------------------------------------------------------
# 2-D Dubins paths


def word_lengths(q0, q1, radius):
    """Length in metres of each of the six words (``[..., 6]``, order of :data:`WORDS`).

    ``q0``, ``q1``: poses ``[..., 3]`` (x, y in metres, heading in radians); ``radius``: minimum
    turn radius in metres, broadcastable to the leading shape. Infeasible words are ``+inf``.
    """
    return _all_words(q0, q1, radius)[1]


def path_length(q0, q1, radius):
    """Shortest 2-D Dubins path length in metres from pose ``q0`` to pose ``q1``.

    Poses ``[..., 3]`` (metres, radians); ``radius`` in metres, broadcastable. Returns ``[...]``.
    """
    return jnp.min(word_lengths(q0, q1, radius), axis=-1)


def dubins_path(q0, q1, radius, word=None):
    """The shortest 2-D Dubins path from ``q0`` to ``q1``, or the path of a given word.

    ``q0``, ``q1``: poses ``[..., 3]`` (metres, radians); ``radius``: metres, broadcastable.
    ``word``: None for the shortest path, or an int (array) index into :data:`WORDS`; an
    infeasible requested word gives ``length = inf`` and zero segments.
    """
    seg, lengths, feasible = _all_words(q0, q1, radius)
    if word is None:
        w = jnp.argmin(lengths, axis=-1).astype(jnp.int32)
    else:
        w = jnp.asarray(word, jnp.int32)
        lead = jnp.broadcast_shapes(lengths.shape[:-1], w.shape)
        w = jnp.broadcast_to(w, lead)
        lengths = jnp.broadcast_to(lengths, lead + (6,))
        feasible = jnp.broadcast_to(feasible, lead + (6,))
        seg = jnp.broadcast_to(seg, lead + (6, 3))
    length = jnp.take_along_axis(lengths, w[..., None], axis=-1)[..., 0]
    ok = jnp.take_along_axis(feasible, w[..., None], axis=-1)[..., 0]
    segs = jnp.take_along_axis(seg, w[..., None, None], axis=-2)[..., 0, :]
    segs = jnp.where(ok[..., None], segs, jnp.zeros_like(segs))
    return DubinsPath(word=w, segments=segs, length=length)


def _steps(turn, ds, r):
    """Flying ``ds`` metres (may be negative) with turn ``turn`` (+1 left, -1 right,
    0 straight) at radius ``r``: the heading change (radians), the offset from the start
    heading to the mean heading (radians) and the chord (metres, along the mean heading).

    The chord form (chord ``2 r sin(ds / 2r)`` along the mean heading) stays accurate for
    short arcs, where ``sin(h1) - sin(h0)`` would cancel.
    """
    k = turn.astype(ds.dtype)
    rs = jnp.where(r > 0, r, jnp.ones_like(r))
    half = 0.5 * ds / rs
    chord = jnp.where(turn != 0, 2.0 * rs * jnp.sin(half), ds)
    return 2.0 * k * half, k * half, chord


def _propagate(x, y, h, turn, ds, r):
    """Pose after flying ``ds`` metres (may be negative) with turn ``turn`` at radius ``r``."""
    dh, mean_off, chord = _steps(turn, ds, r)
    mean_h = h + mean_off
    return x + chord * jnp.cos(mean_h), y + chord * jnp.sin(mean_h), h + dh


def _sample_chain(x0, y0, h0, turns, lens, r, n):
    """``n`` evenly spaced poses along a chain of segments, and their distance from the start.

    ``turns``, ``lens``: ``[..., m]`` turn directions and lengths in metres; ``r``: ``[...]``.
    Returns ``x, y, h, s`` each ``[..., n]`` (h not wrapped).
    """
    dt = x0.dtype
    m = turns.shape[-1]
    # Start pose of every segment at once: headings and chord displacements are cumulative
    # sums, so one sin/cos over the m segments replaces m chained propagations.
    dh, mean_off, chord = _steps(turns, lens, r[..., None])
    sh = h0[..., None] + jnp.cumsum(dh, axis=-1) - dh
    mean_h = sh + mean_off
    dx, dy = chord * jnp.cos(mean_h), chord * jnp.sin(mean_h)
    sx = x0[..., None] + jnp.cumsum(dx, axis=-1) - dx
    sy = y0[..., None] + jnp.cumsum(dy, axis=-1) - dy
    start = jnp.cumsum(lens, axis=-1) - lens
    total = jnp.sum(lens, axis=-1)
    s = total[..., None] * jnp.linspace(0.0, 1.0, n, dtype=dt)
    # The segment holding each sample is the last one starting at or before it.
    idx = jnp.sum(start[..., None, :] <= s[..., :, None], axis=-1) - 1
    idx = jnp.clip(idx, 0, m - 1)

    def take(a):
        return jnp.take_along_axis(a, idx, axis=-1)

    local = jnp.clip(s - take(start), 0.0, None)
    local = jnp.minimum(local, take(lens))
    x, y, h = _propagate(take(sx), take(sy), take(sh), take(turns), local, r[..., None])
    return x, y, h, s


def sample_path(q0, path, radius, n):
    """``n`` poses ``[..., n, 3]`` (metres, radians in ``[0, 2 pi)``) evenly spaced along a
    :class:`DubinsPath` flown from ``q0`` at turn radius ``radius`` (metres); the first is
    ``q0``, the last the path's end pose. ``n`` is a static int.
    """
    dt = _float_dtype(q0, path.segments)
    q0 = jnp.asarray(q0, dt)
    segs = jnp.asarray(path.segments, dt)
    r = jnp.asarray(radius, dt)
    lead = jnp.broadcast_shapes(q0.shape[:-1], segs.shape[:-1], jnp.shape(path.word), r.shape)
    q0 = jnp.broadcast_to(q0, lead + (3,))
    segs = jnp.broadcast_to(segs, lead + (3,))
    r = jnp.broadcast_to(r, lead)
    turns = _turn_table()[jnp.broadcast_to(path.word, lead)]
    x, y, h, _ = _sample_chain(q0[..., 0], q0[..., 1], q0[..., 2], turns, segs, r, n)
    return jnp.stack([x, y, _mod2pi(h, _tiny(dt))], axis=-1)


# ----------------------------------------------------------------------------------------------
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
    turns = _turn_table()
    tol = _residual_tol(dt)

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

    x_p, res_p, (word_p, seg_p), found_p = _scan_bisect(horizontal_of, lo_p, hi_p, tgt_p, dt)
    ok_p = found_p & (jnp.abs(res_p) <= tol * (tgt_p + r_p))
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
    phi = jnp.where(widen, zero, x_sel)
    dp_word = pick(word_p)
    dp_seg = pick(seg_p)
    dp_len = jnp.sum(dp_seg, axis=-1)
    has_arc = (~low) & (phi > 0)

    case = jnp.where(low, 0, jnp.where(medium, 1, 2)).astype(jnp.int32)
    word = jnp.where(low, base.word, dp_word)
    segments = jnp.where(low[..., None], base.segments, dp_seg)
    radius_used = jnp.where(low, r, rad)
    extra_arc = jnp.where(has_arc, r * phi, zero)
    horizontal = jnp.where(low, big_l, TWO_PI * k * rad + extra_arc + dp_len)
    ok = jnp.where(low, True, jnp.any(ok_p, axis=-1))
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
        extra_turn=jnp.where(has_arc, s_turn, 0).astype(jnp.int32),
    )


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
