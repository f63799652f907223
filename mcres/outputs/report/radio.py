"""The report's part for failures learnt over radio links (SPEC 9): the ``comms`` block of
``summary.json`` as a table, the statement of the paper's range bound, and the figure of
success against radio range when ``comms.sweep`` sweeps it."""

from __future__ import annotations

from .. import figures
from .captions import FigureSpec
from .tables import Table, _f, _interval


def bound_statement(comms: dict) -> str:
    """Whether the config's range meets the paper's ``sqrt(2) r_L``, in words."""
    meets = "meets" if comms["meets_paper_bound"] else "does NOT meet"
    return (f"The radio range {comms['range_m']:g} m {meets} the paper's bound "
            f"sqrt(2) r_L = {comms['paper_bound_m']:.1f} m.")


def comms_table(comms: dict) -> Table:
    points = [comms] + (comms["sweep"]["points"] if comms["sweep"] else [])
    param = comms["sweep"]["param"] if comms["sweep"] else "range_m"
    rows = []
    for k, p in enumerate(points):
        rows.append([
            "headline" if k == 0 else f"{param} = {p[param]:g}", f"{p['range_m']:g}",
            "yes" if p["meets_paper_bound"] else "no",
            _f(p["success_rate"]["mean"]), _interval(*p["success_rate"]["ci"]),
            _f(p["undetected_rate"]), _f(p["unreached_rate"]),
            str(p["max_hops"]),
            "-" if p["news_latency_mean_s"] is None else _f(p["news_latency_mean_s"], 2),
        ])
    return Table(
        "table-comms", f"Failure detection over radio links (SPEC 9, {comms['trials']:,} trials "
        f"per setting)",
        ["setting", "range (m)", "meets sqrt(2) r_L", "success rate", "95 % interval",
         "undetected (mean share)", "unreached (mean share)", "max hops",
         "detection + relay (mean s)"],
        rows,
        note=(bound_statement(comms) + f" Detection {comms['detection_delay_s']:g} s after a "
              f"failure, {comms['hop_latency_s']:g} s per relay hop. Success is judged on the "
              f"truth: undetected failures stay holes, unreached movers stay put. Transits "
              f"are not timed in this Monte Carlo; the last column is the radio's share of "
              f"the recovery time (when the last reached mover breaks off)."),
    )


def comms_specs(comms: dict) -> list[FigureSpec]:
    """The figure of success against radio range, with a ``comms.sweep`` over ``range_m``."""
    sweep = comms["sweep"]
    if not sweep or sweep["param"] != "range_m":
        return []
    return [FigureSpec(
        "fig-comms-range", "Success against radio range",
        f"Share of trials that end in full coverage (95 % Wilson interval) and the mean time "
        f"until the last reached mover breaks off (detection plus relay), against the radio "
        f"range; the dashed line is the paper's bound sqrt(2) r_L = "
        f"{comms['paper_bound_m']:.0f} m. {bound_statement(comms)}",
        lambda fig: figures.comms_range(comms, fig=fig))]
