"""The test session compiles with XLA:CPU's classic emitters (``conftest.SUITE_XLA_FLAG``),
which compile in about 40 % less time; the product runs XLA's default emitters. The results
must not depend on which: in a process with the default setting, the chunk program and a
timed sortie give the same integer totals, and float sums that differ only in their order
of summation."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import CONFIGS, SUITE_XLA_FLAG, TIMED, coarse

HERE = Path(__file__).resolve().parent


def _fields(totals) -> dict:
    """Every result field of a totals object as plain lists (not its timings)."""
    return {k: np.asarray(v).tolist() for k, v in sorted(vars(totals).items())
            if k not in ("wall_s", "timings") and v is not None}


def results() -> dict:
    """The campus chunk program's totals (two sweep points, with transit times) and those of
    64 timed sorties."""
    from mcres.config import load_config, parse_config
    from mcres.sim.mission import run_mission
    from mcres.sim.model import Model
    from mcres.sim.simulate import simulate

    campus = coarse(load_config(CONFIGS / "campus.yaml"))
    campus = campus.model_copy(update={"sweep": campus.sweep.model_copy(
        update={"values": [0.1, 0.3]})})
    run = simulate(Model(campus), trials=1024, seed=5)
    sorties = run_mission(Model(parse_config(TIMED)), trials=64, seed=2)
    return {**{f"point{i}": _fields(p.acc) for i, p in enumerate(run.points)},
            "sorties": _fields(sorties)}


def test_the_default_emitters_give_the_suites_results():
    if SUITE_XLA_FLAG not in os.environ.get("XLA_FLAGS", ""):
        pytest.skip("this JAX does not know the flag: the session runs XLA's defaults")
    default = os.environ.get("XLA_FLAGS", "").replace(SUITE_XLA_FLAG, "").strip()
    env = {**os.environ, "XLA_FLAGS": default, "PYTHONPATH": str(HERE),
           "JAX_ENABLE_COMPILATION_CACHE": "false"}  # compiled here, not read back
    out = subprocess.run([sys.executable, "-c", "import json, test_xla_setting as t; "
                          "print(json.dumps(t.results()))"], env=env, capture_output=True,
                         text=True, timeout=600, check=True)
    theirs, ours = json.loads(out.stdout.splitlines()[-1]), results()
    assert theirs.keys() == ours.keys()
    for part in ours:
        assert theirs[part].keys() == ours[part].keys()
        for name, value in ours[part].items():
            value, other = np.asarray(value), np.asarray(theirs[part][name])
            if value.dtype.kind == "f":
                # Seen: the sorties' recovery-time sum, 1e-9 apart relative (another order)
                np.testing.assert_allclose(other, value, rtol=1e-6, err_msg=f"{part}.{name}")
            else:
                np.testing.assert_array_equal(other, value, err_msg=f"{part}.{name}")
