"""Figures of flights: the example's transitions, one transition piece by piece, the deployment."""

from __future__ import annotations

from dataclasses import dataclass

import matplotlib as mpl
import numpy as np
from matplotlib.collections import LineCollection
from matplotlib.figure import FigureBase
from matplotlib.lines import Line2D
from matplotlib.patches import FancyArrowPatch
from mpl_toolkits.mplot3d.art3d import Line3DCollection

from ...config import Base
from ...geometry.airplane import CASES
from ...geometry.dubins import WORDS
from ...geometry.packing import Packing
from ...transits.flights import PATH_ROWS, PATH_SAMPLES, Flight, Flights, sampled_paths
from ...transits.motion import Motion
from ...util.saved_arrays import saved_arrays
from .style import _add_circles, _draw_area, _figure, _frame_map, _styled, level_colour

#: Paths are sampled in batches of this many, so any number of flights uses one program
#: (the one the flights' words come from, :func:`mcres.transits.flights.sample_paths`).
_PATH_BATCH = PATH_ROWS


#: The most paths a figure draws; a larger set is drawn as an evenly spaced subset.
MAX_PATHS = 300


#: The pieces of a Dubins airplane path in flight order, as :func:`sample_airplane_path`
#: flies them: start helix, start extra arc, the three Dubins segments, end arc, end helix.
PIECES = ("helix", "extra arc", "Dubins 1", "Dubins 2", "Dubins 3", "extra arc", "helix")


#: Colours of helix, extra arc and the Dubins turns (L, R) and straight (S), apart from the
#: level colours the circles of the same figure use.
PIECE_COLOURS = {"helix": "#8C510A", "extra arc": "black", "L": "#542788", "R": "#C51B7D",
                 "S": "0.45"}


@dataclass(frozen=True)
class FlightPaths:
    """Sampled shortest Dubins airplane paths of some flights, world frame (metres, radians).

    ``poses[f, i]``: (x, y, z, heading) of flight ``f`` after ``i / (n - 1)`` of its
    horizontal length; ``pieces[f]``: the horizontal lengths of its pieces (:data:`PIECES`).
    The path is the shortest one to the join-in pose (length ``Flight.min_length``); the
    slack ``v T - D`` a UAV flies off on top of it is not drawn.
    """

    flights: list  # the Flight of each row
    poses: np.ndarray  # (F, n, 4)
    pieces: np.ndarray  # (F, 7)
    word: list  # 2-D Dubins word per flight
    case: list  # low | medium | high
    radius: np.ndarray  # (F,) turn radius of helix and Dubins part
    helix_turns: np.ndarray  # (F,)
    climb_angle: np.ndarray  # (F,) radians

    def rows(self, start: int, stop: int) -> "FlightPaths":
        """Flights ``start .. stop - 1``: the report samples every path it draws in one
        :func:`flight_paths` call and hands each figure its share."""
        cut = slice(start, stop)
        return FlightPaths(self.flights[cut], self.poses[cut], self.pieces[cut], self.word[cut],
                           self.case[cut], self.radius[cut], self.helix_turns[cut],
                           self.climb_angle[cut])


def flight_paths(motion: Motion, flights: list, samples: int = PATH_SAMPLES) -> FlightPaths:
    """The paths of ``flights`` (:class:`mcres.transits.flights.Flight`), sampled for drawing.

    Each is computed relative to its break-off point, where float32 is exact enough."""
    if not flights:
        return FlightPaths([], np.zeros((0, samples, 4)), np.zeros((0, 7)), [], [],
                           np.zeros(0), np.zeros(0, int), np.zeros(0))
    q0 = np.array([f.break_off for f in flights], float).reshape(-1, 4)
    q1 = np.array([f.join_in for f in flights], float).reshape(-1, 4)
    origin = q0[:, :2].copy()
    q0[:, :2] -= origin
    q1[:, :2] -= origin
    sampled = saved_arrays("flight_paths", sampled_paths, q0, q1, float(motion.turn_radius),
                           float(motion.climb), samples)
    poses = sampled["poses"].astype(float)
    poses[..., :2] += origin[:, None, :]
    climb = sampled["dz"] > 0
    radius = sampled["radius"].astype(float)
    helix = 2 * np.pi * sampled["helix_turns"] * radius
    extra = sampled["extra_arc"].astype(float)
    segments = sampled["segments"].astype(float)
    zero = np.zeros_like(helix)
    pieces = np.stack([np.where(climb, helix, zero), np.where(climb, extra, zero),
                       *segments.T, np.where(climb, zero, extra), np.where(climb, zero, helix)],
                      axis=1)
    return FlightPaths(list(flights), poses, pieces, [WORDS[int(w)] for w in sampled["word"]],
                       [CASES[int(c)] for c in sampled["case"]], radius, sampled["helix_turns"],
                       sampled["climb_angle"].astype(float))


