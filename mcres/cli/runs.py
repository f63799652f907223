"""The core commands: run, plan, scenario, report, check and bench (SPEC 7)."""

from __future__ import annotations

import json
import sys
import threading
import time
from concurrent.futures import Future
from pathlib import Path

from ..bench import print_result
from ..config import ConfigError, load_config
from ..config.errors import parse_ids
from .args import (
    _STARTED,
    _cache_flag,
    _devices,
    _enumeration_flag,
    _phase,
    _positive,
    _preload,
    _prepare_jax,
    _seed,
    _start_processes,
    _use_every_core,
    _whole,
)


def cmd_run(args) -> int:
    config = load_config(args.config).with_run(trials=args.trials, seed=args.seed,
                                                chunk_size=args.chunk_size)
    cache = _prepare_jax(args, every_core=args.coordinator is None)
    writer = _start_processes(args)  # before anything starts JAX's backend
    if config.timed:  # the arrival search's programs compiled on the core start-up leaves idle
        from ..geometry.packing import config_leaf_side
        from ..transits.motion import Motion, warm_up

        warm_up(Motion.of(config, config_leaf_side(config)))
    # Imported once the chunk program is compiled: that compile is the cold run's peak
    # memory, and the 90 MB of these modules are not needed before the summary.
    compiled = threading.Event()
    # scipy.stats only for the sorties' order-statistic bounds; a plain summary's intervals
    # need scipy.special alone.
    stats = ("scipy.stats",) if config.mission is not None else ()
    preload = _preload("scipy.special", "pandas", *stats, after=compiled)
    from ..outputs.runs import write_run
    from ..sim.checkpoint import checkpoint_path
    from ..sim.model import Model
    from ..sim.simulate import simulate

    started = time.perf_counter()
    # One packing for the trials and the report's parts (a design sweep packs per point).
    model = None if config.design else Model(config)
    packing_s = time.perf_counter() - started
    prepared = (_report_parts(model or config, preload) if writer and not args.no_report
                else None)
    out = Path(args.out) if args.out else Path("reports") / config.name
    checkpoint = checkpoint_path(out) if args.num_processes is None else None
    try:
        result = simulate(model or config, progress=not args.quiet and writer,
                          checkpoint=checkpoint, resume=args.resume,
                          checkpoint_every=args.checkpoint_every, devices=_devices(args.devices),
                          cache=cache, on_compiled=compiled.set)
    except KeyboardInterrupt:
        print(f"mcres: interrupted; the checkpoint is {checkpoint}: run again with --resume",
              file=sys.stderr)
        return 130
    finally:
        compiled.set()  # a run with no chunk program of its own (or none compiled)
    preload.join()  # its imports finished before the folder is written and the process leaves
    if not writer:
        return 0
    timings = result.provenance["timings_s"]
    timings["packing"] = round(timings["packing"] + packing_s, 3)  # packed before simulate
    result.provenance["timings_s"] = {"startup": round(started - _STARTED, 3), **timings}
    write_run(result, out, report=not args.no_report, prepared=prepared)
    if checkpoint is not None:
        checkpoint.unlink(missing_ok=True)  # the run is complete: nothing to resume
    if not args.quiet:
        _print_table(result)
        if result.mission is not None:
            _print_sorties(result.mission)
        comms = result.comms
        if comms is not None:  # SPEC 9: the headline over radio links, one line per point
            print(f"\nover radio links (paper's bound sqrt(2) r_L = {comms['paper_bound_m']:.1f} m):")
            for p in [comms] + (comms["sweep"]["points"] if comms["sweep"] else []):
                rt = p.get("recovery_time")
                print(f"  range {p['range_m']:g} m: success {p['success_rate']['mean']:.4f}, "
                      f"undetected {p['undetected_rate']:.4f}, unreached "
                      f"{p['unreached_rate']:.4f}, max hops {p['max_hops']}"
                      + (f", recovery {rt['mean']:.2f} s (p95 {rt['p95']:g} s)" if rt else ""))
        _print_totals(result, out)
        print("time: " + ", ".join(f"{name.replace('_', ' ')} {seconds:.1f} s" for name, seconds
                                   in result.provenance["timings_s"].items()))
    return 0


