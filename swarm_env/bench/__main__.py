"""The speed benchmark's command line: `python -m swarm_env.bench --json [--only sph,env,...]`
prints {"cpu_threads": ..., "<section>": {...}, ...} for every section of
swarm_env.bench.SECTIONS (or those named), in the registry's order."""

import argparse
import inspect
import json

import numba

from swarm_env.bench import SECTIONS


def main(argv=None):
    parser = argparse.ArgumentParser(description="swarm_env speed benchmark")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--only", help="comma-separated section names: " + ",".join(SECTIONS))
    parser.add_argument("--steps", type=int, default=None, help="env steps of the fuzz section")
    parser.add_argument("--seed", type=int, default=None, help="seed of the fuzz section")
    args = parser.parse_args(argv)
    if args.steps is not None and args.steps < 1:
        parser.error(f"--steps must be >= 1, got {args.steps}")
    names = list(SECTIONS) if not args.only else [s.strip() for s in args.only.split(",") if s.strip()]
    unknown = [s for s in names if s not in SECTIONS]
    if unknown:
        parser.error(f"unknown section(s) {unknown}; known: {sorted(SECTIONS)}")
    result = {"cpu_threads": numba.get_num_threads()}
    given = {"steps": args.steps, "seed": args.seed}
    for name in names:
        accepted = inspect.signature(SECTIONS[name]).parameters
        result[name] = SECTIONS[name](**{k: v for k, v in given.items() if v is not None and k in accepted})
    if args.json:
        print(json.dumps(result))
    else:
        print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
