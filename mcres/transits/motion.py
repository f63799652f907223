"""In-phase transitions (SPEC 6): when a moving UAV arrives, and how far it flies.

The UAVs of level ``l`` circle counter-clockwise at speed ``v`` in phase: a UAV over a cell
with centre ``c`` is at ``c + r_l (cos phi, sin phi)`` with heading ``phi + pi/2`` and
``phi = phi_l(t) = psi_l + (v / r_l) t``. Failures happen at ``t = 0``, when level 1 is at
phase ``phi_0``. The rules (SPEC 3) say where each UAV ends; a UAV that ends above level 1
(a *mover*; moves always go up, so nobody else moves) flies once, from its break-off pose on
its level-1 circle at ``t = 0`` along one Dubins airplane path
(:func:`mcres.geometry.airplane.airplane_path_length`) to a join-in pose tangent to its destination
circle, and joins at the phase the destination level has when it gets there.

Arrival. Joining at phase ``theta`` means arriving at ``T = r_l (theta - psi_l) / v``; the path
of length ``D(theta)`` fits when ``D(theta) <= v T``. The arrival is the earliest fitting
``T > 0``, found on a grid: ``theta`` is sampled at ``phase_grid * OVERSAMPLE`` points per turn,
unrolled over as many turns as it takes; at the first sample where the path fits, the
crossing of ``r_l (theta - psi_l) - D(theta)`` is refined by linear interpolation from the
sample before, and kept if the exact length fits there (to within ``FIT_TOLERANCE``, 10 ppm,
and 1 mm: float32 round-off), else the sample is used. So every
arrival is feasible and in phase by construction, and it is at most one grid step (``2 pi /
(phase_grid * OVERSAMPLE)`` of the destination's phase) later than the exact earliest
crossing, unless the path fits only inside a window narrower than one grid step.

Slack. At an exact crossing ``D = v T``. Otherwise (the refinement's residual, or where
``D`` jumps) the excess ``v T - D`` is flown off by stretching the path's climb over the same
ground track: a shallower climb with a level stretch in the low-altitude case, a wider
helix in the high-altitude case, a longer extra arc in the medium case (the three knobs
Owen, Beard & McLain use to fit a required length). The distance flown is ``v T``.

Phase reference. Everyone starts at level 1, so every destination level is empty at ``t = 0``:
its movers choose ``psi_l`` among the ``phase_grid`` values ``2 pi m / phase_grid`` to minimise
their latest arrival (ties: the smallest ``m``). Recovery time is the latest arrival over all
levels (0 without movers); distance is the sum of ``v T`` over the movers.
"""

from __future__ import annotations

import functools
import math
import threading
from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from ..geometry.airplane import airplane_path_length
from ..geometry.levels import altitude, loiter_radius
from ..util.arrays import pad_rows, power_of_two

#: Join phases sampled per turn, per value of the phase grid (see the module docstring).
OVERSAMPLE = 2


#: Items per batch of :func:`arrivals` (per device): one shape, one program.
BATCH = 256


#: A path fits the time available to within this relative shortfall (and 1 mm): float32
#: round-off at an exact crossing must not decide between the crossing and the next sample.
FIT_TOLERANCE = 1e-5