def _print_totals(result, out: Path) -> None:
    """How many trials ran and in how long: the plain run's and, each with its own seconds
    (compiles and tables included), the sorties and the radio runs."""
    timings = result.provenance["timings_s"]
    parts = [f"{result.provenance['trials'] * len(result.points):,} trials in "
             f"{result.provenance['wall_s']:.1f} s"]
    if result.mission is not None:
        # A sweep's headline may be one of its points, run once: counted per point.
        each = " per point" if result.mission.get("sweep") else ""
        parts.append(f"{result.mission['trials']:,} sorties{each} in {timings['sorties']:.1f} s")
    if result.comms is not None:
        parts.append(f"the radio runs in {timings['radio']:.1f} s")
    print(f"\n{', '.join(parts)}; results in {out}/")


def _print_sorties(mission: dict) -> None:
    """The sorties' line, then one per point of a ``mission.*`` sweep (SPEC 8): the table
    above is the t = 0 batch's, which such a sweep leaves the same at every point. The line
    says whether movers flew: sorties over radio links take transits as instantaneous even
    with ``transitions.enabled``."""
    loss = mission["loss_time"]
    print(f"\nsorties: {mission['trials']:,} of {mission['duration_s']:g} s, "
          f"{mission['failures_mean']:.1f} failures each; full coverage kept to the "
          f"end in {1 - loss['lost_fraction']:.4f}; loss time p05 {loss['p05']:g} s; "
          f"coverage {mission['coverage_mean']['mean']:.4f}, QoC "
          f"{mission['qoc_mean']['mean']:.4f} (time averages); transits {mission['transits']}")
    sweep = mission.get("sweep")
    for point in sweep["points"] if sweep else []:
        loss = point["loss_time"]
        where = ", ".join(f"{name} = {value:g}" for name, value in point["values"].items())
        print(f"  {where}: "
              f"{point['failures_mean']:.1f} failures, kept to the end "
              f"{1 - loss['lost_fraction']:.4f}, loss time p05 {loss['p05']:g} s, "
              f"coverage {point['coverage_mean']['mean']:.4f}, "
              f"QoC {point['qoc_mean']['mean']:.4f}")


def _print_table(result) -> None:
    frame = result.frame()
    params = [c for c in frame.columns if c.startswith("params.") and c != "params.model"]
    table = frame[params].rename(columns=lambda c: c.removeprefix("params."))
    for column in (c for c in frame.columns if c.startswith("design.values.")):
        table[column.removeprefix("design.values.")] = frame[column]  # a design sweep's point
    if "design.uavs" in frame:
        table["UAVs"] = frame["design.uavs"]
    table["success"] = frame["success.rate"].map("{:.4f}".format)
    table["95% CI"] = [f"[{lo:.4f}, {hi:.4f}]" for lo, hi in
                       zip(frame["success.ci_low"], frame["success.ci_high"])]
    table["QoC mean"] = frame["qoc.mean"].map("{:.4f}".format)
    table["coverage"] = frame["coverage_mean"].map("{:.4f}".format)
    levels = [c for c in frame.columns if c.startswith("levels_mean.")]
    table["UAVs per level"] = frame[levels].apply(
        lambda r: " ".join(f"{v:.1f}" for v in r), axis=1)
    if "recovery_time.p95" in frame:
        table["recovery s (p50/p95)"] = [f"{a:.1f} / {b:.1f}" for a, b in
                                         zip(frame["recovery_time.p50"], frame["recovery_time.p95"])]
    table.index = ["headline"] + [f"sweep {k}" for k in range(1, len(table))]
    print(table.to_string())