def flight_paths_of(motion: Motion, parts: list[list],
                    samples: int = PATH_SAMPLES) -> list[FlightPaths | None]:
    """:func:`flight_paths` of several lists of flights in one call, each exactly as it
    would be alone (None for an empty list): every list starts a batch and is padded as
    :func:`flight_paths` pads its last one, so each batch is the one it would have been."""
    every = []
    for part in parts:
        every += list(part) + list(part[-1:]) * (-len(part) % _PATH_BATCH)
    sampled = flight_paths(motion, every, samples)
    out, start = [], 0
    for part in parts:
        out.append(sampled.rows(start, start + len(part)) if part else None)
        start += len(part) + (-len(part) % _PATH_BATCH)
    return out


def subset(count: int, limit: int | None = None) -> np.ndarray:
    """At most ``limit`` (default :data:`MAX_PATHS`) indices of ``range(count)``, evenly
    spaced, first and last included."""
    limit = MAX_PATHS if limit is None else limit
    if count <= limit:
        return np.arange(count)
    return np.unique(np.round(np.linspace(0, count - 1, limit)).astype(int))


def longest_flight(flights: Flights) -> Flight:
    """The flight that arrives last (ties: the lowest UAV id)."""
    return max(flights.flights, key=lambda f: (f.arrival, -f.uav))


def _circle_centre(pose, radius: float) -> np.ndarray:
    """The centre of the counter-clockwise circle of ``radius`` that ``pose`` is tangent to."""
    theta = pose[3] - np.pi / 2
    return np.array([pose[0] - radius * np.cos(theta), pose[1] - radius * np.sin(theta)])


def _ring(centre, radius: float, z: float | None = None, points: int = 97) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, points)
    xy = np.stack([centre[0] + radius * np.cos(t), centre[1] + radius * np.sin(t)], axis=1)
    return xy if z is None else np.column_stack([xy, np.full(points, z)])


def _unique_circles(flights: list, motion: Motion) -> dict:
    """Per destination level: the distinct destination circle centres of ``flights``."""
    found: dict = {}
    for f in flights:
        centre = _circle_centre(f.join_in, motion.radius[f.level - 1])
        found.setdefault(f.level, {})[tuple(np.round(centre, 3))] = centre
    return {lv: np.array(list(c.values())) for lv, c in sorted(found.items())}


