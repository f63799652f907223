"""Ctrl-C at a chunk boundary.

Python runs a signal handler only between bytecodes of the main thread, and while a jitted
chunk runs that may be inside a finaliser, where a ``KeyboardInterrupt`` is printed and
dropped: the run would then go on to the end as if nothing happened. So the first Ctrl-C
only raises a flag, and the chunk loop stops at the next boundary, after the checkpoint
has the chunk; a second Ctrl-C interrupts at once.
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager


class Interrupt:
    def __init__(self):
        self.requested = False

    def check(self) -> None:
        """Raise ``KeyboardInterrupt`` if Ctrl-C was pressed since the last boundary."""
        if self.requested:
            raise KeyboardInterrupt


@contextmanager
def deferred_interrupt():
    """An :class:`Interrupt` whose flag the first SIGINT sets (main thread only; elsewhere
    signals cannot be handled, and the flag stays down)."""
    flag = Interrupt()
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return

    def handler(signum, frame):
        flag.requested = True
        signal.signal(signal.SIGINT, previous)  # the second Ctrl-C is not deferred

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield flag
    finally:
        signal.signal(signal.SIGINT, previous)