def cmd_plan(args) -> int:
    from ..geometry.packing import build_packing

    config = load_config(args.config)
    packing = build_packing(config)
    if args.json:
        doc = packing.document(config.area.frame)
        # E_k per UAV, in id order, with the totals (issue 18); the leaf records stay as they are.
        doc["effective_coverage"] = packing.effective_coverage(config.vehicle)
        print(json.dumps(doc))
    else:
        counts = ", ".join(f"level {l}: {c}" for l, c in packing.counts().items())
        print(f"{packing.n_leaves} UAVs; leaf side {packing.leaf_side:g} m; "
              f"{packing.roots[0]} x {packing.roots[1]} root squares; cells {counts}")
    return 0


def cmd_scenario(args) -> int:
    config = load_config(args.config)
    _prepare_jax(args)
    from ..sim.model import Model
    from ..sim.radio import any_scenarios as scenarios
    from ..sim.scenario import scenario_document

    model = Model(config)
    if args.sortie is not None:
        return _scenario_sortie(args, model)
    if args.then:
        return _scenario_then(args, model)
    if args.fail_file:
        path = Path(args.fail_file)
        try:
            lines = path.read_text().splitlines()
        except (OSError, UnicodeDecodeError) as err:
            raise ConfigError("--fail-file", f"cannot read {path}: {err}") from None
        sets = [parse_ids(line, f"--fail-file line {k}")
                for k, line in enumerate(lines, 1) if line.strip()]
    else:
        sets = [parse_ids(args.fail or "", "--fail")]
    docs = [scenario_document(model, result)
            for result in scenarios(model, sets, args.phase, flights=True)]
    if args.json:
        print(json.dumps(docs if args.fail_file else docs[0]))
    else:
        for doc in docs:
            moved = ", ".join(f"{m['uav']} {m['kind']} to level {m['to_level']}" for m in doc["moves"])
            timed = f", recovery {doc['recovery_time']:.2f} s" if "recovery_time" in doc else ""
            print(f"failed {doc['failed']}: {'success' if doc['success'] else 'NOT covered'}, "
                  f"QoC {doc['qoc']:.4f}, levels {doc['levels']}{timed}; moves: {moved or 'none'}")
    return 0


def _scenario_then(args, model) -> int:
    """``mcres scenario --fail IDS --then T:IDS ...``: events over time (SPEC 8)."""
    from ..sim.events import events_document, run_events, then_batches

    if args.fail_file:
        raise ConfigError("--then", "takes one scenario: use --fail, not --fail-file")
    first = parse_ids(args.fail or "", "--fail")
    model.failed_mask(first)  # the first batch's ids: in range, each once
    batches = then_batches(first, args.then, model.packing.n_leaves)
    doc = events_document(model, batches, run_events(model, batches, args.phase, flights=True))
    if args.json:
        print(json.dumps(doc))
        return 0
    _print_events(doc)
    return 0


def _scenario_sortie(args, model) -> int:
    """``mcres scenario --sortie T``: trial ``T`` of the run's sorties (SPEC 8), its failures
    as the Monte Carlo drew them, event by event through the engine; with transit times the
    movers fly from level 1's phase the Monte Carlo drew for it (or ``--phase``)."""
    import numpy as np

    from ..sim.events import events_document, run_events, sortie_batches
    from ..sim.mission import failure_times
    from ..transits.flights import trial_phase

    mission, seed, trial = model.config.mission, model.config.run.seed, args.sortie
    if mission is None:
        raise ConfigError("--sortie", "needs a config with a mission: block (SPEC 8)")
    if model.config.comms is not None:
        raise ConfigError("--sortie", "replays a sortie without radio links: drop comms: (the "
                                      "run's radio sorties judge what the fleet has heard)")
    if args.then:
        raise ConfigError("--then", "adds failures to --fail, not to a sortie (--sortie)")
    batches = sortie_batches(failure_times(model, [trial])[0])
    phase = args.phase
    if phase is None and model.timed:
        phase = trial_phase(model.motion, seed, trial)
    doc = events_document(model, batches, run_events(model, batches, phase, flights=True))
    lost = next((e["time"] for e in doc["events"] if not e["success"]), None)
    # Censored at the sortie's end as the engine keeps it (float32).
    end = float(np.float32(mission.duration_s))
    doc = {"sortie": trial, "seed": seed, "duration_s": mission.duration_s,
           "mtbf_s": mission.mtbf_s, "lost": lost is not None,
           "loss_time": end if lost is None else lost, **doc}
    if args.json:
        print(json.dumps(doc))
        return 0
    print(f"sortie {trial} (seed {seed}) of {mission.duration_s:g} s: "
          f"{sum(len(ids) for _, ids in batches)} failures in {len(batches)} events; "
          + (f"full coverage lost at t = {lost:g} s" if lost is not None
             else "full coverage kept to the end"))
    _print_events(doc)
    return 0


