"""The pretrained policies shipped in the package (swarm_env/pretrained): intact, reproducing the
figures recorded with them, refused when truncated or from another release; eval.py --pretrained;
and make_pretrained, which writes such a folder from a run."""

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

import eval as eval_script
from swarm_env.agents.controllers.policy import load_ppo_model
from swarm_env.agents.evaluation.episodes import EpisodeSpec, run_episode
from swarm_env.agents.evaluation.evaluate import EvalConfig
from swarm_env.agents.evaluation.make_pretrained import make_pretrained
from swarm_env.agents.evaluation.pretrained import (FORMAT, MANIFEST, SHIPPED_FILES, pretrained_dir, read_manifest,
                                                    verify_pretrained)
from swarm_env.agents.evaluation.runs import build_controller, load_run, observed_env_config
from swarm_env.agents.training.paper_mlp import train_paper_mlp
from swarm_env.env import SwarmHandEnv
from swarm_env.vision.preshapes import render_preshape
from test_eval import LEARNED_VIA, TRAINED_FROM, add_policy, make_run

SHIPPED_CONTROLLERS = ("zero", "random", "mlp", "ppo", "apg", "oracle")


@pytest.fixture
def shipped_copy(tmp_path) -> Path:
    """A copy of the shipped folder, to damage."""
    return Path(shutil.copytree(pretrained_dir(), tmp_path / "pretrained",
                                ignore=shutil.ignore_patterns("__pycache__")))


def test_shipped_folder_is_intact_and_small():
    folder = pretrained_dir()
    manifest = verify_pretrained()
    files = {p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file() and "__pycache__" not in p.parts}
    assert files == set(SHIPPED_FILES) | {MANIFEST}
    assert sum((folder / f).stat().st_size for f in files) < 3_000_000  # "a few MB at most"
    assert list(manifest["figures"]) == list(SHIPPED_CONTROLLERS)
    for name, figures in manifest["figures"].items():
        assert (figures["trained_from"], figures["learned_via"]) == (TRAINED_FROM[name], LEARNED_VIA[name])
        assert len(figures["final_iou"]) == manifest["held_out"]["n_episodes"]
    assert manifest["trained_by"].startswith("python train.py")


@pytest.mark.parametrize("name", ["apg", "ppo", "mlp", "oracle"])
def test_shipped_policies_reproduce_their_recorded_figures(name):
    """The first held-out episode of each class, through the installed package's files, ends on the
    final IoU recorded when the folder was made (to report.json's 6 digits)."""
    manifest = verify_pretrained()
    run = load_run(pretrained_dir())
    controller = build_controller(name, run, manifest["eval_config"]["seed"])
    env = SwarmHandEnv(config=observed_env_config(controller, run.env_config))
    episodes = manifest["held_out"]["episodes"]
    firsts = [i for i, spec in enumerate(episodes) if i == 0 or episodes[i - 1]["kind"] != spec["kind"]]
    assert len(firsts) == len(run.env_config.preshapes)
    recorded = manifest["figures"][name]["final_iou"]
    measured = [round(run_episode(env, controller, EpisodeSpec(**episodes[i])).final_iou, 6) for i in firsts]
    assert measured == [recorded[i] for i in firsts]


