"""The install behaves like a library: the wheel holds the package swarm_env (with swarm_env.agents)
and nothing else at the top level, and, installed into a fresh venv, its commands swarm-train and
swarm-eval run from an empty folder on the installed files, not on the checkout."""

import configparser
import importlib
import json
import os
import re
import shutil
import site
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from swarm_env.agents.evaluation.pretrained import MANIFEST, SHIPPED_FILES

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = {"swarm-train": "swarm_env.agents.training.command:run",
           "swarm-eval": "swarm_env.agents.evaluation.command:run"}
DIST_INFO = re.compile(r"swarm_env-[^/]+\.dist-info")


def _source_files() -> list[str]:
    """The checkout's files as git sees them (tracked, and untracked ones not ignored: no build/,
    .venv/, runs/ or __pycache__/), or, outside git, every file but those."""
    try:
        out = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, capture_output=True,
                             text=True, check=True).stdout
        return [f for f in out.splitlines() if os.path.lexists(ROOT / f)]
    except (OSError, subprocess.CalledProcessError):
        skip = {".git", "build", "runs", "reports", "__pycache__", ".pytest_cache"}
        return [p.relative_to(ROOT).as_posix() for p in ROOT.rglob("*")
                if not (p.is_dir() and not p.is_symlink()) and not skip & set(p.relative_to(ROOT).parts)
                and not any(part.startswith(".venv") or part.endswith(".egg-info") for part in p.parts)]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel pip builds from a clean copy of the checkout (a build in place would pack whatever
    an earlier build left in build/), offline: this venv's setuptools, no build isolation."""
    src, dist = tmp_path_factory.mktemp("src"), tmp_path_factory.mktemp("dist")
    for name in _source_files():
        target = src / name
        target.parent.mkdir(parents=True, exist_ok=True)
        if (ROOT / name).is_symlink():  # swarm_env/agents -> ../agents stays a link
            target.symlink_to(os.readlink(ROOT / name))
        else:
            shutil.copy2(ROOT / name, target)
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index",
                           "-q", "-w", str(dist), str(src)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    (built,) = dist.glob("swarm_env-*.whl")
    return built


def test_wheel_holds_the_package_and_its_commands(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names}
    assert {t for t in tops if not DIST_INFO.fullmatch(t)} == {"swarm_env"}, tops  # no train, eval, agents, tests
    package = {n for n in names if n.startswith("swarm_env/")}
    # every module of the checkout, agents/ as swarm_env/agents/, the shipped pretrained policies with
    # their manifest, the photo segmenter's weights, and nothing else (no cache, no other data)
    expected = {p.relative_to(ROOT).as_posix() for p in (ROOT / "swarm_env").rglob("*.py")}
    expected |= {"swarm_env/" + p.relative_to(ROOT).as_posix() for p in (ROOT / "agents").rglob("*.py")}
    expected |= {f"swarm_env/pretrained/{name}" for name in (*SHIPPED_FILES, MANIFEST)}
    expected.add("swarm_env/vision/segmenter.npz")
    assert package == expected, (sorted(package - expected), sorted(expected - package))
    kernels = {p.relative_to(ROOT).as_posix() for p in (ROOT / "swarm_env").rglob("*.py") if "@njit" in p.read_text()}
    assert {"swarm_env/physics/sph.py", "swarm_env/physics/adjoint.py", "swarm_env/raster.py",
            "swarm_env/vision/kernels.py"} <= kernels <= package
    assert {"swarm_env/agents/training/cli.py", "swarm_env/agents/evaluation/cli.py"} <= package
    (dist_info,) = {t for t in tops if DIST_INFO.fullmatch(t)}
    entry_points = configparser.ConfigParser()
    entry_points.read_string(zipfile.ZipFile(wheel).read(f"{dist_info}/entry_points.txt").decode())
    assert dict(entry_points["console_scripts"]) == SCRIPTS


