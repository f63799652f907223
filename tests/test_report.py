"""The run report (issue 3): complete, self-contained, reproducible, and drawn for real.

One short UH run (300 trials, a 3-point sweep of k) is simulated once for the module; its
folder is written with the report, and the report's claims are checked on it. A short campus
run (iid, a hole, 2 x 2 root squares, a sweep over p) drives the figure functions through
the other failure model and the degenerate inputs (one point, all trials successful). Two
tiny UH runs without transitions (disabled, and one level) check that the report leaves the
SPEC 6 figures and tables out and still builds.
"""

from __future__ import annotations

import base64
import dataclasses
import io
import re
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure

from mcres.outputs import figures
from mcres.outputs.figures import paths as figure_paths
from mcres.outputs.folder import load_saved_run
from mcres.outputs.report import captions, tables, write_report
from mcres.outputs.report import example as report_example
from mcres.outputs.report.example import example_scenario
from mcres.outputs.report.tables import VOLATILE_PROVENANCE
from mcres.outputs.runs import write_run
from mcres.sim.simulate import simulate
from mcres.transits import flights as transitions

BASE_FIGURE_IDS = ["fig-deployment", "fig-scenario", "fig-resilience", "fig-levels", "fig-qoc",
                   "fig-criticality", "fig-convergence", "fig-effective-coverage"]
#: The SPEC 6 figures (issue 5), only where the run has transitions.
TRANSIT_FIGURE_IDS = ["fig-deployment-paths", "fig-transitions", "fig-transition-detail",
                      "fig-recovery-time"]
FIGURE_IDS = ["fig-deployment", "fig-deployment-paths", "fig-scenario", "fig-transitions",
              "fig-transition-detail", "fig-resilience", "fig-levels", "fig-qoc",
              "fig-recovery-time", "fig-criticality", "fig-convergence",
              "fig-effective-coverage"]
TRANSIT_FIGURE_TITLES = ["Deployment from the base", "Transitions between levels",
                         "One transition, piece by piece", "Recovery time"]
BASE_TABLE_IDS = ["table-parameters", "table-levels", "table-packing", "table-headline",
                  "table-scenario", "table-sweep", "table-provenance"]
TRANSIT_TABLE_IDS = ["table-transitions", "table-flights"]
TABLE_IDS = BASE_TABLE_IDS + TRANSIT_TABLE_IDS
SWEEP_K = [0, 19, 60]


class _Document(HTMLParser):
    """Tags, ids, attributes and table rows of an HTML document."""

    def __init__(self, text: str):
        super().__init__()
        self.tags: list[tuple[str, dict]] = []
        self.rows: dict[str, list[list[str]]] = {}
        self._table = None
        self._cell = None
        self.feed(text)
        self.close()

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        self.tags.append((tag, attrs))
        if tag == "table":
            self._table = attrs.get("id")
            self.rows[self._table] = []
        elif tag == "tr" and self._table:
            self.rows[self._table].append([])
        elif tag in ("td", "th") and self._table:
            self._cell = []

    def handle_endtag(self, tag):
        if tag == "table":
            self._table = None
        elif tag in ("td", "th") and self._cell is not None:
            self.rows[self._table][-1].append("".join(self._cell).strip())
            self._cell = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)

    def ids(self) -> set[str]:
        return {a["id"] for _, a in self.tags if "id" in a}


def _png_sources(html: str) -> list[bytes]:
    return [base64.b64decode(m) for m in re.findall(r'src="data:image/png;base64,([^"]+)"', html)]


def _pdf_pages(pdf: bytes) -> int:
    return len(re.findall(rb"/Type\s*/Page(?![a-zA-Z])", pdf))


def _pdf_text(path: Path) -> str:
    return subprocess.run(["pdftotext", "-layout", str(path), "-"], check=True,
                          capture_output=True, text=True, timeout=60).stdout


def _figure_headings(html: str) -> list[str]:
    """The figure ids of the HTML report, in order."""
    return [a["id"] for tag, a in _Document(html).tags if tag == "figure"]


