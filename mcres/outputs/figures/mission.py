"""Figures of sorties (SPEC 8), from the ``mission`` block of ``summary.json``."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import FigureBase

from .style import BAND_ALPHA, TIME_COLOUR, _figure, _styled, level_colour


def _hours(seconds) -> np.ndarray:
    return np.asarray(seconds, dtype=float) / 3600.0


@_styled
def survival_curve(mission: dict, fig: FigureBase | None = None) -> FigureBase:
    """The share of sorties whose plan still gives full coverage at each time, with its 95 %
    Wilson band, against the time into the sortie (hours)."""
    s = mission["survival"]
    t = _hours(s["time_s"])
    fig = _figure(7.5, 4.2, fig)
    ax = fig.subplots()
    ax.fill_between(t, s["ci_low"], s["ci_high"], color=TIME_COLOUR, alpha=BAND_ALPHA, lw=0,
                    label="95 % Wilson interval")
    ax.plot(t, s["fraction"], color=TIME_COLOUR, lw=1.4, label="full coverage still planned")
    loss = mission["loss_time"]
    if loss["p05"] < mission["duration_s"]:
        ax.axvline(loss["p05"] / 3600.0, color="0.3", lw=0.8, linestyle=(0, (2, 2)),
                   label=f"5 % of sorties have lost it by {loss['p05'] / 3600:.2f} h")
    ax.set_xlim(0, t[-1])
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("time into the sortie (h)")
    ax.set_ylabel("share of sorties")
    ax.set_title(f"Survival of full coverage (MTBF {mission['mtbf_s']:g} s, "
                 f"{mission['trials']:,} sorties)")
    ax.grid(True, color="0.92", lw=0.5)
    ax.set_axisbelow(True)
    ax.legend(loc="lower left", frameon=False, fontsize=8)
    return fig


@_styled
def coverage_over_time(mission: dict, fig: FigureBase | None = None) -> FigureBase:
    """Coverage fraction and QoC against the time into the sortie (hours): the mean over
    sorties with the band between their 5 % and 95 % quantiles."""
    fig = _figure(7.5, 4.2, fig)
    ax = fig.subplots()
    for key, label, colour in (("coverage_over_time", "coverage", level_colour(1)),
                               ("qoc_over_time", "QoC", level_colour(3))):
        c = mission[key]
        t = _hours(c["time_s"])
        ax.fill_between(t, c["p05"], c["p95"], color=colour, alpha=BAND_ALPHA, lw=0,
                        label=f"{label}: 5-95 % of sorties")
        ax.plot(t, c["mean"], color=colour, lw=1.4, label=f"{label}: mean")
    ax.set_xlim(0, _hours(mission["duration_s"]))
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("time into the sortie (h)")
    ax.set_ylabel("fraction")
    ax.set_title("Coverage and quality of coverage over the sortie")
    ax.grid(True, color="0.92", lw=0.5)
    ax.set_axisbelow(True)
    ax.legend(loc="lower left", frameon=False, fontsize=8, ncols=2)
    return fig


@_styled
def mission_sweep(mission: dict, fig: FigureBase | None = None) -> FigureBase:
    """A sweep over one parameter (``mission.mtbf_s``, say) of a run of sorties: against the
    swept value, the share of sorties that keep full coverage to the end (95 % Wilson
    interval) and the time-averaged coverage (95 % interval) on the left axis, the loss
    time's 5 % quantile (hours, 95 % order-statistic interval) on the right."""
    sweep = mission["sweep"]
    param = sweep["param"]
    points = sorted(sweep["points"], key=lambda p: p["values"][param])
    x = np.array([p["values"][param] for p in points], dtype=float)
    fig = _figure(7.5, 4.2, fig)
    ax = fig.subplots()
    end = [(p["survival"]["fraction"][-1], p["survival"]["ci_low"][-1],
            p["survival"]["ci_high"][-1]) for p in points]
    cov = [(p["coverage_mean"]["mean"], *p["coverage_mean"]["ci"]) for p in points]
    for rows, label, colour, style in ((end, "full coverage kept to the end", TIME_COLOUR, "o-"),
                                       (cov, "coverage, time average", level_colour(1), "s-")):
        mean, low, high = (np.array(v, dtype=float) for v in zip(*rows))
        ax.fill_between(x, low, high, color=colour, alpha=BAND_ALPHA, lw=0)
        ax.plot(x, mean, style, color=colour, lw=1.4, ms=4, label=label)
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel(param)
    ax.set_ylabel("share of sorties / fraction")
    ax.grid(True, color="0.92", lw=0.5)
    ax.set_axisbelow(True)
    twin = ax.twinx()
    p05 = np.array([p["loss_time"]["p05"] for p in points], dtype=float)
    ci = np.array([p["loss_time"]["p05_ci"] for p in points], dtype=float)
    twin.errorbar(x, _hours(p05), yerr=[_hours(p05 - ci[:, 0]), _hours(ci[:, 1] - p05)],
                  fmt="^:", color=level_colour(3), lw=1.0, ms=4, capsize=2,
                  label="loss time p05 (h, right)")
    twin.set_ylim(bottom=0)
    twin.set_ylabel("loss time p05 (h)")
    lines, more = ax.get_legend_handles_labels(), twin.get_legend_handles_labels()
    ax.legend(lines[0] + more[0], lines[1] + more[1], loc="lower right", frameon=False,
              fontsize=8)
    ax.set_title(f"Sorties against {param} ({points[0]['trials']:,} sorties per point)")
    return fig
