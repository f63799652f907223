"""The report's figures in order, each with its title and the caption that explains it."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from matplotlib.figure import FigureBase

from ...sim.accumulator import TIME_BIN_MS
from .. import figures
from ..figures import PARAM_LABELS, setting_label
from ..folder import SavedRun
from .example import Example, Transits
from .sortie_example import SortieExample
from .tables import _swept_name


@dataclass(frozen=True)
class FigureSpec:
    id: str
    title: str
    caption: str
    draw: Callable[[FigureBase | None], FigureBase]  # into a given (sub)figure, or a new one


def _drawn_note(drawn: int, total: int, what: str) -> str:
    if drawn >= total:
        return ""
    return (f" For legibility {drawn} of the {total} {what} are drawn, evenly spaced by UAV "
            f"id (a deterministic subset).")


def figure_specs(run: SavedRun, example: Example, transits: Transits | None = None,
                 sortie: SortieExample | None = None) -> list[FigureSpec]:
    packing, vehicle = run.model.packing, run.config.vehicle
    headline = run.headline
    label = setting_label(headline["params"])
    name = _swept_name(run.config)
    sweep_points = run.sweep or [headline]
    param = run.config.sweep.param if run.config.sweep else f"failures.{name}"
    n = packing.n_leaves
    timed_curves = run.config.sweep is not None and all("recovery_time" in p for p in sweep_points)
    specs = [
        FigureSpec(
            "fig-deployment", "Deployment map",
            f"The area (black outline) packed with squares of every level, each level in its "
            f"own colour, and the {n} level-1 loiter circles of radius r_min = "
            f"{vehicle.min_loiter_radius:g} m, one UAV per deployed leaf (the paper's Fig. 4a)"
            f"; a scale bar and a north arrow" + (
                f", and longitude / latitude ticks (top and right; the axes are metres of "
                f"{run.config.area.frame.crs})." if run.config.area.frame is not None else "."),
            lambda fig: figures.deployment_map(packing, vehicle, fig=fig,
                                               frame=run.config.area.frame)),
        FigureSpec(
            "fig-scenario", "Example scenario",
            f"One failure scenario through the recovery rules, {example.why}: (a) the initial "
            f"fleet, (b) the failed UAVs, (c) the promoted and lent UAVs with their new loiter "
            f"circles (arrows from where each UAV was), (d) the final layout by level (the "
            f"paper's Fig. 4a-d).",
            lambda fig: figures.scenario_panels(packing, vehicle, example.scenario, fig=fig)),
        FigureSpec(
            "fig-resilience", "Resilience curves",
            f"Against {PARAM_LABELS.get(name, name)}: the share of trials in which the rules "
            f"restore full coverage, with its 95 % Wilson interval band; the mean number of "
            f"UAVs at each level (stacked, failed UAVs on top); the QoC loss, median with the "
            f"band holding 5-95 % of trials" + (
                "; the recovery time (latest arrival, SPEC 6), its mean and the time 95 % of "
                "trials stay within." if timed_curves else ".") + (
                "" if run.config.sweep else " This run has no sweep, so the one setting is "
                "drawn as points with interval bars."),
            lambda fig: figures.resilience_curves(sweep_points, param, n, headline=headline,
                                                  fig=fig)),
        FigureSpec(
            "fig-levels", "Altitude levels at the headline",
            f"At the headline setting ({label}): the share of trials by the highest level "
            f"any UAV had to use, and the mean number of UAVs per level (bars: one standard "
            f"deviation over trials).",
            lambda fig: figures.level_distribution(run.points[0], fig=fig)),
        FigureSpec(
            "fig-qoc", "Quality-of-coverage loss",
            f"At the headline setting ({label}): the distribution of the QoC loss over trials "
            f"(median and 5 % / 95 % marked) and, where some trial leaves part of the area "
            f"uncovered, the distribution of the covered fraction; otherwise the cumulative "
            f"distribution of the QoC loss.",
            lambda fig: figures.qoc_distribution(run.points[0], fig=fig)),
        FigureSpec(
            "fig-criticality", "Criticality map",
            f"At the headline setting ({label}): per leaf, the share of trials that left it "
            f"uncovered and the share that served it only from level 2 or above (its own UAV "
            f"failed or moved up), drawn over the area.",
            lambda fig: figures.criticality_map(packing, run.points[0], fig=fig)),
        FigureSpec(
            "fig-convergence", "Convergence",
            f"At the headline setting ({label}): the running success estimate after each "
            f"chunk of trials with its 95 % Wilson interval (log trial axis); the shaded "
            f"envelope is the interval the final rate would have at each number of trials.",
            lambda fig: figures.convergence(run.points[0], fig=fig)),
    ]
    if transits is not None:
        _add_transit_specs(specs, run, transits)
    if run.summary.get("mission"):
        specs += _mission_specs(run.summary["mission"])
        if sortie is not None:
            specs.append(_sortie_spec(run, sortie))
    return specs


def _sortie_spec(run: SavedRun, ex: SortieExample) -> FigureSpec:
    """One of the run's sorties at its first loss of full coverage (SPEC 8)."""
    after = ex.after
    outcome = ("keeps full coverage" if after.success else
               f"leaves {len(after.uncovered)} of {run.model.packing.n_leaves} leaves "
               f"uncovered")
    what = "the first to lose it" if ex.lost else "its last"
    mission = run.config.mission
    return FigureSpec(
        "fig-sortie-example", "Example sortie",
        f"Sortie {ex.trial} of this run ({ex.why}; {mission.duration_s:g} s, MTBF "
        f"{mission.mtbf_s:g} s), replayed through the plain reference with the failure times "
        f"the Monte Carlo drew for it, at its event {ex.event} ({what}), {ex.time:.0f} s "
        f"({ex.time / 3600:.2f} h) into the sortie. (a) The plan before the event by level (a "
        f"UAV still flying counts at its destination), (b) the UAVs failing at it (hatched "
        f"leaf, circle dashed) among those failed before, (c) the event's moves, (d) the plan "
        f"after it, which {outcome} (QoC {after.qoc:.3f}).",
        lambda fig: figures.sortie_panels(run.model.packing, run.config.vehicle, ex.before,
                                          after, ex.new, ex.time, fig=fig))


