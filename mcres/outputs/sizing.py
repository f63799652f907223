"""``mcres size`` (issue 18): which values of a design parameter meet a target, and the
smallest fleet among them, judged with the gate's one-sided bounds.

Every value of ``--over`` becomes a point of a design sweep with the claim ``--target`` at it
(:func:`mcres.outputs.gate.check`): PASS means the whole one-sided interval at the stated
confidence meets the target. Each value is judged at that confidence on its own (no
correction for the number of values), as ``mcres check`` judges each claim. A value whose
config cannot be planned (a turn radius above the loiter radius, a blind hole, more failures
than UAVs) is listed as not feasible, with the reason.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from ..config import Config, ConfigError, Expectation, KOfN, Sweep
from ..config.metrics import parse_metric
from ..geometry.packing import build_packing
from .gate import EXIT_CODES, FAIL, INCONCLUSIVE, PASS, CheckResult, check


@dataclass(frozen=True)
class SizeRow:
    """One value tried: its fleet size and verdict, or why it cannot be planned."""

    value: float
    uavs: int | None
    verdict: str | None = None
    estimate: float | None = None
    low: float | None = None
    high: float | None = None
    problem: str | None = None


@dataclass(frozen=True)
class SizeResult:
    param: str
    target: tuple[str, str, float]
    confidence: float
    at: dict
    rows: list[SizeRow]
    trials: int
    check: CheckResult | None

    @property
    def meeting(self) -> list[SizeRow]:
        return [r for r in self.rows if r.verdict == PASS]

    @property
    def best(self) -> SizeRow | None:
        """The passing value with the fewest UAVs (ties: the first value tried)."""
        return min(self.meeting, key=lambda r: r.uavs, default=None)

    @property
    def exit_code(self) -> int:
        if self.best is not None:
            return EXIT_CODES[PASS]
        found = {r.verdict for r in self.rows}
        return EXIT_CODES[INCONCLUSIVE if INCONCLUSIVE in found else FAIL]

    def document(self) -> dict:
        metric, op, value = self.target
        best = self.best
        return {"param": self.param, "target": {"metric": metric, "op": op, "value": value},
                "confidence": self.confidence, "at": self.at, "trials": self.trials,
                "rows": [asdict(r) for r in self.rows],
                "smallest_fleet": None if best is None else {"uavs": best.uavs,
                                                             "value": best.value},
                "exit_code": self.exit_code}


def _plan_value(base: Config, param: str, value: float) -> int:
    """The fleet size at one value; ConfigError if that config cannot be planned."""
    point = base.with_values({param: value}, field="--over")
    n = build_packing(point).n_leaves
    if isinstance(point.failures, KOfN) and point.failures.k > n:
        raise ConfigError("failures.k", f"k = {point.failures.k} is above the fleet size {n}")
    return n


def size(config: Config, target: tuple[str, str, float], param: str, values: list[float],
         at: dict | None = None, confidence: float = 0.95, trials: int | None = None,
         seed: int | None = None, until_decided: bool = False,
         max_trials: int | None = None) -> SizeResult:
    """Judge ``target`` at every value of ``param`` (with the ``at`` values fixed)."""
    at = dict(at or {})
    base = config.with_values(at, field="--at")
    metric, op, bound = target
    try:
        parse_metric(metric, base.packing.levels)
    except ConfigError as err:
        raise ConfigError("--target", err.problem) from None
    fleets, problems = {}, {}
    for value in values:
        try:
            fleets[value] = _plan_value(base, param, value)
        except ConfigError as err:
            problems[value] = err.problem
    if not fleets:
        raise ConfigError("--over", f"no value can be planned; {param} = {values[0]:g}: "
                                    f"{problems[values[0]]}")
    feasible = list(fleets)
    claims = [Expectation(metric=metric, op=op, value=bound, confidence=confidence, at=v)
              for v in feasible]
    design = base.model_copy(update={"sweep": Sweep(param=param, values=feasible),
                                     "expect": claims})
    result = check(design, trials=trials, seed=seed, until_decided=until_decided,
                   max_trials=max_trials)
    judged = dict(zip(feasible, result.verdicts))
    rows = []
    for value in values:
        v = judged.get(value)
        rows.append(SizeRow(value, fleets.get(value), problem=problems.get(value)) if v is None
                    else SizeRow(value, fleets[value], v.verdict, float(v.estimate),
                                 float(v.low), float(v.high)))
    return SizeResult(param, target, confidence, at, rows, result.trials, result)


def format_size(result: SizeResult) -> str:
    """The terminal table, one row per value, then the values that meet the target and the
    smallest fleet among them."""
    metric, op, bound = result.target
    header = (result.param, "UAVs", metric, "bounds", "verdict")
    rows = []
    for r in result.rows:
        if r.verdict is None:
            rows.append((f"{r.value:g}", "-", "-", "-", f"not feasible: {r.problem}"))
        else:
            rows.append((f"{r.value:g}", str(r.uavs), f"{r.estimate:.4f}",
                         f"[{r.low:.4f}, {r.high:.4f}]", r.verdict))
    widths = [max(len(row[k]) for row in [header, *rows]) for k in range(len(header))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip() for row in [header, *rows]]
    at = ", ".join(f"{k} = {v:g}" for k, v in result.at.items())
    claim = (f"{metric} {op} {bound:g} at {100 * result.confidence:g} % confidence (one-sided, "
             f"each value on its own), {result.trials:,} trials per value" + (f", {at}" if at else ""))
    best = result.best
    if best is None:
        lines.append(f"\nno value meets {claim}")
    else:
        meeting = ", ".join(f"{r.value:g}" for r in result.meeting)
        lines.append(f"\nmeet {claim}: {result.param} = {meeting}")
        lines.append(f"smallest fleet that meets it: {best.uavs} UAVs at {result.param} = "
                     f"{best.value:g}")
    return "\n".join(lines)
