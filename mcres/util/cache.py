"""Where mcres keeps what a rerun can reuse: compiled programs and arrival tables.

The folder is ``$MCRES_CACHE_DIR``, else ``$XDG_CACHE_HOME/mcres``, else ``~/.cache/mcres``.
Everything in it is derived (a rerun rebuilds what is missing), so it may be deleted at any
time; entries are keyed by what they were made from, so a stale one is never read.
"""

from __future__ import annotations

import os
from pathlib import Path


def cache_dir() -> Path:
    """The user's mcres cache folder (not created here)."""
    if os.environ.get("MCRES_CACHE_DIR"):
        return Path(os.environ["MCRES_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "mcres"


def enable_compilation_cache(folder: Path) -> None:
    """Keep every XLA program JAX compiles in ``folder / "xla"`` and reuse it in later runs
    (JAX's persistent compilation cache): a rerun of the same config compiles nothing."""
    import jax

    jax.config.update("jax_compilation_cache_dir", str(Path(folder) / "xla"))
    # Every program, however quick to compile: a run compiles dozens of small ones.
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    jax.config.update("jax_persistent_cache_enable_xla_caches", "none")
