"""The cache folder: arrival tables and compiled programs a rerun reuses, never results."""

import os
import subprocess
import sys

import numpy as np
import yaml
from conftest import coarse

from mcres.sim.model import Model
from mcres.sim.simulator import Simulator
from mcres.transits.classes import ClassTables


def totals(acc):
    return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in vars(acc).items()}


def test_arrival_tables_from_the_cache_give_the_same_totals(uh_config, tmp_path):
    model = Model(coarse(uh_config))
    plain = Simulator(model, chunk_size=256).run_point(9, 512, seed=3)  # k = 50: many movers

    first = Simulator(model, chunk_size=256, cache=tmp_path)
    assert first.classes.rows_built == 0  # nothing cached yet
    assert totals(first.run_point(9, 512, seed=3)) == totals(plain)
    first.save_tables(tmp_path)
    assert first.classes.cache_file(tmp_path).is_file()

    second = Simulator(model, chunk_size=256, cache=tmp_path)
    built = second.classes.rows_built
    assert built == first.classes.rows_built > 0
    assert totals(second.run_point(9, 512, seed=3)) == totals(plain)
    assert second.classes.rows_built == built  # every row came from the cache


def test_the_cache_key_follows_what_a_row_depends_on(uh_config, tmp_path):
    base = Model(coarse(uh_config)).motion
    faster = Model(coarse(uh_config.model_copy(update={"vehicle": uh_config.vehicle.model_copy(
        update={"speed": 18.0})}))).motion
    fixed = Model(coarse(uh_config, failure_phase=0.5)).motion
    files = {ClassTables(m, 4).cache_file(tmp_path) for m in (base, faster, fixed)}
    assert len(files) == 3
    assert ClassTables(base, 4).cache_file(tmp_path) == ClassTables(base, 4).cache_file(tmp_path)


def test_an_unreadable_cache_file_is_rebuilt_not_trusted(uh_config, tmp_path):
    tables = ClassTables(Model(coarse(uh_config)).motion, 4)
    path = tables.cache_file(tmp_path)
    path.parent.mkdir(parents=True)
    path.write_bytes(b"not an npz")
    assert tables.load(tmp_path) is False and tables.rows_built == 0


def test_a_rerun_compiles_nothing_and_no_cache_writes_nothing(uh_config, tmp_path):
    config = coarse(uh_config).model_dump(mode="json", exclude_none=True)
    del config["sweep"], config["expect"]
    path = tmp_path / "small.yaml"
    path.write_text(yaml.safe_dump(config))
    cache = tmp_path / "cache"
    # The user's setting: the test session's cache size limit (conftest) left out.
    env = {**os.environ, "MCRES_CACHE_DIR": str(cache)}
    env.pop("MCRES_CACHE_MAX_SIZE", None)  # its default limit, far above this folder

    def run(*flags):
        subprocess.run([sys.executable, "-m", "mcres.cli", "run", str(path), "--trials", "256",
                        "--quiet", "--no-report", "--out", str(tmp_path / "out"), *flags],
                       env=env, check=True, capture_output=True, timeout=600)
        return sorted(p.name for p in cache.rglob("*") if p.is_file())

    assert run("--no-cache") == []
    first = run()
    assert any(name.endswith("-cache") for name in first)  # compiled programs
    assert any(name.endswith(".npz") for name in first)  # arrival tables
    # Every program compiled is written to the cache (no minimum compile time), so a rerun
    # that adds no entry compiled nothing.
    assert run() == first
    # Over its size limit, a run deletes what it did not use, here an entry left by an older
    # version, and keeps every entry it used itself, however far over the limit they are.
    stale = cache / "arrivals" / "stale.npz"
    stale.write_bytes(bytes(4096))
    os.utime(stale, (1e9, 1e9))
    env["MCRES_CACHE_MAX_SIZE"] = "1"
    assert run() == first