@pytest.fixture(scope="module")
def uh_run(uh_config):
    # The CI gate's claims name sweep values of the full config; a short sweep drops them.
    config = uh_config.model_copy(
        update={"sweep": uh_config.sweep.model_copy(update={"values": SWEEP_K}), "expect": [],
                "transitions": uh_config.transitions.model_copy(update={"phase_grid": 72})})
    # Three chunks, the last one short; of the size the report-cache tests use (one program).
    return simulate(config, trials=300, seed=0, chunk_size=128)


@pytest.fixture(scope="module")
def run_dir(uh_run, tmp_path_factory) -> Path:
    return write_run(uh_run, tmp_path_factory.mktemp("first") / "uh")


@pytest.fixture(scope="module")
def html(run_dir) -> str:
    return (run_dir / "report.html").read_text(encoding="utf-8")


@pytest.fixture(scope="module")
def uh_saved(run_dir):
    """The UH run as the report loads it, its example scenario and the example's flights."""
    run = load_saved_run(run_dir)
    example = example_scenario(run.model)
    phase = transitions.trial_phase(run.model.motion, run.config.run.seed, example.trial)
    flights = transitions.scenario_flights(run.model.motion, run.model.packing,
                                           example.scenario.level, example.scenario.cell, phase)
    return run, example, flights


@pytest.fixture(scope="module")
def uh_deployment(uh_saved):
    return uh_saved[0].model.deployment()


@pytest.fixture(scope="module")
def campus_run(campus_config):
    config = campus_config.model_copy(
        update={"sweep": campus_config.sweep.model_copy(update={"values": [0.0, 0.3]}),
                "expect": []})
    return simulate(config, trials=200, seed=1, chunk_size=50)


@pytest.fixture(scope="module")
def campus_flights(campus_run):
    """The campus example's flights, at the failure phase of its trial."""
    model = campus_run.model
    example = example_scenario(model)
    phase = transitions.trial_phase(model.motion, campus_run.config.run.seed, example.trial)
    return transitions.scenario_flights(model.motion, model.packing, example.scenario.level,
                                        example.scenario.cell, phase)


# --- complete and self-contained -------------------------------------------------------------


def test_html_holds_every_figure_and_table(html):
    doc = _Document(html)
    ids = doc.ids()
    assert set(FIGURE_IDS) <= ids
    assert set(TABLE_IDS) <= ids
    images = [a for tag, a in doc.tags if tag == "img"]
    assert len(images) == len(FIGURE_IDS)
    assert len(doc.rows["table-sweep"]) == 1 + len(SWEEP_K)  # header + one row per value
    assert [row[0] for row in doc.rows["table-sweep"][1:]] == [str(k) for k in SWEEP_K]
    assert len(doc.rows["table-levels"]) == 1 + 4


def test_html_is_self_contained(html):
    doc = _Document(html)
    for tag, attrs in doc.tags:
        assert tag not in ("link", "script", "iframe"), tag
        if "src" in attrs:
            assert attrs["src"].startswith("data:image/png;base64,")
        if "href" in attrs:
            assert attrs["href"].startswith("#"), attrs["href"]
    assert "url(" not in html  # no stylesheet fetches either


def test_pdf_has_title_tables_and_a_page_per_figure(run_dir):
    pdf = (run_dir / "report.pdf").read_bytes()
    assert pdf.startswith(b"%PDF") and pdf.rstrip().endswith(b"%%EOF")
    assert _pdf_pages(pdf) >= 6
    assert _pdf_pages(pdf) >= len(FIGURE_IDS) + 2


def test_report_states_the_packing_count_against_the_paper(html):
    rows = _Document(html).rows["table-packing"]
    counts = {row[0]: row[1] for row in rows[1:]}
    assert counts["keep = overlap (default): leaf overlaps the area"] == "153"
    assert counts["keep = vertex (the paper's text): a leaf corner inside the area"] == "153"
    assert counts["the paper's Table 1 ('Number of Initial Nodes')"] == "109"


