"""The two modes of ``eval.py``: controllers on a run's held-out set, or a hand photo as the target.

``evaluate_run(cfg)`` runs the controllers on the held-out set (``swarm_env.agents.evaluation.episodes``:
episode j resets a single ``SwarmHandEnv``, configured as in the run's ``config.json``, with
``seed = EvalConfig.seed + j``, so targets and starting blocks are identical across
controllers and disjoint from training's seeds, which start at 0) and summarises them;
``evaluate_image(cfg)`` runs the paper's pipeline on a hand photo (features -> paper MLP class
-> the swarm forms that class's preshape). Both hand their results to
``swarm_env.agents.evaluation.reporting``, which writes the files (report.json, report.md, figures,
videos). ``eval.py`` is the command line over both.
"""


from __future__ import annotations

import dataclasses
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from swarm_env.agents.evaluation import reporting
from swarm_env.agents.evaluation.pretrained import pretrained_dir, verify_pretrained
from swarm_env.agents.evaluation.episodes import (EpisodeSpec, evaluate_controller, held_out_hands, held_out_set,
                                                  run_episode, summarise)
from swarm_env.agents.evaluation.runs import (CONTROLLERS, LEARNED, LEARNED_VIA, MLP_FILE, RUN_CONFIG, TRAINED_FROM,
                                    RunFolder, build_controller, load_paper_mlp, load_run, load_runs,
                                    observed_env_config)
from swarm_env import task
from swarm_env.env import SwarmHandEnv
from swarm_env.vision.features import FEATURE_NAMES, LOW_CONFIDENCE, analyse

IMAGE_CONTROLLERS = ("mlp", "oracle", "ppo", "apg", "dagger")
"""Controllers of the --image episode: mlp (the paper's path, the default), oracle, and the
run's learned policies ppo (from reward alone, model-free), apg (from reward, through the
simulator's gradients) and dagger (imitation of the oracle)."""
TARGETS = ("preshapes", "hands")
"""EvalConfig.targets: the held-out set's targets."""
REPORT_DIR = "report"
"""Default output folder inside the run (train.py's EvalCallback already writes <run>/eval)."""


