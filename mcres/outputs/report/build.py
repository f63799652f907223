"""The run report (issue 3): ``report.html`` and ``report.pdf`` from a run folder.

The report is rebuilt from the saved files alone (``config.yaml``, ``summary.json``,
``accumulators.npz``); the packing is planned again from the config (cheap, host only) and
no Monte-Carlo trial is run. One example scenario goes through the recovery rules. With
transitions (SPEC 6, issue 5) its movers' flights are timed at the failure phase its trial
drew, and the deployment from the base is planned (up to :data:`DEPLOYMENT_MAX_UAVS` UAVs).

Both files are byte-for-byte functions of those inputs, so two runs with the same seed give
identical reports: matplotlib is told to write no dates or tool names, the SVG hash salt is
fixed, and the provenance fields that change from run to run (timings, the creation time)
stay in ``summary.json`` and out of the report. Each file is written under a temporary name
and renamed into place, so a reader never sees half a report.
"""

from __future__ import annotations

from concurrent.futures import Future
from importlib import resources
from pathlib import Path

import jinja2

from ... import __version__
from ...util.files import atomic_write
from ..figures import level_colour, setting_label
from ..folder import SavedRun, load_saved_run
from . import pages
from .captions import figure_specs
from .design import coverage_figure, design_figure, design_table
from .example import Prepared, Transits, example_scenario, transits
from .raster import png_data_uris
from .sortie_example import example_sortie
from .tables import (
    flights_table,
    headline_table,
    level_table,
    packing_table,
    parameter_table,
    provenance_table,
    scenario_table,
    sweep_table,
    transitions_table,
)


def verdict(run: SavedRun, transits: Transits | None = None) -> str:
    """The headline result in a sentence, and with transitions one on the time it takes."""
    h = run.headline
    lo, hi = h["success"]["ci"]
    q = h["qoc"]
    n = run.model.packing.n_leaves
    exact = run.config.failures.model in ("k_of_n", "fraction")
    lost = (f"{h['failed_mean']:.0f} of {n} UAVs failed" if exact
            else f"{h['failed_mean']:.1f} of {n} UAVs failed on average")
    return (f"At the headline setting ({setting_label(h['params'])}: {lost}), the recovery "
            f"rules restored "
            f"full coverage in {100 * h['success']['rate']:.2f} % of {h['trials']:,} trials "
            f"(95 % interval {100 * lo:.2f}–{100 * hi:.2f} %); the median QoC loss was "
            f"{1 - q['p50']:.4f} (5–95 % of trials: {1 - q['p95']:.4f}–{1 - q['p05']:.4f})."
            + _time_verdict(run, transits))


def _time_verdict(run: SavedRun, transits: Transits | None) -> str:
    if transits is None:
        return ""
    t = run.headline["recovery_time"]
    text = (f" Recovery (the latest mover's arrival in phase) took {t['p50']:.2f} s at the "
            f"median and at most {t['p95']:.2f} s in 95 % of trials")
    if transits.deployment is None:
        return text + "."
    return text + (f"; deploying the fleet from the base takes "
                   f"{transits.deployment.recovery_time:.1f} s.")


def _template() -> jinja2.Template:
    text = resources.files("mcres.outputs.report").joinpath("templates/report.html.j2").read_text("utf-8")
    env = jinja2.Environment(autoescape=True, trim_blocks=True, lstrip_blocks=True,
                             undefined=jinja2.StrictUndefined)
    return env.from_string(text)


