"""The vision sweep's report folder: every file the report names is written and readable."""

import json

import cv2
import numpy as np

from swarm_env.agents.evaluation import vision_sweep
from swarm_env.agents.training.paper_mlp import train_paper_mlp


def test_report_names_the_files_it_writes(tmp_path):
    """A tiny dev sweep (60 images of seed 0, with misreads among them, so the gallery is drawn):
    sweep.json lists the confusion matrices and the gallery, each exists, and the gallery is a
    JPEG with one row of tiles per misread image shown."""
    report = vision_sweep.run("dev", n=60, project_n=0, seed=0, out=tmp_path, model=train_paper_mlp(seed=0))
    saved = json.loads((tmp_path / "sweep.json").read_text())
    assert saved["independent"]["files"] == report["independent"]["files"]
    files = report["independent"]["files"]
    assert set(files) == {"confusion_json", "confusion_png", "failures_jpg"}
    for name in files.values():
        if name is not None:
            assert (tmp_path / name).is_file(), name
    assert json.loads((tmp_path / files["confusion_json"]).read_text())["pattern"] == \
        report["independent"]["confusion_pattern"]
    gallery = files["failures_jpg"]
    assert gallery is not None, report["independent"]["confusion_pattern"]
    assert (tmp_path / gallery).read_bytes()[:3] == b"\xff\xd8\xff"  # JPEG's start of image
    image = cv2.imread(str(tmp_path / gallery))
    assert image is not None and image.shape[0] % vision_sweep.TILE == 0
    assert image.shape[1] == 5 * vision_sweep.TILE and np.any(image)