def _mission_specs(mission: dict) -> list[FigureSpec]:
    """The two figures of a run of sorties (SPEC 8)."""
    loss = mission["loss_time"]
    hours = mission["duration_s"] / 3600
    return [
        FigureSpec(
            "fig-survival", "Survival of full coverage",
            f"Over {mission['trials']:,} sorties of {hours:g} h, UAVs failing at exponential "
            f"lifetimes of mean {mission['mtbf_s']:g} s ({mission['failures_mean']:.1f} "
            f"failures per sortie on average): the share of sorties whose plan still gives "
            f"full coverage at each time, with its 95 % Wilson band. "
            f"{100 * loss['lost_fraction']:.1f} % lose it before the end; the restricted "
            f"mean time to the first loss is {loss['restricted_mean'] / 3600:.2f} h. "
            + ("Movers fly: coverage waits for their arrival (figure below)."
               if mission.get("transits") == "timed" else
               "Transits are instantaneous in sorties: a mover covers its new cell at once."),
            lambda fig: figures.survival_curve(mission, fig=fig)),
        FigureSpec(
            "fig-coverage-time", "Coverage over the sortie",
            f"The coverage fraction and the QoC at each time into the sortie: mean over the "
            f"sorties and the band from their 5 % to their 95 % quantile. Averaged over the "
            f"sortie, coverage is {mission['coverage_mean']['mean']:.4f} and QoC "
            f"{mission['qoc_mean']['mean']:.4f}.",
            lambda fig: figures.coverage_over_time(mission, fig=fig)),
    ] + _mission_sweep_specs(mission)


def _mission_sweep_specs(mission: dict) -> list[FigureSpec]:
    """A one-axis sweep of a run of sorties (``sweep: {param: mission.mtbf_s}``, issue 16):
    its figure against the swept value; none for a grid or without a sweep."""
    sweep = mission.get("sweep")
    if not sweep or "," in sweep["param"]:
        return []
    return [FigureSpec(
        "fig-mission-sweep", f"Sorties against {sweep['param']}",
        f"Each point is a Monte Carlo of {sweep['points'][0]['trials']:,} sorties on the "
        f"same trial keys: the share that keep full coverage to the end (95 % Wilson "
        f"interval), the time-averaged coverage (95 % interval) and the loss time's 5 % "
        f"quantile (95 % order-statistic interval; censored at the sortie's end).",
        lambda fig: figures.mission_sweep(mission, fig=fig))]


