"""``mcres export``: one format of a fleet state into a folder, written whole or not at all."""

from __future__ import annotations

import csv
import io
from pathlib import Path

from ..sim.model import Model
from ..util.files import staged_folder
from .autopilot import qgc_text, wpl_text
from .gis import geojson_files, kml_text
from .missions import Fleet, fleet

FORMATS = ("qgc", "wpl", "geojson", "kml")
INDEX_COLUMNS = ("uav", "level", "file", "lat", "lon", "alt", "radius")


def _files(state: Fleet, fmt: str, moves: bool, name: str, speed: float):
    """(file name -> text, UAV -> the file that holds its mission or circle)."""
    digits = len(str(max(state.packing.n_leaves - 1, 0)))
    if fmt in ("qgc", "wpl"):
        suffix = "plan" if fmt == "qgc" else "waypoints"
        files, where = {}, {}
        for m in state.missions:
            file = f"uav_{m.uav:0{digits}d}.{suffix}"
            files[file] = qgc_text(state, m, speed) if fmt == "qgc" else wpl_text(state, m)
            where[m.uav] = file
        return files, where
    if fmt == "geojson":
        return geojson_files(state, moves), {m.uav: "circles.geojson" for m in state.missions}
    return {f"{name}.kml": kml_text(state, moves, name)}, {m.uav: f"{name}.kml"
                                                           for m in state.missions}


def index_csv(state: Fleet, where: dict) -> str:
    """One row per active UAV: its level, file, circle centre (lat, lon, degrees), altitude
    above home and loiter radius (metres)."""
    centers = state.lonlat([m.center for m in state.missions]).reshape(-1, 2)
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(INDEX_COLUMNS)
    for m, (lon, lat) in zip(state.missions, centers):
        writer.writerow([m.uav, m.level, where[m.uav], f"{lat:.8f}", f"{lon:.8f}",
                         f"{m.altitude:g}", f"{m.radius:g}"])
    return buffer.getvalue()


def write_export(model: Model, fmt: str, out: str | Path, failed: list[int] | None = None,
           phase: float | None = None) -> tuple[Path, Fleet]:
    """Write ``fmt`` (one of :data:`FORMATS`) of the plan, or with ``failed`` of the state
    after recovery, into ``out`` (replaced whole, swapped in only when complete)."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown format {fmt!r}")
    state = fleet(model, failed, phase)
    name = model.config.name
    files, where = _files(state, fmt, failed is not None, name, model.config.vehicle.speed)
    with staged_folder(out) as folder:
        for file, text in files.items():
            (folder / file).write_text(text, encoding="utf-8")
        (folder / "index.csv").write_text(index_csv(state, where), encoding="utf-8")
    return Path(out), state
