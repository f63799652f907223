"""mcres export: missions for ground stations and GIS layers (SPEC 11)."""

from __future__ import annotations

from ..config import ConfigError, load_config
from ..config.errors import parse_ids
from .args import (
    _cache_flag,
    _phase,
    _prepare_jax,
)


def cmd_export(args) -> int:
    config = load_config(args.config)
    from ..config.geography import require_frame

    require_frame(config.area)  # an area with no place on the map: exit 2 before JAX
    failed = parse_ids(args.fail, "--fail") if args.fail is not None else None
    if args.phase is not None and failed is None:
        raise ConfigError("--phase", "is the phase at the failures: it needs --fail")
    _prepare_jax(args)
    from ..export.folder import write_export
    from ..sim.model import Model

    out, state = write_export(Model(config), args.format, args.out, failed, args.phase)
    what = f"after losing {len(state.failed)} UAV(s)" if failed is not None else "the plan"
    print(f"{len(state.missions)} missions ({what}) as {args.format} in {out}/")
    return 0


def _add_export(sub) -> None:
    p = sub.add_parser("export", help="missions for ground stations (QGC .plan, WPL) and GIS "
                                      "layers (GeoJSON, KML) of the plan or a recovered state")
    p.add_argument("config")
    p.add_argument("--fail", help="comma-separated UAV ids: export the state after recovery")
    p.add_argument("--phase", type=_phase, metavar="PHI",
                   help="with --fail: level 1's phase at the failures, radians")
    p.add_argument("--format", required=True, choices=("qgc", "wpl", "geojson", "kml"))
    p.add_argument("--out", required=True, help="folder to write (replaced whole)")
    _cache_flag(p)
    p.set_defaults(func=cmd_export)



def add_parsers(sub) -> None:
    """export."""
    _add_export(sub)
