"""The report in seconds (issue 15, item 4): what makes it quicker changes none of its content.

The HTML's PNGs are rasterised from the PDF's figure pages (``outputs/report/raster.py``)
instead of being drawn a second time with Agg; these tests hold them to the picture Agg
draws of the same page, and the run folder's own files to what they were. Speed
itself is measured by hand and in ``mcres bench``, never here.
"""

import base64
import io
import os
import re
import shutil

import numpy as np
import pytest
from matplotlib.transforms import Bbox
from PIL import Image
from pypdf import PdfReader
from test_time_to_answer import coarse

import mcres.outputs.report.build as build
from mcres.outputs.folder import load_saved_run
from mcres.outputs.report import pages, write_report
from mcres.outputs.report.pdf import RC, _figure_page
from mcres.outputs.report.raster import MARGIN_IN, PNG_DPI
from mcres.outputs.runs import write_run
from mcres.sim.simulate import simulate


def small_uh_run(uh_config, folder):
    """A UH run folder of two points (0 and 19 losses), 128 trials, without its report."""
    config = coarse(uh_config).model_copy(
        update={"sweep": uh_config.sweep.model_copy(update={"values": [0, 19]}), "expect": []})
    return write_run(simulate(config, trials=128, seed=0, chunk_size=128), folder / "uh",
                     report=False)


@pytest.fixture(scope="module")
def small_run_dir(uh_config, tmp_path_factory):
    return small_uh_run(uh_config, tmp_path_factory.mktemp("speed"))


@pytest.fixture(scope="module")
def report_files(small_run_dir, tmp_path_factory):
    """The run folder's files before and after its report is written (into a copy). That the
    same folder gives the same bytes is test_report.py's rerun test."""
    folder = tmp_path_factory.mktemp("report") / "uh"
    shutil.copytree(small_run_dir, folder)
    before = {p.name: p.read_bytes() for p in folder.iterdir()}
    write_report(folder)
    return before, {p.name: p.read_bytes() for p in folder.iterdir()}


def _pngs(html: bytes) -> list[Image.Image]:
    found = re.findall(rb'src="data:image/png;base64,([^"]+)"', html)
    return [Image.open(io.BytesIO(base64.b64decode(data))).convert("RGB") for data in found]


def test_the_report_leaves_the_run_as_it_was(report_files):
    before, after = report_files
    assert sorted(set(after) - set(before)) == ["report.html", "report.pdf"]  # no partial file
    # The run's own files are left byte for byte as they were.
    for name in ("summary.json", "accumulators.npz", "config.yaml"):
        assert after[name] == before[name], name
    for figure in ("fig-deployment-paths", "fig-transitions", "fig-transition-detail"):
        assert f'id="{figure}"'.encode() in after["report.html"], figure


def _agg_png(spec, number: int) -> Image.Image:
    """The figure part of the figure's page as Agg draws it (the report's PNG before)."""
    import matplotlib as mpl

    with mpl.rc_context(RC):
        page, body = _figure_page(spec, number)
        box = body.bbox.transformed(page.dpi_scale_trans.inverted())
        box = Bbox.from_extents(box.x0, box.y0 - MARGIN_IN, box.x1, box.y1 + MARGIN_IN)
        buffer = io.BytesIO()
        page.savefig(buffer, format="png", dpi=PNG_DPI, bbox_inches=box)
    return Image.open(buffer).convert("RGB")


