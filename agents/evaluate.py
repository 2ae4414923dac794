"""Evaluation of SwarmHand controllers on a seeded held-out set, and the reports of it.

Every controller meets the same targets: episode j of the held-out set resets a single
``SwarmHandEnv`` (configured as in the run's ``config.json``) with ``seed = EvalConfig.seed + j``
and ``options={"preshape": kind, "aperture": a}``, so targets and starting blocks are
identical across controllers, and disjoint from training's seeds (train.py seeds from 0).
The score of an episode is its final IoU (``info["iou"]`` after the last step).

``evaluate_run(cfg)`` writes report.json, report.md, the PNG figures and a video per class
for the best controller; ``evaluate_image(cfg)`` runs the paper's pipeline on a hand photo
(features -> paper MLP class -> the swarm forms that class's preshape). ``eval.py`` is the
command line over both.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from matplotlib.figure import Figure

from swarm_env import task
from swarm_env.env import SwarmHandEnv
from swarm_env.vision.features import FEATURE_NAMES, analyse, debug_picture
from swarm_env.render import render_frame

CONTROLLERS = ("zero", "random", "mlp", "ppo", "oracle")
"""Controller names eval knows, in report order."""

MLP_FILE = "mlp.pt"
"""The paper MLP in a run folder (agents.mlp.PaperMLP.save); PPO is found by agents.ppo."""
RUN_CONFIG = "config.json"
REPORT_DIR = "report"
"""Default output folder inside the run (train.py's EvalCallback already writes <run>/eval)."""
VIDEO_FPS = 30  # SwarmHandEnv.metadata["render_fps"]


@dataclass(frozen=True)
class EvalConfig:
    """What ``eval.py`` evaluates and where it writes.

    Two modes: with ``image`` None, the controllers are evaluated on the held-out set of
    the run (``run`` required); with ``image`` set, the paper's pipeline runs on that photo
    (``run`` optional: its mlp.pt and env options are used when given).
    """

    run: str | None = None
    """Run folder written by train.py (config.json with the env options under "env",
    mlp.pt, ppo/model.zip, ppo/vecnormalize.pkl). Never modified."""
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
    success_iou: float = 0.8
    """An episode succeeds when its final IoU is at least this."""

    def __post_init__(self):
        for name in ("run", "out", "image"):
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
        if self.image is None:
            if self.run is None:
                raise ValueError("run is required to evaluate controllers (or give image for the photo pipeline)")
        else:
            if self.controllers is not None:
                raise ValueError("controllers do not apply with image: the photo pipeline runs the paper MLP")
            path = Path(self.image)
            if not path.is_file():
                raise ValueError(f"image {self.image!r} does not exist or is not a file")
            if not cv2.haveImageReader(str(path)):
                raise ValueError(f"image {self.image!r} is not an image file OpenCV can read")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


# ---------------------------------------------------------------------------------------
# Run folder and controllers

@dataclass(frozen=True)
class RunFolder:
    """A validated run folder: its path, its config.json ({"train": TrainConfig fields, "env":
    EnvConfig fields}, as train.py writes it) and the env configuration in it."""

    path: Path
    config: dict
    env_config: task.EnvConfig


def load_run(run) -> RunFolder:
    """Read and validate a run folder (read-only). Raises ValueError naming what is wrong."""
    path = Path(run)
    if not path.exists():
        raise ValueError(f"run folder {str(path)!r} does not exist")
    if not path.is_dir():
        raise ValueError(f"run folder {str(path)!r} is not a folder")
    config_path = path / RUN_CONFIG
    if not config_path.is_file():
        raise ValueError(f"run folder {str(path)!r} has no {RUN_CONFIG} (not a train.py run?)")
    try:
        config = json.loads(config_path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"{config_path} is corrupt: not readable JSON ({err})") from None
    if not isinstance(config, dict) or not all(isinstance(config.get(k), dict) for k in ("train", "env")):
        raise ValueError(f"{config_path} is corrupt: expected train.py's JSON object with the "
                         "TrainConfig under \"train\" and the env options under \"env\"")
    try:
        env_config = task.EnvConfig.from_kwargs(**config["env"])
    except (TypeError, ValueError) as err:
        raise ValueError(f"{config_path} has invalid env options: {err}") from None
    return RunFolder(path, config, env_config)


class ZeroController:
    """No force anywhere: the swarm stays a settling block (the floor of the benchmark)."""

    name = "zero"

    def act(self, env) -> np.ndarray:
        return np.zeros(env.unwrapped.config.action_dim, np.float32)


class RandomController:
    """Uniform random region forces in [-1, 1], drawn from its own seeded Generator."""

    name = "random"

    def __init__(self, rng: np.random.Generator):
        self.rng = rng

    def act(self, env) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, env.unwrapped.config.action_dim).astype(np.float32)


