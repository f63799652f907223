"""Issue 15, time to answer: programs saved on disk run as traced, and a rerun never traces."""

import subprocess
import sys
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from mcres import __version__
from mcres.util.programs import SavedPrograms, saved_programs

CALLS = []


def _program(data, key, *, scale):
    CALLS.append(scale)  # runs only while JAX traces the function
    noise = jax.random.uniform(key, data["x"].shape)
    return {"y": data["x"] * scale + noise, "n": data["n"] + 1}


_traced = partial(jax.jit, static_argnames=("scale",))(_program)  # the plain jitted call


def _args():
    return ({"x": jnp.arange(6, dtype=jnp.float32), "n": jnp.int32(4)}, jax.random.key(3))


def test_a_saved_program_gives_the_traced_results_and_is_not_traced_again(tmp_path):
    CALLS.clear()
    first = SavedPrograms(tmp_path).call(_program, _args(), {"scale": 2.0})
    assert CALLS == [2.0]  # traced once, to export it
    assert len(list((tmp_path / "programs").glob("*.jaxexport"))) == 1
    # A new process's view of the folder: the program comes from the file, untraced.
    second = SavedPrograms(tmp_path).call(_program, _args(), {"scale": 2.0})
    assert CALLS == [2.0]
    expected = _traced(*_args(), scale=2.0)
    for out in (first, second):
        assert jax.tree.structure(out) == jax.tree.structure(expected)
        np.testing.assert_array_equal(out["y"], expected["y"])
        assert int(out["n"]) == 5
    # Another static option, or other shapes: another program, never the saved one.
    SavedPrograms(tmp_path).call(_program, _args(), {"scale": 3.0})
    data, key = _args()
    SavedPrograms(tmp_path).call(_program, ({"x": jnp.ones(7), "n": data["n"]}, key),
                                 {"scale": 2.0})
    assert CALLS == [2.0, 2.0, 3.0, 2.0]  # (the second 2.0: _traced's own trace)
    assert len(list((tmp_path / "programs").glob("*.jaxexport"))) == 3


def test_an_unreadable_program_is_exported_again_and_a_lambda_is_never_saved(tmp_path):
    SavedPrograms(tmp_path).call(_program, _args(), {"scale": 5.0})
    (path,) = (tmp_path / "programs").glob("*.jaxexport")
    path.write_bytes(b"not a program")
    CALLS.clear()
    out = SavedPrograms(tmp_path).call(_program, _args(), {"scale": 5.0})
    assert CALLS == [5.0] and path.read_bytes() != b"not a program"
    np.testing.assert_array_equal(out["y"], _traced(*_args(), scale=5.0)["y"])

    def apply(x, *, f):
        return f(x)

    out = SavedPrograms(tmp_path).call(apply, (jnp.ones(3),), {"f": lambda x: x + 1})
    np.testing.assert_array_equal(out, np.full(3, 2.0))
    assert len(list((tmp_path / "programs").glob("*.jaxexport"))) == 1


def test_every_caller_of_one_cache_folder_shares_its_programs(tmp_path):
    assert saved_programs(None) is None  # no folder: callers trace as before
    shared = saved_programs(tmp_path)
    assert saved_programs(str(tmp_path)) is shared
    assert saved_programs(tmp_path / "other") is not shared
    CALLS.clear()
    shared.call(_program, _args(), {"scale": 7.0})
    (path,) = (tmp_path / "programs").glob("*.jaxexport")
    path.unlink()  # a later caller neither reads the file nor traces again
    out = saved_programs(tmp_path).call(_program, _args(), {"scale": 7.0})
    assert CALLS == [7.0] and not path.exists()
    np.testing.assert_array_equal(out["y"], _traced(*_args(), scale=7.0)["y"])


def test_version_answers_without_jax():
    code = ("import sys; from mcres.cli import entry\n"
            "try:\n    entry(['--version'])\nexcept SystemExit as e:\n"
            "    assert 'jax' not in sys.modules and 'scipy' not in sys.modules; raise\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == f"mcres {__version__}"