@_styled
def transition_paths(packing: Packing, motion: Motion, flights: Flights,
                     paths: FlightPaths | None = None, fig: FigureBase | None = None) -> FigureBase:
    """The example's transitions in 3-D (the paper's Fig. 5): every mover's shortest Dubins
    airplane path from its break-off pose on its level-1 circle to its join-in pose on its
    destination circle, coloured by destination level, with those circles at their altitudes.

    ``paths``: the sampled paths to draw (default: :func:`flight_paths` of at most
    :data:`MAX_PATHS` of the flights, evenly spaced)."""
    if paths is None:
        paths = flight_paths(motion, [flights.flights[i] for i in subset(len(flights.flights))])
    fig = _figure(9.0, 6.6, fig)
    ax = fig.add_subplot(projection="3d")
    area = np.asarray(packing.area.exterior.coords)
    ax.plot(area[:, 0], area[:, 1], 0.0, color="black", lw=0.9)
    handles = [Line2D([], [], color="black", lw=0.9, label="area outline (ground)")]
    r1, h1 = motion.radius[0], motion.altitude[0]
    starts = np.array([_circle_centre(f.break_off, r1) for f in paths.flights])
    ax.add_collection3d(Line3DCollection([_ring(c, r1, h1) for c in starts],
                                         colors=level_colour(1), lw=0.7, alpha=0.8))
    handles.append(Line2D([], [], color=level_colour(1), lw=0.8,
                          label=f"movers' level-1 circles (h = {h1:g} m)"))
    levels = [f.level for f in paths.flights]
    for level, centres in _unique_circles(paths.flights, motion).items():
        colour = level_colour(level)
        r, h = motion.radius[level - 1], motion.altitude[level - 1]
        ax.add_collection3d(Line3DCollection([_ring(c, r, h) for c in centres], colors=colour,
                                             lw=1.3, linestyles="--"))
        movers = sum(f.level == level for f in flights.flights)
        handles.append(Line2D([], [], color=colour, lw=1.6,
                              label=f"to level {level}: {movers} mover{'s' * (movers != 1)}, "
                                    f"circles r = {r:g} m at h = {h:g} m (dashed)"))
    ax.add_collection3d(Line3DCollection(list(paths.poses[..., :3]),
                                         colors=[level_colour(lv) for lv in levels], lw=1.2))
    q0 = np.array([f.break_off for f in paths.flights])
    q1 = np.array([f.join_in for f in paths.flights])
    ax.scatter(q0[:, 0], q0[:, 1], q0[:, 2], color="black", s=9, depthshade=False)
    ax.scatter(q1[:, 0], q1[:, 1], q1[:, 2], color=[level_colour(lv) for lv in levels], s=26,
               marker="^", edgecolor="black", linewidths=0.5, depthshade=False)
    handles += [Line2D([], [], color="black", marker="o", ms=4, lw=0, label="break-off (t = 0)"),
                Line2D([], [], color="0.6", marker="^", ms=6, mec="black", lw=0,
                       label="join-in (t = arrival)")]
    pts = np.concatenate([paths.poses[..., :2].reshape(-1, 2), area[:, :2]])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    for level, centres in _unique_circles(paths.flights, motion).items():
        lo = np.minimum(lo, centres.min(axis=0) - motion.radius[level - 1])
        hi = np.maximum(hi, centres.max(axis=0) + motion.radius[level - 1])
    top = max(motion.altitude[lv - 1] for lv in set(levels))
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(0, top * 1.05)
    size = hi - lo
    ax.set_box_aspect((size[0], size[1], 0.5 * size.max()), zoom=1.2)
    ax.set_zticks(sorted({0.0, h1, *(motion.altitude[lv - 1] for lv in set(levels))}))
    ax.view_init(elev=24, azim=-62)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("altitude (m)")
    drawn = len(paths.flights)
    every = (f"{drawn} of {len(flights.flights)} movers drawn" if drawn < len(flights.flights)
             else f"{drawn} mover{'s' if drawn != 1 else ''}")
    ax.set_title(f"Transitions of the example: {every}; recovered after "
                 f"{flights.recovery_time:.2f} s (latest arrival)")
    fig.legend(handles=handles, loc="outside lower center", ncols=2, frameon=False, fontsize=8)
    return fig


def _arrow(ax, pose, length: float, colour: str) -> None:
    """A heading arrow of ``length`` metres at a pose (plan view)."""
    x, y, heading = pose[0], pose[1], pose[3]
    tip = (x + length * np.cos(heading), y + length * np.sin(heading))
    ax.add_patch(FancyArrowPatch((x, y), tip, arrowstyle="-|>", mutation_scale=11, lw=1.2,
                                 color=colour, zorder=9))