def load_paper_mlp(run: RunFolder):
    """The run's paper MLP (agents.mlp.PaperMLP from mlp.pt); FileNotFoundError if it has none,
    ValueError if the file is corrupt."""
    from agents.mlp import PaperMLP

    return PaperMLP.load(run.path / MLP_FILE)


def build_controller(name: str, run: RunFolder, seed: int):
    """The controller called ``name``, loaded from the run where it is learned.

    A learned controller whose artefacts the run lacks raises FileNotFoundError, a corrupt
    one ValueError (both naming the file)."""
    if name == "zero":
        return ZeroController()
    if name == "random":
        return RandomController(np.random.default_rng(seed))
    if name == "oracle":
        from agents.oracle import OracleController

        return OracleController()
    if name == "mlp":
        from agents.mlp import PaperMLPController

        return PaperMLPController(load_paper_mlp(run))
    if name == "ppo":
        from agents.ppo import load_ppo_controller

        return load_ppo_controller(run.path)
    raise ValueError(f"unknown controller {name!r}; choose from {list(CONTROLLERS)}")


def select_controllers(cfg: EvalConfig, run: RunFolder) -> tuple[list, dict[str, str]]:
    """Build the controllers to evaluate; returns them and {name: why skipped}.

    Explicitly requested controllers must have their artefacts (ValueError otherwise); from
    the default list, those whose artefacts are missing are skipped with a printed note."""
    explicit = cfg.controllers is not None
    names = cfg.controllers if explicit else CONTROLLERS
    controllers, skipped = [], {}
    for name in names:
        try:
            controller = build_controller(name, run, cfg.seed)
        except FileNotFoundError as err:
            if explicit:
                raise ValueError(f"controller {name!r} cannot be evaluated: {err}") from None
            print(f"note: skipping controller {name!r}: {err}", flush=True)
            skipped[name] = str(err)
            continue
        trained_on = getattr(controller, "env_config", None)
        if trained_on is not None and trained_on != run.env_config:
            raise ValueError(f"controller {name!r} was trained on another env config than the "
                             f"\"env\" of {run.path / RUN_CONFIG}")
        controllers.append(controller)
    if not controllers:
        raise ValueError("no controller left to evaluate")
    return controllers, skipped


# ---------------------------------------------------------------------------------------
# Episodes

@dataclass(frozen=True)
class EpisodeSpec:
    """One held-out episode: the reset options and seed."""

    kind: str
    aperture: float
    seed: int


@dataclass
class Episode:
    """What one controller did in one episode.

    ious: float64 (T + 1,) IoU after reset and after every step. states: when recorded, the
    particle positions, velocities (float64 (T + 1, N, 2)) and the clipped actions
    (float64 (T + 1, action_dim), zero at reset) for rendering the episode afterwards.
    final_frame: env.render() at the episode end (uint8 (H, W, 3)) when recorded.
    """

    spec: EpisodeSpec
    ious: np.ndarray
    target: task.Target
    states: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    final_frame: np.ndarray | None = None

    @property
    def final_iou(self) -> float:
        return float(self.ious[-1])


def held_out_set(kinds: tuple[str, ...], episodes: int, apertures: tuple[float, ...],
                 seed: int) -> list[EpisodeSpec]:
    """episodes per kind, kind-major; episode i of a kind has apertures[i % len(apertures)];
    the j-th spec overall resets with seed + j."""
    specs = []
    for kind in kinds:
        for i in range(episodes):
            specs.append(EpisodeSpec(kind, apertures[i % len(apertures)], seed + len(specs)))
    return specs