@dataclass(frozen=True)
class Motion:
    """The numbers a transition depends on (metres, seconds, radians; index ``l-1`` is level ``l``)."""

    speed: float
    turn_radius: float
    climb: float
    leaf_side: float
    radius: tuple[float, ...]
    altitude: tuple[float, ...]
    phase_grid: int
    failure_phase: float | None  # None: random per trial among the grid values

    @classmethod
    def of(cls, config, leaf_side: float) -> "Motion":
        v, t, L = config.vehicle, config.transitions, config.packing.levels
        return cls(
            speed=v.speed, turn_radius=v.min_turn_radius, climb=math.radians(v.max_climb_deg),
            leaf_side=leaf_side,
            radius=tuple(loiter_radius(v, level) for level in range(1, L + 1)),
            altitude=tuple(altitude(v, level) for level in range(1, L + 1)),
            phase_grid=t.phase_grid, failure_phase=t.failure_phase)

    def turns(self, level: int) -> int:
        """Turns of join phase that reach a fit for every class of destination ``level``.

        Offsets stay below ``5 * 2^(l-1)`` half leaf sides per axis (see ClassTables); a
        shortest Dubins path is at most the distance plus ``4 pi R``.
        """
        reach = math.hypot(1, 1) * 5 * 2 ** (level - 1) * self.leaf_side / 2
        flat = reach + self.radius[0] + self.radius[level - 1] + 4 * math.pi * self.turn_radius
        dz = self.altitude[level - 1] - self.altitude[0]
        longest = max(math.hypot(flat, dz), dz / math.sin(self.climb))
        return power_of_two(2 + math.ceil(longest / (2 * math.pi * self.radius[level - 1])))

    @property
    def phases(self) -> np.ndarray:
        """The ``psi`` grid (and the random failure phases), radians."""
        return 2 * np.pi * np.arange(self.phase_grid) / self.phase_grid

    @property
    def row_phases(self) -> np.ndarray:
        """The failure phases of a class table's rows (see the module docstring)."""
        if self.failure_phase is None:
            return self.phases
        return self.failure_phase - np.pi / 2 * np.arange(4)


def _join_poses(centre, radius, altitude, theta):
    """Poses ``[..., 4]`` tangent to circles (counter-clockwise) at phases ``theta``."""
    x = centre[..., 0] + radius * jnp.cos(theta)
    y = centre[..., 1] + radius * jnp.sin(theta)
    zero = jnp.zeros_like(x)
    return jnp.stack([x, y, zero + altitude, zero + theta + jnp.pi / 2], axis=-1)


@partial(jax.jit, static_argnames=("samples",))
def _lengths(start, centre, radius, altitude, turn_radius, climb, *, samples):
    """``D[b, j]``: path length of item ``b`` to its circle at phase ``2 pi j / samples``."""
    theta = 2 * jnp.pi * jnp.arange(samples, dtype=jnp.float32) / samples
    col = lambda x: x[:, None]  # noqa: E731
    join = _join_poses(centre[:, None, :], col(radius), col(altitude), theta[None, :])
    return airplane_path_length(start[:, None, :], join, turn_radius, climb)


@partial(jax.jit, static_argnames=("n_phase", "turns"))
def _arrivals(start, centre, radius, altitude, D, turn_radius, climb, speed, *, n_phase, turns):
    """Arrival ``T[b, m]`` (s), path length (m) and join phase for ``psi = 2 pi m / n_phase``.

    ``D`` from :func:`_lengths`; ``turns`` must cover ``2 pi`` plus the longest path (in
    phase) plus one sample, so that every ``psi`` meets a fitting sample.
    """
    S = D.shape[1]
    col = lambda x: x[:, None]  # noqa: E731
    theta = 2 * jnp.pi * jnp.arange(S * turns, dtype=jnp.float32) / S
    # Fitting at theta means g(theta) = r theta - D(theta) >= r psi. Samples before psi never
    # fit (D > 0), so the first fitting sample is where the running maximum of g reaches r psi.
    g = col(radius) * theta - jnp.tile(D, (1, turns))
    reach = jax.lax.cummax(g, axis=1)
    psi = 2 * jnp.pi * jnp.arange(n_phase, dtype=jnp.float32) / n_phase
    target = col(radius) * psi
    j1 = jax.vmap(jnp.searchsorted)(reach, target)
    j0 = j1 - 1
    h0 = jnp.take_along_axis(g, j0, axis=1) - target
    h1 = jnp.take_along_axis(g, j1, axis=1) - target
    t0, t1 = theta[j0], theta[j1]
    mid = t0 + (t1 - t0) * (-h0) / (h1 - h0)
    join = _join_poses(centre[:, None, :], col(radius), col(altitude), mid)
    d_mid = airplane_path_length(start[:, None, :], join, turn_radius, climb)
    fits = d_mid <= col(radius) * (mid - psi) + FIT_TOLERANCE * d_mid + 1e-3
    join_phase = jnp.where(fits, mid, t1)
    length = jnp.where(fits, d_mid, jnp.take_along_axis(D, j1 % S, axis=1))
    return col(radius) * (join_phase - psi) / speed, length, join_phase