def _piece_runs(paths: FlightPaths, row: int):
    """Per drawn piece of flight ``row``: (name, letter, start, end) in horizontal metres."""
    bounds = np.r_[0.0, np.cumsum(paths.pieces[row])]
    word = paths.word[row]
    runs = []
    for k, name in enumerate(PIECES):
        if paths.pieces[row, k] <= 1e-6 * bounds[-1]:
            continue
        letter = word[k - 2] if 2 <= k <= 4 else name
        runs.append((name, letter, bounds[k], bounds[k + 1]))
    return runs


@_styled
def transition_detail(motion: Motion, flights: Flights, uav: int | None = None,
                      fig: FigureBase | None = None,
                      paths: FlightPaths | None = None) -> FigureBase:
    """One transition with its pieces marked (the paper's Fig. 2): in plan view and as altitude
    against horizontal distance flown. ``uav``: whose flight (default: the latest to arrive,
    :func:`longest_flight`). Marks break-off and join-in, the helix turns, extra arc and
    Dubins segments (:data:`PIECES`), the destination circle and the slot the UAV joins: it
    sits at the level's phase reference ``psi_l`` at ``t = 0`` and moves with the level until
    the arrival. ``paths``: that flight's sampled path, if already sampled."""
    flight = (longest_flight(flights) if uav is None
              else next(f for f in flights.flights if f.uav == uav))
    if paths is None:
        paths = flight_paths(motion, [flight])
    s = np.linspace(0.0, paths.pieces[0].sum(), len(paths.poses[0]))
    centre = _circle_centre(flight.join_in, motion.radius[flight.level - 1])
    fig = _figure(11.0, 5.8, fig)
    ax_p, ax_z = fig.subplots(1, 2, width_ratios=[1.25, 1.0])
    _slot_marks(ax_p, motion, flight, flights.phases[flight.level], centre)
    _plan_view(ax_p, motion, flight, paths, s, centre)
    _altitude_profile(ax_z, flight, paths, s)
    for ax in (ax_p, ax_z):
        ax.grid(True, color="0.92", lw=0.5)
        ax.set_axisbelow(True)
    handles, labels = ax_p.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=3, frameon=False, fontsize=8)
    return fig


def _slot_marks(ax, motion: Motion, flight: Flight, psi: float, centre) -> None:
    """Plan view: the destination circle about ``centre`` and the level-1 circle the UAV
    leaves (metres), the slot it joins at phase ``psi`` (radians) at t = 0 and the slot's
    travel until the arrival."""
    level = flight.level
    r, r1 = motion.radius[level - 1], motion.radius[0]
    colour = level_colour(level)
    ax.plot(*_ring(centre, r).T, color=colour, lw=1.3, linestyle="--",
            label=f"destination circle: level {level}, r = {r:g} m")
    ax.plot(*_ring(_circle_centre(flight.break_off, r1), r1).T, color=level_colour(1), lw=0.9,
            label=f"level-1 circle it leaves, r = {r1:g} m")
    sweep = motion.speed * flight.arrival / r  # radians the slot turns while the UAV flies
    arc = psi + np.linspace(0.0, min(sweep, 2 * np.pi), 120)
    ax.plot(centre[0] + r * np.cos(arc), centre[1] + r * np.sin(arc), color=colour, lw=4.0,
            alpha=0.25, solid_capstyle="butt",
            label=f"slot's travel during T ({sweep / (2 * np.pi):.2f} turns)")
    ax.plot(centre[0] + r * np.cos(psi), centre[1] + r * np.sin(psi), "o", ms=8, mfc="white",
            mec=colour, mew=1.6, zorder=8, label=f"slot at t = 0 (ψ = {np.degrees(psi):.1f}°)")


