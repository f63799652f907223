"""Missions for ground stations: QGroundControl ``.plan`` JSON and ``QGC WPL 110`` text (SPEC 11).

Every UAV's mission is three MAVLink mission items after home (the base): take off, fly to the
break-in point, loiter without end (``MAV_CMD_NAV_LOITER_UNLIM``, 17) at the circle's centre
with radius ``-r_l`` in param 3 (negative: counter-clockwise, as every level flies). Altitudes
are relative to home (``MAV_FRAME_GLOBAL_RELATIVE_ALT``); home's own altitude is written as 0,
since mcres knows no terrain. The ``.plan`` also carries the area as a geofence inclusion
polygon and every hole as an exclusion polygon; the text format has no place for a fence.
The item layout follows QGroundControl's plan format (version 1, mission version 2, geofence
version 2), which MAVSDK's importer and Mission Planner read as well.
"""

from __future__ import annotations

import json

import numpy as np

from .missions import Fleet, Mission

MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_LOITER_UNLIM = 17
MAV_CMD_NAV_TAKEOFF = 22
MAV_FRAME_GLOBAL = 0
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_TYPE_FIXED_WING = 1
#: Takeoff's param 1 for a fixed-wing: the minimum pitch while climbing out, degrees.
TAKEOFF_PITCH_DEG = 15.0


def mission_items(fleet: Fleet, mission: Mission) -> list[tuple[int, list[float]]]:
    """``(command, params 1..7)`` of the items after home; params 5-7 are lat, lon, alt."""
    (blon, blat), (wlon, wlat), (clon, clat) = fleet.lonlat(
        [(fleet.base.x, fleet.base.y), mission.break_in, mission.center])
    alt = mission.altitude
    return [
        (MAV_CMD_NAV_TAKEOFF, [TAKEOFF_PITCH_DEG, 0.0, 0.0, 0.0, blat, blon, alt]),
        (MAV_CMD_NAV_WAYPOINT, [0.0, 0.0, 0.0, 0.0, wlat, wlon, alt]),
        (MAV_CMD_NAV_LOITER_UNLIM, [0.0, 0.0, -mission.radius, 0.0, clat, clon, alt]),
    ]


def home(fleet: Fleet) -> tuple[float, float]:
    """The base as (lat, lon), degrees."""
    lon, lat = fleet.lonlat((fleet.base.x, fleet.base.y))
    return float(lat), float(lon)


def _ring_latlon(fleet: Fleet, ring) -> list[list[float]]:
    coords = np.asarray(ring.coords)[:-1]  # QGC polygons do not repeat the first vertex
    return [[float(lat), float(lon)] for lon, lat in fleet.lonlat(coords)]


def qgc_plan(fleet: Fleet, mission: Mission, cruise_speed: float) -> dict:
    """One UAV's QGroundControl plan (``.plan`` JSON as a dict)."""
    items = [{
        "AMSLAltAboveTerrain": None, "Altitude": params[6], "AltitudeMode": 1,
        "autoContinue": True, "command": command, "doJumpId": k,
        "frame": MAV_FRAME_GLOBAL_RELATIVE_ALT, "params": [float(p) for p in params],
        "type": "SimpleItem",
    } for k, (command, params) in enumerate(mission_items(fleet, mission), start=1)]
    area = fleet.packing.area
    polygons = [{"inclusion": True, "polygon": _ring_latlon(fleet, area.exterior), "version": 1}]
    polygons += [{"inclusion": False, "polygon": _ring_latlon(fleet, hole), "version": 1}
                 for hole in area.interiors]
    lat, lon = home(fleet)
    return {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": polygons, "version": 2},
        "groundStation": "mcres",
        "mission": {
            "cruiseSpeed": cruise_speed,
            "firmwareType": MAV_AUTOPILOT_ARDUPILOTMEGA,
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": 5,
            "items": items,
            "plannedHomePosition": [lat, lon, 0.0],
            "vehicleType": MAV_TYPE_FIXED_WING,
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }


def qgc_text(fleet: Fleet, mission: Mission, cruise_speed: float) -> str:
    return json.dumps(qgc_plan(fleet, mission, cruise_speed), indent=2) + "\n"


def wpl_text(fleet: Fleet, mission: Mission) -> str:
    """One UAV's mission as a ``QGC WPL 110`` file (Mission Planner's ``.waypoints``): line 0
    is home (absolute frame), tab-separated fields, lat / lon to 1e-8 degrees (about 1 mm)."""
    lat, lon = home(fleet)
    rows = [(0, 1, MAV_FRAME_GLOBAL, MAV_CMD_NAV_WAYPOINT, [0.0, 0.0, 0.0, 0.0, lat, lon, 0.0])]
    rows += [(k, 0, MAV_FRAME_GLOBAL_RELATIVE_ALT, command, params)
             for k, (command, params) in enumerate(mission_items(fleet, mission), start=1)]
    lines = ["QGC WPL 110"]
    for seq, current, frame, command, p in rows:
        fields = [str(seq), str(current), str(frame), str(command)]
        fields += [f"{v:.6f}" for v in p[:4]] + [f"{p[4]:.8f}", f"{p[5]:.8f}", f"{p[6]:.6f}", "1"]
        lines.append("\t".join(fields))
    return "\n".join(lines) + "\n"