def run_episode(env: SwarmHandEnv, controller, spec: EpisodeSpec, record: bool = False) -> Episode:
    """Reset env to spec, let the controller act for config.max_episode_steps steps."""
    cfg = env.config
    _, info = env.reset(seed=spec.seed, options={"preshape": spec.kind, "aperture": spec.aperture})
    steps = cfg.max_episode_steps
    ious = np.empty(steps + 1)
    ious[0] = info["iou"]
    if record:
        pos = np.empty((steps + 1, cfg.n_particles, 2))
        vel = np.empty_like(pos)
        actions = np.zeros((steps + 1, cfg.action_dim))
        pos[0], vel[0] = env.particles
    for t in range(1, steps + 1):
        action = controller.act(env)
        _, _, _, _, info = env.step(action)
        ious[t] = info["iou"]
        if record:
            pos[t], vel[t] = env.particles
            actions[t] = task.check_actions(action, cfg, 1)[0]
    if not record:
        return Episode(spec, ious, env.target)
    return Episode(spec, ious, env.target, (pos, vel, actions), env.render())


def evaluate_controller(env: SwarmHandEnv, controller, specs: list[EpisodeSpec]) -> list[Episode]:
    """All held-out episodes of one controller; the first episode of each class is recorded."""
    episodes = []
    started = time.perf_counter()
    for spec in specs:
        finals = [e.final_iou for e in episodes if e.spec.kind == spec.kind]
        episodes.append(run_episode(env, controller, spec, record=not finals))
        finals.append(episodes[-1].final_iou)
        if len(finals) == sum(s.kind == spec.kind for s in specs):
            print(f"[{controller.name}] {spec.kind:<10s} {len(finals)} episodes, mean final IoU "
                  f"{np.mean(finals):.3f} ({time.perf_counter() - started:.1f} s so far)", flush=True)
    return episodes


def summarise(episodes: list[Episode], kinds: tuple[str, ...], success_iou: float) -> dict:
    """Final-IoU statistics of one controller: overall and per class."""

    def stats(finals):
        finals = np.asarray(finals)
        return float(finals.mean()), float(finals.std()), float((finals >= success_iou).mean())

    finals = [e.final_iou for e in episodes]
    mean, std, success = stats(finals)
    per_class, per_class_std, per_class_success, per_class_episodes = {}, {}, {}, {}
    for kind in kinds:
        kind_finals = [e.final_iou for e in episodes if e.spec.kind == kind]
        per_class[kind], per_class_std[kind], per_class_success[kind] = stats(kind_finals)
        per_class_episodes[kind] = len(kind_finals)
    return {
        "mean_iou": mean, "std_iou": std, "success_rate": success, "n_episodes": len(finals),
        "per_class": per_class, "per_class_std": per_class_std,
        "per_class_success_rate": per_class_success, "per_class_episodes": per_class_episodes,
        "final_iou": [round(f, 6) for f in finals],
    }


# ---------------------------------------------------------------------------------------
# Output folder, figures, videos