def _draw_pieces(ax, paths: FlightPaths, s: np.ndarray, xs, ys, boundaries: bool) -> None:
    """The path of flight 0 of ``paths`` as ``ys`` against ``xs``, one line per piece in its
    colour, labelled with its length (metres); ``s``: horizontal metres at each sample;
    ``boundaries``: tick where one piece ends and the next begins."""
    total = paths.pieces[0].sum()
    for name, letter, a, b in _piece_runs(paths, 0):
        # The samples inside the piece and one either side, so the pieces join up.
        lo = max(int(np.searchsorted(s, a)) - 1, 0)
        hi = min(int(np.searchsorted(s, b, side="right")) + 1, len(s))
        piece_colour = PIECE_COLOURS[letter]
        if name == "helix":
            turns = int(paths.helix_turns[0])
            label = f"helix: {turns} turn{'s' * (turns != 1)}, {b - a:.0f} m"
        elif name == "extra arc":
            label = f"extra arc: {b - a:.0f} m"
        else:
            label = f"{name}: {letter}, {b - a:.0f} m"
        ax.plot(xs[lo:hi], ys[lo:hi], color=piece_colour, lw=2.2, label=label, zorder=6)
        if boundaries and b < total:
            ax.plot(np.interp(b, s, xs), np.interp(b, s, ys), "|", color="black", ms=9,
                    mew=1.4, zorder=7)


def _plan_view(ax, motion: Motion, flight: Flight, paths: FlightPaths, s: np.ndarray,
               centre) -> None:
    """The path in plan view (metres), its pieces tagged, break-off and join-in with their
    headings, framed to the path and both circles (destination circle about ``centre``)."""
    level = flight.level
    r, r1 = motion.radius[level - 1], motion.radius[0]
    colour = level_colour(level)
    poses = paths.poses[0]
    _draw_pieces(ax, paths, s, poses[:, 0], poses[:, 1], boundaries=True)
    for name, letter, a, b in _piece_runs(paths, 0):
        mid = (a + b) / 2
        tag = {"helix": "H", "extra arc": "E"}.get(name, name[-1])
        ax.annotate(tag, (np.interp(mid, s, poses[:, 0]), np.interp(mid, s, poses[:, 1])),
                    xytext=(5, 5), textcoords="offset points", fontsize=8, fontweight="bold",
                    color=PIECE_COLOURS[letter], zorder=10,
                    bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.8))
    ax.plot(*flight.break_off[:2], "s", ms=7, color="black", zorder=9, label="break-off (t = 0)")
    ax.plot(*flight.join_in[:2], "*", ms=13, color=colour, mec="black", mew=0.6, zorder=9,
            label=f"join-in (t = T = {flight.arrival:.2f} s)")
    start_circle = _ring(_circle_centre(flight.break_off, r1), r1)
    pts = np.concatenate([poses[:, :2], _ring(centre, r), start_circle])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = 0.06 * (hi - lo).max()
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    for pose, c in ((flight.break_off, "black"), (flight.join_in, colour)):
        _arrow(ax, pose, 0.07 * (hi - lo).max(), c)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"UAV {flight.uav}: level 1 → level {level}, plan view")


def _altitude_profile(ax, flight: Flight, paths: FlightPaths, s: np.ndarray) -> None:
    """Altitude (metres) against horizontal distance flown, piece by piece, with the two
    circles' altitudes and the path's facts (radius, lengths, arrival time)."""
    total = paths.pieces[0].sum()
    _draw_pieces(ax, paths, s, s, paths.poses[0][:, 2], boundaries=False)
    for _, _, a, b in _piece_runs(paths, 0)[1:]:
        ax.axvline(a, color="0.75", lw=0.7, zorder=1)
    h0, h1 = flight.break_off[2], flight.join_in[2]
    # Labels at the ends the path does not pass (it climbs from lower left to upper right).
    for h, text, x, ha in ((h0, "break-off altitude", 1.0, "right"),
                           (h1, f"level-{flight.level} altitude", 0.0, "left")):
        ax.axhline(h, color="0.55", lw=0.8, linestyle=(0, (3, 2)), zorder=1)
        ax.annotate(f"{text} {h:g} m", (x, h), xycoords=("axes fraction", "data"),
                    xytext=(3 if ha == "left" else -3, 3), textcoords="offset points", ha=ha,
                    fontsize=7.5, color="0.35")
    ax.set_xlim(0, total)
    span = abs(h1 - h0) or 1.0
    ax.set_ylim(min(h0, h1) - 0.15 * span, max(h0, h1) + 0.25 * span)
    ax.set_xlabel("horizontal distance flown (m)")
    ax.set_ylabel("altitude (m)")
    slack = max(flight.length - flight.min_length, 0.0)  # float32 round-off can make it -0
    ax.set_title(f"{paths.word[0]} path, {paths.case[0]}-altitude case, "
                 f"climb {np.degrees(paths.climb_angle[0]):.1f}°")
    facts = (f"turn radius {paths.radius[0]:.1f} m\n"
             f"shortest 3-D length D = {flight.min_length:.1f} m\n"
             f"flown v T = {flight.length:.1f} m (slack {slack:.1f} m)\n"
             f"arrival T = {flight.arrival:.2f} s")
    ax.text(0.03, 0.80, facts, transform=ax.transAxes, ha="left", va="top", fontsize=8,
            bbox=dict(boxstyle="round,pad=0.35", fc="white", ec="0.8"))


