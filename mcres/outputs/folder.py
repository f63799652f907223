"""The run folder's format: what a finished run leaves, written and read in one place.

A run folder holds ``summary.json`` (estimates per point plus provenance), ``summary.csv`` (a
row per point), ``config.yaml`` (the resolved config), ``accumulators.npz`` (the bounded-size
totals the report draws from) and, unless asked not to, ``report.html`` and ``report.pdf``.
The report reads a folder back with :func:`load_saved_run` alone;
:func:`mcres.outputs.runs.write_run` stages the folder and swaps it in whole.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import yaml

from ..config import Config, parse_config
from ..sim.accumulator import Point, load_accumulators, save_accumulators
from ..sim.model import Model
from ..sim.simulate import RunResult


@dataclass(frozen=True)
class SavedRun:
    """What a run folder holds, loaded: the resolved config, its estimates and totals."""

    config: Config
    model: Model
    summary: dict
    points: list[Point]

    @property
    def headline(self) -> dict:
        return self.summary["points"][0]

    @property
    def sweep(self) -> list[dict]:
        return self.summary["points"][1:]

    def headline_only(self) -> "SavedRun":
        """This run as if it had no sweep: the headline point alone. A design sweep's points
        have packings of their own (issue 18), so the report draws its maps and curves from
        the headline and gives the points a table of their own."""
        config = self.config.model_copy(update={"sweep": None, "expect": []})
        return SavedRun(config, self.model, {**self.summary, "points": self.summary["points"][:1]},
                        self.points[:1])


def load_saved_run(run_dir: Path, model: Model | None = None) -> SavedRun:
    """The run folder's files; ``model``: a Model the caller has built already, used when its
    config is the folder's (else the folder's config is planned again)."""
    run_dir = Path(run_dir)
    config_path = run_dir / "config.yaml"
    config = parse_config(config_path.read_text(encoding="utf-8"), source=str(config_path))
    summary = json.loads((run_dir / "summary.json").read_text(encoding="utf-8"))
    points = load_accumulators(run_dir / "accumulators.npz")
    if model is None or model.config != config:
        model = Model(config)
    return SavedRun(config, model, summary, points)


def write_folder(result: RunResult, folder: Path) -> None:
    """Write a finished run's files into ``folder`` (a staging folder: see
    :func:`mcres.outputs.runs.write_run`)."""
    folder = Path(folder)
    write_summary(result, folder)
    result.frame().to_csv(folder / "summary.csv", index=False)
    resolved = result.config.model_dump(mode="json", exclude_none=True)
    (folder / "config.yaml").write_text(yaml.safe_dump(resolved, sort_keys=False))
    save_accumulators(folder / "accumulators.npz", result.points)


def write_summary(result: RunResult, folder: Path) -> None:
    """``summary.json``: the estimates of every point and the run's provenance."""
    (Path(folder) / "summary.json").write_text(json.dumps(result.summary(), indent=2) + "\n")