def _print_events(doc: dict) -> None:
    """One line per event of an events document (:func:`mcres.sim.events.events_document`)."""
    for event in doc["events"]:
        moved = ", ".join(f"{m['uav']} {m['kind']} to level {m['to_level']}" for m in event["moves"])
        timed = f", recovery {event['recovery_time']:.2f} s" if "recovery_time" in event else ""
        print(f"t = {event['time']:g} s, failed {event['new_failures']}: "
              f"{'success' if event['success'] else 'NOT covered'}, QoC {event['qoc']:.4f}, "
              f"levels {event['levels']}{timed}; moves: {moved or 'none'}")


def _report_parts(config, after: threading.Thread) -> Future:
    """The report's modules imported and its config-only parts made
    (:func:`mcres.outputs.report.example.prepare`: the model and the example scenario) in a
    thread while the simulation waits on XLA; the report waits on the future. Started once
    ``after`` (the preloads) has finished, so the two threads never import the same package
    at once."""
    future: Future = Future()

    def work() -> None:
        after.join()
        try:
            from ..outputs.report.example import prepare

            future.set_result(prepare(config))
        except BaseException as err:  # noqa: BLE001 -- the report computes them itself
            future.set_exception(err)

    threading.Thread(target=work, name="mcres-report-parts", daemon=True).start()
    return future


def cmd_report(args) -> int:
    run_dir = Path(args.run_dir)
    if not (run_dir / "summary.json").is_file() or not (run_dir / "accumulators.npz").is_file():
        raise ConfigError(str(run_dir), "is not a run folder (no summary.json / accumulators.npz)")
    # The devices of the run that made the folder: its report's programs are in the cache.
    _prepare_jax(args, every_core=True)
    from ..outputs.report import write_report

    paths = write_report(run_dir)
    for path in paths:
        print(path)
    return 0


def cmd_check(args) -> int:
    config = load_config(args.config)
    cache = _prepare_jax(args)  # the arrival and sortie tables too, as mcres run's
    from ..outputs.gate import check, check_writable, format_table, write_junit

    if args.junit:
        check_writable(args.junit)
    result = check(config, trials=args.trials, seed=args.seed,
                   until_decided=args.until_decided, max_trials=args.max_trials, cache=cache)
    if args.junit:
        write_junit(result, args.junit)
    if args.json:
        print(json.dumps(result.document()))
    else:
        print(format_table(result))
    return result.exit_code


def cmd_bench(args) -> int:
    config = load_config(args.config)
    scaling = tuple(parse_ids(args.scaling, "--scaling")) if args.scaling else ()
    if any(t < 1 for t in scaling):
        raise ConfigError("--scaling", "trial counts must be at least 1")
    _use_every_core()
    from ..sim.benchmark import bench, main_job_seconds, write_bench

    result = bench(config, args.trials, args.repeats, args.chunk_size, args.reference_sample,
                   scaling, args.dubins_pairs, _devices(args.devices), args.enumeration_k,
                   args.arrival)
    if args.main_job:
        result["line"].update(main_job_seconds(Path(args.config), args.main_job))
    print_result(result, write_bench(result, config.name))
    return 0



