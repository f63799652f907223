"""Issue 15, the main job's arrival tables: faster to build, the same values to the last bit."""

import os
import subprocess
import sys
import textwrap
import threading

import jax
import numpy as np
from conftest import CONFIGS, GRID, coarse

from mcres.sim.model import Model
from mcres.sim.simulator import Simulator
from mcres.transits.classes import ClassTables, decode, encode, likely_classes


def totals(acc):
    return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in vars(acc).items()}


def rows_by_pair(tables: ClassTables) -> dict:
    """Every built row's values, keyed by (class code, start row)."""
    c, row = np.nonzero(tables.index[: tables.count] >= 0)
    codes = np.asarray(tables.codes)[c]
    return {(int(k), int(r)): tables.pool[tables.index[i, r]].tobytes()
            for k, i, r in zip(codes, c, row)}


def test_class_indices_are_those_of_a_loop_over_the_codes(uh_config):
    """The vectorised class numbering: new classes in the order the codes first name them,
    as the per-code loop it replaces numbered them."""
    tables = ClassTables(Model(coarse(uh_config)).motion, 4, view=(4, 64))  # index must grow
    rng = np.random.default_rng(5)
    lookup, order = {}, []
    for _ in range(3):  # classes met across calls keep their numbers
        level = rng.integers(2, 5, 400)
        cx = 2 * rng.integers(0, 3, 400) + 1
        cy = 2 * rng.integers(0, 3, 400) + 1
        codes = encode(level, rng.integers(0, 4, 400), cx, cy).astype(np.int64)
        got = tables._classes(codes)
        want = []
        for code in codes.tolist():
            key = code & ~3
            if key not in lookup:
                lookup[key] = len(order)
                order.append(key)
            want.append(lookup[key])
        assert got.tolist() == want
    assert tables.codes == order and len(tables.index) >= len(order) > 4
    level, q, cx, cy = decode(np.asarray(order))
    assert (q == 0).all() and (cx % 2 == 1).all() and (cy % 2 == 1).all()