def test_truncated_file_is_refused(shipped_copy):
    for name in ("apg/policy.pt", "ppo/model.zip"):
        folder = Path(shutil.copytree(shipped_copy, shipped_copy.with_name(name.replace("/", "_"))))
        data = (folder / name).read_bytes()
        (folder / name).write_bytes(data[: len(data) // 2])
        with pytest.raises(ValueError, match=rf"{folder / name} is truncated: {len(data) // 2} of its {len(data)} bytes"):
            verify_pretrained(folder)


def test_files_from_another_release_are_refused(shipped_copy):
    path = shipped_copy / "apg" / "policy.pt"
    data = bytearray(path.read_bytes())
    data[-1] ^= 0xFF  # same size, other bytes
    path.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=rf"{path} is not the file shipped"):
        verify_pretrained(shipped_copy)
    manifest = json.loads((shipped_copy / MANIFEST).read_text())
    manifest["format"] = "swarm_env.pretrained/0"
    (shipped_copy / MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match=r"pretrained\.json has format 'swarm_env\.pretrained/0', not "
                                         rf"'{FORMAT}': pretrained policies from another release"):
        verify_pretrained(shipped_copy)
    del manifest["files"]["mlp.pt"]
    manifest["format"] = FORMAT
    (shipped_copy / MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match=r"pretrained\.json is corrupt: \"files\" must give bytes and sha256"):
        verify_pretrained(shipped_copy)
    (shipped_copy / MANIFEST).unlink()
    with pytest.raises(ValueError, match="pretrained.json is missing"):
        read_manifest(shipped_copy)


def test_eval_pretrained_reports_the_shipped_policies(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = eval_script.main(EvalConfig(pretrained=True, controllers=("apg", "oracle"), episodes=1, video=False))
    assert Path(result["out"]) == Path("report-pretrained")
    report = json.loads((tmp_path / "report-pretrained" / "report.json").read_text())
    manifest = read_manifest()
    assert report["pretrained"]["trained_by"] == manifest["trained_by"]
    assert report["controllers"]["apg"]["run"] == str(pretrained_dir())
    assert report["controllers"]["apg"]["learned_via"] == "simulator gradients"
    with pytest.raises(ValueError, match="pretrained and run are exclusive"):
        EvalConfig(pretrained=True, run=str(tmp_path))
    with pytest.raises(SystemExit):
        eval_script.parse_args(["--pretrained", "--run", str(tmp_path)])


def test_eval_pretrained_on_a_photo(tmp_path, monkeypatch):
    photo = tmp_path / "hand.png"
    assert cv2.imwrite(str(photo), render_preshape("u", 0.5, size=320, style="photo", rng=np.random.default_rng(2)))
    monkeypatch.chdir(tmp_path)
    result = eval_script.main(EvalConfig(pretrained=True, image=str(photo), controller="apg", video=False))
    assert Path(result["out"]) == Path("report-pretrained-image")
    report = json.loads((tmp_path / "report-pretrained-image" / "image_report.json").read_text())
    assert report["controller"] == "apg" and report["controller_source"] == f"apg policy of {pretrained_dir()}"
    assert 0.0 <= report["final_iou"] <= 1.0


def test_make_pretrained_from_a_run(tmp_path):
    run = make_run(tmp_path / "full")
    train_paper_mlp(seed=0).save(run / "mlp.pt")
    add_policy(run, "ppo")
    add_policy(run, "apg")
    model = load_ppo_model(run / "ppo" / "model.zip")  # one Adam step, so the optimiser has moments to drop
    sum(p.sum() for p in model.policy.parameters()).backward()
    model.policy.optimizer.step()
    model.save(run / "ppo" / "model.zip")
    out = tmp_path / "pretrained"
    manifest = make_pretrained(run, out, "python train.py --test", episodes=1)
    assert verify_pretrained(out) == manifest == read_manifest(out)
    assert manifest["trained_by"] == "python train.py --test" and manifest["source_run"] == str(run)
    assert list(manifest["figures"]) == list(SHIPPED_CONTROLLERS)
    assert manifest["held_out"]["n_episodes"] == 5 and manifest["eval_config"]["episodes"] == 1
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no staging folder left
    # the PPO copy acts with the run's weights, without the optimiser's moments
    source, shipped = load_ppo_model(run / "ppo" / "model.zip"), load_ppo_model(out / "ppo" / "model.zip")
    for (key, a), (_, b) in zip(source.policy.state_dict().items(), shipped.policy.state_dict().items()):
        assert torch.equal(a, b), key
    assert source.policy.optimizer.state_dict()["state"] and not shipped.policy.optimizer.state_dict()["state"]
    assert (out / "ppo" / "model.zip").stat().st_size < 0.6 * (run / "ppo" / "model.zip").stat().st_size
    with pytest.raises(FileExistsError, match="exists"):
        make_pretrained(run, out, "again", episodes=1)
    (run / "apg" / "policy.pt").unlink()
    with pytest.raises(ValueError, match=r"lacks \['apg/policy.pt'\]"):
        make_pretrained(run, out, "again", replace=True, episodes=1)
    assert verify_pretrained(out) == manifest  # the folder a refused call would have replaced is untouched
