"""Where mcres keeps what a rerun can reuse: compiled programs and arrival tables.

The folder is ``$MCRES_CACHE_DIR``, else ``$XDG_CACHE_HOME/mcres``, else ``~/.cache/mcres``.
Everything in it is derived (a rerun rebuilds what is missing), so it may be deleted at any
time; entries are keyed by what they were made from, so a stale one is never read.

Keys change with the code and the config, so entries nothing will read again pile up (a
sortie class table of UH weighs 128 MB, and every vehicle of a sweep has its own). A command
that used the folder therefore trims it when it ends (:func:`trim`), as ccache does: the
entries used least recently go first, until the folder's parts weigh at most
``$MCRES_CACHE_MAX_SIZE`` (:func:`max_size`). What the command itself used stays.
"""

from __future__ import annotations

import os
import re
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

#: The folders mcres (and JAX, ``xla/``) writes in the cache folder: the only ones it lists,
#: trims or clears, so a cache folder pointed at a shared place loses nothing else.
PARTS = ("xla", "programs", "arrays", "arrivals", "selection", "sortie-arrivals")

DEFAULT_MAX_SIZE = 2 << 30  # about sixteen sortie class tables of UH
#: JAX's own limit on ``xla/``, far above any folder: only with a limit does JAX stamp each
#: entry's last use (``<key>-atime``, rewritten on every hit) and lock the folder while it
#: reads and writes, which :func:`trim` needs; the size itself is :func:`max_size`'s to keep.
JAX_LIMIT = 1 << 40
_UNITS = {"K": 1 << 10, "M": 1 << 20, "G": 1 << 30, "T": 1 << 40}

_enabled: dict[str, float] = {}  # the folder this process compiles into -> since when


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
    if jax.config.jax_compilation_cache_max_size == -1:  # unless the user set one
        _stamp_unstamped(Path(folder) / "xla")
        jax.config.update("jax_compilation_cache_max_size", JAX_LIMIT)
    # A second behind the clock: a file's times can round down to the second.
    _enabled.setdefault(str(folder), time.time() - 1.0)


def _stamp_unstamped(xla: Path) -> None:
    """Give each entry JAX wrote without a limit its ``-atime`` stamp (its write time): with
    a limit, JAX reads one for every entry before it writes a new one, and on a missing one
    it writes nothing (a warning, and a compile again in every later run)."""
    for entry in xla.glob("*-cache"):
        stamp = entry.with_name(entry.name.removesuffix("-cache") + "-atime")
        if not stamp.exists():
            try:
                stamp.write_bytes(entry.stat().st_mtime_ns.to_bytes(8, "little"))
            except OSError:
                pass


def max_size() -> int:
    """``$MCRES_CACHE_MAX_SIZE`` in bytes: a whole number of bytes, or a number with K, M, G
    or T (powers of 1024, an optional ``iB`` or ``B`` after them); 0 means no limit. Unset:
    :data:`DEFAULT_MAX_SIZE`. Anything else is a ConfigError naming the variable."""
    text = os.environ.get("MCRES_CACHE_MAX_SIZE", "").strip()
    if not text:
        return DEFAULT_MAX_SIZE
    # A fraction needs a unit: "0.5" would otherwise be 0 bytes, which means no limit.
    match = re.fullmatch(r"(\d+)\s*(?:B)?|(\d+(?:\.\d+)?)\s*([KMGT])(?:i?B)?", text,
                         re.IGNORECASE)
    if match is None or (match.group(2) and float(match.group(2)) == 0):
        from ..config import ConfigError

        raise ConfigError("MCRES_CACHE_MAX_SIZE", f"expected a size such as 2G, 500M or 0 "
                                                  f"(no limit), got {text!r}")
    if match.group(1) is not None:
        return int(match.group(1))
    return int(float(match.group(2)) * _UNITS[match.group(3).upper()])


def used(path: Path) -> None:
    """Mark the cache entry ``path`` as just used (its modification time), so that
    :func:`trim` keeps it over entries nobody reads. mcres's readers call this on a hit;
    JAX rewrites an ``xla/`` entry's stamp itself (:data:`JAX_LIMIT`)."""
    try:
        os.utime(path)
    except OSError:  # gone meanwhile (another process trimmed it) or read-only: no matter
        pass


