"""GIS layers of a fleet state: GeoJSON files and one KML document (SPEC 11).

Layers: the area (with its holes), the cells of every level (squares, with the UAV over each
one, if any), the loiter circles (polygons of :data:`CIRCLE_POINTS` points at their altitude),
the base and, for a state after recovery, the moves (lines from the level-1 centre a mover
left to its new centre, climbing to its new altitude). Longitude / latitude, WGS 84;
altitudes in metres above the base. GeoJSON follows RFC 7946 (exterior rings
counter-clockwise); KML is written with the standard library's XML writer and shows the
circles at their altitude in Google Earth (``relativeToGround``).
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET

import numpy as np
from shapely.geometry.polygon import orient

from .missions import Fleet

CIRCLE_POINTS = 64
KML_NS = "http://www.opengis.net/kml/2.2"
#: Line colours per level in KML's aabbggrr (level 1 blue, 2 green, 3 orange, 4 red, ...).
KML_COLOURS = ("ffb4771f", "ff2ca02c", "ff0e7fff", "ff2827d6", "ffbd6794", "ff4b568c")


def circle_xy(center, radius: float) -> np.ndarray:
    """``CIRCLE_POINTS`` points counter-clockwise on the circle, closed (first repeated)."""
    angle = np.linspace(0.0, 2.0 * np.pi, CIRCLE_POINTS, endpoint=False)
    points = np.stack([center[0] + radius * np.cos(angle), center[1] + radius * np.sin(angle)], 1)
    return np.vstack([points, points[:1]])


def _square(fleet: Fleet, level: int, ij) -> np.ndarray:
    side, m = fleet.packing.side(level), fleet.packing.origin
    x0, y0 = m + ij[0] * side, m + ij[1] * side
    return np.array([(x0, y0), (x0 + side, y0), (x0 + side, y0 + side), (x0, y0 + side), (x0, y0)])


def _coords(fleet: Fleet, xy, alt: float | None = None) -> list:
    lonlat = fleet.lonlat(xy).tolist()
    return lonlat if alt is None else [p + [alt] for p in lonlat]


def layers(fleet: Fleet) -> dict[str, list[dict]]:
    """Every layer as GeoJSON features, by layer name (``cells_level_<l>`` per level)."""
    area = orient(fleet.packing.area, sign=1.0)
    out = {"area": [_feature("Polygon", [_coords(fleet, np.asarray(r.coords)) for r in
                                          [area.exterior, *area.interiors]],
                             {"holes": len(area.interiors)})]}
    for level in range(1, fleet.levels + 1):
        out[f"cells_level_{level}"] = [
            _feature("Polygon", [_coords(fleet, _square(fleet, level, ij))],
                     {"level": level, "i": int(ij[0]), "j": int(ij[1]),
                      "uav": fleet.occupant.get((level, (int(ij[0]), int(ij[1]))))})
            for ij in fleet.packing.cells[level - 1]]
    out["circles"] = [
        _feature("Polygon", [_coords(fleet, circle_xy(m.center, m.radius), m.altitude)],
                 {"uav": m.uav, "level": m.level, "radius_m": m.radius, "altitude_m": m.altitude})
        for m in fleet.missions]
    out["base"] = [_feature("Point", _coords(fleet, [(fleet.base.x, fleet.base.y)])[0],
                            {"heading_rad": fleet.base.heading})]
    out["moves"] = [
        _feature("LineString", [_coords(fleet, [m.moved_from], fleet.base_altitude)[0],
                                _coords(fleet, [m.center], m.altitude)[0]],
                 {"uav": m.uav, "from_level": 1, "to_level": m.level})
        for m in fleet.missions if m.moved_from is not None]
    return out


def _feature(kind: str, coordinates, properties: dict) -> dict:
    return {"type": "Feature", "geometry": {"type": kind, "coordinates": coordinates},
            "properties": properties}


def geojson_files(fleet: Fleet, moves: bool) -> dict[str, str]:
    """File name -> GeoJSON text, one FeatureCollection per layer (moves only if asked)."""
    return {f"{name}.geojson": json.dumps({"type": "FeatureCollection", "name": name,
                                           "features": features}) + "\n"
            for name, features in layers(fleet).items() if moves or name != "moves"}


def kml_text(fleet: Fleet, moves: bool, name: str) -> str:
    """The layers as one KML document, a folder per layer."""
    ET.register_namespace("", KML_NS)
    root = ET.Element(f"{{{KML_NS}}}kml")
    document = _sub(root, "Document")
    _sub(document, "name", name)
    for level, colour in enumerate(KML_COLOURS, start=1):
        style = _sub(document, "Style", id=f"level{level}")
        _sub(_sub(style, "LineStyle"), "color", colour)
        _sub(_sub(style, "PolyStyle"), "fill", "0")
    for layer, features in layers(fleet).items():
        if layer == "moves" and not moves:
            continue
        folder = _sub(document, "Folder")
        _sub(folder, "name", layer)
        for feature in features:
            _placemark(folder, layer, feature)
    return ET.tostring(root, encoding="unicode", xml_declaration=True) + "\n"


def _sub(parent, tag: str, text: str | None = None, **attrib) -> ET.Element:
    element = ET.SubElement(parent, f"{{{KML_NS}}}{tag}", attrib)
    if text is not None:
        element.text = text
    return element


def _placemark(folder, layer: str, feature: dict) -> None:
    props, geometry = feature["properties"], feature["geometry"]
    mark = _sub(folder, "Placemark")
    label = f"UAV {props['uav']}" if props.get("uav") is not None else layer
    _sub(mark, "name", label)
    if "level" in props and props["level"] <= len(KML_COLOURS):
        _sub(mark, "styleUrl", f"#level{props['level']}")  # KML's order: before ExtendedData
    data = _sub(mark, "ExtendedData")
    for key, value in props.items():
        _sub(_sub(data, "Data", name=key), "value", "" if value is None else str(value))
    kind, coords = geometry["type"], geometry["coordinates"]
    flying = layer in ("circles", "moves")
    if kind == "Point":
        _sub(_sub(mark, "Point"), "coordinates", _kml_coords([coords]))
    elif kind == "LineString":
        line = _sub(mark, "LineString")
        _sub(line, "altitudeMode", "relativeToGround")
        _sub(line, "coordinates", _kml_coords(coords))
    else:
        polygon = _sub(mark, "Polygon")
        _sub(polygon, "altitudeMode", "relativeToGround" if flying else "clampToGround")
        for k, ring in enumerate(coords):
            boundary = _sub(polygon, "outerBoundaryIs" if k == 0 else "innerBoundaryIs")
            _sub(_sub(boundary, "LinearRing"), "coordinates", _kml_coords(ring))


def _kml_coords(points) -> str:
    return " ".join(",".join(f"{v:.8f}" if k < 2 else f"{v:.3f}" for k, v in enumerate(p))
                    for p in points)

