"""The HTML's PNG figures, rasterised from the PDF the report has just written.

A figure page used to be drawn twice, once by matplotlib's PDF backend and once by Agg for
the PNG, and the second draw (the layout of every tick label and caption again, then Agg's
text and path rendering) was about a third of the report's time. PDFium (``pypdfium2``)
rasterises the finished vector page at the HTML's resolution in a few tens of milliseconds
instead: the PNG is the PDF's picture, cropped to the figure part of the page (the HTML
gives the heading and the caption as text). The pixels come from PDFium's anti-aliasing
rather than Agg's, the only difference; the same PDF gives the same PNG bytes.
"""

from __future__ import annotations

import base64
import io
from dataclasses import dataclass
from pathlib import Path

from matplotlib.figure import Figure, SubFigure

#: Resolution of the HTML's figures, dots per inch.
PNG_DPI = 120


#: zlib level of the PNGs: 1 encodes UH's twelve figures about 2.5 times quicker than PIL's
#: default 6 (0.6 s against 1.6 s on a loaded 2-core machine) for 1 % more bytes (2.47 MB
#: against 2.44 MB); the pixels are the same.
PNG_COMPRESSION = 1


#: Margin kept around the figure part of a page, inches, so that text touching its edge is
#: not cut.
MARGIN_IN = 0.06


@dataclass(frozen=True)
class Crop:
    """Which part of which page of the PDF a figure's PNG shows."""

    page: int  # 0-based page index in the PDF
    sides: tuple  # points cut off (left, bottom, right, top), as PDFium takes them


def figure_crop(page_index: int, page: Figure, body: SubFigure) -> Crop:
    """The crop of ``body`` (the figure's subfigure, laid out) on PDF page ``page_index``."""
    width, height = page.get_size_inches()
    box = body.bbox.transformed(page.dpi_scale_trans.inverted())  # inches from bottom left
    sides = (box.x0, box.y0 - MARGIN_IN, width - box.x1, height - box.y1 - MARGIN_IN)
    # Rounded so that the crop, like the page, is a function of the figure alone.
    return Crop(page_index, tuple(round(max(0.0, 72 * s), 3) for s in sides))


def png_data_uris(pdf_path: Path, crops: list[Crop]) -> list[str]:
    """Each crop of the PDF at ``pdf_path`` as a ``data:`` URI of a PNG (no text chunks)."""
    import pypdfium2  # only the report needs it, and only here

    document = pypdfium2.PdfDocument(str(pdf_path))
    try:
        uris = []
        for crop in crops:
            page = document[crop.page]
            try:
                image = page.render(scale=PNG_DPI / 72, crop=crop.sides).to_pil()
            finally:
                page.close()
            buffer = io.BytesIO()
            image.save(buffer, format="png", compress_level=PNG_COMPRESSION)
            uris.append("data:image/png;base64," + base64.b64encode(buffer.getvalue()).decode("ascii"))
        return uris
    finally:
        document.close()
