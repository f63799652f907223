"""``mcres check`` on a timed sortie config keeps its class tables in the cache folder, as
``mcres run`` does (issue 16): the second check builds nothing; ``--no-cache`` leaves
nothing behind."""

from __future__ import annotations

import json
import os

import pytest
from conftest import TIMED as SORTIES

from mcres.cli import main

# conftest's timed sorties, with a gate to judge them
TIMED = SORTIES + """run: {trials: 32}
expect:
  - {metric: mission_coverage_mean, op: "<=", value: 1.0}
"""


@pytest.fixture
def builds(monkeypatch):
    """How many times the sortie class tables were computed (not read from the cache)."""
    from mcres.transits import sortie_tables

    calls = []
    real = sortie_tables.class_arrivals
    monkeypatch.setattr(sortie_tables, "class_arrivals",
                        lambda *a, **k: calls.append(1) or real(*a, **k))
    return calls


def _files(folder):
    """Each entry's inode and size: a file written again (atomically, a new inode) differs.
    Not its mtime, which a read sets (the cache's last use)."""
    return {p.relative_to(folder): (p.stat().st_ino, p.stat().st_size)
            for p in folder.rglob("*") if p.is_file() and "xla" not in p.parts}


def test_second_check_reads_the_sortie_tables_from_the_cache(tmp_path, monkeypatch, builds,
                                                             capsys):
    config = tmp_path / "timed.yaml"
    config.write_text(TIMED)
    cache = tmp_path / "cache"
    monkeypatch.setenv("MCRES_CACHE_DIR", str(cache))
    assert main(["check", str(config), "--json"]) == 0
    first = json.loads(capsys.readouterr().out)
    assert len(builds) == 1
    saved = _files(cache)
    assert any(p.parts[0] == "sortie-arrivals" for p in saved), saved
    [table] = (cache / "sortie-arrivals").iterdir()
    os.utime(table, (1e9, 1e9))  # last used in 2001
    assert main(["check", str(config), "--json"]) == 0
    assert len(builds) == 1  # read back, not rebuilt
    assert _files(cache) == saved  # no new or rewritten table
    assert table.stat().st_mtime > 1e9  # marked used, for the cache's trim
    second = json.loads(capsys.readouterr().out)
    assert [v["estimate"] for v in second["verdicts"]] == [v["estimate"]
                                                         for v in first["verdicts"]]


def test_check_without_the_cache_builds_every_time_and_writes_nothing(tmp_path, monkeypatch,
                                                                      builds, capsys):
    config = tmp_path / "timed.yaml"
    config.write_text(TIMED)
    cache = tmp_path / "cache"
    monkeypatch.setenv("MCRES_CACHE_DIR", str(cache))
    for _ in range(2):
        assert main(["check", str(config), "--no-cache", "--json"]) == 0
    capsys.readouterr()
    assert len(builds) == 2
    assert not cache.exists()


def test_an_unreadable_cached_table_is_built_again_and_old_formats_go(tmp_path, builds):
    from mcres.config import parse_config
    from mcres.sim.model import Model
    from mcres.transits.sortie_tables import SortieTables

    model = Model(parse_config(TIMED))
    first = SortieTables.build(model.motion, model.packing, tmp_path)
    (path,) = (tmp_path / "sortie-arrivals").glob("*.npy")
    for broken in (b"", path.read_bytes()[:200]):  # empty, and cut short
        path.write_bytes(broken)
        again = SortieTables.build(model.motion, model.packing, tmp_path)
        assert (again.table == first.table).all()
    assert len(builds) == 3
    stale = tmp_path / "sortie-arrivals" / "0123abcd.npz"  # a table of format 1
    stale.write_bytes(b"PK")
    SortieTables.build(model.motion, model.packing, tmp_path)
    assert len(builds) == 3  # the last build's file is read back
    assert not stale.exists() and path.is_file()  # the old format is gone, today's kept
