"""The pretrained policies shipped inside the package: where they lie and whether they are intact.

``swarm_env/pretrained/`` (package data) is a run folder as train.py writes it (config.json,
metrics.json, mlp.pt, apg/policy.pt, ppo/model.zip, ppo/vecnormalize.pkl) plus ``pretrained.json``,
its manifest: the format tag, the command that trained the policies, every file's size and sha256,
and the held-out figures eval.py measured on exactly these files (``figures``, with the episodes'
seeds under ``held_out``). ``eval.py --pretrained`` evaluates that folder as a run once
``verify_pretrained`` has passed, so a truncated file, a file from another release, or a manifest
of an older format is refused with the file named and what is wrong, before anything runs.
swarm_env.agents.evaluation.make_pretrained writes the folder from a finished run.
"""

from __future__ import annotations

import hashlib
import json
from importlib import resources
from pathlib import Path

FORMAT = "swarm_env.pretrained/1"
"""The manifest's format tag; a folder of another format (an older release's) is refused."""
MANIFEST = "pretrained.json"
SHIPPED_FILES = ("config.json", "metrics.json", "mlp.pt", "apg/policy.pt", "ppo/model.zip", "ppo/vecnormalize.pkl")
"""The run-folder files a pretrained folder holds (paths relative to it)."""
MANIFEST_KEYS = ("format", "trained_by", "source_run", "files", "eval_config", "held_out", "figures")


def pretrained_dir() -> Path:
    """The installed package's pretrained folder (``swarm_env/pretrained``)."""
    return Path(str(resources.files("swarm_env") / "pretrained"))


def sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def read_manifest(folder=None) -> dict:
    """pretrained.json of folder (default pretrained_dir()), checked for its format and keys;
    ValueError naming the file and what is wrong."""
    path = Path(folder if folder is not None else pretrained_dir()) / MANIFEST
    if not path.is_file():
        raise ValueError(f"{path} is missing: {path.parent} is not a pretrained folder "
                         "(make one with python -m swarm_env.agents.evaluation.make_pretrained)")
    try:
        manifest = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"{path} is corrupt: not readable JSON ({err})") from None
    if not isinstance(manifest, dict):
        raise ValueError(f"{path} is corrupt: not a JSON object")
    if manifest.get("format") != FORMAT:
        raise ValueError(f"{path} has format {manifest.get('format')!r}, not {FORMAT!r}: pretrained policies "
                         "from another release of swarm_env; install the release they came with, or remake "
                         "them with python -m swarm_env.agents.evaluation.make_pretrained")
    missing = [k for k in MANIFEST_KEYS if k not in manifest]
    if missing:
        raise ValueError(f"{path} is corrupt: it lacks {missing}")
    files = manifest["files"]
    if not isinstance(files, dict) or sorted(files) != sorted(SHIPPED_FILES) or not all(
            isinstance(r, dict) and isinstance(r.get("bytes"), int) and isinstance(r.get("sha256"), str)
            for r in files.values()):
        raise ValueError(f"{path} is corrupt: \"files\" must give bytes and sha256 of each of {list(SHIPPED_FILES)}")
    return manifest


def verify_pretrained(folder=None) -> dict:
    """read_manifest, then every shipped file against its recorded size and sha256; returns the
    manifest. ValueError naming the file: missing, truncated, longer, or other bytes than shipped."""
    folder = Path(folder if folder is not None else pretrained_dir())
    manifest = read_manifest(folder)
    for name, record in manifest["files"].items():
        path = folder / name
        if not path.is_file():
            raise ValueError(f"pretrained file {path} is missing")
        size = path.stat().st_size
        if size < record["bytes"]:
            raise ValueError(f"pretrained file {path} is truncated: {size} of its {record['bytes']} bytes")
        if size > record["bytes"]:
            raise ValueError(f"pretrained file {path} has {size} bytes, not the {record['bytes']} shipped")
        digest = sha256(path)
        if digest != record["sha256"]:
            raise ValueError(f"pretrained file {path} is not the file shipped with {folder / MANIFEST} "
                             f"(sha256 {digest[:12]}..., shipped {record['sha256'][:12]}...): "
                             "replaced by one from another release, or damaged")
    return manifest