def add_parsers(sub) -> None:
    """run, plan, scenario, report, check and bench."""

    p = sub.add_parser("run", help="simulate a config and write its run folder and report")
    p.add_argument("config")
    p.add_argument("--trials", type=_positive, help="trials per point (overrides run.trials)")
    p.add_argument("--seed", type=_seed, help="overrides run.seed")
    p.add_argument("--chunk-size", type=_positive, help="trials per engine call")
    p.add_argument("--out", help="run folder (default reports/<name>/)")
    p.add_argument("--no-report", action="store_true", help="skip report.html and report.pdf")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no table")
    p.add_argument("--resume", action="store_true",
                   help="continue an interrupted run from its checkpoint")
    p.add_argument("--checkpoint-every", type=float, default=5.0, metavar="SECONDS",
                   help="how often to save the checkpoint (default 5)")
    p.add_argument("--devices", metavar="N|all", help="shard trials over N local JAX devices")
    p.add_argument("--coordinator", metavar="HOST:PORT", help="jax.distributed coordinator")
    p.add_argument("--num-processes", type=_positive, metavar="P")
    p.add_argument("--process-id", type=int, metavar="I")
    _cache_flag(p)
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("plan", help="the square packing")
    p.add_argument("config")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_plan)

    p = sub.add_parser("scenario", help="one failure scenario through the recovery rules")
    p.add_argument("config")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--fail", help="comma-separated UAV ids, e.g. 3,17,42")
    group.add_argument("--fail-file", help="one comma-separated scenario per line")
    group.add_argument("--sortie", type=_whole(0, 2**31 - 1), metavar="T",
                       help="sortie T of the run (mission:), event by event (SPEC 8)")
    p.add_argument("--phase", type=_phase, metavar="PHI",
                   help="level 1's phase at the failures, radians (default: the config's "
                        "transitions.failure_phase, else 0)")
    p.add_argument("--then", action="append", metavar="T:IDS",
                   help="later failures at T seconds (repeatable, times increasing; SPEC 8)")
    p.add_argument("--json", action="store_true")
    _cache_flag(p)
    p.set_defaults(func=cmd_scenario)

    p = sub.add_parser("report", help="rebuild report.html and report.pdf of a run folder")
    p.add_argument("run_dir")
    _cache_flag(p)
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("check", help="the CI gate: judge the config's expect: list "
                                     "(exit 0 pass, 1 fail, 3 inconclusive)")
    p.add_argument("config")
    p.add_argument("--trials", type=_positive,
                   help="trials per point (overrides run.trials); the first look with "
                        "--until-decided")
    p.add_argument("--seed", type=_seed, help="overrides run.seed")
    p.add_argument("--junit", help="also write JUnit XML here, one testcase per expectation")
    p.add_argument("--json", action="store_true", help="print the verdicts as JSON")
    p.add_argument("--until-decided", action="store_true",
                   help="look after doubling batches and stop once every expectation is "
                        "decided (error spent over the looks)")
    p.add_argument("--max-trials", type=_positive, help="the last look with --until-decided")
    _cache_flag(p)
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("bench", help="engine and reference throughput")
    p.add_argument("config")
    p.add_argument("--trials", type=_positive, default=200_000)
    p.add_argument("--repeats", type=_positive, default=3)
    p.add_argument("--chunk-size", type=_positive)
    p.add_argument("--reference-sample", type=_whole(0), default=200,
                   help="scenarios timed through the plain reference (0: skip it; big areas)")
    p.add_argument("--scaling", metavar="N,N,...", help="also time these trial counts (a table)")
    p.add_argument("--dubins-pairs", type=int, default=1_000_000,
                   help="also time Dubins lengths of this many pose pairs (0: skip)")
    p.add_argument("--devices", metavar="N|all", help="shard trials over N local JAX devices")
    _enumeration_flag(p)
    p.add_argument("--main-job", type=_whole(0), default=0, metavar="TRIALS",
                   help="also time `mcres run CONFIG --trials TRIALS` end to end, cold (empty "
                        "cache) and warm, each in a fresh process (0: skip)")
    p.set_defaults(func=cmd_bench)
