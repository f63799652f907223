"""The PDF's pages: figure pages (heading, figure, caption) and text pages that flow tables."""

from __future__ import annotations

import textwrap

import numpy as np
from matplotlib.backends.backend_pdf import PdfPages
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure, SubFigure

from .. import figures
from .captions import FigureSpec
from .tables import Table

#: matplotlib settings while the report is written: the figures' type sizes, TrueType fonts
#: in the PDF, and the salt that makes SVG ids reproducible, should a figure be saved as SVG.
RC = {
    "svg.hashsalt": "mcres-report",
    "pdf.fonttype": 42,
    **figures.STYLE,
}


PDF_METADATA = {"Creator": None, "Producer": None, "CreationDate": None}


def _freeze_layout(fig: Figure) -> Figure:
    """Lay the figure out once, round every axes and subfigure position to 1e-6 of the
    figure, and switch the layout engine off.

    Constrained layout solves for the positions with kiwisolver, whose last bits vary from
    call to call (its internal order follows memory addresses); the PDF writes coordinates
    to 1e-10 pt, so that noise would leak into the bytes (a '-0' for a '0'). Rounded, the
    positions are a function of the figure alone.
    """
    fig.get_layout_engine().execute(fig)  # the layout pass of a draw, without the drawing
    fig.set_layout_engine("none")

    def snap(part) -> None:
        for ax in part.axes:
            ax.set_position(np.round(ax.get_position().bounds, 6))
        for sub in part.subfigs:
            sub.bbox_relative.set_points(np.round(sub.bbox_relative.get_points(), 6))
            snap(sub)

    snap(fig)
    return fig


def _figure_page(spec: FigureSpec, number: int) -> tuple[Figure, SubFigure]:
    """The figure's PDF page, laid out and frozen: its heading above it and its caption
    below, the figure drawn into a subfigure between them so that its own legends and titles
    keep their places. Returns the page and that subfigure."""
    # The figure functions choose their sizes; asked for the size only, one stops there.
    width, height = figures.figure_size(spec.draw)
    lines = textwrap.wrap(spec.caption, width=int(width * 15))
    head, foot = 0.45, 0.22 + 0.16 * len(lines)
    page = Figure(figsize=(width, head + height + foot), layout="constrained")
    top, body, bottom = page.subfigures(3, 1, height_ratios=[head, height, foot])
    top.text(0.025, 0.45, f"Figure {number}. {spec.title}", fontsize=11, fontweight="bold",
             va="center")
    spec.draw(body)
    bottom.text(0.025, 1 - 0.12 / foot, "\n".join(lines), va="top", fontsize=8.5,
                color="0.15", linespacing=1.35)
    return _freeze_layout(page), body


PAGE = (8.27, 11.69)  # A4 portrait, inches


MARGIN = 0.6


ROW_H = 0.215


LINE_H = 0.165


