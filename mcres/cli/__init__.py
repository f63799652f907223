"""The ``mcres`` command line (SPEC 7): arguments in, tables and files out.

Bad input exits 2 with a message, never a traceback. Nothing heavy (JAX, scipy, matplotlib)
is imported before the arguments and the config are checked.
"""

from __future__ import annotations

import argparse
import sys

from ..config import ConfigError
from . import design, places, runs


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mcres", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    runs.add_parsers(sub)
    places.add_parsers(sub)
    design.add_parsers(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ConfigError as err:
        print(f"mcres: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("mcres: interrupted", file=sys.stderr)
        return 130
