"""Dubins car paths in pure JAX, batched over any leading shape.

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

The Dubins airplane (3-D) builds on these in :mod:`mcres.geometry.airplane`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp

#: The six Dubins words, in the order of the ``word`` index.
WORDS = ("LSL", "RSR", "LSR", "RSL", "RLR", "LRL")


TWO_PI = 2.0 * math.pi


# Turn direction of each segment of each word: +1 left (counter-clockwise), -1 right, 0 straight.
_TURNS = ((1, 0, 1), (-1, 0, -1), (1, 0, -1), (-1, 0, 1), (-1, 1, -1), (1, -1, 1))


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


class _Frame(NamedTuple):
    """Poses in the rotated, radius-normalised frame of :func:`_word_params`.

    d: distance from q0 to q1 in radius units (q1 lies on the +x axis).
    alpha, beta: headings of q0, q1 in that frame, radians in ``[0, 2 pi)``.
    sa, sb, ca, cb: ``sin(alpha)``, ``sin(beta)``, ``cos(alpha)``, ``cos(beta)``.
    """

    d: jnp.ndarray
    alpha: jnp.ndarray
    beta: jnp.ndarray
    sa: jnp.ndarray
    sb: jnp.ndarray
    ca: jnp.ndarray
    cb: jnp.ndarray


class _Middles(NamedTuple):
    """Middle segments of the six words and what the end arcs need (:func:`_middle_segments`).

    d_ll, d_rr, p_lr, p_rl: straights of LSL, RSR, LSR, RSL in radius units.
    p_rlr, p_lrl: middle arcs of RLR, LRL in radians.
    psi_ll, psi_rr: directions (radians) of the left-left and right-right centre vectors.
    ang: ``[..., 6]`` the stacked atan2 of the centre vectors and inner tangents.
    ok_lsr, ok_rsl, ok_rlr, ok_lrl: bool feasibility of the four words that can fail.
    """

    d_ll: jnp.ndarray
    d_rr: jnp.ndarray
    p_lr: jnp.ndarray
    p_rl: jnp.ndarray
    p_rlr: jnp.ndarray
    p_lrl: jnp.ndarray
    psi_ll: jnp.ndarray
    psi_rr: jnp.ndarray
    ang: jnp.ndarray
    ok_lsr: jnp.ndarray
    ok_rsl: jnp.ndarray
    ok_rlr: jnp.ndarray
    ok_lrl: jnp.ndarray


def _rotated_frame(q0, q1, r, dt, tiny):
    """Positions divided by the radius, the frame rotated so that q1 lies on the +x axis."""
    rs = jnp.where(r > 0, r, jnp.asarray(tiny, dt))
    dx = q1[..., 0] - q0[..., 0]
    dy = q1[..., 1] - q0[..., 1]
    d = jnp.sqrt(dx * dx + dy * dy) / rs
    theta = jnp.arctan2(dy, dx)
    ab = _mod2pi(jnp.stack([q0[..., 2] - theta, q1[..., 2] - theta], axis=-1), tiny)
    alpha, beta = ab[..., 0], ab[..., 1]
    sin_ab, cos_ab = jnp.sin(ab), jnp.cos(ab)
    sa, sb, ca, cb = sin_ab[..., 0], sin_ab[..., 1], cos_ab[..., 0], cos_ab[..., 1]
    return _Frame(d=d, alpha=alpha, beta=beta, sa=sa, sb=sb, ca=ca, cb=cb)


def _middle_segments(f, tiny):
    """The middle segment of each word from the turning circles' centres, and feasibility."""
    d, sa, sb, ca, cb = f.d, f.sa, f.sb, f.ca, f.cb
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
    return _Middles(
        d_ll=d_ll, d_rr=d_rr, p_lr=p_lr, p_rl=p_rl, p_rlr=p_rlr, p_lrl=p_lrl,
        psi_ll=psi_ll, psi_rr=psi_rr, ang=ang,
        ok_lsr=ok_lsr, ok_rsl=ok_rsl, ok_rlr=ok_rlr, ok_lrl=ok_lrl,
    )


def _end_arcs(f, m, tiny):
    """First and last arcs ``[..., 12]`` (radians), interleaved ``t, q`` per word."""
    alpha, beta, psi_ll, psi_rr = f.alpha, f.beta, m.psi_ll, m.psi_rr
    ang, p_rlr, p_lrl = m.ang, m.p_rlr, m.p_lrl
    # Below this centre distance the direction of the centre vector is rounding noise; any
    # direction gives a valid path then, and the one with no first arc is the shortest.
    same_centre = tiny * (1.0 + f.d)
    lsl_dir = jnp.where(m.d_ll < same_centre, alpha, psi_ll)
    rsr_dir = jnp.where(m.d_rr < same_centre, alpha, psi_rr)
    lsr_dir = ang[..., 2] + ang[..., 4]
    rsl_dir = ang[..., 3] - ang[..., 5]
    return _mod2pi(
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
    f = _rotated_frame(q0, q1, r, dt, tiny)
    m = _middle_segments(f, tiny)
    arcs = _end_arcs(f, m, tiny)
    middle = jnp.stack([m.d_ll, m.d_rr, m.p_lr, m.p_rl, m.p_rlr, m.p_lrl], axis=-1)
    tpq = jnp.stack([arcs[..., 0::2], middle, arcs[..., 1::2]], axis=-1)
    true = jnp.ones_like(f.d, dtype=bool)
    feasible = jnp.stack([true, true, m.ok_lsr, m.ok_rsl, m.ok_rlr, m.ok_lrl], axis=-1)
    return tpq, feasible


def _all_words(q0, q1, radius):
    """Segments in metres ``[..., 6, 3]``, lengths ``[..., 6]`` (inf if infeasible), feasible."""
    q0, q1, r, dt = _prep2d(q0, q1, radius)
    tpq, feasible = _word_params(q0, q1, r, dt)
    seg = r[..., None, None] * tpq
    lengths = jnp.where(feasible, jnp.sum(seg, axis=-1), jnp.asarray(jnp.inf, dt))
    return seg, lengths, feasible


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
