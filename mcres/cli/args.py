"""What every command shares: argument types, and getting JAX ready only once the
arguments and the config are checked."""

from __future__ import annotations

import argparse
import importlib
import math
import os
import threading
import time
from pathlib import Path

from ..config import ConfigError


def _process_start() -> float:
    """When this process started, on the :func:`time.perf_counter` clock: the interpreter's
    own start and its imports before this module belong to the main job's start-up too.
    Linux says when (``/proc``, to 10 ms); elsewhere, when this module was imported."""
    now = time.perf_counter()
    try:
        stat = Path("/proc/self/stat").read_text()
        ticks = int(stat[stat.rindex(")") + 2:].split()[19])  # field 22: starttime
        # Both since boot, on one clock: seconds up now, and clock ticks up at the start.
        age = float(Path("/proc/uptime").read_text().split()[0]) - ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return now
    return now - age if 0.0 <= age < 60.0 else now  # anything odd: this module's import


#: When this process began (for the start-up time the main job reports).
_STARTED = _process_start()


def _whole(low: int, high: int | None = None):
    """An argparse type: a whole number in ``low..high``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if value < low or (high is not None and value > high):
            bound = f"in {low}..{high}" if high is not None else f"at least {low}"
            raise argparse.ArgumentTypeError(f"must be {bound}, got {value}")
        return value

    return parse


_positive = _whole(1)


_seed = _whole(0, 2**32 - 1)


def _phase(text: str) -> float:
    """An argparse type: a finite angle in radians."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number (radians)") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text}")
    return value


def _start_processes(args) -> bool:
    """Join a multi-process run when asked to; True if this process writes the results."""
    given = [args.coordinator is not None, args.num_processes is not None, args.process_id is not None]
    if not any(given):
        return True
    if not all(given):
        raise ConfigError("--coordinator", "needs --num-processes and --process-id as well")
    if not 0 <= args.process_id < args.num_processes:
        raise ConfigError("--process-id", f"must be in 0..{args.num_processes - 1}")
    import jax

    if jax.config.jax_platforms in (None, "", "cpu"):
        # CPU processes exchange their totals through gloo collectives.
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(args.coordinator, args.num_processes, args.process_id)
    return args.process_id == 0


def _use_every_core() -> None:
    """Give JAX one CPU device per core, unless the user chose a count or a platform.

    XLA runs these small fused loops on one thread; separate devices, each with a shard of
    the trials, put every core to work. Results do not depend on the device count.
    """
    if "JAX_NUM_CPU_DEVICES" in os.environ or os.environ.get("JAX_PLATFORMS", "cpu") != "cpu":
        return
    if "device_count" in os.environ.get("XLA_FLAGS", ""):
        return
    import jax

    try:
        jax.config.update("jax_num_cpu_devices", os.cpu_count() or 1)
    except RuntimeError:  # JAX already started in this process (tests, notebooks): keep it
        pass


def _prepare_jax(args, every_core: bool = False) -> Path | None:
    """Once the config is known to be good: JAX's CPU devices (``every_core``) and the caches
    in the user's cache folder (:mod:`mcres.util.cache`) unless ``--no-cache``; returns that
    folder, or None."""
    if every_core:
        _use_every_core()
    if args.no_cache:
        return None
    from ..util.cache import cache_dir, enable_compilation_cache, max_size

    max_size()  # a bad MCRES_CACHE_MAX_SIZE exits 2 before the command does anything
    folder = cache_dir()
    enable_compilation_cache(folder)
    return folder


def _preload(*modules: str, after: threading.Event | None = None) -> threading.Thread:
    """Import ``modules`` in a thread: what a run needs only at its end (the summary's
    scipy and pandas, a second or more to import), imported while the main thread waits
    on XLA (loading and running the programs, which releases the GIL). Started once JAX is
    imported, so the two threads never import the same package at once; join it before
    anything forks. A failed import is left to the main thread's own, which reports it."""

    def work() -> None:
        if after is not None:  # not before this event
            after.wait()
        for name in modules:
            try:
                importlib.import_module(name)
            except Exception:  # noqa: BLE001 -- reported by the main thread's import
                return

    thread = threading.Thread(target=work, name="mcres-preload", daemon=True)
    thread.start()
    return thread


def _devices(text: str | None):
    """``--devices N|all``: the local JAX devices to shard trials over.

    By default every local CPU device (see :func:`_use_every_core`); on an accelerator, the
    default device alone unless asked.
    """
    import jax

    local = jax.local_devices()
    if text is None:
        return local if jax.default_backend() == "cpu" and len(local) > 1 else None
    if text == "all":
        return local
    try:
        count = int(text)
    except ValueError:
        raise ConfigError("--devices", f"expected a number or 'all', got {text!r}") from None
    if not 1 <= count <= len(local):
        raise ConfigError("--devices", f"asked for {count}; this process has {len(local)} device(s)")
    return local[:count]


def _cache_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument("--no-cache", action="store_true",
                   help="neither read nor write the cache of compiled programs and arrival "
                        "tables (default: $MCRES_CACHE_DIR, else ~/.cache/mcres)")


def _check_out(out: str | None) -> None:
    if out and Path(out).exists() and not Path(out).is_dir():
        raise ConfigError("--out", f"{out} exists and is not a folder")


def _enumeration_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument("--enumeration-k", type=_whole(0), default=0, metavar="K",
                   help="also time mcres guarantee's enumeration of every set of size K, in "
                        "sets per second (0: skip)")
    p.add_argument("--arrival", action="store_true",
                   help="also time the same trials under policy.selection: arrival (SPEC 10)")
