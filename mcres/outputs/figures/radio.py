"""The figure of a sweep over ``comms.range_m`` (SPEC 9), from the ``comms`` block of
``summary.json``."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import FigureBase

from .style import BAND_ALPHA, TIME_COLOUR, _figure, _styled, level_colour


@_styled
def comms_range(comms: dict, fig: FigureBase | None = None) -> FigureBase:
    """Success rate (with its Wilson band) and the recovery time (or, untimed, the
    detection-plus-relay latency) against the radio range of a sweep over ``comms.range_m``."""
    points = sorted(comms["sweep"]["points"], key=lambda p: p["range_m"])
    r = np.array([p["range_m"] for p in points])
    rate = np.array([p["success_rate"]["mean"] for p in points])
    low = np.array([p["success_rate"]["ci"][0] for p in points])
    high = np.array([p["success_rate"]["ci"][1] for p in points])
    fig = _figure(7.5, 4.2, fig)
    ax = fig.subplots()
    colour = level_colour(1)
    ax.fill_between(r, low, high, color=colour, alpha=BAND_ALPHA, lw=0)
    ax.plot(r, rate, "o-", color=colour, lw=1.4, ms=4, label="success rate")
    ax.axvline(comms["paper_bound_m"], color="0.3", lw=0.8, linestyle=(0, (4, 3)),
               label="paper's bound sqrt(2) r_L")
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("radio range (m)")
    ax.set_ylabel("share of trials with full coverage")
    ax.grid(True, color="0.92", lw=0.5)
    ax.set_axisbelow(True)
    twin = ax.twinx()
    if comms.get("timed"):  # recovery time from the failure: detection, relay and flight
        for q, style, label in (("mean", "s--", "recovery time, mean (s)"),
                                ("p95", "^:", "recovery time, p95 (s)")):
            # Where nobody flies (no mover: nothing is recovered) there is no time to draw.
            twin.plot(r, [p["recovery_time"][q] if p["movers"] else np.nan for p in points],
                      style, color=TIME_COLOUR, lw=1.0, ms=3, label=label)
        twin.set_ylabel("recovery time from the failure (s)")
    else:
        latency = [np.nan if p["news_latency_mean_s"] is None else p["news_latency_mean_s"]
                   for p in points]
        twin.plot(r, latency, "s--", color=TIME_COLOUR, lw=1.0, ms=3,
                  label="detection + relay, mean (s)")
        twin.set_ylabel("detection + relay (s)")
    lines = ax.get_legend_handles_labels()
    more = twin.get_legend_handles_labels()
    ax.legend(lines[0] + more[0], lines[1] + more[1], loc="center right", frameon=False,
              fontsize=8)
    what = "Success and recovery time" if comms.get("timed") else "Success"
    ax.set_title(f"{what} against radio range ({comms['trials']:,} trials per range)")
    return fig
