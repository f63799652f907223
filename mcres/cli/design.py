"""The design commands: size (fleet sizing), compare (paired policies) and guarantee
(every failure set) (issue 18, SPEC 10)."""

from __future__ import annotations

import json
from pathlib import Path

from ..config import ConfigError, load_config
from .args import (
    _cache_flag,
    _check_out,
    _devices,
    _positive,
    _prepare_jax,
    _seed,
    _whole,
)


def cmd_guarantee(args) -> int:
    config = load_config(args.config)
    _check_out(args.out)
    _prepare_jax(args, every_core=True)
    from ..outputs.policies import print_guarantee, write_guarantee
    from ..sim.defeat import Search
    from ..sim.guarantee import guarantee
    from ..sim.model import Model

    doc = guarantee(Model(config), max_k=args.max_k, budget=args.budget,
                    search=Search(rounds=args.rounds, seed=args.seed or 0),
                    devices=_devices(args.devices))
    if args.out:
        write_guarantee(doc, args.out)
    if args.json:
        print(json.dumps(doc))
    else:
        print_guarantee(doc)
        if args.out:
            print(f"\nresults in {args.out}/ (replay: mcres scenario {args.config} "
                  f"--fail-file {Path(args.out) / 'defeating.txt'})")
    return 0


def cmd_compare(args) -> int:
    if len(args.configs) > 1 and args.policy:
        raise ConfigError("--policy", "applies to one config; with several configs each one "
                                      "brings its own policy: block")
    if len(args.configs) == 1 and not args.policy:
        raise ConfigError("--policy", "give at least one (e.g. --policy lending=false), or two "
                                      "configs to compare")
    configs = [load_config(c) for c in args.configs]
    _check_out(args.out)
    cache = _prepare_jax(args, every_core=True)
    from ..outputs.policies import compare_figure, print_compare, write_compare
    from ..sim.compare import compare, compare_frame, config_variants, policy_variants

    if len(configs) == 1:
        variants = policy_variants(configs[0], args.policy)
    else:
        variants = config_variants(configs, [str(c) for c in args.configs])
    doc = compare(variants, trials=args.trials, seed=args.seed, devices=_devices(args.devices),
                  cache=cache)
    if args.out:
        write_compare(doc, compare_frame(doc), compare_figure(doc), args.out)
    if args.json:
        print(json.dumps(doc))
    else:
        print_compare(doc)
        if args.out:
            print(f"results in {args.out}/")
    return 0


def cmd_size(args) -> int:
    from ..config.sizing import parse_assignments, parse_over, parse_target

    config = load_config(args.config)
    target, at = parse_target(args.target), parse_assignments(args.at)
    param, values = parse_over(args.over)
    if not 0 < args.confidence < 1:
        raise ConfigError("--confidence", f"must be in (0, 1), got {args.confidence:g}")
    _prepare_jax(args)
    from ..outputs.sizing import format_size, size

    result = size(config, target, param, values, at=at, confidence=args.confidence,
                  trials=args.trials, seed=args.seed, until_decided=args.until_decided,
                  max_trials=args.max_trials)
    print(json.dumps(result.document()) if args.json else format_size(result))
    return result.exit_code


def _policy_parsers(sub) -> None:
    """The commands of SPEC 10: ``compare`` and ``guarantee``."""
    p = sub.add_parser("compare", help="policies or configs on the same trials, with paired "
                                       "differences (SPEC 10)")
    p.add_argument("configs", nargs="+", metavar="CONFIG",
                   help="one config with --policy variants, or several over the same area")
    p.add_argument("--policy", action="append", default=[], metavar="KEY=VALUE[,...]",
                   help="a variant of the config's policy, e.g. lending=false (repeatable)")
    p.add_argument("--trials", type=_positive, help="trials per point (overrides run.trials)")
    p.add_argument("--seed", type=_seed, help="overrides run.seed")
    p.add_argument("--out", help="folder for compare.json, compare.csv, compare.html")
    p.add_argument("--json", action="store_true", help="print compare.json")
    p.add_argument("--devices", metavar="N|all", help="shard trials over N local JAX devices")
    _cache_flag(p)
    p.set_defaults(func=cmd_compare)

    p = sub.add_parser("guarantee", help="exact success over every failure set of small size, "
                                         "and the smallest defeating set found (SPEC 10)")
    p.add_argument("config")
    p.add_argument("--max-k", type=_positive, metavar="K", help="enumerate sizes 1..K at most")
    p.add_argument("--budget", type=_positive, default=50_000_000, metavar="N",
                   help="enumerate a size only while C(n, k) <= N (default 50,000,000)")
    p.add_argument("--rounds", type=_whole(0), default=200,
                   help="local-search rounds for the smallest defeating set (default 200)")
    p.add_argument("--seed", type=_seed, help="the search's seed (default 0)")
    p.add_argument("--out", help="folder for guarantee.json, defeating.txt, guarantee.html")
    p.add_argument("--json", action="store_true", help="print guarantee.json")
    p.add_argument("--devices", metavar="N|all", help="shard the sets over N local JAX devices")
    _cache_flag(p)
    p.set_defaults(func=cmd_guarantee)


def _size_parser(sub) -> None:
    """``mcres size`` (issue 18): its flags, apart from build_parser to keep that readable."""
    p = sub.add_parser("size", help="the values of a parameter that meet a target, and the "
                                    "smallest fleet among them (exit 0 found, 1 none, 3 "
                                    "inconclusive)")
    p.add_argument("config")
    p.add_argument("--target", required=True, metavar="METRIC>=VALUE",
                   help="a claim of mcres check, e.g. success_rate>=0.999")
    p.add_argument("--over", required=True, metavar="PARAM=START:STOP:STEP",
                   help="the values to try, e.g. vehicle.min_loiter_radius=60:120:5 (or a list)")
    p.add_argument("--at", action="append", metavar="PARAM=VALUE",
                   help="fix a parameter, e.g. failures.k=19 (repeatable)")
    p.add_argument("--confidence", type=float, default=0.95)
    p.add_argument("--trials", type=_positive, help="trials per value (overrides run.trials)")
    p.add_argument("--seed", type=_seed, help="overrides run.seed")
    p.add_argument("--until-decided", action="store_true",
                   help="look after doubling batches until every value is decided")
    p.add_argument("--max-trials", type=_positive, help="the last look with --until-decided")
    p.add_argument("--json", action="store_true")
    _cache_flag(p)
    p.set_defaults(func=cmd_size)



def add_parsers(sub) -> None:
    """size, compare and guarantee."""
    _size_parser(sub)
    _policy_parsers(sub)
