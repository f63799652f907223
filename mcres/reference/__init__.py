"""The plain-Python oracle of the rules (SPEC 3) and the transits (SPEC 6); shares no code with
the engine, which the tests hold to it."""

from .rules import Move, Outcome, recover
from .selection import arrival_key
from .transits import Transit, Transits, earliest_arrivals, transits

__all__ = ["Move", "Outcome", "Transit", "Transits", "arrival_key", "earliest_arrivals", "recover",
           "transits"]


