"""The bench's command lines (swarm_env.bench, swarm_env.bench.fuzz): section names, errors and
output shape, without timing anything (the sections are replaced by stand-ins); and what the twin
section's windows step."""

import json

import pytest

from swarm_env.bench import SECTIONS
from swarm_env.bench import __main__ as cli
from swarm_env.bench import fuzz

SECTION_NAMES = ["sph", "env", "scale", "step_split", "features", "twin", "twin_gpu", "twin_scale",
                 "distance_map"]


def test_registry_has_the_speed_sections_in_order():
    assert list(SECTIONS) == SECTION_NAMES
    assert all(callable(fn) for fn in SECTIONS.values())


@pytest.mark.parametrize("only", ["bogus", "sph,bogus", "SPH"])
def test_unknown_section_is_an_error_naming_the_valid_ones(only, capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["--json", "--only", only])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "unknown section(s)" in err and repr(only.split(",")[-1]) in err
    assert all(repr(name) in err for name in SECTION_NAMES)


@pytest.mark.parametrize("argv", [["--only", "fuzz"], ["--only", "sph,fuzz"], ["--steps", "1000"],
                                  ["--seed", "3", "--only", "sph"]])
def test_the_fuzz_on_the_speed_command_points_to_its_own(argv, capsys):
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["--json", *argv])
    assert exit_info.value.code == 2
    assert "python -m swarm_env.bench.fuzz" in capsys.readouterr().err


def test_only_runs_the_named_sections_in_the_given_order(monkeypatch, capsys):
    calls = []
    stand_ins = {name: (lambda name=name: calls.append(name) or {"figure": name}) for name in SECTION_NAMES}
    monkeypatch.setattr(cli, "SECTIONS", stand_ins)
    cli.main(["--json", "--only", "twin_scale, sph"])
    out = capsys.readouterr().out
    assert out.count("\n") == 1  # --json: one line
    result = json.loads(out)
    assert list(result) == ["cpu_threads", "twin_scale", "sph"] and calls == ["twin_scale", "sph"]
    assert result["sph"] == {"figure": "sph"} and result["cpu_threads"] >= 1
    cli.main([])
    assert list(json.loads(capsys.readouterr().out)) == ["cpu_threads", *SECTION_NAMES]


def test_fuzz_command_passes_steps_and_seed(monkeypatch, capsys):
    given = []
    monkeypatch.setattr(fuzz, "bench_fuzz", lambda **kwargs: given.append(kwargs) or {"env_steps": kwargs["steps"]})
    fuzz.main(["--json", "--steps", "123", "--seed", "4"])
    assert given == [{"steps": 123, "seed": 4}]
    result = json.loads(capsys.readouterr().out)
    assert list(result) == ["cpu_threads", "fuzz"] and result["fuzz"] == {"env_steps": 123}
    fuzz.main([])
    assert given[-1] == {"steps": fuzz.DEFAULT_STEPS, "seed": 0}
    with pytest.raises(SystemExit) as exit_info:
        fuzz.main(["--steps", "0"])
    assert exit_info.value.code == 2 and "--steps must be >= 1" in capsys.readouterr().err


@pytest.mark.parametrize("backward", [False, True])
def test_every_timed_window_of_the_twin_section_starts_from_the_warmed_state(monkeypatch, backward):
    """bench.twin times the differentiable env and its numba reference on the same states: each
    window restarts from the state WARM_STEPS after the reset, however many windows run."""
    import numpy as np
    import torch

    from swarm_env import diff
    from swarm_env.bench import twin

    env = diff.make(2, n_particles=36, region_grid=(2, 2))
    actions = torch.full((2, env.config.action_dim), 0.5, dtype=torch.float64)
    start = twin._warmed(env, actions).pos.clone()
    seen = []
    step = env.step

    def recording(a):
        seen.append(env.pos.detach().clone())
        return step(a)

    monkeypatch.setattr(env, "step", recording)
    run = twin._twin_window(env, actions, 3, backward)
    run()
    run()
    assert len(seen) == 6
    assert all(torch.equal(seen[k], start) for k in (0, 3)) and not torch.equal(seen[1], start)
    # and so do the reference's, from its own state WARM_STEPS after its reset
    from swarm_env.vector import SwarmHandVectorEnv

    starts = []
    original = SwarmHandVectorEnv.step

    def reference_step(self, batch):
        starts.append(self._pos.copy())
        return original(self, batch)

    monkeypatch.setattr(SwarmHandVectorEnv, "step", reference_step)
    _, reference = twin._numba_reference(2, np.random.default_rng(0), 3)
    reference()
    reference()
    assert np.array_equal(starts[twin.WARM_STEPS], starts[twin.WARM_STEPS + 3])


def test_ab_times_two_trees_engines_in_turn_and_checks_their_bits(tmp_path):
    """The A/B command against this very tree: the same bits, a ratio near 1 is not asserted (a
    shared machine), only that both trees were timed; a folder without an engine is an error."""
    from pathlib import Path

    from swarm_env.bench import ab

    root = Path(ab.__file__).resolve().parents[2]
    result = ab.compare(root, cases=("forward",), rounds=2, n_envs=2)
    forward = result["forward"]
    assert forward["same_bits"] is True
    assert forward["base_us_per_env_step"] > 0 and forward["this_us_per_env_step"] > 0
    assert forward["this_over_base"] > 0 and result["rounds"] == 2
    with pytest.raises(ValueError, match="no swarm_env/physics/sph.py"):
        ab.compare(tmp_path, cases=("forward",))
    with pytest.raises(ValueError, match="unknown case"):
        ab.compare(root, cases=("backward",))
