"""Simulation: the model, the Monte-Carlo driver, accumulators, statistics, one scenario."""