def _contents(full, prepared: Prepared | None = None) -> tuple:
    """The report's parts, in order: the run it describes (the headline of a design sweep),
    the summary sentence, the tables before and after the headline table, the figures.
    ``prepared``: the config-only parts of ``full``, if computed already."""
    run = full.headline_only() if full.config.design else full  # design points: own table
    example = example_scenario(run.model) if prepared is None else prepared.example
    sortie = example_sortie(run.model) if prepared is None else prepared.sortie
    transit = transits(run, example)
    front = [parameter_table(run), level_table(run), packing_table(run)]
    headline = headline_table(run)
    back = [scenario_table(example)]
    if transit is not None:
        back += [transitions_table(run, transit), flights_table(transit)]
    back += [sweep_table(run)] + ([design_table(full)] if full.config.design else [])
    back += [provenance_table(run)]
    specs = figure_specs(run, example, transit, sortie)
    specs.append(coverage_figure(run))  # E_k per UAV (issue 18)
    if full.config.design:
        specs.append(design_figure(full))
    comms = run.summary.get("comms")
    if comms:  # failures over radio links (SPEC 9): a table up front and the range figure
        from .radio import comms_specs, comms_table
        front.append(comms_table(comms))
        specs += comms_specs(comms)
    summary = verdict(run, transit)
    mission = run.summary.get("mission")
    if mission:  # sorties (SPEC 8) lead, a sweep over mission.* first (it is the answer
        # such a run asks for); the plain batch at t = 0 follows
        from .mission import (
            BATCH_FIGURES,
            BATCH_TABLES,
            batch_fails_nobody,
            mission_table,
            mission_verdict,
            secondary,
        )
        front.insert(0, mission_table(mission, comms))
        order = ("fig-mission-sweep", "fig-survival", "fig-coverage-time", "fig-sortie-example")
        lead = sorted((spec for spec in specs if spec.id in order),
                      key=lambda spec: order.index(spec.id))
        specs = lead + [spec for spec in specs if spec not in lead]
        if batch_fails_nobody(full):  # every point of a design sweep, not its headline alone
            # Without failures at t = 0 the plain run's figures and the example's moves show
            # a fleet nobody touched: the sorties are the whole result.
            specs = [spec for spec in specs if spec.id not in BATCH_FIGURES]
            front, back = ([table for table in tables if table.id not in BATCH_TABLES]
                           for tables in (front, back))
        summary = mission_verdict(mission, comms) + " " + secondary(summary, full)
    return run, summary, front, headline, back, specs


def _prepared(prepared: Future | None) -> Prepared | None:
    if prepared is None:
        return None
    try:
        return prepared.result()  # waits here, inside the report's time
    except Exception:  # noqa: BLE001 -- the report's own path computes them again, and
        return None  # raises the error there, if it is one


def write_report(run_dir: Path, prepared: Future | None = None) -> list[Path]:
    """Write ``report.html`` and ``report.pdf`` into ``run_dir`` from its saved files; returns
    their paths. Same files in, same bytes out.

    ``prepared``: a future of :func:`~.example.prepare` (``mcres run`` computes it while its
    simulation runs); used only when it was prepared from the folder's own config, else (or
    when it failed) those parts are computed here, as without it."""
    run_dir = Path(run_dir)
    parts = _prepared(prepared)
    saved = load_saved_run(run_dir, model=parts.model if parts is not None else None)
    if parts is not None and saved.model is not parts.model:
        parts = None  # prepared from another config than the folder's
    run, summary, front, headline, back, specs = _contents(saved, parts)
    title = f"mcres resilience report: {run.config.name}"
    html_path, pdf_path = run_dir / "report.html", run_dir / "report.pdf"

    srcs: list[str] = []

    def write_pdf(path: Path) -> None:
        crops = pages.write_pdf(path, title, summary, front + [headline], specs, back)
        # The HTML's PNGs from the finished PDF (:mod:`.raster`): each page drawn once.
        srcs[:] = png_data_uris(path, crops)

    def write_html(path: Path) -> None:
        rendered = [{"id": spec.id, "number": number, "title": spec.title,
                     "caption": spec.caption, "src": src}
                    for number, (spec, src) in enumerate(zip(specs, srcs), start=1)]
        html = _template().render(
            title=title, version=__version__, verdict=summary, front=front,
            headline=headline, back=back,
            figures=rendered, levels=[(lv, level_colour(lv)) for lv in
                                      range(1, run.config.packing.levels + 1)],
        )
        path.write_text(html, encoding="utf-8")

    atomic_write(pdf_path, write_pdf)
    atomic_write(html_path, write_html)
    return [html_path, pdf_path]
