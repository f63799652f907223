"""What ``mcres bench`` prints (its arguments are in :mod:`mcres.cli`, the measuring in
:mod:`mcres.sim.benchmark`)."""

from __future__ import annotations

import json


def print_result(result: dict, paths: list) -> None:
    """The bench's lines for people, the files it wrote, and last its figures as one JSON line."""
    line = result["line"]
    reference = (f"{line['reference_trials_per_s']:,.1f} trials/s" if line["reference_trials_per_s"]
                 else "skipped")
    rules = (f" ({line['rules_only_trials_per_s']:,.0f} without transit times)"
             if "rules_only_trials_per_s" in line else "")
    print(f"engine: {line['engine_trials_per_s']:,.0f} trials/s{rules} (median of "
          f"{line['repeats']} x {line['trials']:,} trials after a warm-up pass, chunk "
          f"{line['chunk_size']}); reference: {reference}; compile {line['compile_s']:.2f} s, "
          f"warm-up pass {line['first_pass_s']:.2f} s")
    if "arrival_trials_per_s" in line:
        print(f"selection: arrival: {line['arrival_trials_per_s']:,.0f} trials/s on the same "
              f"trials (arrival tables built in {line['arrival_tables_s']:.1f} s)")
    if result["scaling"]:
        import pandas as pd

        print(pd.DataFrame(result["scaling"]).to_string(index=False))
    if "enumeration_sets_per_s" in line:
        print(f"guarantee enumeration: {line['enumeration_sets_per_s']:,.0f} sets/s over all "
              f"{line['enumeration_sets']:,} sets of size {line['enumeration_k']}")
    if "mission_trials_per_s" in line:
        print(f"sorties: {line['mission_trials_per_s']:,.0f} trials/s (median of "
              f"{line['repeats']} x {line['mission_trials']:,} sorties, "
              f"{line['mission_events_mean']:.1f} events each, transits {line['mission_transits']}; "
              f"{line['mission_event_us']:.2f} us an event on each of {line['mission_devices']} "
              f"device{'s' if line['mission_devices'] > 1 else ''})")
    if "dubins_s" in line:
        print(f"dubins: {line['dubins_pairs']:,} pose pairs in {line['dubins_s']:.3f} s")
    for run in ("cold", "warm"):
        if f"main_job_{run}_s" in line:
            parts = ", ".join(f"{k.replace('_', ' ')} {v:.1f} s"
                              for k, v in line[f"main_job_{run}_timings_s"].items())
            outside = line.get(f"main_job_{run}_outside_phases_s")
            print(f"main job, {run} cache: {line[f'main_job_{run}_s']:.1f} s wall, peak "
                  f"{line[f'main_job_{run}_peak_rss_mb']:,.0f} MB"
                  + f" ({parts}" + (f", outside them {outside:.1f} s" if outside is not None
                                    else "") + ")")
    for path in paths:
        print(f"wrote {path}")
    print(json.dumps(line))