@_styled
def deployment_paths(packing: Packing, motion: Motion, deployment: Flights, base: Base,
                     paths: FlightPaths | None = None, fig: FigureBase | None = None,
                     last_path: FlightPaths | None = None) -> FigureBase:
    """The initial deployment in plan view: the ground tracks from the base to every level-1
    circle (at most :data:`MAX_PATHS`, evenly spaced by UAV id, when ``paths`` is not given),
    coloured by arrival time, the last to arrive outlined (``last_path``: its sampled path,
    if already sampled)."""
    flights = deployment.flights
    if paths is None:
        paths = flight_paths(motion, [flights[i] for i in subset(len(flights))])
    fig = _figure(8.0, 7.2, fig)
    ax = fig.subplots()
    handles = _draw_area(ax, packing.area)
    r1 = motion.radius[0]
    _add_circles(ax, packing.centers(1), r1, edgecolor=level_colour(1), lw=0.5, alpha=0.45,
                 zorder=2)
    handles.append(Line2D([], [], color=level_colour(1), lw=0.8, alpha=0.6, marker="o", ms=6,
                          mfc="none", label=f"level-1 circles ({packing.n_leaves}), r = {r1:g} m"))
    arrival = np.array([f.arrival for f in paths.flights])
    tracks = LineCollection(list(paths.poses[..., :2]), array=arrival, cmap="viridis",
                            clim=(0, deployment.recovery_time), lw=0.8, zorder=4)
    ax.add_collection(tracks, autolim=False)
    bar = fig.colorbar(tracks, ax=ax, shrink=0.7, pad=0.02)
    bar.set_label("arrival on its circle (s)")
    last = longest_flight(deployment)
    if last_path is None:
        last_path = flight_paths(motion, [last])
    ax.plot(*last_path.poses[0, :, :2].T, color="black", lw=2.6, zorder=5)
    ax.plot(*last_path.poses[0, :, :2].T, color=mpl.colormaps["viridis"](1.0), lw=1.2, zorder=5)
    handles.append(Line2D([], [], color="black", lw=2.2,
                          label=f"last to arrive: UAV {last.uav}, {last.arrival:.1f} s"))
    ax.plot(base.x, base.y, "*", ms=16, color="black", mec="white", mew=0.8, zorder=9)
    _arrow(ax, (base.x, base.y, 0.0, base.heading), 2.0 * r1, "black")
    handles.append(Line2D([], [], color="black", marker="*", ms=12, lw=0,
                          label="base (ground level)"))
    handles.append(Line2D([], [], color=mpl.colormaps["viridis"](0.5), lw=1.0,
                          label="ground track (colour: arrival)"))
    _frame_map(ax, packing, [(paths.poses[..., :2].reshape(-1, 2), 0.0),
                             (np.array([[base.x, base.y]]), 2.2 * r1)])
    n = len(flights)
    drawn = (f"{len(paths.flights)} of {n} paths drawn (evenly spaced by UAV id)"
             if len(paths.flights) < n else f"all {n} paths")
    ax.set_title(f"Deployment from the base: full after {deployment.recovery_time:.1f} s\n{drawn}")
    fig.legend(handles=handles, loc="outside lower center", ncols=3, frameon=False, fontsize=8)
    return fig