def _dependency_dirs() -> list[str]:
    """Where this interpreter finds the dependencies: a fresh venv reads them from here (a copy of
    torch and the rest would take minutes), while swarm_env itself comes from the wheel."""
    dirs = list(site.getsitepackages())
    for module in ("numpy", "numba", "gymnasium", "torch", "stable_baselines3", "cv2", "matplotlib"):
        dirs.append(str(Path(importlib.import_module(module).__file__).parents[1]))
    return list(dict.fromkeys(dirs))


@pytest.mark.slow
def test_installed_commands_run_from_an_empty_folder(wheel, tmp_path):
    """The wheel installed (no deps) into a fresh venv whose dependencies are this venv's
    site-packages, read as plain paths (so the checkout's editable-install hook, a .pth file
    there, is not run): swarm_env and swarm_env.agents import from the fresh venv, the commands
    answer --help, and swarm-eval runs the photo pipeline and the shipped pretrained policies from an empty folder,
    compiling the numba kernels into the installed package's __pycache__ folders."""
    import cv2
    import numpy as np

    from swarm_env.vision.preshapes import render_preshape

    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    bin_dir = venv / ("Scripts" if os.name == "nt" else "bin")
    python = bin_dir / Path(sys.executable).name
    purelib = Path(subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                                  capture_output=True, text=True, check=True).stdout.strip())
    (purelib / "_swarm_env_test_deps.pth").write_text("\n".join(_dependency_dirs()) + "\n")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps", "--no-index",
                    str(wheel)], check=True, capture_output=True, timeout=300)
    installed = {p.name for p in purelib.iterdir()} - {"_swarm_env_test_deps.pth"}
    assert {n for n in installed if not DIST_INFO.fullmatch(n)} == {"swarm_env"}, installed

    empty = tmp_path / "empty"
    empty.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "NUMBA_CACHE_DIR")}
    env["PYTHONNOUSERSITE"] = "1"

    def run(*argv, timeout=120):
        proc = subprocess.run([str(a) for a in argv], cwd=empty, env=env, capture_output=True, text=True,
                              timeout=timeout)
        assert proc.returncode == 0, f"{argv}: {proc.stdout}{proc.stderr}"
        return proc.stdout

    where = json.loads(run(python, "-c", "import json, importlib.util, swarm_env, swarm_env.agents.training.cli as t; "
                                         "print(json.dumps([swarm_env.__file__, t.__file__, "
                                         "[importlib.util.find_spec(m) is None for m in ('train', 'eval')]]))"))
    assert all(Path(f).is_relative_to(purelib) for f in where[:2]), where
    assert where[2] == [True, True], "train or eval is importable in the fresh venv: the checkout is on sys.path"

    for command in SCRIPTS:
        assert run(bin_dir / command, "--help").startswith(f"usage: {command}")

    photo, out = tmp_path / "hand.png", tmp_path / "out"
    assert cv2.imwrite(str(photo), render_preshape("v", 0.55, size=320, style="photo", rng=np.random.default_rng(3)))
    run(bin_dir / "swarm-eval", "--image", photo, "--no-video", "--out", out, timeout=300)
    report = json.loads((out / "image_report.json").read_text())
    assert report["controller"] == "mlp" and 0.0 <= report["final_iou"] <= 1.0
    assert (out / "side_by_side.png").is_file()

    # the shipped policies, from the installed files: the first held-out episode (line, seed 10000,
    # at any --episodes) ends where the manifest recorded it
    pretrained_out = tmp_path / "pretrained-report"
    run(bin_dir / "swarm-eval", "--pretrained", "--episodes", "1", "--no-video", "--out", pretrained_out, timeout=600)
    report = json.loads((pretrained_out / "report.json").read_text())
    recorded = json.loads((purelib / "swarm_env" / "pretrained" / MANIFEST).read_text())["figures"]
    assert Path(report["run"]).is_relative_to(purelib)
    for name in ("mlp", "ppo", "apg", "oracle"):
        assert report["controllers"][name]["final_iou"][0] == recorded[name]["final_iou"][0], name
    assert not list(empty.iterdir())  # it wrote only into --out
    assert list((purelib / "swarm_env" / "physics" / "__pycache__").glob("sph.*.nbi"))
