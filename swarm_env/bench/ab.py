"""The engine of two trees in one process, timed in turn: `python -m swarm_env.bench.ab --base DIR
[--rounds 20] [--envs 64] [--only forward,adjoint,dam_break] --json`.

On a shared machine the wall and CPU figures of one run and the next swing by up to 2x, so two
trees run one after the other compare the load as much as the code. Here the physics modules of
the tree at DIR (``DIR/swarm_env/physics/sph.py`` and ``adjoint.py``, e.g. a ``git worktree`` of
an earlier commit) and of this tree are loaded side by side (numba's cache off, so each compiles
its own source), and every round times each case for both, one after the other (which tree
goes first alternating from round to round), in process CPU seconds on one thread. For each
case the JSON gives both trees' median per call, the median of the rounds' ratios (this tree
over base) and whether the two gave the same bits:

- "forward": ``sph.step_swarm_in`` on each of ``--envs`` default env states (30 env steps of
  random actions after ``reset(seed=0)``, a random force field), us an env step;
- "adjoint": ``adjoint.step_adjoint_swarms`` over one recorded env step of those states, us an
  env step;
- "dam_break": ``sph.step_swarm_in``, 50 substeps of the validation's dam break (dx = 0.03,
  2,211 particles) after 1,500 substeps of it, ms a call.

The env, the states and everything outside the two modules come from this tree.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import types
from pathlib import Path

import numpy as np

from swarm_env.bench.timing import threads

CASES = ("forward", "adjoint", "dam_break")
WARM_STEPS = 30  # env steps of random actions before the states are taken
DAM_WARM_SUBSTEPS = 1500  # the dam break's collapse under way
DAM_SUBSTEPS = 50  # substeps in a timed dam-break call


def engine_files(root: Path) -> tuple[Path, Path]:
    """The tree's sph.py and adjoint.py; ValueError naming the one missing."""
    paths = tuple(Path(root) / "swarm_env" / "physics" / f"{name}.py" for name in ("sph", "adjoint"))
    for path in paths:
        if not path.is_file():
            raise ValueError(f"--base {root}: no {path.relative_to(root)} (give the root of a swarm_env tree)")
    return paths


def load_engine(root: Path, tag: str) -> tuple[types.ModuleType, types.ModuleType]:
    """The (sph, adjoint) modules of the tree at root, compiled from its files without numba's cache
    (registered as swarm_env_ab_<tag>_sph / _adjoint, apart from the installed swarm_env)."""
    modules = []
    for name, path in zip(("sph", "adjoint"), engine_files(root)):
        source = path.read_text().replace("cache=True", "cache=False")
        module = types.ModuleType(f"swarm_env_ab_{tag}_{name}")
        module.__file__ = str(path)
        if name == "adjoint":
            # the adjoint calls the sph of its own tree
            source = source.replace("from swarm_env.physics import sph\n", "")
            module.sph = modules[0]
        sys.modules[module.__name__] = module
        exec(compile(source, str(path), "exec"), module.__dict__)
        modules.append(module)
    return modules[0], modules[1]


def _env_states(n_envs: int):
    """n_envs default env states after WARM_STEPS random steps, a random field, the kernel's
    arguments, the adjoint's incoming gradients and the substeps of an env step."""
    from swarm_env.vector import SwarmHandVectorEnv

    venv = SwarmHandVectorEnv(num_envs=n_envs)
    venv.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(WARM_STEPS):
        venv.step(rng.uniform(-1.0, 1.0, venv.action_space.shape))
    cfg = venv.config
    field = rng.uniform(-1.0, 1.0, (n_envs, cfg.region_rows, cfg.region_cols, 2)) * cfg.max_force
    grads = rng.standard_normal((2, *venv._pos.shape))
    return venv._pos.copy(), venv._vel.copy(), field, venv._summary._physics, grads, cfg.substeps


def _dam_break_state():
    from swarm_env.physics.solver import kernel_args, step_swarms
    from swarm_env.physics.validate import dam_break_start

    cfg, pos, vel, field, _ = dam_break_start(0.03)
    step_swarms(pos, vel, field, cfg, DAM_WARM_SUBSTEPS)
    return pos[0], vel[0], field[0], kernel_args(cfg, DAM_SUBSTEPS)