def test_levels_table_derives_radii_altitudes_footprints_and_quality(html):
    rows = _Document(html).rows["table-levels"][1:]
    # UH: r_min = h_1 = 80 m, fov 45 degrees, so r_c = h_l.
    assert [row[3] for row in rows] == ["80", "160", "320", "640"]  # r_l
    assert [row[4] for row in rows] == ["80", "160", "320", "640"]  # h_l
    assert [row[5] for row in rows] == ["80.0", "160.0", "320.0", "640.0"]  # r_c
    assert [row[6] for row in rows] == ["1", "0.5", "0.25", "0.125"]  # q_l


def test_figures_are_not_blank(html):
    sources = _png_sources(html)
    assert len(sources) == len(FIGURE_IDS)
    for png in sources:
        pixels = mpimg.imread(io.BytesIO(png), format="png")
        assert pixels.shape[0] > 200 and pixels.shape[1] > 200
        assert pixels[..., :3].std() > 0.05
        assert b"Software" not in png  # no tool stamp in the PNG text chunks


def test_figures_come_in_reading_order(html):
    """Each SPEC 6 figure follows the one it belongs with."""
    assert _figure_headings(html) == FIGURE_IDS


@pytest.mark.skipif(shutil.which("pdftotext") is None, reason="pdftotext is not installed")
def test_pdf_has_a_page_for_every_transit_figure_and_table(run_dir):
    text = _pdf_text(run_dir / "report.pdf")
    headings = re.findall(r"^\s*Figure (\d+)\. (.+?)\s*$", text, flags=re.M)
    titles = [title for _, title in headings]
    assert [int(k) for k, _ in headings] == list(range(1, len(FIGURE_IDS) + 1))
    for title in TRANSIT_FIGURE_TITLES:
        assert title in titles
    assert "Transitions (SPEC 6)" in text and "Flights of the example scenario" in text
    assert "flown off by stretching the climb" in text  # how slack is absorbed, stated


# --- transitions (SPEC 6) --------------------------------------------------------------------


def _rows(html: str, table: str) -> dict[str, list[str]]:
    return {row[0]: row[1:] for row in _Document(html).rows[table][1:]}


def test_headline_table_gives_the_summary_recovery_times(html, uh_saved):
    summary = uh_saved[0].headline
    t = summary["recovery_time"]
    rows = _rows(html, "table-headline")
    mean, interval = rows["recovery time, latest arrival (mean, s)"]
    assert float(mean) == pytest.approx(t["mean"], abs=5e-4)
    lo, hi = (float(v) for v in interval.strip("[]").split(","))
    assert lo <= t["mean"] <= hi
    median, spread = rows["recovery time (median, s; interval: 5-95 % of trials)"]
    # Quantiles are multiples of the 10 ms bins, so two decimals give them exactly.
    assert median == f"{t['p50']:.2f}"
    assert spread == f"[{t['p05']:.2f}, {t['p95']:.2f}]"
    assert t["p05"] <= t["p50"] <= t["p95"] and t["p95"] > 0
    distance, _ = rows["distance flown per trial, all movers (mean, m)"]
    assert float(distance) == pytest.approx(summary["distance_mean"], abs=0.05)


def test_sweep_table_gives_recovery_time_per_point(html, uh_saved):
    by_k = {float(p["params"]["k"]): p for p in uh_saved[0].sweep}
    header, *rows = _Document(html).rows["table-sweep"]
    assert header[-1] == "recovery time mean / 95 % (s)"
    for row in rows:
        t = by_k[float(row[0])]["recovery_time"]
        assert row[-1] == f"{t['mean']:.2f} / {t['p95']:.2f}"
    assert rows[0][-1] == "0.00 / 0.00"  # k = 0: nobody moves


def test_report_states_the_time_to_full_deployment(html, uh_run, uh_deployment):
    deployment = uh_deployment
    rows = _rows(html, "table-transitions")
    value = rows["deployment: time to full deployment"][0]
    assert value.startswith(f"{deployment.recovery_time:.2f} s")
    assert f"deploying the fleet from the base takes {deployment.recovery_time:.1f} s" in html
    base = transitions.default_base(uh_run.config)
    assert rows["deployment: base pose (ground level)"][0].startswith(f"({base.x:g}, {base.y:g}) m")


