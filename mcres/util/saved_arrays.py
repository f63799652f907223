"""Results of host-side array functions kept on disk, so that a rerun neither traces nor runs them.

The report's flights (the arrival search of the example's movers and of the deployment, the
Dubins airplane words, the sampled paths the figures draw) are a few small JAX programs run
once each; in a warm process nearly all their time is tracing and lowering (about 1.9 of the
report's 9.5 s on UH, 2-core machine), which JAX's compilation cache does not skip. Their
results are a function of their input arrays alone, so they are kept in the cache folder,
keyed by those arrays (dtype, shape and bytes), the other arguments' values, the function's
name, the JAX version and the source of every mcres module: a change to the code makes earlier
results unreadable rather than wrong, and a rerun reads the very arrays the first run computed,
so the report's bytes do not depend on whether the cache was warm.

The folder is ``arrays/`` in mcres's cache folder, used only while this process keeps its
compiled programs in that folder (:func:`mcres.util.cache.enable_compilation_cache`), so
``MCRES_CACHE_DIR`` and ``--no-cache`` apply to it as they do to the compiled programs, and no
caller has to pass it along.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Callable

import numpy as np

from .cache import cache_dir, used
from .files import write_npz
from .programs import _source_digest


def cache_folder() -> Path | None:
    """``arrays/`` in mcres's cache folder while this process compiles into that folder's
    ``xla/`` (:func:`~mcres.util.cache.enable_compilation_cache`), else None: caching is off
    (``--no-cache``), or JAX's cache was pointed elsewhere (no folder of mcres's to use)."""
    import jax

    folder = cache_dir()
    if jax.config.jax_compilation_cache_dir != str(folder / "xla"):
        return None
    return folder / "arrays"


def _digest(name: str, args: tuple) -> str:
    import jax

    h = hashlib.sha256()
    h.update(repr((name, jax.__version__, _source_digest())).encode())
    for arg in args:
        if isinstance(arg, np.ndarray):
            a = np.ascontiguousarray(arg)
            h.update(repr(("array", a.dtype.str, a.shape)).encode())
            h.update(a.tobytes())
        else:  # scalars and frozen dataclasses (Motion): their repr is their value
            text = repr(arg)
            if " at 0x" in text:
                raise TypeError(f"no stable description of {type(arg).__name__}")
            h.update(repr(("value", type(arg).__qualname__, text)).encode())
    return h.hexdigest()[:32]


def saved_arrays(name: str, fn: Callable[..., dict], *args) -> dict:
    """``fn(*args)``, a dict of numpy arrays, read from the cache folder when an earlier call
    with equal arguments left it there (else computed and kept). ``name`` tells the function
    apart; ``args``: numpy arrays, numbers, strings and frozen dataclasses."""
    folder = cache_folder()
    if folder is None:
        return fn(*args)
    path = folder / f"{name}-{_digest(name, args)}.npz"
    try:
        with np.load(path, allow_pickle=False) as saved:
            found = {key: saved[key] for key in saved.files}
        used(path)
        return found
    except Exception:  # noqa: BLE001 -- none yet, or unreadable (truncated, another
        pass  # format): computed again and written over, never trusted
    result = {key: np.asarray(value) for key, value in fn(*args).items()}
    folder.mkdir(parents=True, exist_ok=True)
    write_npz(path, result)
    return result
