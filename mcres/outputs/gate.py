"""``mcres check``: the statistical pass/fail gate for CI (SPEC 7, issue 4).

A config's ``expect:`` list makes claims such as ``success_rate >= 0.99`` at a point (the
headline setting or one sweep value). The gate simulates only the points the claims name and
gives each claim a verdict from a one-sided confidence bound at the claim's confidence ``c``:

- for ``>= v``: PASS iff the lower bound is ``>= v``, FAIL iff the upper bound is ``< v``;
- for ``<= v``: PASS iff the upper bound is ``<= v``, FAIL iff the lower bound is ``> v``;
- INCONCLUSIVE otherwise (more trials would decide it).

Each bound alone holds with probability ``c``, so a claim that is false passes with
probability at most ``1 - c`` (and a true one fails with at most ``1 - c``). Proportions use
Clopper-Pearson bounds and quantiles the order-statistic (binomial) bound over the histogram,
widened to the bin edges; both hold exactly. Means use a normal (CLT) bound from the sums of
squares, which holds only approximately, and gives zero width where every trial had the same
value (coverage 1 in every trial): for rare events, claim a proportion instead.

Sequential mode (``until_decided``) looks at the totals after a fixed doubling schedule of trial
counts and stops at the first look where every claim is decided; each of the ``K`` looks uses
``alpha / K`` (Bonferroni), so the error over all looks stays within ``alpha = 1 - c``. Trials
are keyed by index, so the totals at ``2n`` trials are those of a single run of ``2n``.

The verdict arithmetic (``*_bounds``, :func:`verdict`, :func:`schedule`) is pure functions of
counts, so it can be tested on synthetic data without the engine.
"""

from __future__ import annotations

import math
import time
import xml.etree.ElementTree as ET
from dataclasses import asdict, dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Callable

import numpy as np

from .. import __version__
from ..config import Config, ConfigError
from ..config.metrics import METRICS, expectation_problems, parse_metric, point_index
from ..geometry.levels import quality_unit
from ..sim.accumulator import HIST_BINS, TIME_BIN_MS, Accumulator
from ..sim.design import plan_design
from ..sim.guarantee import guarantee
from ..sim.mission import run_mission
from ..sim.model import Model
from ..sim.radio_mc import run_comms
from ..sim.simulator import Simulator
from ..sim.stats import mean_bounds, proportion_bounds, quantile_bounds
from ..util.files import atomic_write

PASS, FAIL, INCONCLUSIVE = "PASS", "FAIL", "INCONCLUSIVE"


#: The ``point`` of a verdict judged over every failure set (SPEC 10), not at a sweep point.
EVERY_SET = {"model": "every_set"}


#: ``mcres check`` exit codes: all pass, any fails, none fails but some are undecided.
EXIT_CODES = {PASS: 0, FAIL: 1, INCONCLUSIVE: 3}


def verdict(op: str, value, low, high):
    """PASS, FAIL or INCONCLUSIVE for ``quantity op value`` given its bounds (elementwise)."""
    if op == ">=":
        passed, failed = np.asarray(low) >= value, np.asarray(high) < value
    elif op == "<=":
        passed, failed = np.asarray(high) <= value, np.asarray(low) > value
    else:
        raise ValueError(f"op must be '>=' or '<=', got {op!r}")
    out = np.where(passed, PASS, np.where(failed, FAIL, INCONCLUSIVE))
    return str(out) if out.ndim == 0 else out


def schedule(first: int, max_trials: int) -> list[int]:
    """The looks of the sequential mode: ``first``, doubling, the last exactly ``max_trials``."""
    looks = [first]
    while looks[-1] < max_trials:
        looks.append(min(2 * looks[-1], max_trials))
    return looks


def look_confidence(confidence: float, looks: int) -> float:
    """The confidence each of ``looks`` looks uses so that the error over all stays ``1 - c``."""
    return 1.0 - (1.0 - confidence) / looks


