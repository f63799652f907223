"""Areas on the map (SPEC 11): lon/lat or any CRS in, local metres out, and the way back.

An area given in a CRS (``area.crs``; ``x`` = longitude, ``y`` = latitude for a geographic
one) is projected to a metric CRS: the UTM zone of its centroid unless ``area.project_to``
names another. The packing then runs in *local* metres: the projected coordinates less a
whole-metre offset (the projected outer ring's south-west bounding corner), so that the grid
starts near zero as it does for a metric config. A metric area with ``area.origin`` is
anchored by a transverse Mercator projection centred on that point: local ``(0, 0)`` is the
origin, ``x`` east and ``y`` north. :class:`GeoFrame` holds either anchoring.

pyproj is imported only where a projection is made (the command line must start quickly).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from .errors import ConfigError


@dataclass(frozen=True)
class GeoFrame:
    """Local metres <-> longitude / latitude (WGS 84, degrees).

    ``crs`` is the projected metric CRS (anything pyproj reads); a local point ``(x, y)`` is
    the projected point ``(x + offset[0], y + offset[1])``.
    """

    crs: str
    offset: tuple[float, float] = (0.0, 0.0)

    def to_lonlat(self, x, y):
        """Local metres to (longitude, latitude) in degrees; scalars or arrays."""
        return _transformer(self.crs, "EPSG:4326").transform(_plus(x, self.offset[0]),
                                                             _plus(y, self.offset[1]))

    def from_lonlat(self, lon, lat):
        """(longitude, latitude) in degrees to local metres; scalars or arrays."""
        px, py = _transformer("EPSG:4326", self.crs).transform(lon, lat)
        return _plus(px, -self.offset[0]), _plus(py, -self.offset[1])

    def document(self) -> dict:
        lon, lat = self.to_lonlat(0.0, 0.0)
        return {"crs": self.crs, "offset": list(self.offset), "origin": {"lat": lat, "lon": lon}}


def require_frame(area) -> GeoFrame:
    """The area's anchoring on the map, or ConfigError naming ``area.origin`` (exports)."""
    if area.frame is None:
        raise ConfigError("area.origin", "the area has no place on the map: give area.origin "
                          "{lat, lon} (where its (0, 0) lies) or the area in lon/lat (area.crs)")
    return area.frame


@lru_cache(maxsize=32)
def _transformer(source: str, target: str):
    # Built once per pair (tens of milliseconds each) and kept out of the frame, so that a
    # config stays a plain value that copies and pickles.
    from pyproj import Transformer

    return Transformer.from_crs(source, target, always_xy=True)


def _plus(values, delta: float):
    if isinstance(values, (list, tuple)):
        return [v + delta for v in values]
    return values + delta


def origin_frame(lat: float, lon: float) -> GeoFrame:
    """The anchoring of a metric area whose local ``(0, 0)`` lies at ``lat``, ``lon``."""
    return GeoFrame(f"+proj=tmerc +lat_0={lat!r} +lon_0={lon!r} +k=1 +x_0=0 +y_0=0 "
                    "+datum=WGS84 +units=m +no_defs")


def utm_zone(lon: float, lat: float) -> str:
    """The WGS 84 UTM zone of a point, as an EPSG code (the regular 6-degree zones)."""
    zone = min(60, int(math.floor((lon + 180.0) / 6.0)) + 1)
    return f"EPSG:{32600 + zone if lat >= 0 else 32700 + zone}"


def ring_centroid(xs: list[float], ys: list[float]) -> tuple[float, float]:
    """The centroid of a simple ring (shoelace), the vertex mean for a degenerate one."""
    n, twice_area, cx, cy = len(xs), 0.0, 0.0, 0.0
    for k in range(n):
        x0, y0, x1, y1 = xs[k], ys[k], xs[(k + 1) % n], ys[(k + 1) % n]
        cross = x0 * y1 - x1 * y0
        twice_area += cross
        cx += (x0 + x1) * cross
        cy += (y0 + y1) * cross
    if abs(twice_area) < 1e-15:
        return sum(xs) / n, sum(ys) / n
    return cx / (3.0 * twice_area), cy / (3.0 * twice_area)


def _crs(text: str, field_name: str):
    from pyproj import CRS
    from pyproj.exceptions import CRSError

    try:
        return CRS.from_user_input(text)
    except CRSError:
        raise ConfigError(field_name, f"unknown CRS {text!r} (try EPSG:4326 or EPSG:32615)") from None