class _TextPages:
    """Flows headings, paragraphs and tables down A4 pages, splitting long tables."""

    def __init__(self, pdf: PdfPages):
        self.pdf = pdf
        self.fig = None
        self.y = 0.0  # inches from the top of the page

    def _new_page(self) -> None:
        self.flush()
        self.fig = Figure(figsize=PAGE)
        self.y = MARGIN

    def flush(self) -> None:
        if self.fig is not None:
            self.pdf.savefig(self.fig)
            self.fig = None

    def _room(self, needed: float) -> None:
        if self.fig is None or self.y + needed > PAGE[1] - MARGIN:
            self._new_page()

    def _text(self, text: str, size: float, **kw) -> None:
        self.fig.text(MARGIN / PAGE[0], 1 - self.y / PAGE[1], text, va="top", ha="left",
                      fontsize=size, **kw)

    def heading(self, text: str, size: float = 12) -> None:
        self._room(0.5 + 3 * ROW_H)  # keep a heading with what follows it
        self._text(text, size, fontweight="bold")
        self.y += size / 72 * 1.7

    def paragraph(self, text: str, size: float = 8.5) -> None:
        lines = textwrap.wrap(text, width=int((PAGE[0] - 2 * MARGIN) * 72 / (size * 0.52)))
        self._room(len(lines) * LINE_H + 0.1)
        self._text("\n".join(lines), size, color="0.15", linespacing=1.4)
        self.y += len(lines) * LINE_H * size / 8.5 + 0.12

    def table(self, table: Table) -> None:
        self.heading(table.title, size=10)
        # Columns as wide as their widest cell; headers wrap onto lines of that width.
        body = [max([len(r[c]) for r in table.rows] + [6]) for c in range(len(table.header))]
        header = [textwrap.wrap(h, width=max(w, 12), break_long_words=False)
                  for h, w in zip(table.header, body)]
        # Bold header text runs about a tenth wider than the body's.
        widths = [max([w] + [1.1 * len(line) for line in lines]) + 2
                  for w, lines in zip(body, header)]
        header_lines = max(len(lines) for lines in header)
        header = ["\n".join(lines) for lines in header]
        usable = PAGE[0] - 2 * MARGIN
        size = min(8.0, usable * 72 / (sum(widths) * 0.55))
        rows = list(table.rows)
        first = True
        while rows or first:
            room = int((PAGE[1] - MARGIN - self.y) / ROW_H) - header_lines
            if room < 3:
                self._new_page()
                continue
            part, rows = rows[:room], rows[room:]
            self._draw_table(header, header_lines, part, widths, size, table.numeric)
            first = False
            if rows:
                self._new_page()
                self._text(f"{table.title} (continued)", 10, fontweight="bold")
                self.y += 0.3
        if table.note:
            self.paragraph(table.note)
        self.y += 0.15

    def _draw_table(self, header, header_lines, rows, widths, size, numeric) -> None:
        # Drawn as one collection of cell rectangles and one Text per cell, in the row-major
        # order a matplotlib Table draws its cells (so pdftotext reads the same text): the
        # Table artist drew a Rectangle per cell and measured every cell's text before
        # placing it, a third of the text pages' drawing time.
        header_h = 0.35 + 0.65 * header_lines  # in body rows
        height = (len(rows) + header_h) * ROW_H
        usable = PAGE[0] - 2 * MARGIN
        ax = self.fig.add_axes([MARGIN / PAGE[0], 1 - (self.y + height) / PAGE[1],
                                usable / PAGE[0], height / PAGE[1]])
        ax.axis("off")
        total_h = len(rows) + header_h
        lefts = np.concatenate([[0.0], np.cumsum(widths)[:-1]]) / sum(widths)
        cols = np.asarray(widths) / sum(widths)
        boxes, faces = [], []
        for r, row in enumerate([header, *rows]):
            top = 1.0 if r == 0 else 1.0 - (header_h + r - 1) / total_h
            h = (header_h if r == 0 else 1.0) / total_h
            for c, text in enumerate(row):
                x0, w = lefts[c], cols[c]
                boxes.append([(x0, top - h), (x0 + w, top - h), (x0 + w, top), (x0, top)])
                faces.append("#E8EDF3" if r == 0 else "white")
        ax.add_collection(PolyCollection(boxes, facecolors=faces, edgecolors="0.8",
                                         linewidths=0.5, transform=ax.transAxes,
                                         clip_on=False))
        for r, row in enumerate([header, *rows]):
            top = 1.0 if r == 0 else 1.0 - (header_h + r - 1) / total_h
            h = (header_h if r == 0 else 1.0) / total_h
            for c, text in enumerate(row):
                # The padding is 0.05 inch in every column, as the Table's cells had it.
                pad = 0.05 / usable
                x = lefts[c] + (cols[c] - pad if numeric[c] else pad)
                ax.text(x, top - h / 2, text, transform=ax.transAxes, clip_on=False,
                        ha="right" if numeric[c] else "left", va="center", fontsize=size,
                        fontweight="bold" if r == 0 else "normal")
        self.y += height + 0.08
