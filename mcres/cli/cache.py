"""mcres cache: what the cache folder holds, and emptying it (:mod:`mcres.util.cache`)."""

from __future__ import annotations

import datetime
import json

from ..util import cache


def _size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    raise AssertionError  # the loop returns at GiB


def cmd_cache(args) -> int:
    folder = cache.cache_dir()
    limit = cache.max_size()  # a bad MCRES_CACHE_MAX_SIZE exits 2 before anything is deleted
    if args.clear:
        count, size = cache.clear(folder)
        print(f"deleted {count} entries ({_size(size)}) from {folder}")
        return 0
    found = cache.entries(folder)
    parts = {}
    for part in cache.PARTS:
        es = [e for e in found if e.part == part]
        parts[part] = {"entries": len(es), "bytes": sum(e.size for e in es),
                       "last_used": max((e.last_used for e in es), default=None)}
    if args.json:
        print(json.dumps({"folder": str(folder), "max_size_bytes": limit, "parts": parts}))
        return 0
    kept = f"kept under {_size(limit)}" if limit else "no size limit"
    print(f"{folder} ({kept}: MCRES_CACHE_MAX_SIZE)")
    print(f"{'part':<16}{'entries':>8}{'size':>12}  last used")
    for part, p in parts.items():
        last = p["last_used"]
        when = datetime.datetime.fromtimestamp(last).strftime("%Y-%m-%d %H:%M") if last else "-"
        print(f"{part:<16}{p['entries']:>8}{_size(p['bytes']):>12}  {when}")
    total = sum(p["bytes"] for p in parts.values())
    print(f"{'total':<16}{len(found):>8}{_size(total):>12}")
    return 0


def add_parsers(sub) -> None:
    """cache."""
    p = sub.add_parser("cache", help="what the cache folder of compiled programs and tables "
                                     "holds ($MCRES_CACHE_DIR), or empty it")
    p.add_argument("--clear", action="store_true",
                   help="delete every entry (a rerun builds what it needs again)")
    p.add_argument("--json", action="store_true", help="the listing as JSON")
    p.set_defaults(func=cmd_cache)
