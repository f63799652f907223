"""The house rules of the package's layout: no import cycles, no god files, no long functions,
and the import-free start-up of the command line."""

import ast
import math
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "mcres"
MAX_FILE_LINES = 500
MAX_FUNCTION_LINES = 80


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def imported(name: str, path: Path, known: set[str]) -> set[str]:
    """The mcres modules that ``name`` imports, at any depth of its code (function-level
    imports count: they are edges too), except under ``if TYPE_CHECKING:``."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()

    def visit(node):
        if isinstance(node, ast.If) and is_type_checking(node):
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name in known)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for alias in node.names:  # ``from pkg import module`` imports the module
                if f"{target}.{alias.name}" in known:
                    out.add(f"{target}.{alias.name}")
                elif target in known:
                    out.add(target)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(ast.parse(path.read_text()))
    out.discard(name)
    return out


def import_graph() -> dict[str, set[str]]:
    found = modules()
    return {name: imported(name, path, set(found)) for name, path in found.items()}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle as a list of modules (first = last), or None."""
    state, stack = {}, []

    def visit(node):
        state[node] = "open"
        stack.append(node)
        for other in sorted(graph[node]):
            if state.get(other) == "open":
                return stack[stack.index(other):] + [other]
            if other not in state:
                cycle = visit(other)
                if cycle:
                    return cycle
        state[node] = "done"
        stack.pop()
        return None

    for node in sorted(graph):
        if node not in state:
            cycle = visit(node)
            if cycle:
                return cycle
    return None


def test_the_cycle_finder_finds_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_no_import_cycles_among_mcres_modules():
    graph = import_graph()
    assert len(graph) > 30 and graph["mcres.cli"], "the graph was read"
    assert find_cycle(graph) is None, " -> ".join(find_cycle(graph))


@pytest.mark.parametrize("module, forbidden", [
    ("mcres.config", "mcres.outputs"),  # the metric names live in config.metrics
    ("mcres.engine", "mcres.sim"),  # the engine does not know the driver or the scenario
    ("mcres.sim.simulator", "mcres.sim.scenario"),
    ("mcres.sim.stats", "mcres.engine"),
    ("mcres.outputs.report", "mcres.outputs.runs"),  # the folder's format has one owner
    ("mcres.reference", "mcres.engine"),  # the oracle shares no code with the engine
])
def test_layers_import_only_downwards(module, forbidden):
    graph = import_graph()
    offenders = {(m, i) for m, deps in graph.items() if m == module or m.startswith(module + ".")
                 for i in deps if i == forbidden or i.startswith(forbidden + ".")}
    assert not offenders, offenders


def test_no_file_over_500_lines():
    long = {str(p.relative_to(PACKAGE)): n for p in PACKAGE.rglob("*.py")
            if (n := len(p.read_text().splitlines())) > MAX_FILE_LINES}
    assert not long, long


def test_no_function_over_80_lines():
    long = {}
    for path in PACKAGE.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                lines = node.end_lineno - node.lineno + 1
                if lines > MAX_FUNCTION_LINES:
                    long[f"{path.relative_to(PACKAGE)}:{node.lineno} {node.name}"] = lines
    assert not long, long


def _python(code: str) -> subprocess.CompletedProcess:
    """``code`` run by a fresh interpreter: what it imports is its own."""
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True)


def test_the_command_line_starts_without_jax_scipy_or_matplotlib():
    # --help and config errors must answer before the heavy imports (they take seconds).
    code = ("import sys\n"
            "from mcres.cli import build_parser\n"
            "build_parser()\n"
            "import mcres\n"
            "heavy = [m for m in ('jax', 'scipy', 'matplotlib') if m in sys.modules]\n"
            "print(','.join(heavy))")
    done = _python(code)
    assert done.stdout.strip() == ""


def test_the_report_and_a_plain_summary_need_no_scipy_stats():
    # scipy.stats takes about half a second to import: the report's and a plain summary's
    # intervals come from scipy.special, and the normal quantile is the same number.
    code = ("import sys\n"
            "import mcres.outputs.report, mcres.sim.summary\n"
            "from mcres.sim.stats import mean_bounds, proportion_ci\n"
            "print(repr((mean_bounds(30.0, 100.0, 10, 0.975, 0.0, 9.0), proportion_ci(3, 10))))\n"
            "print('scipy.stats' in sys.modules)")
    done = _python(code)
    bounds, loaded = done.stdout.strip().splitlines()
    assert loaded == "False"
    from scipy import stats

    from mcres.sim.stats import wilson_interval

    half = stats.norm.ppf(0.975) * math.sqrt((100.0 - 10 * 3.0**2) / 9 / 10)
    assert bounds == repr(((3.0 - half, 3.0 + half), wilson_interval(0.3, 10)))


@pytest.mark.parametrize("command", ["run", "scenario", "check", "bench"])
def test_a_config_error_is_reported_before_the_heavy_imports(tmp_path, command):
    bad = tmp_path / "bad.yaml"
    bad.write_text("area: {x: [0, 1], y: [0, 1]}\nvehicle: {min_loiter_radius: 80}\n"
                   "failures: {model: k_of_n, k: 1}\n")
    code = ("import sys\n"
            "from mcres.cli import main\n"
            f"code = main([{command!r}, {str(bad)!r}])\n"
            "heavy = [m for m in ('jax', 'scipy', 'matplotlib') if m in sys.modules]\n"
            "print(code, ','.join(heavy))")
    done = _python(code)
    assert done.stdout.split() == ["2"], done.stdout
    assert "area: a polygon needs at least 3 vertices" in done.stderr


def test_the_public_api_names_resolve():
    import mcres

    for name in mcres.__all__:
        value = getattr(mcres, name)
        assert value.__doc__, f"mcres.{name} has no docstring"
