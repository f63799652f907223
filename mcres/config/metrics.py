"""The names of the quantities ``mcres check`` can judge, shared by the schema and the gate.

The schema checks an ``expect:`` entry against these names when a config is loaded; the gate
(:mod:`mcres.outputs.gate`) gives each name its bounds. Adding a metric is one entry here and
one function there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from .errors import ConfigError

if TYPE_CHECKING:
    from .schema import Config


@dataclass(frozen=True)
class MetricName:
    """A metric's spelling: ``name`` or, ``per_level``, ``name.<level>``."""

    description: str
    per_level: bool = False
    timed: bool = False  # needs transit times (SPEC 6)
    exact: bool = False  # judged over every failure set, not a sample (SPEC 10)
    per_size: bool = False  # spelt ``name@<k>``: failure sets of size k
    mission: bool = False  # judged over sorties (SPEC 8): needs a mission: block
    seconds: bool = False  # spelt ``name:<seconds>`` (a time into the sortie)
    comms: bool = False  # judged over the radio's trials (SPEC 9): needs a comms: block


#: Every metric an expectation can name.
METRICS: dict[str, MetricName] = {
    "success_rate": MetricName("share of trials that end in full coverage"),
    "qoc_mean": MetricName("mean quality of coverage"),
    "qoc_loss_p95": MetricName("95th percentile of QoC loss"),
    "coverage_mean": MetricName("mean covered fraction of the area"),
    "level_mean": MetricName("mean number of UAVs at level l", per_level=True),
    "top_level_share": MetricName("share of trials whose highest level is l or more",
                                  per_level=True),
    "recovery_time_mean": MetricName("mean recovery time, seconds (SPEC 6)", timed=True),
    "recovery_time_p95": MetricName("95th percentile of recovery time, seconds", timed=True),
    "exact_success_rate": MetricName("share of all failure sets of size k that recover, "
                                     "enumerated (SPEC 10)", exact=True, per_size=True),
    "min_defeating_set": MetricName("size of the smallest failure set that defeats recovery: "
                                    "proved from below by enumeration, found from above by "
                                    "search (SPEC 10)", exact=True),
    "survival_at": MetricName("share of sorties whose plan still gives full coverage at "
                              "<seconds> into the sortie (SPEC 8)", mission=True, seconds=True),
    "mission_coverage_mean": MetricName("mean over sorties of the time-averaged coverage",
                                        mission=True),
    "loss_time_p05": MetricName("5th percentile of the time of the first loss of full "
                                "coverage (censored at the sortie's end), seconds", mission=True),
    "undetected_rate": MetricName("mean over trials of the share of failures no alive UAV is "
                                  "linked to (SPEC 9)", comms=True),
    "unreached_rate": MetricName("mean over trials of the share of movers the news never "
                                 "reaches (SPEC 9)", comms=True),
    "radio_recovery_time_mean": MetricName("mean recovery time over radio links, from the "
                                           "failure (detection and relay in it), seconds",
                                           timed=True, comms=True),
    "radio_recovery_time_p95": MetricName("95th percentile of the recovery time over radio "
                                          "links, seconds", timed=True, comms=True),
}


def _known() -> str:
    return ", ".join(f"{k}.<level>" if m.per_level else f"{k}@<k>" if m.per_size
                     else f"{k}:<seconds>" if m.seconds else k for k, m in METRICS.items())


def parse_metric(name: str, levels: int) -> tuple[str, int | float | None]:
    """The metric and level (``name.<level>``), failure-set size (``name@<k>``) or seconds
    (``name:<seconds>``) an expectation names; ConfigError (field ``metric``) if unknown."""
    base, colon, seconds = name.partition(":")
    if colon:
        if not METRICS.get(base, MetricName("")).seconds:
            raise ConfigError("metric", f"{base} takes no ':<seconds>', got {name!r}")
        try:
            value = float(seconds)
        except ValueError:
            value = math.nan
        if not math.isfinite(value) or value < 0:
            raise ConfigError("metric", f"{base} needs a time in seconds >= 0, as in "
                                        f"{base}:3600; got {name!r}")
        return base, value
    base, dot, suffix = name.partition("@" if "@" in name else ".")
    metric = METRICS.get(base)
    if metric is None:
        raise ConfigError("metric", f"unknown metric {name!r} (known: {_known()})")
    if metric.seconds:
        raise ConfigError("metric", f"{base} needs a time, as in {base}:3600; got {name!r}")
    if metric.per_size:
        if dot != "@" or not suffix.isdigit() or int(suffix) < 1:
            raise ConfigError("metric", f"{base} needs a failure-set size k >= 1, as in "
                                        f"{base}@2; got {name!r}")
        return base, int(suffix)
    if dot == "@":
        raise ConfigError("metric", f"{base} takes no @<k>, got {name!r}")
    if not metric.per_level:
        if dot:
            raise ConfigError("metric", f"{base} takes no level, got {name!r}")
        return base, None
    if not suffix.isdigit() or not 1 <= int(suffix) <= levels:
        raise ConfigError("metric", f"{base} needs a level 1..{levels}, as in {base}.2; "
                                    f"got {name!r}")
    return base, int(suffix)