def fresh_dir(path) -> Path:
    """Create path, or path-2, path-3, ... if it exists: an earlier report is never touched."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    candidate, k = path, 1
    while True:
        try:
            candidate.mkdir()
            return candidate
        except FileExistsError:
            k += 1
            candidate = path.with_name(f"{path.name}-{k}")


def _label(frame: np.ndarray, text: str) -> np.ndarray:
    out = frame.copy()
    cv2.putText(out, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return out


def episode_frames(episode: Episode, cfg: task.EnvConfig, title: str) -> list[np.ndarray]:
    """The recorded episode as env frames (the env's own render_frame), labelled per step."""
    pos, vel, actions = episode.states
    return [_label(render_frame(cfg, episode.target, pos[t], vel[t], actions[t]),
                   f"{title}  step {t}  IoU {episode.ious[t]:.2f}") for t in range(len(pos))]


def write_video(frames: list[np.ndarray], stem: Path) -> Path:
    """stem.mp4 (H.264 through imageio-ffmpeg), or stem.gif where ffmpeg fails."""
    import imageio.v2 as imageio

    mp4 = stem.with_suffix(".mp4")
    try:
        with imageio.get_writer(mp4, format="FFMPEG", fps=VIDEO_FPS, codec="libx264",
                                macro_block_size=16, quality=7) as writer:
            for frame in frames:
                writer.append_data(frame)
        return mp4
    except Exception as err:  # ffmpeg missing or failing: the GIF needs only Pillow
        print(f"note: MP4 failed ({err}); writing a GIF instead", flush=True)
        mp4.unlink(missing_ok=True)
        gif = stem.with_suffix(".gif")
        imageio.mimsave(gif, frames, duration=1000.0 / VIDEO_FPS, loop=0)
        return gif


def formation_grid(recorded: dict[str, dict[str, Episode]], kinds, path: Path) -> Path:
    """Rows: classes; columns: controllers; each the env frame at the end of that class's
    first held-out episode (target silhouette under the particles)."""
    names = list(recorded)
    fig = Figure(figsize=(2.3 * len(names), 2.45 * len(kinds)), dpi=110)
    axes = fig.subplots(len(kinds), len(names), squeeze=False)
    for r, kind in enumerate(kinds):
        for c, name in enumerate(names):
            ax = axes[r, c]
            ep = recorded[name][kind]
            ax.imshow(ep.final_frame)
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"{name}: IoU {ep.final_iou:.2f}", fontsize=9)
            if c == 0:
                ax.set_ylabel(f"{kind}\na={ep.spec.aperture:.2f}", fontsize=9)
    fig.suptitle("Final formations (first held-out episode per class)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    return path


def iou_curves(results: dict[str, list[Episode]], kinds, step_seconds: float, path: Path) -> Path:
    """Mean IoU over time per controller with a band of +-1 std across episodes: all
    classes together, then one panel per class."""
    panels = [("all classes", None)] + [(k, k) for k in kinds]
    cols = 3
    rows = math.ceil(len(panels) / cols)
    fig = Figure(figsize=(4.2 * cols, 3.0 * rows), dpi=110)
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax, (title, kind) in zip(axes, panels):
        for name, episodes in results.items():
            curves = np.stack([e.ious for e in episodes if kind is None or e.spec.kind == kind])
            t = np.arange(curves.shape[1]) * step_seconds
            mean, std = curves.mean(axis=0), curves.std(axis=0)
            line, = ax.plot(t, mean, label=name, lw=1.5)
            ax.fill_between(t, np.clip(mean - std, 0, 1), np.clip(mean + std, 0, 1),
                            color=line.get_color(), alpha=0.18, lw=0)
        ax.set_title(f"{title} ({curves.shape[0]} episodes each)", fontsize=9)
        ax.set_xlabel("time [s]", fontsize=8)
        ax.set_ylabel("IoU", fontsize=8)
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
    for ax in axes[len(panels):]:
        ax.set_visible(False)
    axes[0].legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    fig.savefig(path)
    return path


def _md_table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


CONTROLLER_DESCRIPTIONS = {
    "zero": "no force at all (the swarm stays a block)",
    "random": "uniform random actions in [-1, 1], seeded",
    "mlp": ("the paper's controller: features -> 6-5-1 MLP -> body-force class -> that class's static "
            "force pattern (open-loop in the particles)"),
    "oracle": ("closed-loop oracle: sees the target and the particles, assigns particles to target "
               "cells and fits the region forces by least squares (privileged upper reference)"),
}


def _ppo_description(train: dict | None) -> str:
    if not train:
        return "PPO policy"
    dagger = train.get("dagger_rounds", 0)
    text = f"PPO, {train.get('total_timesteps')} env steps"
    if dagger:
        text += (f", warm-started by DAgger imitation of the oracle ({dagger} rounds of "
                 f"{train.get('dagger_episodes')} episodes): the policy learns mostly from the "
                 "privileged oracle, not from reward alone")
    else:
        text += ", from scratch"
    return text


def report_markdown(report: dict) -> str:
    kinds = report["held_out"]["kinds"]
    ev, env = report["eval_config"], report["env_config"]
    out = [f"# SwarmHand evaluation: {report['run']}", "",
           f"Held-out set: {report['held_out']['n_episodes']} episodes per controller "
           f"({ev['episodes']} per class, apertures {list(ev['apertures'])}, reset seeds "
           f"{ev['seed']}..{ev['seed'] + report['held_out']['n_episodes'] - 1}); every controller "
           "meets the same targets and starting blocks.",
           f"Env: {env['n_particles']} particles, region grid {tuple(env['region_grid'])}, "
           f"{env['max_episode_steps']} steps of {report['step_seconds']:.3f} s, "
           f"randomize_pose={env['randomize_pose']}.", "",
           f"## Final IoU (mean ± std over episodes; success rate = share with IoU ≥ {ev['success_iou']})", ""]
    rows = []
    for name, s in report["controllers"].items():
        cells = [f"{s['mean_iou']:.3f} ± {s['std_iou']:.3f} ({100 * s['success_rate']:.0f}%)"]
        cells += [f"{s['per_class'][k]:.3f} ± {s['per_class_std'][k]:.3f} "
                  f"({100 * s['per_class_success_rate'][k]:.0f}%)" for k in kinds]
        rows.append([f"**{name}**" if name == report["best_controller"] else name] + cells)
    out += [_md_table(["controller", "all"] + kinds, rows), ""]
    if report["skipped"]:
        out += ["Skipped: " + "; ".join(f"{n} ({why})" for n, why in report["skipped"].items()), ""]
    out += ["Controllers:", ""]
    for name in report["controllers"]:
        text = _ppo_description(report.get("train_config")) if name == "ppo" else CONTROLLER_DESCRIPTIONS[name]
        out.append(f"- **{name}**: {text}.")
    out += ["", "## The paper MLP's test table (paper: Tilki et al., Y)", ""]
    table = report["mlp_paper_table"]
    if table is None:
        out += ["No mlp.pt in the run: no paper table.", ""]
    else:
        rows = [[k, f"{a:.2f}", f"{t:g}", f"{y:.4f}", f"{p:.4f}", f"{e:.4f}"]
                for k, a, t, y, p, e in zip(table["kinds"], table["apertures"], table["target"],
                                            table["output"], table["paper_y"], table["abs_error"])]
        out += [_md_table(["kind", "aperture", "class", "this MLP", "paper Y", "abs. error"], rows), "",
                f"Largest error {table['max_abs_error']:.4f}; all within 0.25: {table['all_within_0.25']}.", ""]
    out += ["## Figures", "", "![final formations](formations.png)", "", "![IoU over time](iou_curves.png)", ""]
    if report["videos"]:
        out += [f"## Videos ({report['best_controller']}, the best controller by mean final IoU)", ""]
        out += [f"- {kind}: [{p}]({p})" for kind, p in report["videos"].items()]
        out.append("")
    return "\n".join(out)


def _json_default(value):
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def _write_json(path: Path, data: dict) -> None:
    path.write_text(json.dumps(data, indent=2, default=_json_default) + "\n")


# ---------------------------------------------------------------------------------------
# The two modes

def evaluate_run(cfg: EvalConfig) -> dict:
    """Evaluate the controllers on the run's held-out set and write the report folder.

    Everything is loaded and validated before the output folder is created. Returns the
    report (as written to report.json) with "out" added."""
    run = load_run(cfg.run)
    controllers, skipped = select_controllers(cfg, run)
    env_cfg = run.env_config
    table = None
    if (run.path / MLP_FILE).is_file():
        from agents.mlp import paper_table

        table = paper_table(load_paper_mlp(run))
    out = fresh_dir(cfg.out if cfg.out is not None else run.path / REPORT_DIR)
    print(f"evaluating {[c.name for c in controllers]} on {cfg.episodes} episodes x "
          f"{len(env_cfg.preshapes)} classes -> {out}", flush=True)
    specs = held_out_set(env_cfg.preshapes, cfg.episodes, cfg.apertures, cfg.seed)
    env = SwarmHandEnv(render_mode="rgb_array", config=env_cfg)
    results, seconds = {}, {}
    for controller in controllers:
        started = time.perf_counter()
        results[controller.name] = evaluate_controller(env, controller, specs)
        seconds[controller.name] = time.perf_counter() - started
    summaries = {name: summarise(eps, env_cfg.preshapes, cfg.success_iou) for name, eps in results.items()}
    best = max(summaries, key=lambda n: summaries[n]["mean_iou"])
    recorded = {name: {e.spec.kind: e for e in eps if e.states is not None} for name, eps in results.items()}
    figures = {"formations": formation_grid(recorded, env_cfg.preshapes, out / "formations.png").name,
               "iou_curves": iou_curves(results, env_cfg.preshapes, env_cfg.step_seconds,
                                        out / "iou_curves.png").name}
    videos = {}
    if cfg.video:
        for kind, episode in recorded[best].items():
            frames = episode_frames(episode, env_cfg, f"{best} / {kind} a={episode.spec.aperture:.2f}")
            videos[kind] = write_video(frames, out / f"video_{best}_{kind}").name
    report = {
        "run": str(run.path),
        "eval_config": cfg.to_dict(),
        "env_config": env_cfg.to_dict(),
        "train_config": run.config.get("train"),
        "step_seconds": env_cfg.step_seconds,
        "held_out": {"kinds": list(env_cfg.preshapes), "n_episodes": len(specs),
                     "episodes": [dataclasses.asdict(s) for s in specs]},
        "controllers": summaries,
        "skipped": skipped,
        "best_controller": best,
        "mlp_paper_table": table,
        "figures": figures,
        "videos": videos,
        "timing_s": {name: round(s, 3) for name, s in seconds.items()},
    }
    _write_json(out / "report.json", report)
    (out / "report.md").write_text(report_markdown(report))
    print("\n" + _md_table(["controller", "mean final IoU", "success"],
                           [[n, f"{s['mean_iou']:.3f} ± {s['std_iou']:.3f}", f"{100 * s['success_rate']:.0f}%"]
                            for n, s in summaries.items()]), flush=True)
    print(f"wrote {out / 'report.md'}", flush=True)
    return {**report, "out": str(out)}


def evaluate_image(cfg: EvalConfig) -> dict:
    """The paper's pipeline on a hand photo: features -> paper MLP class -> the swarm forms
    that class's preshape (aperture from the features) under the paper MLP controller.

    Writes features_debug.png (mask | edges | skeleton | fitted branches), formation.png, the
    video and image_report.json. The MLP is the run's mlp.pt when run is given, else
    train_paper_mlp(seed=0)."""
    from agents.mlp import BODY_FORCE_CLASS, PaperMLPController, train_paper_mlp

    info = analyse(cfg.image)
    features = info["features"]
    if cfg.run is not None:
        run = load_run(cfg.run)
        try:
            model = load_paper_mlp(run)
        except FileNotFoundError as err:
            raise ValueError(f"the photo pipeline needs the run's paper MLP: {err}") from None
        env_cfg, source = run.env_config, str(run.path / MLP_FILE)
    else:
        print("training the paper MLP (seed 0)...", flush=True)
        model, env_cfg, source = train_paper_mlp(seed=0), task.EnvConfig(), "train_paper_mlp(seed=0)"
    value = float(model.predict(features)[0])
    kind = model.classify(features)[0]
    aperture = float(features[FEATURE_NAMES.index("aperture")])
    if cfg.out is not None:
        out_base = Path(cfg.out)
    else:
        out_base = Path(cfg.run) / f"{REPORT_DIR}-image" if cfg.run is not None else Path(f"{REPORT_DIR}-image")
    out = fresh_dir(out_base)
    print(f"{cfg.image}: features {np.round(features, 3).tolist()} -> MLP {value:.3f} -> {kind} "
          f"(aperture {aperture:.2f}) -> {out}", flush=True)
    if not cv2.imwrite(str(out / "features_debug.png"), debug_picture(info)):
        raise ValueError(f"could not write {out / 'features_debug.png'}")
    env = SwarmHandEnv(render_mode="rgb_array", config=env_cfg)
    controller = PaperMLPController(model)
    episode = run_episode(env, controller, EpisodeSpec(kind, aperture, cfg.seed), record=True)
    env_class = model.classify(episode.target.features)[0]
    cv2.imwrite(str(out / "formation.png"), cv2.cvtColor(episode.final_frame, cv2.COLOR_RGB2BGR))
    video = None
    if cfg.video:
        frames = episode_frames(episode, env_cfg, f"photo -> {kind} a={aperture:.2f}")
        video = write_video(frames, out / f"video_{kind}").name
    report = {
        "image": cfg.image,
        "features": {n: float(v) for n, v in zip(FEATURE_NAMES, features)},
        "mlp": source,
        "mlp_output": value,
        "class": kind,
        "body_force_class": BODY_FORCE_CLASS[kind],
        "aperture": aperture,
        "env_target_class": env_class,
        "final_iou": episode.final_iou,
        "iou": [round(float(v), 6) for v in episode.ious],
        "eval_config": cfg.to_dict(),
        "env_config": env_cfg.to_dict(),
        "files": {"debug": "features_debug.png", "formation": "formation.png", "video": video},
    }
    _write_json(out / "image_report.json", report)
    print(f"final IoU {episode.final_iou:.3f}; wrote {out}", flush=True)
    return {**report, "out": str(out)}


def evaluate(cfg: EvalConfig) -> dict:
    """evaluate_image when cfg.image is set, else evaluate_run."""
    return evaluate_image(cfg) if cfg.image is not None else evaluate_run(cfg)
