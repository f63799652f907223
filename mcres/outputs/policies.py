"""The folders of ``mcres guarantee`` and ``mcres compare`` (SPEC 10), and their terminal text.

Each folder is staged and swapped in whole (:func:`mcres.util.files.staged_folder`): the JSON
document, a CSV where there is a table, and a small HTML report of its own (the run report's
sections are unchanged).
"""

from __future__ import annotations

import json
from pathlib import Path

import jinja2
import numpy as np

from ..util.files import staged_folder

_PAGE = jinja2.Environment(autoescape=True).from_string("""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>{{ title }}</title>
<style>body{font-family:sans-serif;max-width:60em;margin:2em auto}
table{border-collapse:collapse}td,th{border:1px solid #bbb;padding:.2em .5em;text-align:right}
</style></head><body>
<h1>{{ title }}</h1>
{% for line in lines %}<p>{{ line }}</p>{% endfor %}
{% if header %}<table><tr>{% for h in header %}<th>{{ h }}</th>{% endfor %}</tr>
{% for row in rows %}<tr>{% for cell in row %}<td>{{ cell }}</td>{% endfor %}</tr>{% endfor %}
</table>{% endif %}
{% for figure in figures %}<figure><img alt="{{ figure.caption }}" src="{{ figure.uri }}">
<figcaption>{{ figure.caption }}</figcaption></figure>{% endfor %}
</body></html>
""")


def guarantee_rows(doc: dict) -> tuple[list[str], list[list[str]]]:
    """The per-size table of a guarantee document."""
    timed = any("recovery_time_s" in e for e in doc["exact"])
    header = ["k", "sets checked", "exact success", "failing sets", "QoC min", "QoC mean",
              "UAVs per level (mean)"] + (["recovery s p50 / p95 / max"] if timed else [])
    rows = []
    for e in doc["exact"]:
        row = [str(e["k"]), f"{e['sets']:,}", f"{e['success_fraction']:.6f}",
               f"{e['failing_sets']:,}", f"{e['qoc']['min']:.4f}", f"{e['qoc']['mean']:.4f}",
               " ".join(f"{v:.2f}" for v in e["level_mean"])]
        if timed:
            t = e["recovery_time_s"]
            row.append(f"{t['p50']:.2f} / {t['p95']:.2f} / {t['max']:.2f}")
        rows.append(row)
    return header, rows


def guarantee_lines(doc: dict) -> list[str]:
    """The guarantee's statements, in words."""
    lines = [f"{doc['config']}: {doc['uavs']} UAVs, policy {doc['policy']}, failures at phase "
             f"{doc['failure_phase']:g} rad; {doc['sets_checked']:,} failure sets checked."]
    bound = doc["lower_bound"]
    lines.append(f"Proved by enumeration: {bound['statement']}." if bound["k"] else
                 "Enumeration proved no size safe (a single failure can defeat recovery).")
    found = doc["min_defeating_set"]
    if found is None:
        lines.append("No failure set defeats recovery.")
    else:
        proved = " (the smallest possible: enumeration proved every smaller set recovers)" \
            if found["proved_minimal"] else ""
        lines.append(f"Smallest defeating set found: {found['size']} failures{proved}: "
                     f"{','.join(map(str, found['ids']))}")
    return lines