@dataclass(frozen=True)
class Bounds:
    estimate: float
    low: float
    high: float


def _proportion(count: int, n: int, confidence: float) -> Bounds:
    low, high = proportion_bounds(count, n, confidence)
    return Bounds(count / n, float(low), float(high))


def _mean(total: float, total_sq: float, n: int, confidence: float, highest: float) -> Bounds:
    return Bounds(total / n, *mean_bounds(total, total_sq, n, confidence, 0.0, highest))


def _qoc_mean(acc, tables, level, confidence):
    scale = tables.total_weight * quality_unit(tables.levels)
    return _mean(acc.quality_weight / scale, acc.qoc_sq, acc.trials, confidence, 1.0)


def _coverage_mean(acc, tables, level, confidence):
    return _mean(acc.covered_weight / tables.total_weight, acc.coverage_sq, acc.trials,
                 confidence, 1.0)


def _qoc_loss_p95(acc, tables, level, confidence):
    # QoC bin b holds [b/B, (b+1)/B) (bin B: exactly 1), so QoC loss bin j = B - b holds
    # ((j-1)/B, j/B] (bin 0: exactly 0).
    loss_hist = acc.qoc_hist[::-1]
    j = np.arange(HIST_BINS + 1)
    return Bounds(*quantile_bounds(loss_hist, 0.95, confidence,
                                   np.maximum(j - 1, 0) / HIST_BINS, j / HIST_BINS))


def _recovery_time_mean(acc, tables, level, confidence):
    ms, sq = acc.time_ms, acc.time_sq
    return _mean(ms / 1000, sq / 1e6, acc.trials, confidence, math.inf)


def _recovery_time_p95(acc, tables, level, confidence):
    # Bin j holds [j, j + 1) * 10 ms; one more, empty, bin stands for "beyond the largest",
    # so a high bound no rank reaches is unbounded rather than the largest time seen.
    hist = np.append(acc.time_hist, 0)
    j = np.arange(len(hist), dtype=float)
    upper = (j + 1) * TIME_BIN_MS / 1000
    upper[-1] = math.inf
    return Bounds(*quantile_bounds(hist, 0.95, confidence, j * TIME_BIN_MS / 1000, upper))


#: Each metric's bounds, ``(acc, tables, level, confidence) -> Bounds``, by the names of
#: :data:`mcres.config.metrics.METRICS` (a new metric is one entry there and one here).
BOUNDS: dict[str, Callable] = {
    "success_rate": lambda acc, tables, level, c: _proportion(acc.success, acc.trials, c),
    "qoc_mean": _qoc_mean,
    "qoc_loss_p95": _qoc_loss_p95,
    "coverage_mean": _coverage_mean,
    "level_mean": lambda acc, tables, level, c: _mean(
        float(acc.level_count[level - 1]), float(acc.level_sq[level - 1]), acc.trials, c,
        float(tables.n)),
    "top_level_share": lambda acc, tables, level, c: _proportion(
        int(acc.top_level[level - 1:].sum()), acc.trials, c),
    "recovery_time_mean": _recovery_time_mean,
    "recovery_time_p95": _recovery_time_p95,
}


def _loss_time_p05(totals, tables, level, confidence):
    # Loss-time bin j holds [j, j + 1) seconds; the last bin is the censored end.
    j = np.arange(len(totals.loss_hist), dtype=float)
    return Bounds(*quantile_bounds(totals.loss_hist, 0.05, confidence, j,
                                   np.minimum(j + 1, totals.duration)))


#: The bounds of the metrics judged over sorties (SPEC 8), ``(totals, tables, seconds, c)``
#: with :class:`mcres.sim.mission.MissionTotals`.
MISSION_BOUNDS: dict[str, Callable] = {
    "survival_at": lambda totals, tables, seconds, c: _proportion(
        int(totals.surviving_at[totals.at.index(seconds)]), totals.trials, c),
    "mission_coverage_mean": lambda totals, tables, seconds, c: _mean(
        totals.coverage_s, totals.coverage_sq, totals.trials, c, 1.0),
    "loss_time_p05": _loss_time_p05,
}


