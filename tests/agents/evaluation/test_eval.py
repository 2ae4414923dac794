"""eval.py / swarm_env.agents.evaluation.evaluate and swarm_env.agents.evaluation.reporting: end to end on
a tiny env, the photo pipeline, bad inputs, determinism."""

import hashlib
import json
from pathlib import Path

import cv2
import imageio.v2 as imageio
import numpy as np
import pytest

import eval as eval_script
from swarm_env.agents.controllers.baselines import ZeroController
from swarm_env.agents.controllers.oracle import OracleController
from swarm_env.agents.evaluation.episodes import evaluate_controller, held_out_set
from swarm_env.agents.controllers.apg import save_apg_policy
from swarm_env.agents.evaluation.evaluate import CONTROLLERS, EvalConfig
from swarm_env.agents.training.apg import Learner
from swarm_env.agents.training.config import TrainConfig
from swarm_env.agents.training.paper_mlp import train_paper_mlp
from swarm_env.agents.training.ppo import make_ppo, make_vec_env
from swarm_env.env import SwarmHandEnv
from swarm_env.task import EnvConfig
from swarm_env.vision.preshapes import PRESHAPES, render_preshape

TINY = {"n_particles": 36, "max_episode_steps": 16, "target_in_obs": True}  # observed as by the default job
BASIC = ("zero", "random", "oracle")
SUMMARY_KEYS = {"mean_iou", "std_iou", "success_rate", "n_episodes", "per_class", "per_class_std",
                "per_class_success_rate", "per_class_episodes", "final_iou", "backend", "trained_from",
                "learned_via", "run"}
TRAINED_FROM = {"zero": "none", "random": "none", "mlp": "paper", "ppo": "reward", "apg": "reward",
                "dagger": "oracle", "oracle": "none"}
LEARNED_VIA = {"zero": "nothing", "random": "nothing", "mlp": "supervised fit", "ppo": "model-free RL",
               "apg": "simulator gradients", "dagger": "supervised imitation", "oracle": "nothing"}
LEARNED = ("mlp", "ppo", "apg", "dagger")


def make_run(path: Path, env=TINY) -> Path:
    """A run folder as train.py writes it, without the learned artefacts."""
    path.mkdir(parents=True)
    config = {"train": TrainConfig(env=dict(env)).to_dict(), "env": EnvConfig(**env).to_dict()}
    (path / "config.json").write_text(json.dumps(config))
    (path / "metrics.json").write_text("{}")
    return path


