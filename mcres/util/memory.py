"""The process's peak resident memory."""

from __future__ import annotations

import resource


def peak_rss_mb() -> float:
    """This process's peak resident set size, MB.

    Linux's ``ru_maxrss`` survives ``execve``: a process started from a large one (``mcres
    bench`` timing the main job, pytest running the CLI) reports at least its parent's size
    at the fork. ``VmHWM`` in ``/proc/self/status`` is the high-water mark of this process's
    own memory map, so it is read first; ``ru_maxrss`` (KiB on Linux) elsewhere.
    """
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def release_free_memory() -> None:
    """Hand the C heap's free pages back to the system (glibc's ``malloc_trim``).

    XLA's compiler and the arrays of a cold run free hundreds of MB that glibc keeps mapped
    in its arenas, so the resident size stays at its highest and the next allocations come
    on top of it in another arena; trimmed, they reuse the pages. A no-op without glibc.
    """
    try:
        import ctypes

        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass
