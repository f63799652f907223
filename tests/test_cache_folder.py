"""The cache folder's upkeep: its size limit, trimming by last use, `mcres cache`."""

import json
import os
import time

import numpy as np
import pytest
from conftest import CONFIGS

from mcres.cli import main
from mcres.util import cache
from mcres.util import saved_arrays as saved

DAY = 86400.0


def entry(folder, name, size, days_ago):
    """A file of ``size`` bytes under ``folder``, last used ``days_ago`` days ago."""
    path = folder / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"x" * size)
    when = time.time() - days_ago * DAY
    os.utime(path, (when, when))
    return path


@pytest.fixture
def folder(tmp_path, monkeypatch):
    """A cache folder with entries in four parts, and two files that are not mcres's. The
    test session's own folder is out of reach of the commands these tests run (the trim at
    their end would apply these tests' size limits to it)."""
    monkeypatch.setattr(cache, "_enabled", {})
    f = tmp_path / "cache"
    entry(f, "arrivals/old.npz", 1000, 30)
    entry(f, "sortie-arrivals/mid.npy", 1000, 10)
    entry(f, "xla/jit_f-abc-cache", 900, 20)
    entry(f, "xla/jit_f-abc-atime", 8, 5)  # JAX's access stamp: the entry was used 5 days ago
    entry(f, "programs/new.jaxexport", 1000, 1)
    entry(f, "notes.txt", 5000, 100)  # the user's own files, if the folder is a shared one
    entry(f, "other/big.bin", 5000, 100)
    return f


def names(folder):
    """The files in ``folder``, but for hidden ones (the lock JAX and the trim take)."""
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*")
                  if p.is_file() and not p.name.startswith("."))


def test_entries_pair_jax_files_and_skip_what_is_not_mcres(folder):
    found = cache.entries(folder)
    assert [(e.part, e.size) for e in found] == [
        ("arrivals", 1000), ("sortie-arrivals", 1000), ("xla", 908), ("programs", 1000)]
    xla = found[2]
    assert sorted(p.name for p in xla.files) == ["jit_f-abc-atime", "jit_f-abc-cache"]
    assert xla.last_used == pytest.approx(time.time() - 5 * DAY, abs=60)


def test_trim_deletes_the_least_recently_used_until_under_the_limit(folder):
    assert cache.trim(folder, 2500) == (2, 2000)
    assert names(folder) == ["notes.txt", "other/big.bin", "programs/new.jaxexport",
                             "xla/jit_f-abc-atime", "xla/jit_f-abc-cache"]
    assert cache.trim(folder, 2500) == (0, 0)  # under the limit: nothing more goes
    assert cache.trim(folder, 1000) == (1, 908)  # an xla entry goes with its stamp
    assert names(folder) == ["notes.txt", "other/big.bin", "programs/new.jaxexport"]


def test_trim_spares_what_the_command_used_and_zero_means_no_limit(folder):
    before = names(folder)
    assert cache.trim(folder, 0) == (0, 0)
    assert names(folder) == before
    # used since 15 days ago: only the entry last used 30 days ago may go, even at 1 byte
    assert cache.trim(folder, 1, keep_since=time.time() - 15 * DAY) == (1, 1000)
    assert "arrivals/old.npz" not in names(folder)
    assert len(cache.entries(folder)) == 3


@pytest.mark.parametrize("text, size", [("", cache.DEFAULT_MAX_SIZE), ("0", 0), ("123", 123),
                                        ("123B", 123), ("500M", 500 << 20), ("1.5G", 3 << 29),
                                        ("2GiB", 2 << 30), ("4kb", 4096), ("0.5K", 512)])
def test_the_size_limit_reads_sizes_with_units(monkeypatch, text, size):
    monkeypatch.setenv("MCRES_CACHE_MAX_SIZE", text)
    assert cache.max_size() == size


@pytest.mark.parametrize("text", ["lots", "-1", "0.5", "1.5", "0K", "100iB", "2 GB extra"])
def test_a_size_that_is_not_one_is_refused(monkeypatch, text):
    # "0.5" would be 0 bytes, which means no limit: a fraction needs its unit
    monkeypatch.setenv("MCRES_CACHE_MAX_SIZE", text)
    with pytest.raises(ValueError, match="MCRES_CACHE_MAX_SIZE: expected a size"):
        cache.max_size()


