"""The report's PNG figures, rendered in a second process while the first writes the PDF.

Each figure page is drawn twice, once into the PDF and once as the PNG the HTML embeds, and
drawing is most of the report's time. With a second core free, a forked child builds the
same pages and renders their PNGs while the parent writes the PDF: the child inherits the
figure specs (closures over the run's data) as they are, so nothing is pickled but the PNGs
coming back. A page is a function of its spec and number alone (layouts are frozen and
rounded, :func:`~mcres.outputs.report.pdf._freeze_layout`), so the child's PNGs are byte for
byte the parent's (tested).

The child only draws with matplotlib and never calls JAX, whose threads do not survive a
fork; it leaves by ``os._exit``, running none of the parent's exit handlers. Without fork
(not POSIX), without a free core (:func:`parallel_wanted`), with ``MCRES_REPORT_PROCESSES=1``,
or should the child fail, the parent renders the PNGs itself: the same bytes, later.
"""

from __future__ import annotations

import multiprocessing
import os
import warnings
from collections.abc import Callable

#: The longest the parent waits for the child's PNGs after writing the PDF, seconds.
WAIT_S = 600.0


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def parallel_wanted() -> bool:
    """Whether to render in a second process (see the module docstring): with fork, two
    cores or more, and one of them free (the load average, this process included, below
    ``cores - 0.5``: on a machine other jobs keep busy the child's share of the pages only
    competes with them and the parent, and the report took longer so). ``MCRES_REPORT_PROCESSES``
    ``=1`` never, ``=2`` always."""
    setting = os.environ.get("MCRES_REPORT_PROCESSES")
    if setting == "1" or "fork" not in multiprocessing.get_all_start_methods():
        return False
    if setting == "2":
        return True
    cores = _cores()
    return cores >= 2 and os.getloadavg()[0] < cores - 0.5


def _no_jax_in_child() -> None:
    """Make a JAX array's host value an error in the child, not a deadlock: its transfer
    would wait on a thread the fork did not copy. The report's figures draw from arrays
    alone (their paths are sampled before), so this only guards against a regression."""
    import sys

    array = sys.modules.get("jax._src.array")
    if array is not None:
        def refuse(self):
            raise RuntimeError("a JAX array reached the report's render process")

        array.ArrayImpl._value = property(refuse)


def _child(conn, render: Callable[[int], str], count: int) -> None:
    try:
        _no_jax_in_child()
        conn.send(("ok", [render(i) for i in range(count)]))
    except BaseException as error:  # noqa: BLE001 - any failure: the parent renders instead
        try:
            conn.send(("error", repr(error)))
        except BaseException:  # noqa: BLE001
            pass
    finally:
        conn.close()
        os._exit(0)


class Background:
    """``render(i)`` for ``i < count``, started in a forked child; :meth:`results` waits."""

    def __init__(self, render: Callable[[int], str], count: int):
        self.render, self.count = render, count
        self.process = self.conn = None
        if count and parallel_wanted():
            ctx = multiprocessing.get_context("fork")
            self.conn, child_end = ctx.Pipe(duplex=False)
            # JAX warns at every fork once it has started; this child never calls it.
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message=r"os\.fork\(\)", category=RuntimeWarning)
                self.process = ctx.Process(target=_child, args=(child_end, render, count),
                                           daemon=True)
                self.process.start()
            child_end.close()

    @property
    def running(self) -> bool:
        """Whether a child renders (else the caller renders as it goes)."""
        return self.process is not None

    def results(self) -> list[str]:
        """The rendered values in order: the child's, or (without one, or if it failed)
        rendered here."""
        if self.process is not None:
            try:
                # A generous bound, in case the child hangs all the same: then it is ended
                # and the PNGs are rendered here.
                ready = self.conn.poll(WAIT_S)
                status, values = self.conn.recv() if ready else ("timeout", None)
            except (EOFError, OSError):
                status, values = "error", None
            finally:
                self.conn.close()
                if self.process.is_alive() and status != "ok":
                    self.process.kill()
                self.process.join()
            if status == "ok":
                return values
        return [self.render(i) for i in range(self.count)]
