"""The speed benchmark's command line: `python -m swarm_env.bench --json [--only sph,env,...]`
prints {"cpu_threads": ..., "<section>": {...}, ...} for every section of
swarm_env.bench.SECTIONS (or those named), in the registry's order."""

import argparse
import json

import numba

from swarm_env.bench import SECTIONS

FUZZ_COMMAND = "python -m swarm_env.bench.fuzz --steps N [--seed S] --json"


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m swarm_env.bench",
                                     description=f"swarm_env speed benchmark (the config fuzz: {FUZZ_COMMAND})")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--only", help="comma-separated section names: " + ",".join(SECTIONS))
    # the fuzz's options, kept so that an old command line is told where the fuzz went
    parser.add_argument("--steps", type=int, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--seed", type=int, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    names = list(SECTIONS) if not args.only else [s.strip() for s in args.only.split(",") if s.strip()]
    if "fuzz" in names or args.steps is not None or args.seed is not None:
        parser.error(f"the config fuzz is no longer a section of the speed benchmark: run `{FUZZ_COMMAND}`")
    unknown = [s for s in names if s not in SECTIONS]
    if unknown:
        parser.error(f"unknown section(s) {unknown}; known: {sorted(SECTIONS)}")
    result = {"cpu_threads": numba.get_num_threads()}
    for name in names:
        result[name] = SECTIONS[name]()
    print(json.dumps(result, indent=None if args.json else 2))


if __name__ == "__main__":
    main()