def _add_transit_specs(specs: list[FigureSpec], run: SavedRun, transits: Transits) -> None:
    """The SPEC 6 figures, each after the figure it belongs with."""
    packing, m = run.model.packing, transits.motion
    label = setting_label(run.headline["params"])
    flights, paths = transits.example, transits.example_paths
    later = []
    if transits.deployment is not None:
        d, b = transits.deployment, transits.base
        last = figures.longest_flight(d)
        later.append(("fig-deployment", FigureSpec(
            "fig-deployment-paths", "Deployment from the base",
            f"The initial deployment (SPEC 6): every UAV takes off from the base at ({b.x:g}, "
            f"{b.y:g}) m, heading {math.degrees(b.heading) % 360:.0f}°, at ground level, and "
            f"flies one Dubins airplane path to its leaf's level-1 circle at h_1 = "
            f"{m.altitude[0]:g} m, joining level 1 in phase. Ground tracks are coloured by "
            f"arrival time; the last to arrive (UAV {last.uav}) is outlined. The fleet is fully "
            f"deployed after {d.recovery_time:.2f} s, having flown {d.distance / 1000:,.1f} km "
            f"in all." + _drawn_note(len(transits.deployment_paths.flights), len(d.flights),
                                     "paths"),
            lambda fig: figures.deployment_paths(packing, m, d, b, paths=transits.deployment_paths,
                                                 fig=fig,
                                                 last_path=transits.deployment_last_path))))
    if flights.flights:
        detail = figures.longest_flight(flights)
        psi = flights.phases[detail.level]
        drawn = transits.detail_path or figures.flight_paths(m, [detail])
        turns = int(drawn.helix_turns[0])
        pieces = ([f"{turns} helix turn{'s' if turns != 1 else ''} (H)"] if turns else []) + (
            ["an extra arc (E)"] if drawn.pieces[0, [1, 5]].sum() > 0 else [])
        later.append(("fig-scenario", FigureSpec(
            "fig-transitions", "Transitions between levels",
            f"The example scenario's transitions (the paper's Fig. 5), with level 1 at phase "
            f"φ0 = {math.degrees(flights.failure_phase) % 360:.1f}° at the failures (the phase "
            f"the Monte Carlo drew for trial {transits.trial}): each mover's shortest Dubins "
            f"airplane path from its break-off pose on its level-1 circle (at h_1) to its "
            f"join-in pose on its destination circle (dashed, at that level's altitude), "
            f"coloured by destination level. The last arrives after "
            f"{flights.recovery_time:.2f} s, the recovery time of this scenario; together the "
            f"movers fly {flights.distance:,.0f} m."
            + _drawn_note(len(paths.flights), len(flights.flights), "movers"),
            lambda fig: figures.transition_paths(packing, m, flights, paths=paths, fig=fig))))
        later.append(("fig-transitions", FigureSpec(
            "fig-transition-detail", "One transition, piece by piece",
            f"The example's last mover to arrive, UAV {detail.uav}, to level {detail.level} "
            f"(the paper's Fig. 2). Left, in plan view: break-off (square) and join-in (star) "
            f"with their headings; the pieces in flight order, their boundaries ticked: "
            + "".join(f"{p}, " for p in pieces) + f"the segments of the 2-D Dubins word "
            f"{detail.word} (1-3; L a left turn, S straight, R a right turn); the destination "
            f"circle (dashed) and the slot the UAV joins, at the level's phase reference "
            f"ψ = {math.degrees(psi) % 360:.1f}° at t = 0 (open circle) and moving with the "
            f"level (shaded) until the UAV meets it at T = {detail.arrival:.2f} s. Right: the "
            f"altitude against horizontal distance, flown at one flight-path angle "
            f"({detail.case}-altitude case). The drawn path is the shortest, of length D; the "
            f"slack v T - D ({max(detail.length - detail.min_length, 0.0):.1f} m here) is "
            f"flown off as the transitions table explains.",
            lambda fig: figures.transition_detail(m, flights, uav=detail.uav, fig=fig,
                                                  paths=drawn))))
    later.append(("fig-qoc", FigureSpec(
        "fig-recovery-time", "Recovery time",
        f"At the headline setting ({label}): the recovery time of each trial, the latest arrival "
        f"of its movers on their destination circles (SPEC 6), binned by {TIME_BIN_MS} ms and "
        f"grouped for display, with the median, the time 95 % of trials stay within and the "
        f"mean marked (the headline table's values); right, its cumulative distribution.",
        lambda fig: figures.recovery_time_distribution(run.points[0], fig=fig))))
    for after, spec in later:
        k = next(i for i, s in enumerate(specs) if s.id == after)
        specs.insert(k + 1, spec)