def _share_bounds(totals: dict, name: str, confidence: float) -> Bounds:
    """Bounds on the mean per-trial share of failures undetected (movers unreached).

    A trial's share is at most 1 when it has one and 0 otherwise, so its mean is at most the
    share of trials that have one: the Clopper-Pearson upper bound of that proportion holds
    where the normal bound would not (all zeros have no variance). The lower bound is the
    normal one over the shares.
    """
    n = totals["trials"]
    mean = totals[f"{name}_share"] / n
    low, _ = mean_bounds(totals[f"{name}_share"], totals[f"{name}_share_sq"], n, confidence,
                         0.0, 1.0)
    _, high = proportion_bounds(totals[f"trials_{name}"], n, confidence)
    return Bounds(mean, float(low), float(max(high, mean)))


#: The bounds of the metrics judged over radio links (SPEC 9), ``(totals, c)`` with the
#: headline's totals of :func:`mcres.sim.radio_mc.run_comms`.
COMMS_BOUNDS: dict[str, Callable] = {
    name: (lambda totals, c, name=name: _share_bounds(totals, name, c))
    for name in ("undetected", "unreached")
}


COMMS_METRICS = {"undetected_rate": "undetected", "unreached_rate": "unreached",
                 "radio_recovery_time_mean": "recovery_time_mean",
                 "radio_recovery_time_p95": "recovery_time_p95"}

# The radio's recovery times are folded as the plain accumulator folds them (same fields),
# so the plain bounds apply to them as they are.
for _name, _bounds in (("recovery_time_mean", _recovery_time_mean),
                       ("recovery_time_p95", _recovery_time_p95)):
    COMMS_BOUNDS[_name] = (lambda totals, c, f=_bounds: f(SimpleNamespace(**totals), None,
                                                         None, c))


@dataclass(frozen=True)
class Verdict:
    """One expectation's outcome at the look the gate stopped at."""

    metric: str
    op: str
    value: float
    confidence: float  # the expectation's
    at: float | dict | None  # a mapping of the swept parameters for a design sweep's point
    point: dict  # the failure setting it was judged at
    trials: int
    look_confidence: float  # the confidence of each bound at that look (Bonferroni-adjusted)
    estimate: float
    low: float
    high: float
    verdict: str

    @property
    def name(self) -> str:
        return f"{self.metric} {self.op} {self.value:g}"


@dataclass
class CheckResult:
    config: Config
    verdicts: list[Verdict]
    seed: int
    trials: int  # per point, at the look the gate stopped at
    looks: list[int]  # the fixed schedule (one entry without the sequential mode)
    sequential: bool
    wall_s: float

    @property
    def outcome(self) -> str:
        found = {v.verdict for v in self.verdicts}
        return FAIL if FAIL in found else INCONCLUSIVE if INCONCLUSIVE in found else PASS

    @property
    def exit_code(self) -> int:
        return EXIT_CODES[self.outcome]

    def document(self) -> dict:
        """The machine-readable verdicts of ``mcres check --json``."""
        return {
            "mcres": __version__,
            "config": self.config.name,
            "seed": self.seed,
            "trials": self.trials,
            "sequential": {"looks": self.looks, "max_trials": self.looks[-1]}
            if self.sequential else None,
            "outcome": self.outcome,
            "exit_code": self.exit_code,
            "wall_s": round(self.wall_s, 3),
            "verdicts": [asdict(v) for v in self.verdicts],
        }


