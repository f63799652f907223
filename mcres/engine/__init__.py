"""The JAX engine: static tables, failure models, the recovery rules and the chunk program."""