def _env_calls(sph, adjoint, cases, env):
    """forward (and adjoint) of one tree's modules on the env states: calls returning their outputs."""
    pos, vel, field, args, grads, substeps = env
    n_envs, n = pos.shape[:2]
    workspaces = sph.new_batch_workspace(n_envs, n)

    def forward():
        p, v = pos.copy(), vel.copy()
        for b in range(n_envs):
            sph.step_swarm_in(p[b], v[b], field[b], *args, sph.swarm_workspace(workspaces, b))
        return p, v

    calls = {"forward": forward}
    if "adjoint" in cases:
        pos_hist = np.empty((n_envs, substeps + 1, n, 2))
        vel_hist = np.empty_like(pos_hist)
        recorded = sph.new_batch_workspace(n_envs, n)
        adjoint.step_swarms_recorded(pos.copy(), vel.copy(), field, *args, pos_hist, vel_hist, recorded)
        lists = adjoint.saved_lists(recorded)

        def backward():
            gpos, gvel, gfield = grads[0].copy(), grads[1].copy(), np.empty_like(field)
            adjoint.step_adjoint_swarms(pos_hist, vel_hist, field, *args, gpos, gvel, gfield, lists)
            return gpos, gvel, gfield

        calls["adjoint"] = backward
    return calls


def _dam_break_call(sph, dam):
    pos, vel, field, args = dam
    workspace = sph.new_workspace(pos.shape[0])

    def dam_break():
        p, v = pos.copy(), vel.copy()
        sph.step_swarm_in(p, v, field, *args, workspace)
        return p, v

    return dam_break


def _calls(sph, adjoint, cases, env, dam):
    """case -> a call returning its outputs, for one tree's modules."""
    calls = _env_calls(sph, adjoint, cases, env) if env is not None else {}
    if dam is not None:
        calls["dam_break"] = _dam_break_call(sph, dam)
    return {case: calls[case] for case in cases}


def compare(base: Path, cases=CASES, rounds: int = 20, n_envs: int = 64) -> dict:
    """The figures of the module docstring as a dict, for the tree at base against this one."""
    unknown = [c for c in cases if c not in CASES]
    if unknown or not cases:
        raise ValueError(f"unknown case(s) {unknown}; known: {', '.join(CASES)}")
    if rounds < 1 or n_envs < 1:
        raise ValueError(f"rounds and envs must be >= 1, got {rounds} and {n_envs}")
    here = Path(__file__).resolve().parents[2]
    engine_files(base)
    env = _env_states(n_envs) if {"forward", "adjoint"} & set(cases) else None
    dam = _dam_break_state() if "dam_break" in cases else None
    trees = {"base": Path(base).resolve(), "this": here}
    calls = {tag: _calls(*load_engine(root, tag), cases, env, dam) for tag, root in trees.items()}
    result = {"base": str(trees["base"]), "this": str(here), "rounds": rounds, "threads": 1}
    with threads(numba_threads=1):
        outputs = {tag: {case: fn() for case, fn in tree.items()} for tag, tree in calls.items()}
        seconds = {(tag, case): [] for tag in calls for case in cases}
        for round_ in range(rounds):
            # the tree timed second runs on the states the first just warmed in the caches: the
            # order alternates, else the same code read 0.96-0.99 of itself
            order = ("base", "this") if round_ % 2 == 0 else ("this", "base")
            for case in cases:
                for tag in order:
                    start = time.process_time()
                    calls[tag][case]()
                    seconds[tag, case].append(time.process_time() - start)
    for case in cases:
        scale, unit = (1e3, "ms_per_call") if case == "dam_break" else (1e6 / n_envs, "us_per_env_step")
        base_s, this_s = (np.array(seconds[tag, case]) for tag in ("base", "this"))
        result[case] = {
            f"base_{unit}": float(np.median(base_s) * scale),
            f"this_{unit}": float(np.median(this_s) * scale),
            "this_over_base": float(np.median(this_s / base_s)),
            "same_bits": all(np.array_equal(a, b) for a, b in zip(outputs["base"][case], outputs["this"][case])),
        }
    return result


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(prog="python -m swarm_env.bench.ab",
                                     description="this tree's SPH engine against another tree's, in one process")
    parser.add_argument("--base", required=True, type=Path, help="root of the other swarm_env tree")
    parser.add_argument("--rounds", type=int, default=20, help="timed rounds (each times every case for both)")
    parser.add_argument("--envs", type=int, default=64, help="env states of forward and adjoint")
    parser.add_argument("--only", default=",".join(CASES), help="comma-separated cases: " + ",".join(CASES))
    parser.add_argument("--json", action="store_true", help="print one JSON object (the only output)")
    args = parser.parse_args(argv)
    cases = tuple(c.strip() for c in args.only.split(",") if c.strip())
    try:
        result = compare(args.base, cases, args.rounds, args.envs)
    except ValueError as err:
        parser.error(str(err))
    print(json.dumps(result, indent=None if args.json else 2))
    return result


if __name__ == "__main__":
    main()
