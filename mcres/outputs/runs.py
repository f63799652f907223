"""The main job's last step: a simulated run into its folder, with its report, swapped in whole."""

from __future__ import annotations

import time
from pathlib import Path

from ..sim.simulate import RunResult
from ..util.files import staged_folder
from ..util.memory import peak_rss_mb
from .folder import write_folder, write_summary


def write_run(result: RunResult, out_dir: Path, report: bool = True, prepared=None) -> Path:
    """Write the run folder (:mod:`mcres.outputs.folder`) and, unless ``report`` is False, its
    report, into a hidden sibling that is swapped in for ``out_dir`` only once complete (an
    interrupted run never leaves a folder that looks finished); returns ``out_dir``.
    ``prepared``: a future of the report's config-only parts (:func:`write_report`)."""
    out_dir = Path(out_dir)
    with staged_folder(out_dir) as staging:
        write_folder(result, staging)
        if report:
            # Imported here: matplotlib's import is the report's time, not a --no-report run's.
            from .report import write_report

            start = time.perf_counter()
            write_report(staging, prepared=prepared)
            timings = result.provenance.setdefault("timings_s", {})
            timings["report"] = round(time.perf_counter() - start, 3)
            result.provenance["peak_rss_mb"] = round(peak_rss_mb(), 1)
            write_summary(result, staging)  # now with the report's time and the peak memory
    return out_dir
