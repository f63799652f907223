"""Transitions between levels (SPEC 6): motion model, arrival tables, flights."""


