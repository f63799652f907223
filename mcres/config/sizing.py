"""The arguments of ``mcres size`` (issue 18), parsed without importing anything heavy.

``--target success_rate>=0.999`` is a claim of the gate (:mod:`mcres.config.metrics`);
``--at failures.k=19`` fixes a parameter (a dotted path into the config); ``--over
vehicle.min_loiter_radius=60:120:5`` gives the values to try, as ``start:stop:step``
(``stop`` included when the steps reach it) or a comma-separated list.
"""

from __future__ import annotations

import math
import re

from .errors import ConfigError
from .metrics import METRICS

_TARGET = re.compile(r"^\s*([A-Za-z_][\w.]*)\s*(>=|<=)\s*([-+0-9.eE]+)\s*$")


def parse_target(text: str) -> tuple[str, str, float]:
    """``metric op value`` from ``success_rate>=0.999``."""
    match = _TARGET.match(text)
    if not match:
        raise ConfigError("--target", f"expected METRIC>=VALUE or METRIC<=VALUE, e.g. "
                                      f"success_rate>=0.999; got {text!r}")
    metric, op, value = match.groups()
    if metric.partition(".")[0] not in METRICS:
        raise ConfigError("--target", f"unknown metric {metric!r} (known: {', '.join(METRICS)})")
    try:
        number = float(value)
    except ValueError:
        raise ConfigError("--target", f"{value!r} is not a number") from None
    return metric, op, number


def _number(text: str, field: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ConfigError(field, f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise ConfigError(field, f"{text!r} is not finite")
    return value


def parse_assignments(items: list[str] | None) -> dict[str, float]:
    """``{"failures.k": 19.0}`` from ``["failures.k=19"]`` (each item may hold several,
    comma-separated)."""
    out: dict[str, float] = {}
    for item in items or []:
        for part in filter(None, (p.strip() for p in item.split(","))):
            path, eq, value = part.partition("=")
            if not eq or not path:
                raise ConfigError("--at", f"expected PARAM=VALUE, e.g. failures.k=19; got {part!r}")
            out[path.strip()] = _number(value.strip(), "--at")
    return out


def parse_over(text: str) -> tuple[str, list[float]]:
    """``(path, values)`` from ``vehicle.min_loiter_radius=60:120:5`` or ``...=60,80,100``."""
    path, eq, spec = text.partition("=")
    if not eq or not path.strip():
        raise ConfigError("--over", f"expected PARAM=START:STOP:STEP or PARAM=V1,V2,...; got {text!r}")
    if ":" in spec:
        parts = spec.split(":")
        if len(parts) != 3:
            raise ConfigError("--over", f"expected START:STOP:STEP, got {spec!r}")
        start, stop, step = (_number(p, "--over") for p in parts)
        if step <= 0 or stop < start:
            raise ConfigError("--over", f"needs START <= STOP and STEP > 0, got {spec!r}")
        count = math.floor((stop - start) / step + 1e-9) + 1
        if count > 1000:
            raise ConfigError("--over", f"{count} values; at most 1000")
        # start + k step, not repeated additions: 60:120:5 gives 60, 65, ..., 120 exactly.
        values = [round(start + k * step, 12) for k in range(count)]
    else:
        values = [_number(v.strip(), "--over") for v in spec.split(",") if v.strip()]
    if not values:
        raise ConfigError("--over", "no values")
    return path.strip(), values
