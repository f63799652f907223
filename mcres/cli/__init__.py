"""The ``mcres`` command line (SPEC 7): arguments in, tables and files out.

Bad input exits 2 with a message, never a traceback. Nothing heavy (JAX, scipy, matplotlib)
is imported before the arguments and the config are checked.
"""

from __future__ import annotations

import argparse
import os
import sys

from .. import __version__
from ..config import ConfigError
from ..util.cache import trim_after_command
from . import cache, design, places, runs


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mcres", description=__doc__)
    parser.add_argument("--version", action="version", version=f"mcres {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    runs.add_parsers(sub)
    places.add_parsers(sub)
    design.add_parsers(sub)
    cache.add_parsers(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        code = args.func(args)
        # Once everything is written: the entries nobody used for longest go while the
        # folder is over its size (a no-op for a command that kept no cache).
        trim_after_command()
        sys.stdout.flush()  # here, where a closed pipe is caught below
        return code
    except ConfigError as err:
        print(f"mcres: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("mcres: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        if not _stdout_gone():
            raise  # another pipe: a fault to see
        # The reader went away (`mcres plan --json | head -c 100`): no traceback, and
        # nothing more for the interpreter to flush into the closed pipe at exit.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
        return 1


def _stdout_gone() -> bool:
    """Whether stdout is a pipe whose reader has closed it (poll says POLLERR)."""
    import select

    try:
        poll = select.poll()
        poll.register(sys.stdout.fileno(), select.POLLOUT)
        return any(events & select.POLLERR for _, events in poll.poll(0))
    except (AttributeError, OSError, ValueError):  # no descriptor (a notebook, capsys)
        return False


def entry(argv: list[str] | None = None) -> None:
    """The ``mcres`` program (console script and ``python -m mcres.cli``): :func:`main`, then
    leave.

    Once JAX has started, a normal interpreter exit tears down its CPU client, thread pools
    and loaded executables, which took 0.5-1.3 s after a warm ``mcres run`` had written
    everything (measured on the 2-core development machine). Everything mcres writes is
    written and closed before :func:`main` returns (atomically, :mod:`mcres.util.files`), so
    the process flushes its streams and ends with ``os._exit``, skipping only that teardown.
    Without JAX, or called in-process (tests, notebooks: :func:`main`), nothing changes.
    """
    code = main(argv)
    if "jax" not in sys.modules:
        sys.exit(code)
    sys.stdout.flush()
    sys.stderr.flush()
    import jax

    if jax.distributed.is_initialized():
        # Process 0 hosts the coordination service: gone without the shutdown barrier, it
        # leaves the processes still polling it to abort (SIGABRT), whichever ends first.
        jax.distributed.shutdown()
    os._exit(code if isinstance(code, int) else 1)