def test_a_hit_marks_the_entry_used(tmp_path, monkeypatch):
    monkeypatch.setattr(saved, "cache_folder", lambda: tmp_path / "arrays")
    value = np.arange(7)
    first = saved.saved_arrays("test_touch", lambda a: {"a": a * 2}, value)
    [path] = (tmp_path / "arrays").glob("test_touch-*.npz")
    os.utime(path, (time.time() - 30 * DAY,) * 2)
    again = saved.saved_arrays("test_touch", lambda a: {"a": a * 3}, value)  # read, not run
    np.testing.assert_array_equal(again["a"], first["a"])
    assert path.stat().st_mtime == pytest.approx(time.time(), abs=60)


def test_a_command_trims_the_folders_it_used_when_it_ends(folder, monkeypatch, capsys):
    monkeypatch.setattr(cache, "_enabled", {str(folder): time.time() - 3 * DAY})
    monkeypatch.setenv("MCRES_CACHE_MAX_SIZE", "1K")
    assert main(["plan", str(CONFIGS / "campus.yaml")]) == 0
    # everything last used before the command's start goes, down to 1 KiB; the entry it
    # used (the program, a day ago by this clock, after the start 3 days ago) stays
    assert names(folder) == ["notes.txt", "other/big.bin", "programs/new.jaxexport"]


def test_entries_jax_wrote_without_a_limit_get_their_stamps(tmp_path):
    # with a limit JAX reads every entry's stamp before it writes one, and writes nothing
    # where one is missing: a folder of an earlier mcres would have stopped the cache
    old = entry(tmp_path, "xla/jit_g-old-cache", 100, 3)
    entry(tmp_path, "xla/jit_f-new-cache", 100, 1)
    stamp = entry(tmp_path, "xla/jit_f-new-atime", 8, 0)
    before = stamp.read_bytes()
    cache._stamp_unstamped(tmp_path / "xla")
    written = (tmp_path / "xla" / "jit_g-old-atime").read_bytes()
    assert int.from_bytes(written, "little") == old.stat().st_mtime_ns
    assert stamp.read_bytes() == before


def test_a_command_without_the_cache_ignores_the_limit(folder, monkeypatch, capsys):
    monkeypatch.setenv("MCRES_CACHE_MAX_SIZE", "lots")  # no cache used: not read, no exit 2
    assert main(["plan", str(CONFIGS / "campus.yaml")]) == 0
    assert "UAVs" in capsys.readouterr().out


def test_mcres_cache_lists_the_parts_and_clears_only_them(folder, monkeypatch, capsys):
    monkeypatch.setenv("MCRES_CACHE_DIR", str(folder))
    monkeypatch.setenv("MCRES_CACHE_MAX_SIZE", "3M")
    assert main(["cache"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0] == f"{folder} (kept under 3.0 MiB: MCRES_CACHE_MAX_SIZE)"
    assert "sortie-arrivals        1      1000 B  " in out
    assert out.splitlines()[-1].split() == ["total", "4", "3.8", "KiB"]
    assert main(["cache", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["max_size_bytes"] == 3 << 20
    assert {p: v["entries"] for p, v in doc["parts"].items()} == {
        "xla": 1, "programs": 1, "arrays": 0, "arrivals": 1, "selection": 0,
        "sortie-arrivals": 1}
    assert doc["parts"]["xla"]["bytes"] == 908
    (folder / "xla" / ".lockfile").touch()  # JAX's lock, left by its last write
    assert main(["cache", "--clear"]) == 0
    assert capsys.readouterr().out == f"deleted 4 entries (3.8 KiB) from {folder}\n"
    assert names(folder) == ["notes.txt", "other/big.bin"]
    assert sorted(p.name for p in folder.iterdir()) == ["notes.txt", "other"]


def test_a_bad_size_limit_exits_2_naming_it_and_deletes_nothing(folder, monkeypatch, capsys):
    monkeypatch.setenv("MCRES_CACHE_DIR", str(folder))
    monkeypatch.setenv("MCRES_CACHE_MAX_SIZE", "lots")
    before = names(folder)
    assert main(["cache", "--clear"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("mcres: error: MCRES_CACHE_MAX_SIZE: expected a size") and "'lots'" in err
    assert names(folder) == before
