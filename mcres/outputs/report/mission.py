"""The report's part for sorties (SPEC 8): with a ``mission:`` config the sortie is the
question, so its numbers lead -- a sentence and a table from the ``mission`` block of
``summary.json`` -- and the plain batch at ``t = 0`` follows as the secondary result."""

from __future__ import annotations

from .radio import bound_statement
from .tables import Table, _f, _interval


def _hours(seconds: float) -> str:
    return f"{seconds / 3600:.2f} h"


def mission_verdict(mission: dict, comms: dict | None = None) -> str:
    """The sortie's headline in a sentence; over radio links, what the radio missed in
    another (with ``comms``, the summary's block, whether the range meets the bound)."""
    loss = mission["loss_time"]
    hours = mission["duration_s"] / 3600
    survived = 1 - loss["lost_fraction"]
    text = (f"Over {mission['trials']:,} sorties of {hours:g} h (UAV lifetimes exponential, "
            f"mean {mission['mtbf_s']:g} s: {mission['failures_mean']:.1f} failures per sortie "
            f"on average), {100 * survived:.2f} % of sorties kept a plan with full coverage to "
            f"the end; the first loss came after {_hours(loss['p05'])} in the worst 5 % of "
            f"sorties (restricted mean {_hours(loss['restricted_mean'])}). Averaged over the "
            f"sortie, coverage was {mission['coverage_mean']['mean']:.4f} and QoC "
            f"{mission['qoc_mean']['mean']:.4f}")
    rec = mission.get("recovery_time")
    if rec and rec["events"]:
        text += (f"; after a failure, the movers were all in place {rec['p50']:.2f} s later "
                 f"at the median event and within {rec['p95']:.2f} s at 95 % of events.")
    else:
        text += " (transits instantaneous: a mover covers its new cell at once)."
    radio = mission.get("comms")
    if radio:
        text += (f" Failures were learnt over radio links: "
                 f"{100 * radio['undetected_share']:.1f} % of them went undetected and "
                 f"{100 * radio['unreached_share']:.2f} % of the movers were never reached."
                 + (f" {bound_statement(comms)}" if comms else ""))
    return text


#: The figures of the plain run (its failures at ``t = 0``): a run of sorties whose batch
#: fails nobody leaves them out (:func:`batch_fails_nobody`).
BATCH_FIGURES = ("fig-scenario", "fig-transitions", "fig-transition-detail", "fig-resilience",
                 "fig-levels", "fig-qoc", "fig-recovery-time", "fig-criticality",
                 "fig-convergence", "fig-comms-range", "fig-design")
#: The plain run's tables that go with them: the example's moves and flights, and the radio
#: at t = 0 (the sortie's table says what the radio missed over the sorties).
BATCH_TABLES = ("table-scenario", "table-flights", "table-comms")


def batch_fails_nobody(run) -> bool:
    """Whether no trial of any setting of the run (the headline and its sweep's points)
    loses a UAV at ``t = 0``."""
    return all(p["failed_mean"] == 0 for p in [run.headline, *(run.sweep or [])])


def secondary(verdict: str, run=None) -> str:
    """The plain run's sentence, introduced as the batch at ``t = 0``; when that batch fails
    nobody (``run``, :func:`batch_fails_nobody`), a sentence that says so instead."""
    if run is not None and batch_fails_nobody(run):
        return ("No trial fails a UAV at t = 0, so the plain run's figures are left out; "
                "its tables below describe the untouched fleet.")
    return ("The failures at t = 0 alone (the plain run, secondary here): "
            + verdict[0].lower() + verdict[1:])


def _radio_rows(radio: dict) -> list:
    """What the radio missed over the sorties (the ``mission.comms`` block)."""
    return [
        ["failures undetected (share)", _f(radio["undetected_share"]),
         f"{radio['undetected']:,} failures; in {100 * radio['trials_with_undetected']:.1f} % "
         f"of sorties"],
        ["movers unreached (share)", _f(radio["unreached_share"]),
         f"{radio['unreached']:,} of {radio['movers']:,} movers; in "
         f"{100 * radio['trials_with_unreached']:.1f} % of sorties"],
    ]


def _radio_note(comms: dict | None) -> str:
    """The table's note over radio links (SPEC 9); ``comms``: the summary's block."""
    delay = f", {comms['detection_delay_s']:g} s after it happens," if comms else ""
    return (f"A failure is an event at its detection time{delay} when UAVs linked to it miss "
            f"its heartbeats, or never (undetected: the rules never learn of it, and its leaf "
            f"stays a hole "
            f"unless a later move covers it from above); the rules then run on the fleet as "
            f"planned minus the failures detected so far, the news reaches movers over the "
            f"links, and an unreached mover stays put. Loss time: the first event after "
            f"which the plan, minus every failure whose detection time has come, lacks full "
            f"coverage. Coverage and QoC are judged on the truth; the hop latency does not "
            f"enter them (transits instantaneous over radio links)."
            + (f" {bound_statement(comms)}" if comms else ""))


def mission_table(mission: dict, comms: dict | None = None) -> Table:
    """The sortie's numbers, first among the tables; over radio links (the block's own
    ``comms``), what the radio missed, and the range (``comms``: the summary's block)."""
    loss, cov, qoc = mission["loss_time"], mission["coverage_mean"], mission["qoc_mean"]
    at_end = mission["survival"]
    rows = [
        ["sorties", f"{mission['trials']:,}", ""],
        ["duration / MTBF (s)", f"{mission['duration_s']:g} / {mission['mtbf_s']:g}", ""],
        ["full coverage kept to the end", _f(at_end["fraction"][-1]),
         _interval(at_end["ci_low"][-1], at_end["ci_high"][-1])],
        ["loss time p05 / p50 (s)", f"{loss['p05']:g} / {loss['p50']:g}",
         "censored at the duration"],
        ["loss time, restricted mean (s)", f"{loss['restricted_mean']:.0f}", ""],
        ["coverage, time average", _f(cov["mean"]), _interval(*cov["ci"])],
        ["QoC, time average", _f(qoc["mean"]), _interval(*qoc["ci"])],
        ["failures per sortie", _f(mission["failures_mean"], 2),
         f"expected {mission['failures_expected_lifetimes']:.2f} from lifetimes"],
        ["events per sortie", _f(mission["events_mean"], 2), ""],
    ]
    rec = mission.get("recovery_time")
    if rec and rec["events"]:
        rows.append(["recovery time p50 / p95 (s)", f"{rec['p50']:.2f} / {rec['p95']:.2f}",
                     f"mean {rec['mean']:.2f}, max {rec['max']:.2f}, {rec['events']:,} events"])
    radio = mission.get("comms")
    if radio:
        rows += _radio_rows(radio)
    timed = mission.get("transits") == "timed"
    plain = ("Each failure is an event at which the recovery rules run on the fleet as "
             "planned then. Loss time: the first event after which the plan lacks full "
             "coverage. " + ("Movers fly (transit times): a leaf counts as covered once a "
                             "UAV planned over it has arrived; recovery time is an event's "
                             "latest arrival minus its time." if timed else
                             "Transits are instantaneous (transitions: enabled: false)."))
    return Table(
        "table-mission", "The sortie (SPEC 8)", ["quantity", "value", "95 % interval / note"],
        rows, note=_radio_note(comms) if radio else plain)
