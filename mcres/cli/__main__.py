"""``python -m mcres.cli``: the command line."""

from . import entry

entry()
