"""The report's part for failures learnt over radio links (SPEC 9): the ``comms`` block of
``summary.json`` as a table, the statement of the paper's range bound, and the figure of
success and recovery time against radio range when a ``sweep:`` over ``comms.range_m``
gives its points."""

from __future__ import annotations

from .. import figures
from .captions import FigureSpec
from .tables import Table, _f, _interval


def bound_statement(comms: dict) -> str:
    """Whether the config's range meets the paper's ``sqrt(2) r_L``, in words."""
    meets = "meets" if comms["meets_paper_bound"] else "does NOT meet"
    return (f"The radio range {comms['range_m']:g} m {meets} the paper's bound "
            f"sqrt(2) r_L = {comms['paper_bound_m']:.1f} m.")


def _label(k: int, p: dict) -> str:
    if k == 0:
        return "headline"
    return ", ".join(f"{name} = {value:g}" if isinstance(value, (int, float)) else
                     f"{name} = {value}" for name, value in p.get("values", {}).items())


def _seconds(p: dict, q: str) -> str:
    return _f(p["recovery_time"][q], 2) if p.get("recovery_time") else "-"


def comms_table(comms: dict) -> Table:
    points = [comms] + (comms["sweep"]["points"] if comms["sweep"] else [])
    rows = []
    for k, p in enumerate(points):
        rows.append([
            _label(k, p), f"{p['range_m']:g}",
            "yes" if p["meets_paper_bound"] else "no",
            _f(p["success_rate"]["mean"]), _interval(*p["success_rate"]["ci"]),
            _f(p["undetected_rate"]), _f(p["unreached_rate"]),
            str(p["max_hops"]),
            "-" if p["news_latency_mean_s"] is None else _f(p["news_latency_mean_s"], 2),
            _seconds(p, "mean"), _seconds(p, "p95"),
        ])
    timed = ("Recovery time is counted from the failure: detection, relay and the flight "
             "from each mover's own break-off." if comms.get("timed") else
             "Transits are not timed (transitions off).")
    return Table(
        "table-comms", f"Failure detection over radio links (SPEC 9, {comms['trials']:,} trials "
        f"per setting)",
        ["setting", "range (m)", "meets sqrt(2) r_L", "success rate", "95 % interval",
         "undetected (mean share)", "unreached (mean share)", "max hops",
         "detection + relay (mean s)", "recovery time mean (s)", "recovery time p95 (s)"],
        rows,
        note=(bound_statement(comms) + f" Detection {comms['detection_delay_s']:g} s after a "
              f"failure, {comms['hop_latency_s']:g} s per relay hop. Success is judged on the "
              f"truth: undetected failures stay holes, unreached movers stay put. {timed} "
              f"The detection + relay column is when the last reached mover breaks off."),
    )


def comms_specs(comms: dict) -> list[FigureSpec]:
    """The figure of success and recovery time against radio range, from the points of a
    ``sweep:`` over ``comms.range_m``."""
    sweep = comms["sweep"]
    if not sweep or sweep["param"] != "comms.range_m":
        return []
    timed = ("the mean and 95th percentile of the recovery time counted from the failure"
             if comms.get("timed") else
             "the mean time until the last reached mover breaks off (detection plus relay)")
    return [FigureSpec(
        "fig-comms-range", "Success and recovery time against radio range",
        f"Share of trials that end in full coverage (95 % Wilson interval) and {timed}, "
        f"against the radio range; the dashed line is the paper's bound sqrt(2) r_L = "
        f"{comms['paper_bound_m']:.0f} m. {bound_statement(comms)}",
        lambda fig: figures.comms_range(comms, fig=fig))]
