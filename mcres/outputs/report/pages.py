"""The report's PDF drawn in two parts at once: figure pages by a second process (issue 15).

matplotlib draws on one core, and the report's PDF was most of the report's time, with the
machine's other core idle. So the PDF is written as two documents: part A, the text pages and
the last figures, drawn here, and part B, the first :data:`FORKED_SHARE` of the figures, drawn
by a forked copy of this process at the same time. pypdf joins them in reading order.

The split depends only on the number of figures, and part B is the same document whichever
process draws it: where no second process can run (one core, no ``fork``) or it fails, this
process draws part B itself, and the report has the same bytes.

The forked process only draws with matplotlib and writes its part to a temporary folder; it
never calls JAX, whose threads it does not have (JAX warns on any fork for that reason), and
it ends with ``os._exit``, running no interpreter teardown.
"""

from __future__ import annotations

import io
import json
import os
import signal
import sys
import tempfile
import warnings
from pathlib import Path

import matplotlib as mpl
from matplotlib.backends.backend_pdf import PdfPages

from .captions import FigureSpec
from .pdf import PDF_METADATA, RC, _figure_page, _TextPages
from .raster import Crop, figure_crop
from .tables import Table

#: The figures part B takes, from the first: part A also draws the text pages. UH's report,
#: each part timed alone on a 2-core machine, twice: with 7 of 12 figures in B, A took 4.4 and
#: 6.3 s and B 4.6 and 5.0 s; with 6, A 6.7-6.8 s and B 5.4-5.8 s; with 8, A 3.9-5.4 s and B
#: 5.2-5.7 s.
FORKED_SHARE = 0.6


def write_pdf(path: Path, title: str, summary: str, front: list[Table], specs: list[FigureSpec],
              back: list[Table], fork: bool | None = None) -> list[Crop]:
    """Write the report's PDF to ``path``: the title, ``summary`` and ``front`` tables, a page
    per figure of ``specs``, then the ``back`` tables. Returns each figure's crop (its page in
    the PDF). ``fork``: draw part B in a second process (None: where one can run)."""
    split = round(FORKED_SHARE * len(specs)) if len(specs) > 1 else 0
    forked, ours = specs[:split], specs[split:]
    with tempfile.TemporaryDirectory(prefix="mcres-report-") as folder:
        part_b = Path(folder) / "figures.pdf"
        child = None
        if forked and (can_fork() if fork is None else fork):
            child = _start(lambda: _figure_part(part_b, forked))
        try:
            part_a, front_pages, pages_a, crops_a = _text_part(title, summary, front, ours,
                                                               split + 1, back)
        finally:
            crops_b = _finish(child, part_b)
        if crops_b is None:  # no second process, or it failed: the same part, drawn here
            crops_b = _figure_part(part_b, forked) if forked else []
        order = ([("a", i) for i in range(front_pages)] + [("b", i) for i in range(split)]
                 + [("a", i) for i in range(front_pages, pages_a)])
        _join(path, {"a": part_a, "b": part_b.read_bytes() if forked else b""}, order)
    # In the joined PDF, part B's figures come after part A's front pages, and A's after B's.
    return ([Crop(front_pages + c.page, c.sides) for c in crops_b]
            + [Crop(split + c.page, c.sides) for c in crops_a])


def can_fork() -> bool:
    """Whether a second process may draw part B: on Linux (``fork`` is its default way to
    start one), with a second core to run it, and outside ``jax.distributed`` (a copy of a
    process holding its coordination links is left alone)."""
    if not sys.platform.startswith("linux") or len(os.sched_getaffinity(0)) < 2:
        return False
    jax = sys.modules.get("jax")
    return jax is None or not jax.distributed.is_initialized()


def _text_part(title, summary, front, specs, first: int, back) -> tuple:
    """Part A: the front text pages, the figures ``specs`` (numbered from ``first``), the back
    text pages; returns its bytes, its numbers of front pages and of pages, and its figures'
    crops."""
    buffer = io.BytesIO()
    with mpl.rc_context(RC), PdfPages(buffer, metadata=PDF_METADATA) as pdf:
        pages = _TextPages(pdf)
        pages.heading(title, size=15)
        pages.paragraph(summary, size=9.5)
        for table in front:
            pages.table(table)
        pages.flush()
        front_pages = pdf.get_pagecount()
        crops = _figures(pdf, specs, first)
        for table in back:
            pages.table(table)
        pages.flush()
        count = pdf.get_pagecount()
    return buffer.getvalue(), front_pages, count, crops


def _figures(pdf: PdfPages, specs: list[FigureSpec], first: int) -> list[Crop]:
    crops = []
    for number, spec in enumerate(specs, start=first):
        page, body = _figure_page(spec, number)
        crops.append(figure_crop(pdf.get_pagecount(), page, body))
        pdf.savefig(page)
    return crops


def _figure_part(path: Path, specs: list[FigureSpec]) -> list[Crop]:
    """Part B: a page per figure of ``specs`` (the report's first) in a PDF at ``path``, and
    its crops beside it (``path`` with ``.json``), for the process that forked this one."""
    with mpl.rc_context(RC), PdfPages(path, metadata=PDF_METADATA) as pdf:
        crops = _figures(pdf, specs, 1)
    path.with_suffix(".json").write_text(json.dumps([[c.page, list(c.sides)] for c in crops]))
    return crops


def _start(work) -> int:
    """``work()`` in a forked process; returns its pid. The child's exit status says whether
    ``work`` returned (0) or raised (1)."""
    for stream in (sys.stdout, sys.stderr):
        stream.flush()  # nothing buffered here is written twice
    with warnings.catch_warnings():
        # JAX's warning is for a child that uses JAX; Python 3.12's for any threaded parent.
        warnings.filterwarnings("ignore", message=r".*fork\(\)", category=RuntimeWarning)
        warnings.filterwarnings("ignore", message=r".*fork\(\)", category=DeprecationWarning)
        pid = os.fork()
    if pid == 0:  # the child
        code = 1
        try:
            work()
            code = 0
        finally:
            os._exit(code)
    return pid


def _finish(pid: int | None, part: Path) -> list[Crop] | None:
    """Wait for the child ``pid`` (None: none started); its crops, or None if it failed. The
    child is killed if this process is interrupted while waiting."""
    if pid is None:
        return None
    try:
        _, status = os.waitpid(pid, 0)
    except BaseException:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        raise
    if os.waitstatus_to_exitcode(status) != 0:
        return None
    try:
        found = json.loads(part.with_suffix(".json").read_text())
    except (OSError, ValueError):
        return None
    return [Crop(page, tuple(sides)) for page, sides in found]


def _join(path: Path, parts: dict[str, bytes], order: list) -> None:
    """The pages ``order`` (``(part, index)`` pairs) of ``parts`` as one PDF at ``path``, with
    no document information (no producer or date: the bytes are a function of the parts)."""
    from pypdf import PdfReader, PdfWriter

    readers = {name: PdfReader(io.BytesIO(data)) for name, data in parts.items() if data}
    writer = PdfWriter()
    for name, index in order:
        writer.add_page(readers[name].pages[index])
    writer.metadata = None
    with open(path, "wb") as fh:
        writer.write(fh)