def snapshot(folder: Path) -> dict:
    """Every file's hash and every folder under folder (so an empty new folder shows too)."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
            for p in sorted(folder.rglob("*"))}


def read_png(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert image is not None, f"{path} is not a readable image"
    return image


@pytest.fixture(scope="module")
def basic(tmp_path_factory):
    """The zero/random/oracle evaluation of a tiny run, into the default <run>/report."""
    run = make_run(tmp_path_factory.mktemp("runs") / "tiny")
    before = snapshot(run)
    cfg = EvalConfig(run=str(run), controllers=BASIC, episodes=2, apertures=(0.2, 0.7))
    return run, before, cfg, eval_script.main(cfg)


def add_policy(run: Path, algo: str) -> Path:
    """An untrained policy of algo ("ppo": force-mode actions, "dagger": raw, "apg": the gradient
    learner's) saved as train.py does."""
    if algo == "apg":
        save_apg_policy(run / "apg" / "policy.pt", Learner(TrainConfig(env=dict(TINY))).policy)
        return run
    cfg = TrainConfig(env=dict(TINY), num_envs=2, n_steps=16, batch_size=32).policy_config(algo)
    venv = make_vec_env(cfg)
    (run / algo).mkdir()
    make_ppo(cfg, venv).save(run / algo / "model.zip")
    venv.save(str(run / algo / "vecnormalize.pkl"))
    venv.close()
    return run


@pytest.fixture(scope="module")
def full_run(tmp_path_factory):
    """A tiny run with every artefact: a trained paper MLP and (untrained) PPO, APG and DAgger policies."""
    run = make_run(tmp_path_factory.mktemp("runs") / "full")
    train_paper_mlp(seed=0).save(run / "mlp.pt")
    add_policy(run, "ppo")
    add_policy(run, "apg")
    return add_policy(run, "dagger")


def test_report_json(basic):
    run, _, _, result = basic
    out = Path(result["out"])
    assert out == run / "report"
    report = json.loads((out / "report.json").read_text())
    assert list(report["controllers"]) == list(BASIC)
    assert report["skipped"] == {}
    assert report["mlp_paper_table"] is None
    assert report["env_config"]["n_particles"] == 36 and report["env_config"]["max_episode_steps"] == 16
    assert report["eval_config"]["episodes"] == 2
    specs = report["held_out"]["episodes"]
    assert [s["seed"] for s in specs] == list(range(10_000, 10_010))
    assert [s["kind"] for s in specs] == [k for k in PRESHAPES for _ in range(2)]
    assert [s["aperture"] for s in specs] == [0.2, 0.7] * 5
    for name, s in report["controllers"].items():
        assert set(s) == SUMMARY_KEYS, name
        finals = np.array(s["final_iou"])
        assert s["n_episodes"] == finals.size == 10
        assert s["per_class_episodes"] == {k: 2 for k in PRESHAPES}
        assert set(s["per_class"]) == set(PRESHAPES)
        assert np.all((finals >= 0) & (finals <= 1))
        assert s["mean_iou"] == pytest.approx(finals.mean(), abs=1e-6)
        assert s["mean_iou"] == pytest.approx(np.mean(list(s["per_class"].values())), abs=1e-9)
        assert s["per_class"]["u"] == pytest.approx(finals[2:4].mean(), abs=1e-6)
        assert s["std_iou"] == pytest.approx(finals.std(), abs=1e-6)
        assert s["success_rate"] == pytest.approx(np.mean(finals >= 0.8))
    means = {n: s["mean_iou"] for n, s in report["controllers"].items()}
    assert report["best_controller"] == max(means, key=means.get)
    # The oracle pushes the swarm into the target even in 16 steps; the zero action does not.
    assert means["oracle"] > means["zero"]


def test_markdown_figures_and_videos(basic):
    _, _, _, result = basic
    out = Path(result["out"])
    md = (out / "report.md").read_text()
    for name in BASIC:
        assert f"| {name} |" in md or f"| **{name}** |" in md
    for link in ("formations.png", "iou_curves.png"):
        assert f"]({link})" in md
    grid = read_png(out / "formations.png")
    assert grid.shape[0] > grid.shape[1]  # 5 class rows x 3 controller columns
    assert grid.std() > 10  # not a blank canvas
    curves = read_png(out / "iou_curves.png")
    assert curves.shape[1] > curves.shape[0] and curves.std() > 10
    assert set(result["videos"]) == set(PRESHAPES)
    for kind, name in result["videos"].items():
        assert f"]({name})" in md
        assert name.startswith(f"video_{result['best_controller']}_{kind}.")
        frames = imageio.mimread(out / name, memtest=False)
        assert len(frames) == TINY["max_episode_steps"] + 1
        assert frames[0].shape == (384, 384, 3)


def test_run_folder_only_gains_the_report(basic):
    run, before, _, _ = basic
    after = snapshot(run)
    assert {k: v for k, v in after.items() if k.split("/")[0] != "report"} == before


def test_episodes_follow_the_documented_held_out_set(basic):
    """Episode j resets with seed 10000 + j and the spec's options; every controller meets the
    same targets and starting blocks."""
    _, _, _, result = basic
    env = SwarmHandEnv(render_mode="rgb_array", **TINY)
    specs = held_out_set(PRESHAPES, 2, (0.2, 0.7), 10_000)
    zero = evaluate_controller(env, ZeroController(), specs)
    oracle = evaluate_controller(env, OracleController(), specs)
    for a, b in zip(zero, oracle):
        assert np.array_equal(a.target.mask, b.target.mask)
        assert a.ious[0] == b.ious[0]
    _, info = env.reset(seed=10_004, options={"preshape": "v", "aperture": 0.2})
    for _ in range(TINY["max_episode_steps"]):
        _, _, _, _, info = env.step(np.zeros(env.action_space.shape, np.float32))
    assert result["controllers"]["zero"]["final_iou"][4] == pytest.approx(info["iou"], abs=1e-6)
    assert [e.final_iou for e in oracle] == pytest.approx(result["controllers"]["oracle"]["final_iou"], abs=1e-6)


def test_same_seed_same_numbers_and_earlier_report_kept(basic):
    run, _, cfg, first = basic
    first_files = snapshot(run / "report")
    again = eval_script.main(EvalConfig(**{**cfg.to_dict(), "video": False}))
    assert Path(again["out"]) == run / "report-2"
    assert again["controllers"] == first["controllers"]
    assert snapshot(run / "report") == first_files
    other = eval_script.main(EvalConfig(**{**cfg.to_dict(), "video": False, "seed": 20_000,
                                           "controllers": ("zero",)}))
    assert Path(other["out"]) == run / "report-3"
    assert other["held_out"]["episodes"][0]["seed"] == 20_000


def test_all_controllers_from_a_full_run(full_run, tmp_path):
    before = snapshot(full_run)
    result = eval_script.main(EvalConfig(run=str(full_run), episodes=1, out=str(tmp_path / "out"),
                                         video=False))
    assert list(result["controllers"]) == list(CONTROLLERS) and result["skipped"] == {}
    assert {n: c["backend"] for n, c in result["controllers"].items()} == \
        {"zero": None, "random": None, "mlp": None, "ppo": "sb3", "apg": "diff", "dagger": "sb3", "oracle": None}
    assert {n: s["trained_from"] for n, s in result["controllers"].items()} == TRAINED_FROM
    assert {n: s["learned_via"] for n, s in result["controllers"].items()} == LEARNED_VIA
    on_disk = json.loads((tmp_path / "out" / "report.json").read_text())
    assert {n: s["trained_from"] for n, s in on_disk["controllers"].items()} == TRAINED_FROM
    assert {n: s["run"] for n, s in on_disk["controllers"].items()} == \
        {n: str(full_run) if n in LEARNED else None for n in CONTROLLERS}
    table = result["mlp_paper_table"]
    assert table["kinds"] == list(PRESHAPES) and len(table["output"]) == 5
    md = (tmp_path / "out" / "report.md").read_text()
    assert "paper Y" in md and f"{table['output'][2]:.4f}" in md
    assert "| trained from | learned via |" in md
    for name, source in TRAINED_FROM.items():
        row = f" | {source} | {LEARNED_VIA[name]} |"
        assert f"| {name}{row}" in md or f"| **{name}**{row}" in md
    assert "**ppo** (trained from the env's reward alone): PPO from the reward alone" in md
    assert "**dagger** (trained from imitation of the privileged oracle): DAgger imitation" in md
    assert "**apg** (trained from the env's reward alone): short-horizon analytic policy gradient" in md
    assert snapshot(full_run) == before


def test_a_ppo_run_and_a_dagger_run_in_one_report(tmp_path):
    ppo_run = add_policy(add_policy(make_run(tmp_path / "ppo_seed0"), "ppo"), "apg")
    train_paper_mlp(seed=0).save(ppo_run / "mlp.pt")
    dagger_run = add_policy(make_run(tmp_path / "dagger_seed0"), "dagger")
    before = snapshot(ppo_run), snapshot(dagger_run)
    result = eval_script.main(EvalConfig(run=(str(ppo_run), str(dagger_run)), episodes=1, video=False))
    assert Path(result["out"]) == ppo_run / "report"
    controllers = result["controllers"]
    assert list(controllers) == list(CONTROLLERS) and result["skipped"] == {}
    assert {n: s["trained_from"] for n, s in controllers.items()} == TRAINED_FROM
    assert (controllers["ppo"]["run"], controllers["mlp"]["run"], controllers["dagger"]["run"]) == \
        (str(ppo_run), str(ppo_run), str(dagger_run))
    assert list(result["runs"]) == [str(ppo_run), str(dagger_run)]
    md = (ppo_run / "report" / "report.md").read_text()
    assert f"(from {dagger_run})" in md and f"(from {ppo_run})" in md
    gained = {k: v for k, v in snapshot(ppo_run).items() if k.split("/")[0] != "report"}
    assert (gained, snapshot(dagger_run)) == before  # the runs only gain the report
    # The same two, requested by name and listed the other way round.
    again = eval_script.main(EvalConfig(run=(str(dagger_run), str(ppo_run)), controllers="ppo,dagger",
                                        episodes=1, video=False, out=str(tmp_path / "again")))
    assert again["controllers"]["ppo"]["final_iou"] == controllers["ppo"]["final_iou"]
    assert again["controllers"]["dagger"]["final_iou"] == controllers["dagger"]["final_iou"]


def test_runs_with_different_envs_cannot_share_a_report(tmp_path):
    first = make_run(tmp_path / "a")
    other = make_run(tmp_path / "b", env={**TINY, "n_particles": 49})
    with pytest.raises(ValueError, match="different env options.*n_particles"):
        eval_script.main(EvalConfig(run=(str(first), str(other)), controllers="zero"))


def test_default_list_skips_missing_artefacts_with_a_note(basic, capsys):
    run, _, _, _ = basic
    result = eval_script.main(EvalConfig(run=str(run), episodes=1, apertures=(0.5,), video=False))
    assert list(result["controllers"]) == list(BASIC)
    assert set(result["skipped"]) == set(LEARNED)
    printed = capsys.readouterr().out
    for name in LEARNED:
        assert f"skipping controller {name!r}" in printed


def test_image_pipeline(full_run, tmp_path):
    photo = tmp_path / "hand.png"
    image = render_preshape("v", 0.55, size=320, style="photo", rng=np.random.default_rng(3))
    assert cv2.imwrite(str(photo), image)
    before = snapshot(full_run)
    result = eval_script.main(EvalConfig(image=str(photo), run=str(full_run), out=str(tmp_path / "img")))
    out = Path(result["out"])
    report = json.loads((out / "image_report.json").read_text())
    assert report["controller"] == "mlp" and report["class"] == "v"
    assert report["mlp_output"] == pytest.approx(10.0, abs=0.5)
    assert 0.0 <= report["final_iou"] <= 1.0 and len(report["iou"]) == TINY["max_episode_steps"] + 1
    # the target is the photo's own silhouette: photo | vision stages | target | formation
    side = read_png(out / report["files"]["side_by_side"])
    assert side.shape[0] == 256 and side.shape[1] > 6 * 256
    debug = read_png(out / "features_debug.png")
    assert debug.shape[1] == 4 * debug.shape[0]  # mask | edges | skeleton | fitted branches
    assert read_png(out / "formation.png").shape == (384, 384, 3)
    frames = imageio.mimread(out / report["files"]["video"], memtest=False)
    assert len(frames) == TINY["max_episode_steps"] + 1
    assert snapshot(full_run) == before


def test_image_with_other_controllers(full_run, tmp_path):
    photo = tmp_path / "hand.png"
    assert cv2.imwrite(str(photo), render_preshape("line_curve", 0.5, size=256, canonical=True))
    result = eval_script.main(EvalConfig(image=str(photo), controller="oracle", out=str(tmp_path / "o"),
                                         video=False))
    assert result["controller"] == "oracle" and "class" not in result
    assert result["final_iou"] == pytest.approx(result["iou"][-1])
    with pytest.raises(ValueError, match="needs run"):
        EvalConfig(image=str(photo), controller="ppo")
    dagger = eval_script.main(EvalConfig(image=str(photo), controller="dagger", run=str(full_run),
                                         out=str(tmp_path / "d"), video=False))
    assert dagger["controller_source"].startswith("dagger policy of")
    bare = make_run(tmp_path / "bare")
    with pytest.raises(ValueError, match="'ppo' is not available"):
        eval_script.main(EvalConfig(image=str(photo), controller="ppo", run=str(bare), video=False))
    with pytest.raises(ValueError, match="'dagger' is not available.*no dagger policy.*--algo dagger"):
        eval_script.main(EvalConfig(image=str(photo), controller="dagger", run=str(bare), video=False))
    with pytest.raises(ValueError, match="image only"):
        EvalConfig(run=str(full_run), controller="oracle")


def _corrupt_config(run):
    (run / "config.json").write_text('{"train": {"seed": 0}, "env": {"n_partic')


def _config_without_env(run):
    (run / "config.json").write_text('{"train": {}}')


def _config_without_train(run):
    (run / "config.json").write_text(json.dumps({"env": dict(TINY)}))


def _bad_env_option(run):
    (run / "config.json").write_text(json.dumps({"train": {}, "env": {"n_particles": 2}}))


def _corrupt_mlp(run):
    (run / "mlp.pt").write_bytes(b"not a torch file")


def _ppo_with_corrupt_metrics(run):
    add_policy(run, "ppo")
    (run / "metrics.json").write_text('{"ppo": {"timesteps": 12')


def _ppo_of_an_old_killed_run(run):
    """A PPO policy in a run folder from before PPO learned from reward alone (config.json without
    action_modes), killed before train.py wrote metrics.json: nothing says whether it was warm-started."""
    add_policy(run, "ppo")
    config = json.loads((run / "config.json").read_text())
    del config["train"]["action_modes"]
    (run / "config.json").write_text(json.dumps(config))
    (run / "metrics.json").unlink()


def _text_as_image(run):
    (run / "hand.jpg").write_text("this is not a picture")


def _blank_image(run):
    cv2.imwrite(str(run / "blank.png"), np.full((64, 64), 128, np.uint8))


BAD = {
    "unknown controller": (None, lambda run: EvalConfig(run=str(run), controllers="zero,bogus"),
                           "unknown controller"),
    "missing run folder": (None, lambda run: EvalConfig(run=str(run / "nope")), "does not exist"),
    "run is a file": (None, lambda run: EvalConfig(run=str(run / "metrics.json")), "is not a folder"),
    "corrupt config.json": (_corrupt_config, lambda run: EvalConfig(run=str(run)), "corrupt"),
    "config.json without env": (_config_without_env, lambda run: EvalConfig(run=str(run)), "corrupt"),
    "config.json without train": (_config_without_train, lambda run: EvalConfig(run=str(run)), "corrupt"),
    "invalid env option": (_bad_env_option, lambda run: EvalConfig(run=str(run)), "n_particles"),
    "requested mlp missing": (None, lambda run: EvalConfig(run=str(run), controllers="zero,mlp"),
                              "controller 'mlp' cannot be evaluated: no saved PaperMLP"),
    "requested ppo missing": (None, lambda run: EvalConfig(run=str(run), controllers="ppo"),
                              "controller 'ppo' cannot be evaluated: no PPO model"),
    "requested dagger missing": (None, lambda run: EvalConfig(run=str(run), controllers="zero,dagger"),
                                 "controller 'dagger' cannot be evaluated: no dagger policy at .*dagger/model.zip "
                                 r"\(train one with `python train.py --algo dagger`\)"),
    "corrupt mlp.pt": (_corrupt_mlp, lambda run: EvalConfig(run=str(run)), "not a valid saved PaperMLP"),
    # what the policy learned from is never assumed: neither skipped nor labelled "reward"
    "corrupt metrics.json": (_ppo_with_corrupt_metrics, lambda run: EvalConfig(run=str(run), episodes=1, video=False),
                             r"corrupt metrics.json .*run/metrics\.json"),
    "ppo of an old killed run": (_ppo_of_an_old_killed_run,
                                 lambda run: EvalConfig(run=str(run), controllers="ppo", episodes=1, video=False),
                                 r"controller 'ppo' cannot be evaluated: cannot tell what the PPO policy .*"
                                 r"no .*run/metrics\.json"),
    "non-image --image": (_text_as_image, lambda run: EvalConfig(image=str(run / "hand.jpg")),
                          "not an image file"),
    "missing --image": (None, lambda run: EvalConfig(image=str(run / "none.png")), "does not exist"),
    "image without a hand": (_blank_image, lambda run: EvalConfig(image=str(run / "blank.png"), run=str(run)),
                             "no hand"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_is_a_clear_error_and_leaves_the_run_untouched(case, tmp_path):
    prepare, make_cfg, message = BAD[case]
    run = make_run(tmp_path / "run")
    if prepare is not None:
        prepare(run)
    before = snapshot(run)
    with pytest.raises(ValueError, match=message):
        eval_script.main(make_cfg(run))
    assert snapshot(run) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_hands_as_targets(tmp_path):
    from swarm_env.agents.evaluation.episodes import HAND_SEED, hand_image, held_out_hands
    from swarm_env.vision import handgen

    specs = held_out_hands(PRESHAPES, 2, (0.2, 0.7), 10_000)
    assert [(s.kind, s.aperture, s.seed) for s in specs] == \
        [(s.kind, s.aperture, s.seed) for s in held_out_set(PRESHAPES, 2, (0.2, 0.7), 10_000)]
    # hand i of class k: the renderer's hand from default_rng(HAND_SEED + k + 5 i), all distinct
    assert [s.hand_seed for s in specs] == [HAND_SEED + k + 5 * i for k in range(5) for i in range(2)]
    hand = handgen.render_hand("u", 0.2, np.random.default_rng(HAND_SEED + 1), size=320, style="mask")
    assert np.array_equal(hand_image(specs[2]), hand.image)
    run = make_run(tmp_path / "run", env={**TINY, "max_episode_steps": 80})
    report = eval_script.main(EvalConfig(run=str(run), controllers=("zero", "oracle"), targets="hands",
                                         episodes=1, apertures=(0.5,), video=False))
    assert Path(report["out"]) == run / "report-hands"
    assert report["held_out"]["targets"] == "hands"
    assert [e["hand_seed"] for e in report["held_out"]["episodes"]] == [HAND_SEED + k for k in range(5)]
    rows = report["controllers"]
    assert rows["oracle"]["mean_iou"] > rows["zero"]["mean_iou"] + 0.2
    # the target is the hand's own silhouette, not the class's canonical preshape
    env = SwarmHandEnv(config=EnvConfig(**TINY))
    spec = report["held_out"]["episodes"][1]
    env.reset(seed=spec["seed"], options={"target_image": hand_image(specs[2].__class__(**spec))})
    on_hand = env.target.mask
    env.reset(seed=spec["seed"], options={"preshape": "u", "aperture": 0.5})
    assert not np.array_equal(on_hand, env.target.mask)
    cli = eval_script.parse_args(["--run", "runs/x", "--targets", "hands"])
    assert cli.targets == "hands"


@pytest.mark.parametrize("field, value", [("episodes", 0), ("seed", -1), ("apertures", (1.5,)),
                                          ("apertures", ()), ("controllers", "zero,zero"),
                                          ("success_iou", 0.0), ("video", "yes"), ("targets", "photos")])
def test_config_validation_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        EvalConfig(run="runs/x", **{field: value})


def test_command_line(tmp_path):
    cfg = eval_script.parse_args(["--run", "runs/x", "--controllers", "zero,oracle", "--episodes", "3",
                                  "--apertures", "0.1,0.9", "--seed", "7", "--no-video"])
    assert cfg == EvalConfig(run="runs/x", controllers=("zero", "oracle"), episodes=3,
                             apertures=(0.1, 0.9), seed=7, video=False)
    with pytest.raises(SystemExit) as exit_info:
        eval_script.parse_args(["--run", "runs/x", "--controllers", "zero,bogus"])
    assert exit_info.value.code == 2
    assert eval_script.parse_args(["--run", "runs/a", "runs/b"]).runs == ("runs/a", "runs/b")


def test_video_falls_back_to_gif_when_ffmpeg_fails(tmp_path, monkeypatch):
    from swarm_env.agents.evaluation import reporting

    def broken_writer(*args, **kwargs):
        raise RuntimeError("no ffmpeg here")

    monkeypatch.setattr(imageio, "get_writer", broken_writer)
    frames = [np.full((32, 32, 3), v, np.uint8) for v in (0, 100, 200)]
    path = reporting.write_video(frames, tmp_path / "clip")
    assert path == tmp_path / "clip.gif" and not (tmp_path / "clip.mp4").exists()
    assert [int(f[..., :3].mean()) for f in imageio.mimread(path)] == [0, 100, 200]


def test_image_warns_when_the_vision_reading_is_unsure(tmp_path, monkeypatch, capsys):
    """eval.py --image says so (stderr and image_report.json) when analyse's confidence is
    below LOW_CONFIDENCE, and stays quiet on a confident reading."""
    from swarm_env.agents.evaluation import evaluate

    photo = tmp_path / "hand.png"
    assert cv2.imwrite(str(photo), render_preshape("u", 0.5, size=256, canonical=True))
    confident = eval_script.main(EvalConfig(image=str(photo), controller="oracle", video=False,
                                            out=str(tmp_path / "sure")))
    assert confident["vision_confidence"] >= evaluate.LOW_CONFIDENCE
    assert confident["vision_warning"] is None and "warning" not in capsys.readouterr().err
    real = evaluate.analyse
    monkeypatch.setattr(evaluate, "analyse", lambda image: {**real(image), "confidence": 0.05})
    unsure = eval_script.main(EvalConfig(image=str(photo), controller="oracle", video=False,
                                         out=str(tmp_path / "unsure")))
    err = capsys.readouterr().err
    assert "warning: the vision reading is unsure (confidence 0.05 < 0.3" in err
    report = json.loads((Path(unsure["out"]) / "image_report.json").read_text())
    assert report["vision_warning"].startswith("the vision reading is unsure") and report["vision_confidence"] == 0.05