def arrivals(motion: Motion, start, centres, levels, turns: int | None = None,
             batch: int = BATCH, stop=None, times_only: bool = False):
    """Arrival times ``(B, N)`` (s), path lengths (m) and join phases of ``B`` items, per
    ``psi`` of the grid: item ``b`` flies from pose ``start[b]`` (x, y, z, heading) to the
    level-``levels[b]`` circle around ``centres[b]`` (x, y), in any common frame.

    Items go in batches of one fixed size, and ``turns`` (join phases are searched over that
    many turns; None: enough for the batch at hand) is static, so an item's result does not
    depend on the other items of its batch: float programs of one shape are the same program.
    With ``turns`` given, every local device takes a batch at once (:func:`_spread`).
    ``stop``: an event that, once set, leaves the items not started yet NaN; ``times_only``:
    the lengths and phases come back empty.
    """
    start = np.atleast_2d(np.asarray(start, np.float64))
    centres = np.atleast_2d(np.asarray(centres, np.float64))
    levels = np.broadcast_to(np.asarray(levels), (len(centres),))
    start = np.broadcast_to(start, (len(centres), 4))
    radius = np.asarray(motion.radius)[levels - 1]
    altitude = np.asarray(motion.altitude)[levels - 1]
    N = motion.phase_grid
    fixed = (np.float32(motion.turn_radius), np.float32(motion.climb))
    out, pending = ([], [], []), None
    keep = 1 if times_only else 3
    # Without ``turns``, at least as many as the class tables search (:meth:`Motion.turns`):
    # the same two programs then serve the report's flights (no compile of their own).
    floor = max((motion.turns(lv) for lv in range(2, len(motion.radius) + 1)), default=1)
    devices = tuple(jax.local_devices())
    rows, lengths, search = _ready(devices, N * OVERSAMPLE, N, turns or floor)
    batch *= len(rows.mesh.devices.flat)
    for lo in range(0, len(centres), batch):
        hi = min(len(centres), lo + batch)
        if stop is not None and stop.is_set():
            got = (np.full((hi - lo, N), np.nan, np.float32),) * keep
        else:
            items = jax.device_put(_batch(lo, hi, batch, start, centres, radius, altitude), rows)
            D = lengths(*items, *fixed)
            find = search
            if turns is None:  # enough for this batch, and no fewer than the tables search
                # On the host (float32 as on the device): there each operation was a
                # program of its own, compiled in every cold report.
                widest = (np.asarray(D).max(axis=1) / np.asarray(items[2])).max()
                need = power_of_two(2 + math.ceil(float(widest) / (2 * math.pi)))
                find = _ready(devices, N * OVERSAMPLE, N, max(need, floor))[2]
            got = find(*items, D, *fixed, np.float32(motion.speed))
        # Collected one batch late: the next batch is dispatched first, so the devices do
        # not wait on the host between batches.
        pending, got = (hi - lo, got[:keep]), pending
        _collect(out, got)
    _collect(out, pending)
    return tuple(np.concatenate(x) if x else np.zeros((0, N), np.float32) for x in out)


def _batch(lo: int, hi: int, size: int, *arrays) -> tuple:
    return tuple(pad_rows(x[lo:hi], size).astype(np.float32) for x in arrays)


def _collect(out: tuple, got) -> None:
    if got is not None:
        for acc, x in zip(out, got[1]):
            acc.append(np.asarray(x)[: got[0]])


