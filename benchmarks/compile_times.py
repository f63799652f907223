"""Where the test suite's time goes: JAX's trace, lowering and XLA compile time per test.

A pytest plugin, not part of the suite. Run it as::

    PYTHONPATH=benchmarks pytest -p compile_times

It listens to JAX's compile events (``jax.monitoring``) in the test processes (the xdist
workers; not the subprocesses some tests start), writes one JSON list per process under
``reports/compile-times/`` (``[test id, event, program name, seconds]``), and at the end
prints the programs that took the most XLA time and the files that compiled the most. Most
of the suite's time is XLA compiling programs of each test's own shapes, so a test that
can use a shape another test compiles anyway (a chunk size, a trial count) saves a compile.
"""

from __future__ import annotations

import collections
import json
import os
from pathlib import Path

import pytest

FOLDER = Path("reports") / "compile-times"
EVENTS = {"jaxpr_trace_duration": "trace", "jaxpr_to_mlir_module_duration": "lower",
          "backend_compile_duration": "xla"}

_test: list = [None]
_rows: list = []


def _listen(event: str, seconds: float, **labels) -> None:
    kind = EVENTS.get(event.rsplit("/", 1)[-1])
    if kind is not None:
        _rows.append((_test[0], kind, labels.get("fun_name", "?"), seconds))


def pytest_configure(config) -> None:
    import jax.monitoring

    jax.monitoring.register_event_duration_secs_listener(_listen)
    if not os.environ.get("PYTEST_XDIST_WORKER"):  # the controller, or a serial run
        FOLDER.mkdir(parents=True, exist_ok=True)
        for old in FOLDER.glob("*.json"):
            old.unlink()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    _test[0] = item.nodeid
    yield
    _test[0] = None


def pytest_sessionfinish(session) -> None:
    # On a worker before it reports its end, so before the controller's summary reads it.
    # An xdist controller runs no test: it has nothing to write.
    if not _rows:
        return
    name = os.environ.get("PYTEST_XDIST_WORKER", "main")
    FOLDER.mkdir(parents=True, exist_ok=True)
    (FOLDER / f"{name}.json").write_text(json.dumps(_rows))


def pytest_terminal_summary(terminalreporter) -> None:
    if os.environ.get("PYTEST_XDIST_WORKER"):
        return
    rows = list(_rows)  # a serial run's own; the workers' files are written by now
    for path in FOLDER.glob("gw*.json"):
        rows += json.loads(path.read_text())
    write = terminalreporter.write_line
    totals = collections.Counter()
    for _, kind, _, seconds in rows:
        totals[kind] += seconds
    write("compile times: " + ", ".join(f"{k} {totals[k]:.0f} s" for k in EVENTS.values()))
    programs: dict = collections.defaultdict(lambda: [0, 0.0])
    files: dict = collections.defaultdict(lambda: [0, 0.0])
    for test, kind, name, seconds in rows:
        if kind == "xla" and seconds > 1.0:  # a real compile, not a cache hit
            for table, key in ((programs, name), (files, (test or "?").split("::")[0])):
                table[key][0] += 1
                table[key][1] += seconds
    for title, table in (("program", programs), ("file", files)):
        write(f"XLA compiles over 1 s, by {title}:")
        for key, (count, seconds) in sorted(table.items(), key=lambda kv: -kv[1][1])[:12]:
            write(f"  {seconds:7.1f} s {count:4d} x  {key}")
