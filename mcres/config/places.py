"""Where things are: the area (metres, or on the map: SPEC 1 and 11) and the fleet's base."""

from __future__ import annotations

from typing import Any

from pydantic import (
    Field,
    PrivateAttr,
    ValidationError,
    ValidationInfo,
    model_validator,
)
from pydantic_core import InitErrorDetails, PydanticCustomError

from .errors import ConfigError
from .fields import FiniteFloat, _Model
from .geography import GeoFrame, origin_frame, project_rings, read_geojson_area


class Ring(_Model):
    """A closed ring given by its vertex coordinates (the last vertex need not repeat the first)."""

    x: list[FiniteFloat]
    y: list[FiniteFloat]

    @model_validator(mode="after")
    def _same_length(self) -> "Ring":
        if len(self.x) != len(self.y):
            raise ValueError(f"x has {len(self.x)} values but y has {len(self.y)}")
        if len(self.x) < 3:
            raise ValueError(f"a polygon needs at least 3 vertices, got {len(self.x)}")
        return self

    def points(self) -> list[tuple[float, float]]:
        return list(zip(self.x, self.y))


class Origin(_Model):
    """Where a metric area's local ``(0, 0)`` lies on the map, WGS 84 degrees."""

    lat: float = Field(ge=-90, le=90, allow_inf_nan=False)
    lon: float = Field(ge=-180, le=180, allow_inf_nan=False)


def _located(err: ConfigError, within: str, value: Any = None) -> ValidationError:
    """A ConfigError of a nested model as a ValidationError at its own location, so that the
    message names ``area.crs`` rather than ``area`` (pydantic prefixes the parents)."""
    path = err.field.removeprefix(within).removeprefix(".")
    loc = tuple(int(p) if p.isdigit() else p for p in path.split(".") if p)
    return ValidationError.from_exception_data("Area", [InitErrorDetails(
        type=PydanticCustomError("value_error", "{problem}", {"problem": err.problem}),
        loc=loc, input=value)])


class Area(Ring):
    """The area to keep covered, minus optional no-deployment holes (SPEC 1 and 11).

    Metres (x east, y north) by default; with ``crs`` the coordinates are in that CRS
    (``x`` longitude, ``y`` latitude for EPSG:4326) and are projected to local metres
    (:mod:`mcres.config.geography`); ``geojson`` reads them from a file. ``origin`` anchors a
    metric area on the map, for exports.
    """

    holes: list[Ring] = []
    crs: str | None = Field(None, description="absent: local metres")
    project_to: str | None = Field(None, description="metric CRS; absent: the centroid's UTM zone")
    origin: Origin | None = Field(None, description="lat/lon of local (0, 0), metric areas only")
    _frame: GeoFrame | None = PrivateAttr(None)
    _local: "Area | None" = PrivateAttr(None)

    @model_validator(mode="before")
    @classmethod
    def _read_file(cls, data: Any, info: ValidationInfo) -> Any:
        if not (isinstance(data, dict) and "geojson" in data):
            return data
        folder = (info.context or {}).get("folder")
        try:
            return read_geojson_area(data, folder)
        except ConfigError as err:
            raise _located(err, "area", data.get("geojson")) from None

    @model_validator(mode="after")
    def _place(self) -> "Area":
        if self.crs is None:
            if self.project_to is not None:
                raise _located(ConfigError("project_to", "needs area.crs (the coordinates' "
                                           "CRS); a metric area is already projected"), "")
            if self.origin is not None:
                self._frame = origin_frame(self.origin.lat, self.origin.lon)
            return self
        if self.origin is not None:
            raise _located(ConfigError("origin", "is for metric areas only; an area with "
                                       "area.crs is already on the map"), "")
        rings = [(self.x, self.y)] + [(h.x, h.y) for h in self.holes]
        try:
            self._frame, local = project_rings(self.crs, self.project_to, rings)
        except ConfigError as err:
            raise _located(err, "area") from None
        (x, y), holes = local[0], local[1:]
        self._local = Area(x=x, y=y, holes=[Ring(x=hx, y=hy) for hx, hy in holes])
        return self

    @property
    def frame(self) -> GeoFrame | None:
        """Local metres <-> lon/lat, or None for a metric area without ``origin``."""
        return self._frame

    @property
    def local(self) -> "Area":
        """The area in local metres (itself for a metric area): what the packing uses."""
        return self if self._local is None else self._local


class Base(_Model):
    """Where the fleet takes off for its initial deployment (ground level, z = 0): local
    metres ``x``, ``y``, or ``lat``, ``lon`` (WGS 84 degrees) for an area on the map."""

    x: FiniteFloat | None = None
    y: FiniteFloat | None = None
    lat: float | None = Field(None, ge=-90, le=90, allow_inf_nan=False)
    lon: float | None = Field(None, ge=-180, le=180, allow_inf_nan=False)
    heading: FiniteFloat = Field(0.0, description="radians, counter-clockwise from +x (east)")

    @model_validator(mode="after")
    def _one_place(self) -> "Base":
        metric = [k for k in ("x", "y") if getattr(self, k) is not None]
        geo = [k for k in ("lat", "lon") if getattr(self, k) is not None]
        if metric and geo:
            raise ValueError("give either x, y (metres) or lat, lon (degrees), not both")
        # The missing coordinate is named (base.y), as pydantic names a missing key.
        if geo and len(geo) < 2:
            missing = "lon" if geo == ["lat"] else "lat"
            raise _located(ConfigError(missing, "required key is missing (lat and lon go "
                                       "together)"), "")
        if not geo and len(metric) < 2:
            missing = "y" if metric == ["x"] else "x"
            raise _located(ConfigError(missing, "required key is missing (x and y, or lat and "
                                       "lon for an area on the map)"), "")
        return self
