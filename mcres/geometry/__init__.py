"""Geometry on the host and in JAX: the square packing, per-level sizes, Dubins paths."""