def project_rings(crs: str, project_to: str | None, rings: list[tuple[list, list]]):
    """Project ``rings`` (outer first, then holes; ``(xs, ys)`` in ``crs``) to local metres.

    Returns ``(frame, local rings)``; raises ConfigError naming ``area.crs``,
    ``area.project_to`` or the offending coordinate (``area.y.3``, ``area.holes.0.y.1``).
    """
    source = _crs(crs, "area.crs")
    if source.is_geographic:
        for k, (xs, ys) in enumerate(rings):
            where = "area" if k == 0 else f"area.holes.{k - 1}"
            for m, (lon, lat) in enumerate(zip(xs, ys)):
                if not -90.0 <= lat <= 90.0:
                    raise ConfigError(f"{where}.y.{m}", f"latitude {lat:g} is outside [-90, 90]")
                if not -180.0 <= lon <= 180.0:
                    raise ConfigError(f"{where}.x.{m}", f"longitude {lon:g} is outside [-180, 180]")
    if project_to is not None:
        target = _crs(project_to, "area.project_to")
    elif source.is_projected and _in_metres(source):
        target = source
    else:
        from pyproj import Transformer

        to_lonlat = Transformer.from_crs(source, "EPSG:4326", always_xy=True)
        lon, lat = to_lonlat.transform(*ring_centroid(*rings[0]))
        target = _crs(utm_zone(lon, lat), "area.crs")
    if not (target.is_projected and _in_metres(target)):
        raise ConfigError("area.project_to", f"{target.name} is not a projected CRS in metres")
    from pyproj import Transformer

    forward = Transformer.from_crs(source, target, always_xy=True)
    projected = [forward.transform(list(xs), list(ys)) for xs, ys in rings]
    if any(not math.isfinite(v) for px, py in projected for v in (*px, *py)):
        raise ConfigError("area", f"some points cannot be projected to {target.name}")
    offset = (float(math.floor(min(projected[0][0]))), float(math.floor(min(projected[0][1]))))
    code = target.to_authority()
    frame = GeoFrame(":".join(code) if code else target.to_proj4(), offset)
    local = [([x - offset[0] for x in px], [y - offset[1] for y in py]) for px, py in projected]
    return frame, local


def _in_metres(crs) -> bool:
    return all(axis.unit_name in ("metre", "meter") for axis in crs.axis_info)


def read_geojson_area(spec: dict, folder: Path | None) -> dict:
    """``area: {geojson: PATH, ...}`` as the plain area mapping (crs, x, y, holes, ...).

    PATH is relative to ``folder`` (the config's); the file holds a Polygon or a MultiPolygon
    of one polygon, bare, as a Feature or as a FeatureCollection of one feature. Interior
    rings become holes. The CRS is the file's ``crs`` member if it has one (GeoJSON 2008),
    else longitude / latitude (RFC 7946).
    """
    given = [k for k in ("x", "y", "holes", "crs") if k in spec]
    if given:
        raise ConfigError("area.geojson", f"give the area either as a file or as "
                          f"coordinates, not both (also found area.{given[0]})")
    raw = spec["geojson"]
    if not isinstance(raw, str) or not raw:
        raise ConfigError("area.geojson", "expected a path to a GeoJSON file")
    path = Path(raw)
    if not path.is_absolute() and folder is not None:
        path = folder / path
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError("area.geojson", f"no such file: {path}") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ConfigError("area.geojson", f"cannot read {path} as GeoJSON ({err})") from None
    rings, crs = _polygon_rings(document, path)
    out = {k: v for k, v in spec.items() if k != "geojson"}
    outer, holes = rings[0], rings[1:]
    out.update(crs=crs, x=[p[0] for p in outer], y=[p[1] for p in outer],
               holes=[{"x": [p[0] for p in h], "y": [p[1] for p in h]} for h in holes])
    return out


def _polygon_rings(document, path: Path) -> tuple[list, str]:
    def bad(problem: str) -> ConfigError:
        return ConfigError("area.geojson", f"{path}: {problem}")

    if not isinstance(document, dict):
        raise bad("not a GeoJSON object")
    crs = "EPSG:4326"
    named = (document.get("crs") or {}).get("properties", {}).get("name")
    if isinstance(named, str):
        crs = named
    if document.get("type") == "FeatureCollection":
        features = document.get("features") or []
        if len(features) != 1:
            raise bad(f"a FeatureCollection of {len(features)} features; mcres packs one area")
        document = features[0]
    geometry = document.get("geometry") if document.get("type") == "Feature" else document
    if not isinstance(geometry, dict):
        raise bad("no geometry")
    kind, coords = geometry.get("type"), geometry.get("coordinates")
    if kind == "MultiPolygon":
        if not isinstance(coords, list) or len(coords) != 1:
            raise bad(f"a MultiPolygon of {len(coords or [])} polygons; mcres packs one polygon")
        kind, coords = "Polygon", coords[0]
    if kind != "Polygon":
        raise bad(f"a {kind} geometry; expected a Polygon or MultiPolygon")
    rings = []
    for k, ring in enumerate(coords or []):
        try:
            points = [(float(p[0]), float(p[1])) for p in ring]
        except (TypeError, ValueError, IndexError):
            raise bad(f"ring {k} is not a list of [x, y] positions") from None
        if len(points) > 1 and points[0] == points[-1]:
            points = points[:-1]  # GeoJSON repeats the first position; mcres rings do not
        if len(points) < 3:
            raise bad(f"ring {k} has {len(points)} distinct positions; a polygon needs 3")
        rings.append(points)
    if not rings:
        raise bad("the polygon has no rings")
    return rings, crs
