"""Traced programs kept on disk (``jax.export``), so that a rerun neither traces nor lowers.

JAX's persistent compilation cache (:func:`mcres.util.cache.enable_compilation_cache`) keeps
the compiled executable, but it is keyed by the lowered module, so every process still
traces the Python function and lowers it first: for the Monte-Carlo chunk program that was
2.7 of a warm run's 3.1 s of "compile" (1.9 s tracing, 0.7 s lowering, 0.4 s loading the
executable; JAX_LOG_COMPILES=1, UH, 2-core machine). Here a program is traced and lowered
once, serialised with ``jax.export`` into the cache folder, and later runs deserialise it and
call it: its compile is then a hit in the compilation cache.

A saved program is keyed by everything it is made from: the flattened arguments' tree, shapes,
dtypes and shardings, the static options, the JAX version and the source of every mcres module
(a change to the code makes earlier programs unreadable rather than wrong). The first run calls
the program it exported, not the function it traced, so a cold run and a warm one run the same
program. A static option without a stable description (a lambda, a closure) is not cached: that
call goes to the function as before.
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path
from typing import Callable

import jax

from .cache import used
from .files import atomic_write
from .memory import release_free_memory

#: Compiler options for a program that runs a few times per command, on small inputs (one
#: scenario's rules, a report's drawn paths): its compile is most of its cost, and at XLA's
#: optimisation level 0 the compile takes half as long or less. Not for the chunk and sortie
#: programs or the arrival tables, which run long: their code runs about three times as
#: slowly at level 0, and float arithmetic rounds differently there (the arrival tables'
#: times must be those the engine looks up).
RUN_FEW_TIMES = {"xla_backend_optimization_level": 0}


class SavedPrograms:
    """Calls of jitted functions through programs exported into ``folder / "programs"``."""

    def __init__(self, folder: Path):
        self.folder = Path(folder) / "programs"
        self._calls: dict[str, Callable] = {}

    def call(self, fn: Callable, args: tuple, static: dict):
        """``fn(*args, **static)``, through the saved program for these arguments' shapes."""
        leaves, tree = jax.tree.flatten(args)
        if not all(isinstance(x, jax.Array) for x in leaves):
            return fn(*args, **static)
        impls = {i: jax.random.key_impl(x) for i, x in enumerate(leaves)
                 if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key)}
        flat = [jax.random.key_data(x) if i in impls else x for i, x in enumerate(leaves)]
        options = {name: _describe(value) for name, value in static.items()}
        if any(text is None for text in options.values()):
            return fn(*args, **static)
        signature = repr((_qualified(fn), str(tree), [_aval(x) for x in flat],
                          sorted(options.items()), {i: str(v) for i, v in impls.items()},
                          jax.__version__, _source_digest()))
        key = hashlib.sha256(signature.encode()).hexdigest()[:32]
        program = self._calls.get(key)
        if program is None:
            program = self._calls[key] = self._program(key, fn, tree, impls, flat, static)
            # The tracing's garbage back to the system before XLA compiles the program: the
            # cold main job's peak memory is that compile (issue 15, 1 GB).
            release_free_memory()
        return program(*flat)

    def _program(self, key: str, fn, tree, impls: dict, flat: list, static: dict) -> Callable:
        path = self.folder / f"{key}.jaxexport"
        try:
            exported = jax.export.deserialize(bytearray(path.read_bytes()))
        except FileNotFoundError:
            exported = None
        except Exception:  # noqa: BLE001 -- unreadable (the flatbuffer parser raises many
            exported = None  # kinds): exported again, never trusted
        if exported is not None:
            used(path)
            return jax.jit(exported.call)

        def flat_fn(*leaves):
            leaves = [jax.random.wrap_key_data(x, impl=impls[i]) if i in impls else x
                      for i, x in enumerate(leaves)]
            return fn(*jax.tree.unflatten(tree, leaves), **static)

        shardings = [x.sharding for x in flat]
        jitted = jax.jit(flat_fn, in_shardings=shardings) if len(
            {d for s in shardings for d in s.device_set}) > 1 else jax.jit(flat_fn)
        try:
            exported = jax.export.export(jitted)(*flat)
            data = exported.serialize()  # needs the flatbuffers package
        except ImportError:
            return flat_fn  # the function as before, traced in every process
        self.folder.mkdir(parents=True, exist_ok=True)
        atomic_write(path, lambda tmp: tmp.write_bytes(data))
        return jax.jit(exported.call)


def saved_programs(cache: Path | None) -> SavedPrograms | None:
    """This process's :class:`SavedPrograms` of the cache folder ``cache``: one per folder,
    so that a program read once is called again as it is (reading and wrapping a saved
    sortie program costs 0.65 s, which every point of a sweep would pay). None without a
    folder, or across processes (``jax.distributed``, whose shardings span machines): the
    caller traces its function in every process."""
    if cache is None or jax.process_count() != 1:
        return None
    return _in_folder(Path(cache))


@functools.cache
def _in_folder(folder: Path) -> SavedPrograms:
    return SavedPrograms(folder)


def _aval(x: jax.Array) -> tuple:
    spec = getattr(x.sharding, "spec", None)
    return (x.shape, str(x.dtype), bool(getattr(x, "weak_type", False)), str(spec),
            len(x.sharding.device_set))


def _qualified(obj) -> str | None:
    name = getattr(obj, "__qualname__", None)
    if name is None or "<" in name:  # a lambda or a closure: no stable name
        return None
    return f"{obj.__module__}.{name}"


def _describe(value) -> str | None:
    """A stable text for a static option, or None where there is none."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return repr(value)
    if isinstance(value, jax.sharding.Mesh):
        return f"Mesh({value.devices.shape}, {value.axis_names}, {value.devices.flat[0].platform})"
    if callable(value) and not hasattr(value, "__dataclass_fields__"):
        return _qualified(value)
    if hasattr(value, "__dataclass_fields__"):  # frozen dataclasses: their repr is their value
        text = f"{type(value).__module__}.{repr(value)}"
        return None if " at 0x" in text else text
    return None


@functools.cache
def _source_digest() -> str:
    """A digest of every mcres module's source."""
    package = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for path in sorted(package.rglob("*.py")):
        digest.update(str(path.relative_to(package)).encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]