def check(config: Config, trials: int | None = None, seed: int | None = None,
          until_decided: bool = False, max_trials: int | None = None,
          cache: Path | None = None) -> CheckResult:
    """Judge ``config.expect``: ``trials`` per point (default ``run.trials``), or in the
    sequential mode looks from ``trials`` doubling up to ``max_trials``. ``cache``: the
    folder ``mcres run`` takes arrival and sortie class tables from and leaves them in
    (:mod:`mcres.util.cache`; None: built in memory only), so a gate on a timed config
    builds them once, not on every check."""
    _refuse_bad_check(config, until_decided, max_trials)
    config = config.with_run(trials=trials, seed=seed)
    first, seed = config.run.trials, config.run.seed
    if until_decided and max_trials < first:
        raise ConfigError("--max-trials", f"must be at least the first look's {first} trials, "
                                          f"got {max_trials}")
    looks = schedule(first, max_trials) if until_decided else [first]

    start = time.perf_counter()
    metrics = [parse_metric(e.metric, config.packing.levels) for e in config.expect]
    exact = [METRICS[m].exact for m, _ in metrics]
    verdicts_exact = _exact_verdicts(config, [(e, m) for e, m, x in
                                              zip(config.expect, metrics, exact) if x])
    sampled = [(e, m) for e, m, x in zip(config.expect, metrics, exact) if not x]
    if not sampled:
        return CheckResult(config, verdicts_exact, seed, 0, looks[:1], until_decided,
                           time.perf_counter() - start)
    expect, metrics = [e for e, _ in sampled], [m for _, m in sampled]
    chunk = min(config.run.chunk_size, first)
    where = _point_simulators(config, chunk, cache)
    index = [point_index(config, e.at) for e in expect]
    # One accumulator per failure setting of a model: the headline repeated as a sweep value
    # runs once.
    runs, keys = {}, []
    for i in index:
        simulator, local = where(i)
        tables = simulator.model.tables
        keys.append((id(simulator), simulator.points[local]))
        runs.setdefault(keys[-1], (simulator, local, Accumulator(tables.levels, tables.n)))

    at = tuple(sorted({arg for metric, arg in metrics if metric == "survival_at"}))
    for n in looks:
        for simulator, local, acc in runs.values():
            simulator.run_point(local, n, seed, acc=acc)  # continues acc from acc.trials
        # Sorties are keyed by index too: n of them from scratch are the first n of any run.
        headline = where(0)[0].model
        # Once per point however many sortie metrics name it.
        totals = {i: _sorties(config, where, i, n, seed, at, cache)
                  for i in sorted({i for i, (metric, _) in zip(index, metrics)
                                   if metric in MISSION_BOUNDS})}
        radio_timed = any(metric.startswith("radio_recovery") for metric, _ in metrics)
        radio = (run_comms(headline, n, seed, times=radio_timed)
                 if any(metric in COMMS_METRICS for metric, _ in metrics) else None)
        verdicts = []
        for e, (metric, level), key, i in zip(expect, metrics, keys, index):
            simulator, local, acc = runs[key]
            c = look_confidence(e.confidence, len(looks))
            if metric in MISSION_BOUNDS:
                b = MISSION_BOUNDS[metric](totals[i], simulator.model.tables, level, c)
            elif metric in COMMS_METRICS:
                b = COMMS_BOUNDS[COMMS_METRICS[metric]](radio, c)
            else:
                b = BOUNDS[metric](acc, simulator.model.tables, level, c)
            verdicts.append(Verdict(e.metric, e.op, e.value, e.confidence, e.at,
                                    simulator.points[local].model_dump(), n, c, b.estimate,
                                    b.low, b.high, verdict(e.op, e.value, b.low, b.high)))
        if all(v.verdict != INCONCLUSIVE for v in verdicts):
            break
    if cache is not None:  # the arrival rows the looks built, for the next check (or run)
        for simulator in {id(s): s for s, _, _ in runs.values()}.values():
            simulator.save_tables(cache)
    exact_in, sampled_in = iter(verdicts_exact), iter(verdicts)  # the config's order
    ordered = [next(exact_in) if x else next(sampled_in) for x in exact]
    return CheckResult(config, ordered, seed, n, looks, until_decided,
                       time.perf_counter() - start)