def point_index(config: Config, at) -> int:
    """The index in ``config.failure_points()`` of an expectation's ``at`` (0: headline); for a
    design sweep (issue 18), the index in ``config.design_points()``."""
    if at is None:
        return 0
    if config.sweep is None:
        raise ConfigError("at", f"at = {_shown(at)} names a sweep value, but the config has no sweep")
    axes = config.sweep_axes
    if not isinstance(at, dict):
        if len(axes) > 1:
            raise ConfigError("at", "a grid point is a mapping of every swept parameter to its "
                                    "value, e.g. {" + ", ".join(f"{a.param}: {a.values[0]}"
                                                               for a in axes) + "}")
        at = {axes[0].param: at}
    names = [a.param for a in axes]
    if sorted(at) != sorted(names):
        raise ConfigError("at", f"names {', '.join(sorted(at))}; the sweep's parameters are "
                                f"{', '.join(names)}")
    index = 0
    for axis in axes:
        value = at[axis.param]
        if value not in axis.values:
            values = ", ".join(_shown(v) for v in axis.values)
            raise ConfigError("at", f"{_shown(value)} is not one of the sweep values of "
                                    f"{axis.param} ({values})")
        index = index * len(axis.values) + axis.values.index(value)
    return 1 + index


def _shown(value) -> str:
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {_shown(v)}" for k, v in value.items()) + "}"
    return f"{value:g}" if isinstance(value, float) else str(value)


def _duration(config: Config, at) -> float:
    """The sortie's length at an expectation's point (a sweep may vary it); the headline's
    where ``at`` does not name a point."""
    try:
        index = point_index(config, at)
    except ConfigError:
        index = 0  # reported on its own below
    if index and config.design:
        return config.design_points()[index][1].mission.duration_s
    return config.mission.duration_s


def expectation_problems(config: Config) -> list[tuple[int, str, str]]:
    """``(index, field, problem)`` for every expectation the config cannot judge."""
    problems = []
    for k, e in enumerate(config.expect):
        try:
            base, _ = parse_metric(e.metric, config.packing.levels)
        except ConfigError as err:
            problems.append((k, "metric", err.problem))
        else:
            metric = METRICS[base]
            if metric.exact and e.at is not None:
                problems.append((k, "at", f"{e.metric} is a statement about every failure "
                                          "set, not a sweep point: drop at"))
                continue
            if metric.timed and not config.timed:
                problems.append((k, "metric", f"{e.metric} needs transit times "
                                 "(transitions.enabled: true and packing.levels >= 2)"))
            if metric.mission and config.mission is None:
                problems.append((k, "metric", f"{e.metric} is judged over sorties: the config "
                                 "needs a mission: block (SPEC 8)"))
            elif metric.mission and e.at is not None and not config.design:
                problems.append((k, "at", f"{e.metric} is judged over the sorties, which "
                                 "have no sweep point but in a sweep over mission.* (or "
                                 "any other design sweep)"))
            elif metric.seconds and parse_metric(e.metric, 1)[1] > _duration(config, e.at):
                problems.append((k, "metric", f"{e.metric} asks past the sortie's end "
                                 f"(mission.duration_s = {_duration(config, e.at):g})"))
            if metric.comms and config.comms is None:
                problems.append((k, "metric", f"{e.metric} is judged over radio links: the "
                                 "config needs a comms: block (SPEC 9)"))
            elif metric.comms and e.at is not None:
                problems.append((k, "at", f"{e.metric} is judged at the headline comms "
                                 "setting, which has no sweep point"))
        try:
            point_index(config, e.at)
        except ConfigError as err:
            problems.append((k, "at", err.problem))
    return problems
