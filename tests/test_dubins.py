"""Tests of mcres.geometry.dubins and .airplane against independent truths.

The 2-D reference below builds each word from its turning circles and their tangent lines
(plain numpy, world frame), not from the normalised (d, alpha, beta) formulas the module uses.
Sampled paths are checked by where they end, closed-form cases by their known lengths, the
Dubins airplane by the case formulas of Owen, Beard & McLain (2014).

Every jitted function is called with a few fixed shapes so that each compiles once.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mcres.geometry import airplane as air
from mcres.geometry import dubins as db

TWO_PI = 2.0 * math.pi
N_PAIRS = 384  # random 2-D pose pairs (and the padded batch size of run_d2)
N_AIR = 384  # airplane batch
N_SAMPLES = 257  # points sampled along a 2-D path
N_AIR_SAMPLES = 1025  # points sampled along an airplane path (helices are long)


def x64():
    """Context manager enabling float64 (the API moved between jax versions)."""
    if hasattr(jax, "enable_x64"):
        return jax.enable_x64(True)
    from jax.experimental import enable_x64  # pragma: no cover

    return enable_x64()  # pragma: no cover


def wrap(a):
    """Angle difference reduced to [-pi, pi)."""
    return np.mod(np.asarray(a) + math.pi, TWO_PI) - math.pi


# ----------------------------------------------------------------------------------------------
# independent numpy reference: circles and tangent lines in the world frame


def _m(a):
    return np.mod(a, TWO_PI)


def _centre(x, y, h, r, side):
    """Centre of the left (side=+1) or right (side=-1) turning circle of a pose."""
    return x - side * r * np.sin(h), y + side * r * np.cos(h)


def ref_words(q0, q1, r):
    """Per-word lengths ``[N, 8]``: LSL, RSR, LSR, RSL, RLR (two middle circles), LRL (two).

    Infeasible entries are inf.
    """
    q0 = np.asarray(q0, float)
    q1 = np.asarray(q1, float)
    r = np.broadcast_to(np.asarray(r, float), q0.shape[:-1])
    x0, y0, h0 = q0[..., 0], q0[..., 1], q0[..., 2]
    x1, y1, h1 = q1[..., 0], q1[..., 1], q1[..., 2]
    out = []
    # CSC words
    for s0, s1 in ((1, 1), (-1, -1), (1, -1), (-1, 1)):
        ax, ay = _centre(x0, y0, h0, r, s0)
        bx, by = _centre(x1, y1, h1, r, s1)
        vx, vy = bx - ax, by - ay
        dist = np.hypot(vx, vy)
        if s0 == s1:
            straight = dist
            psi = np.arctan2(vy, vx)
            ok = np.ones_like(dist, bool)
        else:
            ok = dist >= 2 * r
            straight = np.sqrt(np.maximum(dist**2 - 4 * r**2, 0.0))
            # inner tangent: the line makes an angle atan(2 r / straight) with the centre line
            psi = np.arctan2(vy, vx) + s0 * np.arctan2(2 * r, straight)
        first = _m(s0 * (psi - h0))
        last = _m(s1 * (h1 - psi))
        out.append(np.where(ok, r * first + straight + r * last, np.inf))
    # CCC words, both positions of the middle circle
    for s in (-1, 1):  # RLR then LRL
        ax, ay = _centre(x0, y0, h0, r, s)
        bx, by = _centre(x1, y1, h1, r, s)
        vx, vy = bx - ax, by - ay
        dist = np.hypot(vx, vy)
        ok = dist <= 4 * r
        half = np.arccos(np.clip(dist / (4 * r), -1, 1))
        for sg in (1, -1):
            phi = np.arctan2(vy, vx) + sg * half
            mx, my = ax + 2 * r * np.cos(phi), ay + 2 * r * np.sin(phi)
            phi2 = np.arctan2(by - my, bx - mx)
            ha = phi + s * math.pi / 2  # heading where the first circle meets the middle one
            hb = phi2 - s * math.pi / 2  # heading where the middle circle meets the last one
            arcs = _m(s * (ha - h0)) + _m(-s * (hb - ha)) + _m(s * (h1 - hb))
            out.append(np.where(ok, r * arcs, np.inf))
    return np.stack(out, axis=-1)


def random_pairs(rng, n, spread=4.0):
    """Pose pairs with positions within ``spread`` radii, so every word shows up."""
    r = rng.uniform(0.5, 20.0, n)
    q0 = np.c_[rng.uniform(-1, 1, (n, 2)) * spread * r[:, None], rng.uniform(-7, 7, n)]
    q1 = np.c_[rng.uniform(-1, 1, (n, 2)) * spread * r[:, None], rng.uniform(-7, 7, n)]
    return q0, q1, r


# ----------------------------------------------------------------------------------------------
# jitted functions, each called with one shape per dtype so that it compiles once


@jax.jit
def _d2(q0, q1, r):
    """Everything 2-D for a batch ``[N]``: each word's length and samples ``[N, 6, n, 3]``,
    ``word_lengths``, the shortest path and its samples, and ``path_length``."""
    words = jnp.arange(6)
    paths = db.dubins_path(q0[:, None, :], q1[:, None, :], r[:, None], word=words)
    best = db.dubins_path(q0, q1, r)
    return {
        "word_len": paths.length,
        "word_pts": db.sample_path(q0[:, None, :], paths, r[:, None], N_SAMPLES),
        "word_lengths": db.word_lengths(q0, q1, r),
        "best": best,
        "best_pts": db.sample_path(q0, best, r, 9),
        "length": db.path_length(q0, q1, r),
    }


def run_d2(q0, q1, r):
    """``_d2`` in float64 on a batch padded to ``N_PAIRS`` rows, cut back to its length."""
    n = len(q0)
    assert n <= N_PAIRS
    pad = N_PAIRS - n
    q0p = np.concatenate([q0, np.zeros((pad, 3))])
    q1p = np.concatenate([q1, np.tile([[5.0, 1.0, 2.0]], (pad, 1))])
    rp = np.concatenate([np.broadcast_to(r, (n,)), np.ones(pad)])
    with x64():
        out = _d2(q0p, q1p, rp)
    return jax.tree_util.tree_map(lambda v: np.asarray(v)[:n], out)


_path_length = jax.jit(db.path_length)


@jax.jit
def _airplane(q0, q1, r, gamma):
    p = air.airplane_path(q0, q1, r, gamma)
    pts = air.sample_airplane_path(q0, p, N_AIR_SAMPLES)
    return p, pts, air.airplane_path_length(q0, q1, r, gamma)


@pytest.fixture(scope="module")
def pairs():
    rng = np.random.default_rng(20140601)
    q0, q1, r = random_pairs(rng, N_PAIRS)
    return q0, q1, r, run_d2(q0, q1, r)


# ----------------------------------------------------------------------------------------------
# 2-D Dubins


def test_every_word_ends_on_q1_and_has_its_length(pairs):
    q0, q1, r, out = pairs
    lengths, pts, wl = out["word_len"], out["word_pts"], out["word_lengths"]
    feasible = np.isfinite(lengths)
    assert feasible.sum(axis=0).min() > 20  # every word is exercised
    np.testing.assert_array_equal(lengths, wl)
    end = pts[:, :, -1, :]
    pos_err = np.hypot(end[..., 0] - q1[:, None, 0], end[..., 1] - q1[:, None, 1])
    head_err = np.abs(wrap(end[..., 2] - q1[:, None, 2]))
    assert np.all(pos_err[feasible] <= 1e-6 * np.broadcast_to(r[:, None], pos_err.shape)[feasible])
    assert np.all(head_err[feasible] <= 1e-6)
    start = pts[:, :, 0, :]
    assert np.allclose(start[..., :2], q0[:, None, :2], atol=1e-9 * r.max())
    # the samples trace a curve as long as the reported length (chords of short arcs)
    steps = np.linalg.norm(np.diff(pts[..., :2], axis=2), axis=-1)
    polyline = steps.sum(axis=-1)
    np.testing.assert_allclose(polyline[feasible], lengths[feasible], rtol=1e-3)
    # evenly spaced: no chord longer than the arc length between samples
    assert np.all(steps.max(axis=-1)[feasible] <= lengths[feasible] / (N_SAMPLES - 1) * (1 + 1e-9))
    assert np.all(np.isfinite(pts))


def test_word_lengths_match_reference(pairs):
    q0, q1, r, out = pairs
    wl = out["word_lengths"]
    ref = ref_words(q0, q1, r)
    # CSC words are unique: same feasibility, same length
    csc_ok = np.isfinite(ref[:, :4])
    np.testing.assert_array_equal(np.isfinite(wl[:, :4]), csc_ok)
    np.testing.assert_allclose(wl[:, :4][csc_ok], ref[:, :4][csc_ok], rtol=1e-9, atol=1e-9)
    # CCC words: the module's is one of the two middle-circle positions
    for j, cols in ((4, [4, 5]), (5, [6, 7])):
        ok = np.isfinite(ref[:, cols[0]])
        np.testing.assert_array_equal(np.isfinite(wl[:, j]), ok)
        dev = np.min(np.abs(wl[ok, j][:, None] - ref[ok][:, cols]), axis=-1)
        assert np.all(dev <= 1e-9 * r[ok] + 1e-9 * wl[ok, j])


def test_shortest_is_min_over_reference_words(pairs):
    q0, q1, r, out = pairs
    best, pl = out["best"], out["length"]
    ref = ref_words(q0, q1, r).min(axis=-1)
    np.testing.assert_allclose(pl, ref, rtol=1e-9)
    np.testing.assert_allclose(best.length, ref, rtol=1e-9)
    np.testing.assert_allclose(best.segments.sum(-1), ref, rtol=1e-9)
    assert np.all(pl >= np.hypot(*(q1 - q0)[:, :2].T) * (1 - 1e-12))
    assert set(np.unique(best.word)) == set(range(6))


def _closed_form_cases():
    """(q0, q1, radius, expected length) with lengths known in closed form."""
    cases = []
    for h in (0.3, -2.0, 0.0):
        c, s = math.cos(h), math.sin(h)
        x, y, r = 12.0, -4.0, 7.5
        cases.append(((x, y, h), (x + 40 * c, y + 40 * s, h), r, 40.0))  # straight ahead
        left = (-s, c)
        # half circles: q1 2 R to the left (right) with the heading reversed
        for side in (1, -1):
            q1 = (x + side * 2 * r * left[0], y + side * 2 * r * left[1], h + side * math.pi)
            cases.append(((x, y, h), q1, r, math.pi * r))
        # quarter turn left: end on the left circle, heading turned by pi/2
        cx, cy = x + r * left[0], y + r * left[1]
        h1 = h + math.pi / 2
        q1 = (cx + r * math.sin(h1), cy - r * math.cos(h1), h1)
        cases.append(((x, y, h), q1, r, math.pi * r / 2))
        # directly behind, same heading, more than 4 R back: two half turns and the straight
        cases.append(((x, y, h), (x - 5 * r * c, y - 5 * r * s, h), r, 5 * r + TWO_PI * r))
        cases.append(((x, y, h), (x, y, h), r, 0.0))  # same pose
    return cases


def test_closed_form_lengths():
    cases = _closed_form_cases()
    q0 = np.array([c[0] for c in cases])
    q1 = np.array([c[1] for c in cases])
    r = np.array([c[2] for c in cases])
    want = np.array([c[3] for c in cases])
    out = run_d2(q0, q1, r)
    np.testing.assert_allclose(out["length"], want, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(out["best"].length, want, rtol=1e-12, atol=1e-9)
    end = out["best_pts"][:, -1]
    assert np.all(np.hypot(*(end[:, :2] - q1[:, :2]).T) <= 1e-6 * r)
    assert np.all(np.abs(wrap(end[:, 2] - q1[:, 2])) <= 1e-6)


def test_scaling_2d(pairs):
    q0, q1, r, out = pairs
    for s in (3.7, 0.01):
        scale = np.array([s, s, 1.0])
        scaled = run_d2(q0 * scale, q1 * scale, r * s)
        np.testing.assert_allclose(scaled["length"], s * out["length"], rtol=1e-9)
        np.testing.assert_allclose(scaled["word_lengths"], s * out["word_lengths"], rtol=1e-9)


def _edge_pairs():
    """Pose pairs at the edges (radius 1): wrap-around headings, coincident poses, tangent
    circles. Returns q0, q1 and the expected length (nan where only the reference is known).
    """
    heads = [0.0, TWO_PI - 1e-12, -1e-12, 1e-12, TWO_PI]
    rows = []
    for a in heads:  # coincident, same heading up to 1e-12
        for b in heads:
            rows.append(((1.0, -2.0, a), (1.0, -2.0, b), 0.0))
    for a, b in ((0.0, math.pi), (-1e-12, math.pi / 2), (TWO_PI - 1e-12, -math.pi / 2)):
        rows.append(((0.0, 0.0, a), (0.0, 0.0, b), math.nan))  # coincident, other heading
    for a in heads:
        rows.append(((0.0, 0.0, a), (1e-10, 0.0, a), 1e-10))  # nearly coincident, ahead
        rows.append(((0.0, 0.0, a), (-1e-10, 0.0, a), math.nan))  # nearly coincident, behind
        rows.append(((0.0, 0.0, a), (0.0, 2.0, a + math.pi), math.pi))  # left circles coincide
        rows.append(((0.0, 0.0, a), (4.0, 0.0, a), 4.0))  # straight ahead, zero arcs
    # left circle of q0 and right circle of q1 tangent (centre distance exactly 2)
    for phi in (0.3, 2.0, -1.0):
        cx, cy = 2 * math.cos(phi), 1.0 + 2 * math.sin(phi)
        h1 = phi + 1.1
        rows.append(((0.0, 0.0, 0.0), (cx - math.sin(h1), cy + math.cos(h1), h1), math.nan))
    # right circles 4 apart: the middle circle of RLR touches both
    for h1 in (0.0, 1.0, -2.5):
        cx, cy = 4.0 * math.cos(0.7), -1.0 + 4.0 * math.sin(0.7)
        rows.append(((0.0, 0.0, 0.0), (cx - math.sin(h1), cy + math.cos(h1), h1), math.nan))
    q0, q1, want = zip(*rows)
    return np.array(q0), np.array(q1), np.array(want)


def _scaled(q, radii):
    """Poses ``q [M, 3]`` at radius 1 scaled to each radius of ``radii [...]``: ``[..., M, 3]``."""
    pos = q[..., :2] * np.asarray(radii)[..., None, None]
    head = np.broadcast_to(q[..., 2:], pos.shape[:-1] + (1,))
    return np.concatenate([pos, head], axis=-1)


def test_edges_finite_jit_vmap():
    q0, q1, want = _edge_pairs()
    radii = np.array([[1.0, 2.5, 10.0], [0.3, 7.0, 100.0]])  # batch shape (2, 3)
    Q0, Q1 = _scaled(q0, radii), _scaled(q1, radii)
    R = np.broadcast_to(radii[..., None], Q0.shape[:-1])
    with x64():
        vl = np.asarray(jax.jit(jax.vmap(jax.vmap(db.path_length)))(Q0, Q1, R))
    assert vl.shape == (2, 3, len(q0))
    out = run_d2(Q0.reshape(-1, 3), Q1.reshape(-1, 3), R.reshape(-1))
    jl = out["length"].reshape(vl.shape)
    assert np.all(np.isfinite(jl)) and np.all(jl >= 0)
    np.testing.assert_allclose(vl, jl, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(out["best"].length.reshape(vl.shape), jl, rtol=1e-12, atol=1e-12)
    assert np.all(np.isfinite(out["word_lengths"]) | np.isposinf(out["word_lengths"]))
    known = np.isfinite(want)
    assert np.all(np.abs(jl - want * R)[..., known] <= 1e-9 * R[..., known] * (1 + want[known]))
    assert np.all(jl[..., want == 0] == 0.0)
    # never longer than the reference's best (which may miss a tangent path) ...
    ref = ref_words(Q0, Q1, R).min(axis=-1)
    assert np.all(jl <= ref + 1e-6 * R)
    # ... and really a path: the shortest and every feasible word end on q1
    flat1, flat_r = Q1.reshape(-1, 3), R.reshape(-1)
    checks = (
        (out["best_pts"][:, None], out["best"].length[:, None]),
        (out["word_pts"], out["word_len"]),
    )
    for pts, lengths in checks:
        assert np.all(np.isfinite(pts))
        end = pts[:, :, -1]
        feasible = np.isfinite(lengths)
        err = np.hypot(end[..., 0] - flat1[:, None, 0], end[..., 1] - flat1[:, None, 1])
        assert np.all((err <= 1e-6 * flat_r[:, None])[feasible])
        assert np.all((np.abs(wrap(end[..., 2] - flat1[:, None, 2])) <= 1e-6)[feasible])


@pytest.fixture(scope="module")
def large_batch():
    rng = np.random.default_rng(7)
    n = 10_000
    q0 = np.c_[rng.uniform(-1e3, 1e3, (n, 2)), rng.uniform(-10, 10, n)]
    q1 = np.c_[rng.uniform(-1e3, 1e3, (n, 2)), rng.uniform(-10, 10, n)]
    with x64():
        out = np.asarray(_path_length(q0, q1, 60.0))
    return q0, q1, out


def test_large_batch_runs(large_batch):
    q0, q1, out = large_batch
    assert out.shape == (10_000,)
    assert np.all(np.isfinite(out))
    assert np.all(out >= np.hypot(*(q1 - q0)[:, :2].T) * (1 - 1e-12))


def test_float32(large_batch):
    q0, q1, l64 = large_batch
    # jax's default 32-bit configuration
    l32 = _path_length(q0.astype(np.float32), q1.astype(np.float32), np.float32(60.0))
    assert l32.dtype == jnp.float32
    assert np.all(np.isfinite(np.asarray(l32)))
    np.testing.assert_allclose(np.asarray(l32), l64, rtol=1e-3)


# ----------------------------------------------------------------------------------------------
# Dubins airplane


def _airplane_batch(seed=5):
    """A batch at and between the case boundaries, climbing and descending.

    Returns q0, q1 ``[N_AIR, 4]``, radius, gamma, the reference 2-D length and expected case.
    """
    rng = np.random.default_rng(seed)
    variants = [  # (which boundary, factor, expected case)
        ("low", 0.0, 0),
        ("low", 0.5, 0),
        ("low", 1 - 1e-6, 0),
        ("low", 1 + 1e-6, 1),
        ("mid", 0.5, 1),
        ("high", 1 - 1e-6, 1),
        ("high", 1 + 1e-6, 2),
        ("high", 3.7, 2),
    ]
    n_base = N_AIR // len(variants)
    q0, q1, r = random_pairs(rng, n_base, spread=6.0)
    gamma = rng.uniform(0.05, math.pi / 4, n_base)
    length2d = ref_words(q0, q1, r).min(axis=-1)
    lo = length2d * np.tan(gamma)
    hi = (length2d + TWO_PI * r) * np.tan(gamma)
    sign = np.where(np.arange(n_base) % 2 == 0, 1.0, -1.0)
    z0 = rng.uniform(-100, 100, n_base)
    rows = []
    for which, f, case in variants:
        dz = {"low": f * lo, "high": f * hi, "mid": lo + f * (hi - lo)}[which] * sign
        a = np.c_[q0[:, :2], z0, q0[:, 2]]
        b = np.c_[q1[:, :2], z0 + dz, q1[:, 2]]
        rows.append((a, b, r, gamma, length2d, np.full(n_base, case)))
    return tuple(np.concatenate(col) for col in zip(*rows))


@pytest.fixture(scope="module")
def airplane_batch():
    q0, q1, r, gamma, length2d, case = _airplane_batch()
    with x64():
        path, pts, apl = _airplane(q0, q1, r, gamma)
    return q0, q1, r, gamma, length2d, case, path, np.asarray(pts), np.asarray(apl)


def test_airplane_cases_and_lengths(airplane_batch):
    q0, q1, r, gamma, length2d, case, path, _, apl = airplane_batch
    np.testing.assert_array_equal(np.asarray(path.case), case)
    np.testing.assert_allclose(np.asarray(path.length_2d), length2d, rtol=1e-9)
    dz = q1[:, 2] - q0[:, 2]
    want = np.where(case == 0, np.hypot(length2d, dz), np.abs(dz) / np.sin(gamma))
    np.testing.assert_allclose(np.asarray(path.length), want, rtol=1e-9)
    np.testing.assert_allclose(apl, want, rtol=1e-9)
    high = case == 2
    k = np.floor((np.abs(dz) / np.tan(gamma) - length2d) / (TWO_PI * r))
    np.testing.assert_array_equal(np.asarray(path.helix_turns)[high], k[high])
    np.testing.assert_array_equal(np.asarray(path.helix_turns)[~high], 0)
    assert np.all(np.asarray(path.radius) >= r * (1 - 1e-12))
    np.testing.assert_array_equal(np.asarray(path.radius)[~high], r[~high])
    assert set(np.asarray(path.word)[case == 0]) <= set(range(6))


def test_airplane_geometry(airplane_batch):
    q0, q1, r, gamma, length2d, case, path, pts, _ = airplane_batch
    ok = np.asarray(path.ok)
    assert ok[case == 0].all()
    assert ok.mean() >= 0.95
    dz = q1[:, 2] - q0[:, 2]
    horizontal = np.asarray(path.horizontal_length)
    want_h = np.where(case == 0, length2d, np.abs(dz) / np.tan(gamma))
    np.testing.assert_allclose(horizontal[ok], want_h[ok], rtol=1e-7)
    # never steeper than the limit, even where a root find failed
    assert np.all(horizontal >= want_h * (1 - 1e-9))
    assert np.all(np.abs(np.asarray(path.climb_angle)) <= gamma * (1 + 1e-9))
    # samples end on q1 (position, altitude, heading) in every case
    assert np.all(np.isfinite(pts))
    end = pts[:, -1]
    assert np.all(np.linalg.norm(end[:, :3] - q1[:, :3], axis=-1) <= 1e-6 * r)
    assert np.all(np.abs(wrap(end[:, 3] - q1[:, 3])) <= 1e-6)
    np.testing.assert_allclose(pts[:, 0, :3], q0[:, :3], atol=1e-9)
    # and trace a curve as long as the 3-D length
    polyline = np.linalg.norm(np.diff(pts[..., :3], axis=1), axis=-1).sum(-1)
    np.testing.assert_allclose(polyline[ok], np.asarray(path.length)[ok], rtol=2e-3)
    # helix turns and widened radius (high) or extra arc (medium) are really flown
    medium = (case == 1) & ok
    assert np.all(np.asarray(path.extra_arc)[medium] > 0)
    assert np.all(np.asarray(path.extra_turn)[medium] != 0)


def test_airplane_scaling(airplane_batch):
    q0, q1, r, gamma, _, case, path, _, _ = airplane_batch
    s = 2.5
    with x64():
        scale = np.array([s, s, s, 1.0])
        scaled, _, apl = _airplane(q0 * scale, q1 * scale, r * s, gamma)
    np.testing.assert_allclose(np.asarray(scaled.length), s * np.asarray(path.length), rtol=1e-9)
    np.testing.assert_allclose(np.asarray(apl), s * np.asarray(path.length), rtol=1e-9)
    np.testing.assert_array_equal(np.asarray(scaled.case), case)
    np.testing.assert_array_equal(np.asarray(scaled.helix_turns), np.asarray(path.helix_turns))
    both = np.asarray(path.ok) & np.asarray(scaled.ok)
    radius, scaled_radius = np.asarray(path.radius), np.asarray(scaled.radius)
    np.testing.assert_allclose(scaled_radius[both], s * radius[both], rtol=1e-6)


def test_airplane_edges_and_float32(airplane_batch):
    q0, q1, r, gamma, _, _, _, _, _ = airplane_batch
    e0, e1, _ = _edge_pairs()
    m = len(e0)
    a, b = q0.copy(), q1.copy()
    a[:m] = np.c_[e0[:, :2] * r[:m, None], np.zeros(m), e0[:, 2]]
    dz = np.array([0.0, 1e-9, 0.3, 3.0, 40.0, -40.0, -0.2])[np.arange(m) % 7] * r[:m]
    b[:m] = np.c_[e1[:, :2] * r[:m, None], dz, e1[:, 2]]
    with x64():
        path, pts, apl = _airplane(a, b, r, gamma)
        f32 = [v.astype(np.float32) for v in (a, b, r, gamma)]
        p32, pts32, apl32 = _airplane(*f32)
    for p, s, l in ((path, pts, apl), (p32, pts32, apl32)):
        for field in p:
            assert np.all(np.isfinite(np.asarray(field, dtype=float)))
        assert np.all(np.isfinite(np.asarray(s)))
        assert np.all(np.isfinite(np.asarray(l)))
    assert p32.length.dtype == jnp.float32 and pts32.dtype == jnp.float32
    # identical poses give a zero-length path
    same = np.all(a == b, axis=-1)
    assert same.any()
    assert np.all(np.asarray(path.length)[same] == 0.0)
    # edge lanes end on q1 and are never steeper than the limit
    end = np.asarray(pts)[:, -1]
    assert np.all(np.linalg.norm(end[:, :3] - b[:, :3], axis=-1) <= 1e-6 * r)
    assert np.all(np.abs(np.asarray(path.climb_angle)) <= gamma * (1 + 1e-9))
    # float32 agrees with float64 away from the near-coincident edge lanes
    rest = slice(m, None)
    length = np.asarray(path.length)
    np.testing.assert_allclose(np.asarray(p32.length)[rest], length[rest], rtol=1e-3)
    np.testing.assert_allclose(np.asarray(apl32)[rest], length[rest], rtol=1e-3)
    end32 = np.asarray(pts32)[rest, -1].astype(float)
    assert np.all(np.linalg.norm(end32[:, :3] - b[rest, :3], axis=-1) <= 1e-3 * r[rest])
    # vmap over a (2, 3, ...) batch
    sl = slice(0, 6 * 8)
    A, B = a[sl].reshape(2, 3, 8, 4), b[sl].reshape(2, 3, 8, 4)
    R, G = r[sl].reshape(2, 3, 8), gamma[sl].reshape(2, 3, 8)
    with x64():
        vl = jax.jit(jax.vmap(jax.vmap(air.airplane_path_length)))(A, B, R, G)
    assert vl.shape == (2, 3, 8)
    np.testing.assert_allclose(np.asarray(vl).reshape(-1), np.asarray(apl)[sl], rtol=1e-12)