#: The threads of :func:`warm_up` still compiling, by :func:`_spread`'s arguments.
_warming: dict[tuple, threading.Thread] = {}


def warm_up(motion: Motion) -> None:
    """Compile, in a thread, the programs the class tables will build rows with (at every
    number of turns their levels search), by running them once on a batch of zeros:
    ``mcres run`` calls this as soon as JAX is set up, beside its imports and packing (one
    core's work), and the arrival rows' first batch then finds them compiled (1.1 + 1.4 s
    of XLA in a cold UH run, which came beside the chunk program's compile). The same
    programs as without, so the same values; :func:`arrivals` waits for a warm-up of the
    programs it calls, so that no program is compiled twice at once."""
    devices = tuple(jax.local_devices())
    N = motion.phase_grid
    keys = [(devices, N * OVERSAMPLE, N, t) for t in
            sorted({motion.turns(lv) for lv in range(2, len(motion.radius) + 1)})]
    keys = [key for key in keys if key not in _warming]
    if not keys:
        return

    def work() -> None:
        fixed = (np.float32(motion.turn_radius), np.float32(motion.climb))
        size = BATCH * len(devices)
        zeros = (np.zeros((size, 4)), np.zeros((size, 2)), np.full(size, motion.radius[-1]),
                 np.full(size, motion.altitude[-1]))
        try:
            for key in keys:
                rows, lengths, search = _spread(*key)
                items = jax.device_put(_batch(0, size, size, *zeros), rows)
                jax.block_until_ready(search(*items, lengths(*items, *fixed), *fixed,
                                             np.float32(motion.speed)))
        except Exception:  # noqa: BLE001 -- a head start only: arrivals compiles what it needs
            pass

    thread = threading.Thread(target=work, name="mcres-arrival-programs", daemon=True)
    for key in keys:
        _warming[key] = thread
    thread.start()


def _ready(devices: tuple, samples: int, n_phase: int, turns: int):
    """:func:`_spread`, once a :func:`warm_up` compiling those programs has finished."""
    thread = _warming.get((devices, samples, n_phase, turns))
    if thread is not None and thread is not threading.current_thread():
        thread.join()
    return _spread(devices, samples, n_phase, turns)


@functools.cache
def _spread(devices: tuple, samples: int, n_phase: int, turns: int):
    """:func:`_lengths` and :func:`_arrivals` run on every device at once, a batch each: the
    same two programs per device (``shard_map``: each device runs the function as written on
    its own rows), so the same values as on one device, computed on every core (XLA runs
    such loops on one thread per device; on CPU mcres makes a device per core). Both return
    everything the functions do: a program with fewer outputs fuses differently, and its
    values could differ in the last bit."""
    mesh = Mesh(np.asarray(devices), ("items",))
    rows, fixed = PartitionSpec("items"), PartitionSpec()
    lengths = jax.jit(jax.shard_map(partial(_lengths.__wrapped__, samples=samples), mesh=mesh,
                                    in_specs=(rows,) * 4 + (fixed,) * 2, out_specs=rows))
    search = jax.jit(jax.shard_map(partial(_arrivals.__wrapped__, n_phase=n_phase, turns=turns),
                                   mesh=mesh, in_specs=(rows,) * 5 + (fixed,) * 3,
                                   out_specs=(rows,) * 3))
    return NamedSharding(mesh, rows), lengths, search


def break_off(motion: Motion, phi0) -> np.ndarray:
    """Break-off poses ``[..., 4]`` on a level-1 circle around the origin at phases ``phi0``."""
    phi0 = np.asarray(phi0, dtype=np.float64)
    r, h = motion.radius[0], motion.altitude[0]
    return np.stack([r * np.cos(phi0), r * np.sin(phi0), np.full_like(phi0, h),
                     phi0 + np.pi / 2], axis=-1)