def test_transit_table_and_flights_follow_the_example_trial(html, uh_saved):
    """The example's flights are timed at the failure phase its Monte-Carlo trial drew."""
    _, example, flights = uh_saved
    phase = flights.failure_phase
    rows = _rows(html, "table-transitions")
    assert rows["example: trial, level 1's phase φ0 at the failures"][0].startswith(
        f"trial {example.trial}, φ0 = {phase:.4f} rad")
    assert rows["example: recovery time (latest arrival)"][0] == f"{flights.recovery_time:.2f} s"
    listed = _Document(html).rows["table-flights"][1:]
    assert [int(r[0]) for r in listed] == [f.uav for f in flights.flights][:tables.FLIGHT_ROWS]
    assert max(float(r[-1]) for r in listed) == pytest.approx(flights.recovery_time, abs=0.005)
    # Every listed flight flies at least its shortest path: v T >= D (to float32 round-off).
    assert all(float(r[5]) >= float(r[4]) - 0.1 for r in listed)


def test_deployment_figure_is_left_out_above_the_fleet_limit(uh_saved, monkeypatch):
    run, example, _ = uh_saved
    monkeypatch.setattr(report_example, "DEPLOYMENT_MAX_UAVS", run.model.packing.n_leaves - 1)
    transit = report_example.transits(run, example)
    assert transit.deployment is None and transit.example.flights
    ids = [spec.id for spec in captions.figure_specs(run, example, transit)]
    assert "fig-deployment-paths" not in ids
    assert set(TRANSIT_FIGURE_IDS) - {"fig-deployment-paths"} <= set(ids)
    table = tables.transitions_table(run, transit)
    assert "deployment paths are left out" in table.note
    assert dict(table.rows)["deployment: time to full deployment"].startswith("not computed")


@pytest.fixture(scope="module", params=["disabled", "one level"])
def untimed_dir(request, uh_config, tmp_path_factory) -> Path:
    if request.param == "disabled":
        update = {"transitions": uh_config.transitions.model_copy(update={"enabled": False})}
    else:
        update = {"packing": uh_config.packing.model_copy(update={"levels": 1})}
    config = uh_config.model_copy(update={**update, "sweep": None, "expect": []})
    result = simulate(config, trials=40, seed=0, chunk_size=40)
    return write_run(result, tmp_path_factory.mktemp("untimed") / "uh")


def test_report_without_transitions_builds_without_their_figures(untimed_dir):
    html = (untimed_dir / "report.html").read_text(encoding="utf-8")
    doc = _Document(html)
    assert _figure_headings(html) == BASE_FIGURE_IDS
    assert not set(TRANSIT_TABLE_IDS) & doc.ids()
    assert set(BASE_TABLE_IDS) <= doc.ids()
    assert not any(row[0].startswith("recovery time") for row in doc.rows["table-headline"])
    assert "recovery time mean / 95 % (s)" not in doc.rows["table-sweep"][0]
    assert _rows(html, "table-parameters")["transitions (SPEC 6)"][0].startswith("off")
    assert len(_png_sources(html)) == len(BASE_FIGURE_IDS)
    pdf = (untimed_dir / "report.pdf").read_bytes()
    assert pdf.startswith(b"%PDF") and _pdf_pages(pdf) >= len(BASE_FIGURE_IDS) + 2
    if shutil.which("pdftotext"):
        text = _pdf_text(untimed_dir / "report.pdf")
        assert "Transitions between levels" not in text and "Recovery time" not in text


# --- reproducible ----------------------------------------------------------------------------


def test_rerun_with_same_seed_gives_identical_files(uh_run, run_dir, tmp_path):
    """A rerun with the same seed gives the same totals (SPEC 5) and differs only in the
    timing (and resume) fields of the provenance, so those are changed here; the second
    folder is written without a report and ``write_report`` then rebuilds it from the saved
    files alone."""
    timings = {"created": "1999-12-31T23:59:59+00:00", "wall_s": 1234.5, "compile_s": 99.9,
               "trials_per_s": 0.1, "resumed_from_trials": 100,
               "timings_s": {"startup": 9.9, "report": 0.1}, "peak_rss_mb": 1.0}
    assert set(timings) == set(VOLATILE_PROVENANCE)
    rerun = dataclasses.replace(uh_run, provenance={**uh_run.provenance, **timings})
    other = write_run(rerun, tmp_path / "uh", report=False)
    assert not (other / "report.html").exists()
    paths = write_report(other)
    assert paths == [other / "report.html", other / "report.pdf"]
    for name in ("report.html", "report.pdf"):
        assert (other / name).read_bytes() == (run_dir / name).read_bytes(), name
    assert not [p.name for p in other.iterdir() if ".partial-" in p.name]


