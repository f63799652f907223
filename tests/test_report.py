"""The run report (issue 3): complete, self-contained, reproducible, and drawn for real.

One short UH run (300 trials, a 3-point sweep of k) is simulated once for the module; its
folder is written with the report, and the report's claims are checked on it. A short campus
run (iid, a hole, 2 x 2 root squares, a sweep over p) drives the figure functions through
the other failure model and the degenerate inputs (one point, all trials successful).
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
from matplotlib.figure import Figure

from mcres import figures
from mcres.report import VOLATILE_PROVENANCE, example_scenario, write_report
from mcres.run import simulate, write_run

FIGURE_IDS = ["fig-deployment", "fig-scenario", "fig-resilience", "fig-levels", "fig-qoc",
              "fig-criticality", "fig-convergence"]
TABLE_IDS = ["table-parameters", "table-levels", "table-packing", "table-headline",
             "table-scenario", "table-sweep", "table-provenance"]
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


@pytest.fixture(scope="module")
def uh_run(uh_config):
    # The CI gate's claims name sweep values of the full config; a short sweep drops them.
    config = uh_config.model_copy(
        update={"sweep": uh_config.sweep.model_copy(update={"values": SWEEP_K}), "expect": []})
    return simulate(config, trials=300, seed=0, chunk_size=100)


@pytest.fixture(scope="module")
def run_dir(uh_run, tmp_path_factory) -> Path:
    return write_run(uh_run, tmp_path_factory.mktemp("first") / "uh")


@pytest.fixture(scope="module")
def html(run_dir) -> str:
    return (run_dir / "report.html").read_text(encoding="utf-8")


@pytest.fixture(scope="module")
def campus_run(campus_config):
    config = campus_config.model_copy(
        update={"sweep": campus_config.sweep.model_copy(update={"values": [0.0, 0.3]}),
                "expect": []})
    return simulate(config, trials=200, seed=1, chunk_size=50)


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


# --- reproducible ----------------------------------------------------------------------------


def test_rerun_with_same_seed_gives_identical_files(uh_run, run_dir, tmp_path):
    """A rerun with the same seed gives the same totals (SPEC 5) and differs only in the
    timing (and resume) fields of the provenance, so those are changed here; the second
    folder is written without a report and ``write_report`` then rebuilds it from the saved
    files alone."""
    timings = {"created": "1999-12-31T23:59:59+00:00", "wall_s": 1234.5, "compile_s": 99.9,
               "trials_per_s": 0.1, "resumed_from_trials": 100}
    assert set(timings) == set(VOLATILE_PROVENANCE)
    rerun = dataclasses.replace(uh_run, provenance={**uh_run.provenance, **timings})
    other = write_run(rerun, tmp_path / "uh", report=False)
    assert not (other / "report.html").exists()
    paths = write_report(other)
    assert paths == [other / "report.html", other / "report.pdf"]
    for name in ("report.html", "report.pdf"):
        assert (other / name).read_bytes() == (run_dir / name).read_bytes(), name
    assert not [p.name for p in other.iterdir() if ".tmp-" in p.name]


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
         f"--screenshot={shot}", f"--window-size={cols * width},{2 * height}",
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
    packing, vehicle = campus_run.planner.packing, campus_run.config.vehicle
    summary = campus_run.summary()["points"]
    headline = campus_run.points[0]
    example = example_scenario(campus_run.planner)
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


def test_figure_functions_handle_one_point_and_all_successes(campus_run):
    """p = 0: no failure, every trial a success, a QoC loss of exactly 0 (a point mass), a
    criticality map of zeros; and a 'sweep' of that one point."""
    packing = campus_run.planner.packing
    point = campus_run.points[1]
    assert point.params["p"] == 0.0 and point.acc.success == point.acc.trials
    one = campus_run.summary()["points"][1:2]
    for fig in [
        figures.resilience_curves(one, "failures.p", packing.n_leaves),
        figures.level_distribution(point),
        figures.qoc_distribution(point),
        figures.criticality_map(packing, point),
        figures.convergence(point),
    ]:
        assert _drawn(fig)[..., :3].std() > 0.05