@dataclass(frozen=True)
class Entry:
    """One cache entry: its files (an ``xla/`` entry keeps its access stamp beside it),
    their bytes and the last time it was used (seconds since the epoch)."""

    part: str
    files: tuple[Path, ...]
    size: int
    last_used: float


def entries(folder: Path) -> list[Entry]:
    """Every entry in the parts of the cache ``folder`` (:data:`PARTS`), least recently used
    first (by modification time: :func:`used`, JAX's stamps). Hidden files (locks, files
    being written) are not entries."""
    found = []
    for part in PARTS:
        try:
            names = sorted(p for p in (Path(folder) / part).iterdir()
                           if p.is_file() and not p.name.startswith("."))
        except OSError:
            continue
        groups: dict[str, list[Path]] = {}
        for path in names:
            # "<key>-atime" beside "<key>-cache" is the entry's last use: the two are one
            # entry, and go together (JAX reads the stamp of every entry it lists).
            key = re.sub(r"-(cache|atime)$", "", path.name) if part == "xla" else path.name
            groups.setdefault(key, []).append(path)
        for files in groups.values():
            try:
                stats = [p.stat() for p in files]
            except OSError:
                continue
            found.append(Entry(part, tuple(files), sum(s.st_size for s in stats),
                               max(s.st_mtime for s in stats)))
    return sorted(found, key=lambda e: e.last_used)


def trim(folder: Path, limit: int, keep_since: float = float("inf")) -> tuple[int, int]:
    """Delete the entries of ``folder`` used least recently until its parts weigh at most
    ``limit`` bytes (0: no limit), sparing every entry used at or after ``keep_since``.
    Returns the entries and bytes deleted."""
    if not limit:
        return 0, 0
    found = entries(folder)
    total = sum(e.size for e in found)
    removed = freed = 0
    with _jax_lock(Path(folder) / "xla"):
        for entry in found:
            if total <= limit or entry.last_used >= keep_since:
                break  # sorted by last use: every later entry is newer still
            _delete(entry)
            total -= entry.size
            removed, freed = removed + 1, freed + entry.size
    return removed, freed


def _delete(entry: Entry) -> None:
    """Delete an entry's files: "-cache" first, as JAX skips a lone stamp but reads the
    stamp of every entry it lists."""
    for path in sorted(entry.files, key=lambda p: not p.name.endswith("-cache")):
        path.unlink(missing_ok=True)


@contextmanager
def _jax_lock(xla: Path):
    """The lock JAX takes around each read and write of ``xla/`` (with a limit set): held
    while entries go, no JAX process reads one half deleted. Where it is not to be had in
    a few seconds (or JAX never made the folder), the trim goes on without it: JAX takes a
    vanished entry for a miss. Yields whether it is held."""
    import filelock

    lock = filelock.FileLock(xla / ".lockfile") if xla.is_dir() else None
    try:
        if lock is not None:
            lock.acquire(timeout=5)
    except (filelock.Timeout, OSError):
        lock = None
    try:
        yield lock is not None
    finally:
        if lock is not None:
            lock.release()


def trim_after_command() -> None:
    """:func:`trim` each folder this process compiled into, sparing what it used: called
    once a command has written everything. A folder that cannot be trimmed (read-only,
    another process deleting the same entries) is left as it is."""
    if not _enabled:
        return  # a command that kept no cache: nothing to trim, and no limit to read
    limit = max_size()
    for folder, since in _enabled.items():
        try:
            trim(Path(folder), limit, keep_since=since)
        except OSError:
            pass


def clear(folder: Path) -> tuple[int, int]:
    """Delete every entry of the cache ``folder``'s parts (and the parts' folders, once
    empty); anything else in ``folder`` stays. Returns the entries and bytes deleted."""
    xla = Path(folder) / "xla"
    with _jax_lock(xla) as held:
        found = entries(folder)
        for entry in found:
            _delete(entry)
        if held:
            # The lock file goes too, so that the emptied folder can. A JAX process already
            # waiting on it then locks a deleted file while a newcomer locks a new one: two
            # may write one entry at once. A rare race, taken for a user's explicit clear:
            # JAX reads an entry it cannot read as a miss (with a warning) and compiles.
            (xla / ".lockfile").unlink(missing_ok=True)
    for part in PARTS:
        try:
            (Path(folder) / part).rmdir()
        except OSError:  # absent, or something not an entry is left in it
            pass
    return len(found), sum(e.size for e in found)