def _sorties(config: Config, where: Callable, i: int, trials: int, seed: int, at: tuple,
             cache: Path | None):
    """The sorties of point ``i`` (0: the headline), on its own config in a design sweep
    (a sweep over ``mission.mtbf_s``, say), with the survival counts at the times ``at``."""
    point = config.design_points()[i][1] if i and config.design else None
    return run_mission(where(i)[0].model, trials, seed, at=at, cache=cache, config=point)


def _refuse_bad_check(config: Config, until_decided: bool, max_trials: int | None) -> None:
    """A check with nothing to judge, a bad expectation or a bad pair of flags: exit 2."""
    if not config.expect:
        raise ConfigError("expect", "the config has no expectations to check; add an expect: "
                                    "list (metric, op, value, confidence, at)")
    problems = expectation_problems(config)
    if problems:
        k, key, problem = problems[0]
        raise ConfigError(f"expect.{k}.{key}", problem)
    if until_decided and max_trials is None:
        raise ConfigError("--max-trials", "is required with --until-decided")
    if max_trials is not None and not until_decided:
        raise ConfigError("--max-trials", "only applies with --until-decided")


def _exact_verdicts(config: Config, claims: list) -> list[Verdict]:
    """SPEC 10's claims, judged over every failure set (``mcres guarantee``): no sampling
    error, so each bound is the exact value (confidence 1).

    ``exact_success_rate@k`` is the enumerated fraction (INCONCLUSIVE, bounds [0, 1], where
    ``C(n, k)`` is over the default budget). ``min_defeating_set`` lies between the size that
    enumeration proved safe plus one and the size of the set the search found.
    """
    if not claims:
        return []  # most configs: no model to build for it
    model = Model(config)
    ks = [level for (_, (metric, level)) in claims if metric == "exact_success_rate"]
    floors = [math.ceil(e.value) - 1 for (e, (metric, _)) in claims
              if metric == "min_defeating_set"]
    search = any(metric == "min_defeating_set" for _, (metric, _) in claims)
    doc = guarantee(model, max_k=max(ks + floors + [1]), find=search)
    sizes = {e["k"]: e for e in doc["exact"]}
    out = []
    for e, (metric, k) in claims:
        if metric == "exact_success_rate":
            size = sizes.get(k)
            fraction = size["success_fraction"] if size else None
            b = Bounds(fraction, fraction, fraction) if size else Bounds(math.nan, 0.0, 1.0)
            checked = size["sets"] if size else 0
        else:
            found = doc["min_defeating_set"]
            high = found["size"] if found else model.packing.n_leaves + 1
            b = Bounds(float(high), float(doc["lower_bound"]["k"] + 1), float(high))
            checked = doc["sets_checked"]
        out.append(Verdict(e.metric, e.op, e.value, e.confidence, None, EVERY_SET,
                           checked, 1.0, b.estimate, b.low, b.high,
                           verdict(e.op, e.value, b.low, b.high)))
    return out


def _point_simulators(config: Config, chunk: int, cache: Path | None = None
                      ) -> Callable[[int], tuple[Simulator, int]]:
    """Point index -> (the simulator that runs it, its index among that simulator's points).
    A design sweep's points (issue 18) run on the simulators of their own models, built only
    for the points the claims name."""
    if not config.design:
        simulator = Simulator(Model(config), chunk_size=chunk, cache=cache)
        return lambda i: (simulator, i)
    plan, simulators = plan_design(config), {}

    def where(i: int) -> tuple[Simulator, int]:
        point = plan.points[i]
        if point.group not in simulators:
            model, settings = plan.groups[point.group]
            simulators[point.group] = Simulator(model, chunk_size=chunk, points=settings,
                                                cache=cache)
        return simulators[point.group], point.index
    return where