def _difference(a: Image.Image, b: Image.Image) -> float:
    """Mean absolute difference of two pictures, 0..1, over their common part, seen at a
    quarter of the resolution: anti-aliasing and sub-pixel offsets of thin lines average out
    there, what the picture shows does not."""
    w, h = min(a.width, b.width) // 4 * 4, min(a.height, b.height) // 4 * 4
    pa, pb = (np.asarray(x.crop((0, 0, w, h)).resize((w // 4, h // 4), Image.BOX), float) / 255
              for x in (a, b))
    return float(np.abs(pa - pb).mean())


def test_each_png_is_its_figure_page_as_agg_draws_it(report_files, small_run_dir):
    html = report_files[1]["report.html"]
    pngs = _pngs(html)
    specs = build._contents(load_saved_run(small_run_dir))[-1]
    assert len(pngs) == len(specs)
    ids = [spec.id for spec in specs]
    for figure in ("fig-deployment", "fig-resilience", "fig-transitions"):
        i = ids.index(figure)
        agg = _agg_png(specs[i], i + 1)
        png = pngs[i]
        # The same crop of the same page at the same resolution (rounding: a pixel).
        assert abs(png.width - agg.width) <= 1 and abs(png.height - agg.height) <= 1, figure
        # The same picture: only the anti-aliasing differs (PDFium's, not Agg's). On the UH
        # run's 12 figures this measured 0.006-0.021, and a neighbouring figure 0.061-0.29.
        same = _difference(png, agg)
        assert same < 0.03, (figure, same)
        other = _difference(pngs[(i + 1) % len(pngs)], agg)
        assert other > 2 * same, (figure, same, other)


def test_the_example_is_the_one_all_its_trials_would_choose(small_run_dir):
    """The example's search stops at the first trial using every kind of move; the scenario
    is the one the argmax over all EXAMPLE_TRIALS trials gives."""
    from mcres import reference
    from mcres.outputs.report.example import EXAMPLE_TRIALS, example_scenario
    from mcres.sim.simulator import Simulator, sample_failures

    run = load_saved_run(small_run_dir)
    model = run.model
    example = example_scenario(model)
    simulator = Simulator(model)
    index = [p.model_dump() for p in simulator.points].index(example.params)
    masks = sample_failures(simulator, range(EXAMPLE_TRIALS), run.config.run.seed, index=index)
    outcomes = [reference.recover(model.packing, np.nonzero(m)[0].tolist()) for m in masks]
    kinds = [len({m.kind for m in o.moves}) for o in outcomes]
    assert example.trial == int(np.argmax(kinds))
    assert example.scenario.failed == list(outcomes[example.trial].failed)
    assert [m.uav for m in example.scenario.moves] == [m.uav for m in outcomes[example.trial].moves]


def test_the_example_comes_from_trials_the_run_ran(uh_config):
    """A run of fewer trials than the search reads: its example is one of them."""
    from mcres.outputs.report.example import example_scenario
    from mcres.sim.model import Model

    full = example_scenario(Model(uh_config.with_run(trials=64)))
    assert full.trial >= 3  # the first 3 trials of UH's headline would not be searched
    few = example_scenario(Model(uh_config.with_run(trials=3)))
    assert few.trial < 3 and "its trials 0-2 " in few.why


#: Three of the report's quicker figures: two for part B, one for part A.
PARTS_FIGURES = ("fig-deployment", "fig-transitions", "fig-effective-coverage")


@pytest.fixture(scope="module")
def contents(small_run_dir):
    return build._contents(load_saved_run(small_run_dir))


def _pdf_of(contents, tmp_path, name, **kw):
    """A PDF of the small run's first and last tables and :data:`PARTS_FIGURES` by
    :func:`pages.write_pdf` (``kw``: how), its crops and those figures."""
    run, summary, front, headline, back, specs = contents
    specs = [spec for spec in specs if spec.id in PARTS_FIGURES]
    path = tmp_path / f"{name}.pdf"
    crops = pages.write_pdf(path, "title", summary, front[:1], specs, back[-1:], **kw)
    return path.read_bytes(), crops, specs


def test_a_second_process_draws_the_same_pdf(contents, tmp_path, report_files):
    forked, crops, specs = _pdf_of(contents, tmp_path, "forked", fork=True)
    alone, crops_alone, _ = _pdf_of(contents, tmp_path, "alone", fork=False)
    assert forked == alone and crops == crops_alone
    assert len(specs) == 3 and round(pages.FORKED_SHARE * len(specs)) == 2  # both parts
    # Every figure has a page of its own, in reading order, after the front text pages.
    assert [c.page for c in crops] == list(range(crops[0].page, crops[0].page + len(specs)))
    reader = PdfReader(io.BytesIO(forked))
    assert reader.metadata is None  # no producer, creator or date: bytes from the inputs
    for number, (spec, crop) in enumerate(zip(specs, crops), start=1):
        assert f"Figure {number}. {spec.title}" in reader.pages[crop.page].extract_text()
    # The report's own PDF is joined the same way: every figure and table has its page.
    report = PdfReader(io.BytesIO(report_files[1]["report.pdf"]))
    assert report.metadata is None
    text = "".join(page.extract_text() for page in report.pages)
    assert all(spec.title in text for spec in contents[-1])


def test_a_failed_second_process_leaves_its_part_to_this_one(contents, tmp_path, monkeypatch):
    alone, crops_alone, _ = _pdf_of(contents, tmp_path, "alone", fork=False)
    parent, drawn = os.getpid(), []
    figure_part = pages._figure_part

    def only_here(path, specs):
        if os.getpid() != parent:
            raise RuntimeError("the second process fails")
        drawn.append(len(specs))
        return figure_part(path, specs)

    monkeypatch.setattr(pages, "_figure_part", only_here)
    forked, crops, specs = _pdf_of(contents, tmp_path, "forked", fork=True)
    assert drawn == [round(pages.FORKED_SHARE * len(specs))]  # part B, drawn here instead
    assert forked == alone and crops == crops_alone