def test_prefetched_rows_are_the_filled_rows_and_totals_do_not_change(uh_config):
    """Rows built ahead (in a thread, while the program compiles) have the values the chunks'
    own fill gives them, and a run with them has the same totals as one without."""
    model = Model(coarse(uh_config))
    plain = Simulator(model, chunk_size=256)
    assert plain.classes.rows_built == 0 and plain.classes._prefetch is None  # a small run
    want = plain.run_point(9, 512, seed=3)  # k = 50: many movers

    ahead = Simulator(model, chunk_size=256)
    ahead.classes.prefetch()
    ahead.classes._prefetch[0].join()  # let it finish: every likely row is built
    ahead.classes.take_prefetched()
    likely = likely_classes(4, ahead.classes.view[1] // 2, GRID)
    assert ahead.classes.rows_built == len(likely) * GRID > 0
    assert totals(ahead.run_point(9, 512, seed=3)) == totals(want)

    built, filled = rows_by_pair(ahead.classes), rows_by_pair(plain.classes)
    shared = built.keys() & filled.keys()
    assert len(shared) > 0.5 * len(filled)  # most rows the run needed were guessed
    assert all(built[pair] == filled[pair] for pair in shared)


def test_a_fill_builds_likely_rows_in_its_padding(uh_config):
    """The padding of a fill's last batch holds unbuilt rows of the classes it needed most."""
    tables = ClassTables(Model(coarse(uh_config)).motion, 4)
    codes = encode(np.array([2, 2, 3]), np.array([0, 1, 0]), np.array([1, 1, 3]),
                   np.array([1, 1, 5]))
    row_base = np.arange(20)
    needed = {(int(code) & ~3, int(r)) for code in codes
              for r in tables.row_of(np.full(20, code), row_base)}
    assert len(needed) == 58  # quarter turns 0 and 1 of the first class share two rows
    assert tables.fill(np.tile(codes, (20, 1)), row_base) == len(needed)
    # The padding up to a full batch per device: every other row of both classes, no more.
    assert tables.rows_built == min(256 * len(jax.local_devices()), 2 * GRID)
    c, row = np.nonzero(tables.index[: tables.count] >= 0)
    pairs = set(zip(np.asarray(tables.codes)[c].tolist(), row.tolist()))
    assert len(pairs) == tables.rows_built and needed <= pairs  # each row once
    assert {code for code, _ in pairs} == {int(code) & ~3 for code in codes}


class StopAfter:
    """An event that reads as set from its ``calls``-th check on."""

    def __init__(self, calls):
        self.calls = calls

    def is_set(self):
        self.calls -= 1
        return self.calls < 0


def test_a_stopped_prefetch_keeps_only_the_rows_it_finished(uh_config):
    tables = ClassTables(Model(coarse(uh_config)).motion, 4)
    codes = likely_classes(4, tables.view[1] // 2, GRID)
    c = np.repeat(tables._classes(codes), GRID)
    row = np.tile(np.arange(GRID), len(codes))
    T = tables._compute(c, row, stop=StopAfter(2))  # two batches, then stopped
    done = np.flatnonzero(~np.isnan(T).any(axis=1))
    assert 0 < len(done) < len(c) and np.isnan(T[len(done):]).all()
    assert (T[: len(done)] > 0).all()

    thread = threading.Thread(target=lambda: None)
    thread.start()
    tables._prefetch = (thread, threading.Event(), [(c, row, T)])
    tables.take_prefetched()
    assert tables._prefetch is None and tables.rows_built == len(done)
    assert np.array_equal(tables.pool[: len(done), :GRID], T[done])
    assert (tables.index[c[done], row[done]] >= 0).all()
    assert (tables.index[c[len(done):], row[len(done):]] < 0).all()


SPREAD = textwrap.dedent("""
    import sys
    import numpy as np, jax
    from mcres.config import load_config
    from mcres.sim.model import Model
    from mcres.transits import motion as M
    config = load_config(sys.argv[1])
    t = config.transitions.model_copy(update={"phase_grid": 72})
    motion = Model(config.model_copy(update={"transitions": t})).motion
    assert len(jax.local_devices()) == 2
    rng = np.random.default_rng(0)
    n = 700  # a batch per device, and a last one padded
    phi = rng.uniform(0, 2 * np.pi, n)
    start = M.break_off(motion, phi)
    centres = (2 * rng.integers(0, 4, (n, 2)) + 1) * motion.leaf_side / 2
    levels = rng.integers(2, 5, n)
    both = M.arrivals(motion, start, centres, levels, turns=4)
    # The programs as they ran on one device before, one batch of 256 at a time.
    one = [], [], []
    for lo in range(0, n, 256):
        args = M._batch(lo, min(n, lo + 256), 256, start, centres,
                        np.asarray(motion.radius)[levels - 1],
                        np.asarray(motion.altitude)[levels - 1])
        fixed = (np.float32(motion.turn_radius), np.float32(motion.climb))
        D = M._lengths(*args, *fixed, samples=144)
        got = M._arrivals(*args, D, *fixed, np.float32(motion.speed), n_phase=72, turns=4)
        for acc, x in zip(one, got):
            acc.append(np.asarray(x)[: min(n, lo + 256) - lo])
    for a, b in zip(both, one):
        b = np.concatenate(b)
        assert a.shape == b.shape == (n, 72), (a.shape, b.shape)
        assert np.array_equal(a.view(np.uint32), b.view(np.uint32))
    times = M.arrivals(motion, start, centres, levels, turns=4, times_only=True)
    assert np.array_equal(times[0], both[0]) and times[1].shape == (0, 72)
    print("same")
""")


def test_arrivals_on_two_devices_are_those_of_one_bit_for_bit():
    """Batches spread over a device per core run the same programs as one device did."""
    env = {**os.environ, "JAX_NUM_CPU_DEVICES": "2", "JAX_PLATFORMS": "cpu"}
    out = subprocess.run([sys.executable, "-c", SPREAD, str(CONFIGS / "uh.yaml")], env=env,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip() == "same"