def _where(config: Config, v: Verdict) -> str:
    if v.point == EVERY_SET:
        return "every set"
    if v.at is None:
        return "headline"
    if isinstance(v.at, dict):
        return ",".join(f"{k}={x:g}" if isinstance(x, float) else f"{k}={x}"
                        for k, x in v.at.items())
    if config.design:
        return f"{config.sweep_axes[0].param}={v.at:g}"
    return f"{config.sweep.param.split('.', 1)[1]}={v.at:g}"


def format_table(result: CheckResult) -> str:
    """The terminal table: one row per expectation, then a summary line."""
    header = ("expectation", "at", "estimate", "bounds", "conf", "verdict")
    rows = [(v.name, _where(result.config, v), f"{v.estimate:.4f}",
             f"[{v.low:.4f}, {v.high:.4f}]", f"{v.look_confidence:.4g}", v.verdict)
            for v in result.verdicts]
    widths = [max(len(r[k]) for r in [header, *rows]) for k in range(len(header))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip()
             for row in [header, *rows]]
    counts = {s: sum(v.verdict == s for v in result.verdicts) for s in EXIT_CODES}
    how = (f"decided after {result.trials:,} of at most {result.looks[-1]:,} trials per point "
           f"(looks {', '.join(f'{n:,}' for n in result.looks)})"
           if result.sequential else f"{result.trials:,} trials per point")
    lines.append(f"\n{counts[PASS]} pass, {counts[FAIL]} fail, {counts[INCONCLUSIVE]} "
                 f"inconclusive; {how}, seed {result.seed}; {result.wall_s:.1f} s -> "
                 f"{result.outcome} (exit {result.exit_code})")
    return "\n".join(lines)


def junit_tree(result: CheckResult) -> ET.ElementTree:
    """JUnit XML: one testcase per expectation, ``failure`` for FAIL, ``skipped`` for
    INCONCLUSIVE."""
    counts = {s: sum(v.verdict == s for v in result.verdicts) for s in EXIT_CODES}
    suites = ET.Element("testsuites")
    suite = ET.SubElement(suites, "testsuite", {
        "name": f"mcres check {result.config.name}", "tests": str(len(result.verdicts)),
        "failures": str(counts[FAIL]), "skipped": str(counts[INCONCLUSIVE]), "errors": "0",
        "time": f"{result.wall_s:.3f}"})
    props = ET.SubElement(suite, "properties")
    for name, value in [("mcres", __version__), ("seed", result.seed), ("trials", result.trials),
                        ("looks", ",".join(map(str, result.looks)))]:
        ET.SubElement(props, "property", {"name": name, "value": str(value)})
    for v in result.verdicts:
        case = ET.SubElement(suite, "testcase", {
            "classname": f"mcres.check.{result.config.name}",
            "name": f"{v.name} at {_where(result.config, v)}", "time": "0"})
        detail = (f"estimate {v.estimate:.6g}, one-sided bounds at {v.look_confidence:.4g}: "
                  f"[{v.low:.6g}, {v.high:.6g}], {v.trials} trials")
        if v.verdict == FAIL:
            ET.SubElement(case, "failure", {"message": f"{v.name} is false: {detail}",
                                            "type": "FAIL"})
        elif v.verdict == INCONCLUSIVE:
            ET.SubElement(case, "skipped", {"message": f"inconclusive: {detail}; "
                                                       "more trials would decide it"})
    return ET.ElementTree(suites)


def check_writable(path: str | Path, field: str = "--junit") -> None:
    """ConfigError now, before any simulating, if ``path`` cannot be written later."""
    path = Path(path)
    if path.is_dir():
        raise ConfigError(field, f"{path} is a directory")
    if not path.parent.is_dir():
        raise ConfigError(field, f"folder {path.parent} does not exist")


def write_junit(result: CheckResult, path: str | Path) -> Path:
    """Write :func:`junit_tree` to ``path`` atomically."""
    return atomic_write(path, lambda tmp: junit_tree(result).write(
        tmp, encoding="utf-8", xml_declaration=True))