def format_table(header: list[str], rows: list[list[str]]) -> str:
    widths = [max(len(r[k]) for r in [header, *rows]) for k in range(len(header))]
    return "\n".join("  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in [header, *rows])


def print_guarantee(doc: dict) -> None:
    print(format_table(*guarantee_rows(doc)))
    print()
    print("\n".join(guarantee_lines(doc)))


def write_guarantee(doc: dict, out: str | Path) -> Path:
    """``guarantee.json``, ``defeating.txt`` (a ``--fail-file`` line) and ``guarantee.html``."""
    header, rows = guarantee_rows(doc)
    with staged_folder(out) as folder:
        (folder / "guarantee.json").write_text(json.dumps(doc, indent=1))
        found = doc["min_defeating_set"]
        if found is not None:
            (folder / "defeating.txt").write_text(",".join(map(str, found["ids"])) + "\n")
        (folder / "guarantee.html").write_text(_PAGE.render(
            title=f"Guarantee: {doc['config']}", lines=guarantee_lines(doc), header=header,
            rows=rows, figures=[]))
    return Path(out)


def write_compare(doc: dict, frame, figure_uri: str | None, out: str | Path) -> Path:
    """``compare.json``, ``compare.csv`` (a row per point, variant and metric) and
    ``compare.html`` with the difference curves."""
    header = list(frame.columns)
    rows = [[_cell(v) for v in r] for r in frame.itertuples(index=False)]
    with staged_folder(out) as folder:
        (folder / "compare.json").write_text(json.dumps(doc, indent=1))
        frame.to_csv(folder / "compare.csv", index=False)
        figures = [] if figure_uri is None else [{
            "uri": figure_uri, "caption": "Paired differences against the first variant, per "
                                          "sweep point, with their intervals"}]
        (folder / "compare.html").write_text(_PAGE.render(
            title=f"Comparison: {doc['config']}", lines=compare_lines(doc), header=header,
            rows=rows, figures=figures))
    return Path(out)


def compare_lines(doc: dict) -> list[str]:
    names = ", ".join(v["name"] for v in doc["variants"])
    return [f"{doc['config']}: variants {names}, {doc['trials']:,} trials per point, seed "
            f"{doc['seed']}, the same failures in every variant (common random numbers); "
            f"differences are against {doc['variants'][0]['name']}, with "
            f"{doc['confidence']:.0%} intervals."]


def _cell(value) -> str:
    return f"{value:.4f}" if isinstance(value, float) else str(value)


def _setting(params: dict) -> str:
    return ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"
                     for k, v in params.items() if k != "model")


def compare_table(doc: dict) -> tuple[list[str], list[list[str]]]:
    """Per point and variant: the estimates, and the paired differences against the first."""
    header = ["point", "variant", "success", "diff [interval]", "QoC mean", "diff [interval]"]
    timed = "recovery_time_mean" in doc["points"][0]["variants"][0]
    if timed:
        header += ["time mean s", "diff [interval]", "time p95 s", "diff [interval]"]
    rows = []
    for point in doc["points"]:
        diffs = {d["name"]: d for d in point["differences"]}
        for var in point["variants"]:
            d = diffs.get(var["name"])
            row = [_setting(point["params"]), var["name"]]
            metrics = ["success_rate", "qoc_mean"] + (
                ["recovery_time_mean", "recovery_time_p95"] if timed else [])
            for metric in metrics:
                row.append(f"{var[metric]['estimate']:.4f}")
                if d is None:
                    row.append("(baseline)")
                else:
                    m = d[metric]
                    row.append(f"{m['difference']:+.4f} [{m['ci_low']:+.4f}, {m['ci_high']:+.4f}]")
            rows.append(row)
    return header, rows


def print_compare(doc: dict) -> None:
    print(format_table(*compare_table(doc)))
    print()
    print("\n".join(compare_lines(doc)))


def compare_figure(doc: dict) -> str | None:
    """The paired differences per metric against the swept parameter, as a PNG data URI."""
    import base64
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if len(doc["variants"]) < 2:
        return None
    points = doc["points"]
    keys = [k for k in points[0]["params"] if k != "model"]
    varying = [k for k in keys if len({str(p["params"][k]) for p in points}) > 1] or keys[:1]
    x = np.array([float(p["params"][varying[0]]) for p in points])
    order = np.argsort(x, kind="stable")
    metrics = [m for m in ("success_rate", "qoc_mean", "recovery_time_mean", "recovery_time_p95")
               if m in points[0]["differences"][0]]
    fig, axes = plt.subplots(1, len(metrics), figsize=(4 * len(metrics), 3.2), squeeze=False)
    for ax, metric in zip(axes[0], metrics):
        for v in range(len(points[0]["differences"])):
            d = [points[i]["differences"][v][metric] for i in order]
            y = np.array([e["difference"] for e in d])
            err = np.array([[e["difference"] - e["ci_low"] for e in d],
                            [e["ci_high"] - e["difference"] for e in d]])
            ax.errorbar(x[order], y, yerr=err, marker="o", capsize=3,
                        label=points[0]["differences"][v]["name"])
        ax.axhline(0, color="grey", lw=0.8)
        ax.set_title(metric.replace("_", " "))
        ax.set_xlabel(varying[0])
    axes[0][0].set_ylabel(f"difference from {doc['variants'][0]['name']}")
    axes[0][0].legend(fontsize="small")
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=90, metadata={"Software": None})
    plt.close(fig)
    return "data:image/png;base64," + base64.b64encode(buffer.getvalue()).decode()