@dataclass(frozen=True)
class EvalConfig:
    """What ``eval.py`` evaluates and where it writes.

    Two modes: with ``image`` None, the controllers are evaluated on the held-out set of
    the run (``run`` required); with ``image`` set, the paper's pipeline runs on that photo
    (``run`` optional: its mlp.pt and env options are used when given).
    """

    run: str | tuple[str, ...] | None = None
    """Run folder written by train.py (config.json with the env options under "env", mlp.pt,
    ppo/, apg/, dagger/), or several (a sequence) whose controllers join one report: each learned
    controller comes from the first run listed that has it (e.g. ``("runs/all_seed0",
    "runs/dagger_seed0")`` for mlp and ppo from the first, dagger from the second); all must
    have the same env options. Never modified."""
    controllers: tuple[str, ...] | None = None
    """Controllers to evaluate, from CONTROLLERS (a comma-separated string is accepted).
    None: all of CONTROLLERS, skipping (with a printed note) those whose artefacts the run
    lacks; a controller named explicitly whose artefacts are missing is an error."""
    episodes: int = 8
    """Held-out episodes per preshape class."""
    apertures: tuple[float, ...] = (0.1, 0.3, 0.6, 0.9)
    """Apertures of the held-out set, cycled over a class's episodes (episode i of a class
    gets apertures[i % len]); off the paper MLP's training apertures (0.2, 0.5, 0.8)."""
    seed: int = 10_000
    """Reset seed of held-out episode 0 (episode j uses seed + j), and the seed of the random
    controller and of the --image episode."""
    out: str | None = None
    """Output folder. None: <run>/report (held-out mode), <run>/report-image or ./report-image
    (image mode). An existing folder is never reused: "-2", "-3", ... is appended."""
    video: bool = True
    """Write the videos (MP4, GIF if ffmpeg fails)."""
    image: str | None = None
    """A hand photo: run the paper pipeline on it instead of the held-out evaluation."""
    controller: str = "mlp"
    """Controller of the image episode, from IMAGE_CONTROLLERS: "mlp" (the paper's path: the
    MLP's class of the photo's features -> that class's force pattern), "oracle", "ppo", "apg"
    or "dagger" (these three need run)."""
    success_iou: float = 0.8
    """An episode succeeds when its final IoU is at least this."""
    targets: str = "preshapes"
    """Targets of the held-out set (TARGETS): "preshapes", the canonical preshapes the learners
    train on (held_out_set); "hands", silhouettes of the independent hand renderer
    (swarm_env.vision.handgen, held_out_hands: rotated, proportioned and placed at random, with
    or without forearm), which no learner trains on: how far a controller generalises. Reports
    go to <run>/report-hands unless out is given."""
    pretrained: bool = False
    """Evaluate the policies shipped in the package (swarm_env/pretrained: the paper MLP, APG and
    PPO of one run, checked against its manifest pretrained.json first) as the run; exclusive
    with run. Reports go to ./report-pretrained (./report-pretrained-image) unless out is given."""

    def __post_init__(self):
        if not isinstance(self.pretrained, bool):
            raise ValueError(f"pretrained must be True or False, got {self.pretrained!r}")
        if self.pretrained:
            if self.run is not None:
                raise ValueError("pretrained and run are exclusive: pretrained evaluates the policies "
                                 "shipped in the package, run a train.py run folder")
            object.__setattr__(self, "run", str(pretrained_dir()))
        if self.run is not None and not isinstance(self.run, (str, Path)):
            runs = tuple(self.run)
            if not runs:
                raise ValueError("run must name at least one run folder")
            if any(not isinstance(r, (str, Path)) or not str(r) for r in runs):
                raise ValueError(f"run must be non-empty paths, got {self.run!r}")
            if len(set(map(str, runs))) != len(runs):
                raise ValueError(f"run lists a run folder twice: {[str(r) for r in runs]}")
            object.__setattr__(self, "run", str(runs[0]) if len(runs) == 1 else tuple(map(str, runs)))
        for name in ("out", "image") if isinstance(self.run, tuple) else ("run", "out", "image"):
            value = getattr(self, name)
            if value is not None:
                if not isinstance(value, (str, Path)) or not str(value):
                    raise ValueError(f"{name} must be a non-empty path or None, got {value!r}")
                object.__setattr__(self, name, str(value))
        names = self.controllers
        if names is not None:
            if isinstance(names, str):
                names = [n.strip() for n in names.split(",")]
            names = tuple(names)
            if not names or any(not isinstance(n, str) or not n for n in names):
                raise ValueError(f"controllers must name at least one controller, got {self.controllers!r}")
            unknown = [n for n in names if n not in CONTROLLERS]
            if unknown:
                raise ValueError(f"unknown controller(s) {unknown}; choose from {list(CONTROLLERS)}")
            if len(set(names)) != len(names):
                raise ValueError(f"controllers lists a controller twice: {list(names)}")
            object.__setattr__(self, "controllers", names)
        for name in ("episodes", "seed"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise ValueError(f"{name} must be an integer, got {value!r}")
            object.__setattr__(self, name, int(value))
        if self.episodes < 1:
            raise ValueError(f"episodes must be >= 1, got {self.episodes}")
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0, got {self.seed}")
        try:
            apertures = tuple(float(a) for a in self.apertures)
        except (TypeError, ValueError):
            raise ValueError(f"apertures must be a sequence of numbers, got {self.apertures!r}") from None
        if not apertures or not all(0.0 <= a <= 1.0 for a in apertures):
            raise ValueError(f"apertures must be one or more numbers in [0, 1], got {self.apertures!r}")
        object.__setattr__(self, "apertures", apertures)
        if not isinstance(self.video, bool):
            raise ValueError(f"video must be True or False, got {self.video!r}")
        if isinstance(self.success_iou, bool) or not isinstance(self.success_iou, (int, float)) \
                or not 0.0 < self.success_iou <= 1.0:
            raise ValueError(f"success_iou must be a number in (0, 1], got {self.success_iou!r}")
        if self.controller not in IMAGE_CONTROLLERS:
            raise ValueError(f"unknown image controller {self.controller!r}; choose from {list(IMAGE_CONTROLLERS)}")
        if self.targets not in TARGETS:
            raise ValueError(f"targets must be one of {TARGETS}, got {self.targets!r}")
        if self.image is not None and self.targets != "preshapes":
            raise ValueError("targets applies to the held-out mode; image gives its own target")
        if self.image is None:
            if self.run is None:
                raise ValueError("run is required to evaluate controllers (or give image for the photo pipeline)")
            if self.controller != "mlp":
                raise ValueError("controller applies with image only; the held-out mode takes controllers")
        else:
            if self.controller in LEARNED and self.controller != "mlp" and self.run is None:
                raise ValueError(f"controller {self.controller!r} needs run (the run folder it was trained in) "
                                 "or pretrained")
            if self.controllers is not None:
                raise ValueError("controllers do not apply with image: the photo pipeline runs the paper MLP")
            if isinstance(self.run, tuple):
                raise ValueError("the photo pipeline takes one run folder (its paper MLP), got several")
            path = Path(self.image)
            if not path.is_file():
                raise ValueError(f"image {self.image!r} does not exist or is not a file")
            if not cv2.haveImageReader(str(path)):
                raise ValueError(f"image {self.image!r} is not an image file OpenCV can read")

    @property
    def runs(self) -> tuple[str, ...]:
        """The run folders, in order (one or more; none in image mode without a run)."""
        if self.run is None:
            return ()
        return self.run if isinstance(self.run, tuple) else (self.run,)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


# ---------------------------------------------------------------------------------------
# Run folder and controllers

def select_controllers(cfg: EvalConfig, runs: list[RunFolder]) -> tuple[list, dict[str, str]]:
    """Build the controllers to evaluate; returns them and {name: why skipped}. Each controller
    gets ``run``: the run folder it was loaded from (None for those not learned).

    A learned controller comes from the first run that has it. Explicitly requested
    controllers must have their artefacts (ValueError otherwise); from the default list, those
    whose artefacts are missing are skipped with a printed note."""
    explicit = cfg.controllers is not None
    names = cfg.controllers if explicit else CONTROLLERS
    controllers, skipped = [], {}
    for name in names:
        controller, missing = None, []
        for run in runs if name in LEARNED else runs[:1]:
            try:
                controller = build_controller(name, run, cfg.seed)
            except FileNotFoundError as err:
                missing.append(str(err))
                continue
            controller.run = str(run.path) if name in LEARNED else None
            break
        if controller is None:
            why = "; ".join(missing)
            if explicit:
                raise ValueError(f"controller {name!r} cannot be evaluated: {why}") from None
            print(f"note: skipping controller {name!r}: {why}", flush=True)
            skipped[name] = why
            continue
        trained_on = getattr(controller, "env_config", None)
        if trained_on is not None and not task.same_task(trained_on, runs[0].env_config):
            raise ValueError(f"controller {name!r} was trained on another env config than the "
                             f"\"env\" of {Path(controller.run) / RUN_CONFIG}")
        if controller.trained_from not in TRAINED_FROM:
            raise ValueError(f"controller {name!r} says it learned from {controller.trained_from!r}, "
                             f"not one of {TRAINED_FROM}")
        if controller.learned_via not in LEARNED_VIA:
            raise ValueError(f"controller {name!r} says it learned via {controller.learned_via!r}, "
                             f"not one of {LEARNED_VIA}")
        controllers.append(controller)
    if not controllers:
        raise ValueError("no controller left to evaluate")
    return controllers, skipped


def evaluate_run(cfg: EvalConfig) -> dict:
    """Evaluate the controllers on the run's held-out set and write the report folder
    (swarm_env.agents.evaluation.reporting.write_run_report).

    Everything is loaded and validated before the output folder is created. Returns the
    report (as written to report.json) with "out" added."""
    manifest = verify_pretrained(cfg.run) if cfg.pretrained else None
    runs = load_runs(cfg.runs)
    run = runs[0]
    controllers, skipped = select_controllers(cfg, runs)
    env_cfg = run.env_config
    table = None
    # The table of the evaluated MLP, else of the first run that has one.
    mlp_run = next((c.run for c in controllers if c.name == "mlp"), None)
    with_mlp = [r for r in runs if str(r.path) == mlp_run] or [r for r in runs if (r.path / MLP_FILE).is_file()]
    if with_mlp:
        from swarm_env.agents.training.paper_mlp import paper_table

        table = paper_table(load_paper_mlp(with_mlp[0]))
    suffix = "-hands" if cfg.targets == "hands" else ""
    default_out = Path(f"{REPORT_DIR}-pretrained{suffix}") if cfg.pretrained else run.path / f"{REPORT_DIR}{suffix}"
    out = reporting.fresh_dir(cfg.out if cfg.out is not None else default_out)
    print(f"evaluating {[c.name for c in controllers]} on {cfg.episodes} episodes x "
          f"{len(env_cfg.preshapes)} classes ({cfg.targets}) -> {out}", flush=True)
    held_out = held_out_hands if cfg.targets == "hands" else held_out_set
    specs = held_out(env_cfg.preshapes, cfg.episodes, cfg.apertures, cfg.seed)
    results, seconds = {}, {}
    for controller in controllers:
        started = time.perf_counter()
        # the same task for every controller, each observing it as it trained (APG: the velocity map)
        env = SwarmHandEnv(render_mode="rgb_array", config=observed_env_config(controller, env_cfg))
        results[controller.name] = evaluate_controller(env, controller, specs)
        seconds[controller.name] = time.perf_counter() - started
    # What trained each controller and how, where it came from, and on which backend (the learned ones).
    summaries = {c.name: {**summarise(results[c.name], env_cfg.preshapes, cfg.success_iou),
                          "trained_from": c.trained_from, "learned_via": c.learned_via, "run": c.run,
                          "backend": getattr(c, "backend", None)}
                 for c in controllers}
    report = {
        "run": str(run.path),
        "runs": {str(r.path): r.config.get("train") for r in runs},
        "eval_config": cfg.to_dict(),
        "env_config": env_cfg.to_dict(),
        "train_config": run.config.get("train"),
        "step_seconds": env_cfg.step_seconds,
        "held_out": {"kinds": list(env_cfg.preshapes), "targets": cfg.targets, "n_episodes": len(specs),
                     "episodes": [dataclasses.asdict(s) for s in specs]},
        "controllers": summaries,
        "skipped": skipped,
        "best_controller": max(summaries, key=lambda n: summaries[n]["mean_iou"]),
        "mlp_paper_table": table,
        "timing_s": {name: round(s, 3) for name, s in seconds.items()},
    }
    if manifest is not None:  # what the shipped policies are, and what they scored when made
        report["pretrained"] = {"trained_by": manifest["trained_by"], "source_run": manifest["source_run"],
                                "recorded_mean_iou": {n: f["mean_iou"] for n, f in manifest["figures"].items()}}
    report = reporting.write_run_report(out, report, results, env_cfg, video=cfg.video)
    return {**report, "out": str(out)}


def image_controller(cfg: EvalConfig, run: RunFolder | None):
    """The controller of the image episode, its env config and its source (what it is).

    mlp is the run's mlp.pt, or train_paper_mlp(seed=0) without a run; oracle needs nothing;
    ppo, apg and dagger are the run's policies (ppo/, apg/, dagger/).
    Missing artefacts raise ValueError naming them."""
    env_cfg = run.env_config if run is not None else task.EnvConfig()
    name = cfg.controller
    if name == "mlp":
        from swarm_env.agents.controllers.mlp import PaperMLPController
        from swarm_env.agents.training.paper_mlp import train_paper_mlp

        if run is None:
            print("training the paper MLP (seed 0)...", flush=True)
            return PaperMLPController(train_paper_mlp(seed=0)), env_cfg, "train_paper_mlp(seed=0)"
        try:
            return PaperMLPController(load_paper_mlp(run)), env_cfg, str(run.path / MLP_FILE)
        except FileNotFoundError as err:
            raise ValueError(f"controller 'mlp' needs the run's paper MLP: {err}") from None
    if name == "oracle":
        from swarm_env.agents.controllers.oracle import OracleController

        return OracleController(), env_cfg, "oracle (privileged: reads the target mask)"
    try:
        controller = build_controller(name, run, cfg.seed)  # SB3 or RLlib, as the run trained
    except FileNotFoundError as err:
        raise ValueError(f"controller {name!r} is not available in {run.path}: {err}") from None
    return controller, observed_env_config(controller, env_cfg), f"{name} policy of {run.path}"


def low_confidence_warning(info: dict) -> str | None:
    """What to tell the user when the vision pipeline is unsure of a reading (``analyse``'s
    confidence below LOW_CONFIDENCE: about half of such readings are misread), else None."""
    if info["confidence"] >= LOW_CONFIDENCE:
        return None
    return (f"the vision reading is unsure (confidence {info['confidence']:.2f} < {LOW_CONFIDENCE}: "
            f"segmentation {info['segmentation_margin']:.2f}, decision {info['decision_margin']:.2f}); "
            "the features and the silhouette may be wrong: check features_debug.png")


def evaluate_image(cfg: EvalConfig) -> dict:
    """A hand photo as the swarm's target: the photo goes through the vision pipeline, its
    features fill the observation and its segmented silhouette is the target
    (``reset(options={"target_image": ...})``); the chosen controller (cfg.controller) forms it.

    With mlp (the paper's path) the MLP classifies the photo's features and the swarm gets
    that class's force pattern. The score is the final IoU against the photo's own silhouette.
    Writes (swarm_env.agents.evaluation.reporting.write_image_report) side_by_side.png (photo | vision stages |
    target | final formation), features_debug.png, formation.png, the video and
    image_report.json."""
    from swarm_env.agents.controllers.mlp import BODY_FORCE_CLASS

    info = analyse(cfg.image)
    features = info["features"]
    unsure = low_confidence_warning(info)
    if unsure:
        print(f"warning: {unsure}", file=sys.stderr, flush=True)
    if cfg.pretrained:
        verify_pretrained(cfg.run)
    run = load_run(cfg.run) if cfg.run is not None else None
    controller, env_cfg, source = image_controller(cfg, run)
    if cfg.out is not None:
        out_base = Path(cfg.out)
    elif cfg.pretrained:
        out_base = Path(f"{REPORT_DIR}-pretrained-image")
    else:
        out_base = Path(cfg.run) / f"{REPORT_DIR}-image" if cfg.run is not None else Path(f"{REPORT_DIR}-image")
    out = reporting.fresh_dir(out_base)
    aperture = float(features[FEATURE_NAMES.index("aperture")])
    print(f"{cfg.image}: features {np.round(features, 3).tolist()} -> {cfg.controller} -> {out}", flush=True)
    env = SwarmHandEnv(render_mode="rgb_array", config=env_cfg)
    episode = run_episode(env, controller, EpisodeSpec(task.IMAGE_KIND, aperture, cfg.seed), record=True,
                          options={"target_image": cfg.image})
    report = {
        "image": cfg.image,
        "features": {n: float(v) for n, v in zip(FEATURE_NAMES, features)},
        "vision_confidence": float(info["confidence"]),
        "vision_warning": unsure,
        "controller": cfg.controller,
        "controller_source": source,
        "aperture": aperture,
        "final_iou": episode.final_iou,
        "iou_against": "the photo's segmented silhouette, placed and area-matched by the env",
        "iou": [round(float(v), 6) for v in episode.ious],
        "eval_config": cfg.to_dict(),
        "env_config": env_cfg.to_dict(),
    }
    if cfg.controller == "mlp":
        kind = controller.predicted_kind
        report.update({"mlp_output": float(controller.model.predict(features)[0]), "class": kind,
                       "body_force_class": BODY_FORCE_CLASS[kind]})
    report = reporting.write_image_report(out, report, info, episode, env_cfg, video=cfg.video)
    return {**report, "out": str(out)}


def evaluate(cfg: EvalConfig) -> dict:
    """evaluate_image when cfg.image is set, else evaluate_run."""
    return evaluate_image(cfg) if cfg.image is not None else evaluate_run(cfg)