def test_report_leaves_out_run_dependent_provenance(html, run_dir):
    pdf = (run_dir / "report.pdf").read_bytes()
    assert b"/CreationDate" not in pdf and b"/Producer" not in pdf and b"/Creator" not in pdf
    fields = {row[0] for row in _Document(html).rows["table-provenance"][1:]}
    assert "seed" in fields and "trials" in fields
    assert not fields & set(VOLATILE_PROVENANCE)


# --- drawn in a browser ----------------------------------------------------------------------


@pytest.mark.skipif(shutil.which("chromium") is None, reason="chromium is not installed")
def test_chromium_draws_every_figure(html, tmp_path):
    """The report opened in headless Chromium, its figures pinned into a grid of white cells
    above the page: a figure the browser cannot decode leaves its cell plain white."""
    cols, width, height = 4, 400, 300
    pins = "".join(
        f"#{fid} img {{ left: {(k % cols) * width}px; top: {(k // cols) * height}px; }}"
        for k, fid in enumerate(FIGURE_IDS))
    style = (f"<style>#test-cover {{ position: fixed; inset: 0; background: #fff; z-index: 9; }}"
             f"figure img {{ position: fixed; width: {width - 10}px; height: {height - 10}px; "
             f"object-fit: fill; z-index: 10; border: 0; margin: 0; max-width: none; }}"
             f"{pins}</style>")
    page = html.replace("</head>", style + "</head>", 1).replace(
        "<body>", '<body><div id="test-cover"></div>', 1)
    page = re.sub(r'alt="[^"]*"', 'alt=""', page)  # a broken image then draws nothing
    (tmp_path / "page.html").write_text(page, encoding="utf-8")
    shot = tmp_path / "shot.png"
    subprocess.run(
        ["chromium", "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--no-first-run", f"--user-data-dir={tmp_path / 'profile'}",
         f"--screenshot={shot}",
         f"--window-size={cols * width},{-(-len(FIGURE_IDS) // cols) * height}",
         (tmp_path / "page.html").as_uri()],
        check=True, capture_output=True, timeout=60)
    pixels = mpimg.imread(shot)[..., :3]
    for k, fid in enumerate(FIGURE_IDS):
        x, y = (k % cols) * width, (k // cols) * height
        cell = pixels[y + 10:y + height - 20, x + 10:x + width - 20]
        assert cell.std() > 0.03, f"{fid} looks blank in Chromium"


# --- the figure functions on other inputs ----------------------------------------------------


def _drawn(fig) -> np.ndarray:
    assert isinstance(fig, Figure)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=40)
    return mpimg.imread(io.BytesIO(buffer.getvalue()), format="png")


def test_figure_functions_draw_the_campus_run(campus_run):
    """iid failures, a hole, 2 x 2 root squares, a sweep over p (not k)."""
    packing, vehicle = campus_run.model.packing, campus_run.config.vehicle
    summary = campus_run.summary()["points"]
    headline = campus_run.points[0]
    example = example_scenario(campus_run.model)
    assert example.scenario.failed  # p = 0.1 of 312 UAVs: some fail
    drawn = [
        figures.deployment_map(packing, vehicle),
        figures.scenario_panels(packing, vehicle, example.scenario),
        figures.resilience_curves(summary[1:], "failures.p", packing.n_leaves, headline=summary[0]),
        figures.level_distribution(headline),
        figures.qoc_distribution(headline),
        figures.criticality_map(packing, headline),
        figures.convergence(headline),
    ]
    for fig in drawn:
        assert _drawn(fig)[..., :3].std() > 0.05


def test_transit_figures_draw_the_campus_run(campus_run, campus_flights):
    """The SPEC 6 figures on another area: recovery-time panel in the sweep curves, the
    recovery-time distribution, the example's transitions and its latest mover."""
    packing, motion = campus_run.model.packing, campus_run.model.motion
    summary = campus_run.summary()["points"]
    flights = campus_flights
    assert flights.flights
    curves = figures.resilience_curves(summary[1:], "failures.p", packing.n_leaves)
    assert [ax.get_title() for ax in curves.axes][3] == "Recovery time (latest arrival)"
    detail = figures.transition_detail(motion, flights)
    last = figures.longest_flight(flights)
    assert f"UAV {last.uav}:" in detail.axes[0].get_title()
    for fig in [curves, figures.recovery_time_distribution(campus_run.points[0]),
                figures.transition_paths(packing, motion, flights), detail]:
        assert _drawn(fig)[..., :3].std() > 0.05


def test_flight_paths_run_from_break_off_to_join_in(campus_run, campus_flights):
    """The drawn paths are the flights' own: they start at break-off, end at join-in, and
    their pieces add up to the horizontal length of the shortest path."""
    flights = campus_flights
    paths = figures.flight_paths(campus_run.model.motion, flights.flights)
    start = np.array([f.break_off for f in flights.flights])
    end = np.array([f.join_in for f in flights.flights])
    assert np.abs(paths.poses[:, 0, :3] - start[:, :3]).max() < 0.01
    assert np.abs(paths.poses[:, -1, :3] - end[:, :3]).max() < 0.05
    horizontal = np.hypot(*np.diff(paths.poses[..., :2], axis=1).transpose(2, 0, 1)).sum(axis=1)
    assert horizontal == pytest.approx(paths.pieces.sum(axis=1), rel=1e-3)
    D = np.array([f.min_length for f in flights.flights])
    climb = end[:, 2] - start[:, 2]
    assert np.hypot(paths.pieces.sum(axis=1), climb) == pytest.approx(D, rel=1e-3)


def test_big_fleets_draw_an_evenly_spaced_subset_of_paths():
    picked = figures.subset(50_000)
    assert len(picked) == figures.MAX_PATHS
    assert picked[0] == 0 and picked[-1] == 49_999 and np.all(np.diff(picked) > 0)
    assert np.array_equal(figures.subset(120), np.arange(120))


def test_deployment_figure_draws_the_subset_it_states(uh_saved, uh_deployment, monkeypatch):
    """With a limit below UH's 153 UAVs, the figure draws that many paths and says so."""
    run = uh_saved[0]
    model, deployment = run.model, uh_deployment
    assert len(deployment.flights) == model.packing.n_leaves == 153
    monkeypatch.setattr(figure_paths, "MAX_PATHS", 50)
    fig = figures.deployment_paths(model.packing, model.motion, deployment,
                                   transitions.default_base(run.config))
    ax = fig.axes[0]
    tracks = [c for c in ax.collections if isinstance(c, LineCollection)]
    assert len(tracks) == 1 and len(tracks[0].get_segments()) == 50
    assert "50 of 153 paths drawn" in ax.get_title()
    assert f"full after {deployment.recovery_time:.1f} s" in ax.get_title()
    assert _drawn(fig)[..., :3].std() > 0.05


def test_figure_functions_handle_one_point_and_all_successes(campus_run):
    """p = 0: no failure, every trial a success, a QoC loss of exactly 0 (a point mass), a
    criticality map of zeros; and a 'sweep' of that one point."""
    packing = campus_run.model.packing
    point = campus_run.points[1]
    assert point.params["p"] == 0.0 and point.acc.success == point.acc.trials
    one = campus_run.summary()["points"][1:2]
    assert point.acc.time_hist.sum() == point.acc.time_hist[0] == point.acc.trials
    for fig in [
        figures.resilience_curves(one, "failures.p", packing.n_leaves),
        figures.recovery_time_distribution(point),
        figures.level_distribution(point),
        figures.qoc_distribution(point),
        figures.criticality_map(packing, point),
        figures.convergence(point),
    ]:
        assert _drawn(fig)[..., :3].std() > 0.05
