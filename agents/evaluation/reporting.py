"""Reports of an evaluation: the output folder, figures, videos, markdown and JSON.

``swarm_env.agents.evaluation.evaluate`` runs the episodes and summarises them; ``write_run_report`` and
``write_image_report`` turn its results into files. Nothing here runs an env.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np
from matplotlib.figure import Figure

from swarm_env import task
from swarm_env.agents.training.config import POLICY_BEFORE_CONV
from swarm_env.render import render_frame
from swarm_env.vision.features import debug_picture

if TYPE_CHECKING:  # swarm_env.agents.evaluation.evaluate imports this module
    from swarm_env.agents.evaluation.episodes import Episode

VIDEO_FPS = 30  # SwarmHandEnv.metadata["render_fps"]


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


TRAINED_FROM_TEXT = {"reward": "the env's reward alone", "oracle": "imitation of the privileged oracle",
                     "paper": "the paper's training set", "none": "nothing (not learned)"}


def _apg_description(train: dict) -> str:
    """What the run's apg policy is, from its TrainConfig's "apg" fields."""
    a = train.get("apg") or {}
    modes = a.get("action_modes", 0)
    kind = ("SHAC (short-horizon analytic policy gradient with a learned value closing each window)"
            if a.get("critic") else "short-horizon analytic policy gradient (APG)")
    text = (f"{kind} from the reward, back-propagated through the SPH engine's exact adjoint "
            f"(swarm_env.diff): {a.get('env_steps')} env steps, {a.get('num_envs')} envs, windows of "
            f"{a.get('window')} env steps, decisions every {a.get('action_repeat')}, "
            + (f"actions: {modes} x {modes} force modes per component" if modes else "actions: the raw region forces"))
    if a.get("policy", POLICY_BEFORE_CONV) == "conv":
        velocity = a.get("observe_velocity") or (train.get("env") or {}).get("velocity_in_obs")
        maps = "occupancy, target and velocity maps" if velocity else "occupancy and target maps"
        text += f"; a convolutional policy ({a.get('conv_channels')} channels) on the {maps}"
    else:
        text += f"; an MLP policy ({'-'.join(map(str, a.get('net_arch', ())))} {a.get('activation')}) on the flat observation"
    if a.get("train_preshapes"):
        text += f"; trained on the kinds {', '.join(a['train_preshapes'])} (uniform over the list)"
    if a.get("distance_weight"):
        text += f"; loss plus {a['distance_weight']} x the change of the particles' mean distance to the target"
    if a.get("transport_weight"):
        text += (f"; loss plus {a['transport_weight']} x the change of the swarm's optimal-transport "
                 "distance to the target")
    return text


def _policy_description(name: str, train: dict | None, trained_from: str) -> str:
    """What the run's ppo, apg or dagger policy is, from the run's TrainConfig fields."""
    if not train:
        return f"{name} policy"
    if name == "apg":
        return _apg_description(train)
    if name == "ppo" and trained_from == "oracle":
        return (f"PPO warm-started by DAgger imitation of the oracle ({train.get('dagger_rounds')} rounds; "
                "a run from before PPO and DAgger were separated): it learned mostly from the oracle")
    if name == "dagger":
        return (f"DAgger imitation of the privileged oracle ({train.get('dagger_rounds')} rounds of "
                f"{train.get('dagger_episodes')} episodes, each visited observation labelled with the "
                "oracle's action): an imitation baseline, not reinforcement learning")
    if train.get("backend") == "rllib":
        text = (f"PPO on Ray RLlib from the reward alone ({train.get('num_env_runners')} env runners, "
                f"{train.get('num_envs')} envs in all), {train.get('total_timesteps')} env steps, "
                "actions: the raw region forces")
    else:
        modes = train.get("action_modes", 0)
        repeat = train.get("action_repeat", 1)
        steps = (f"{train.get('total_timesteps')} env steps" if repeat == 1 else
                 f"{train.get('total_timesteps')} decisions, each held for {repeat} env steps")
        text = (f"PPO from the reward alone, {steps}, "
                f"{train.get('num_envs')} envs, " + (f"actions: {modes} x {modes} force modes per component"
                                                      if modes else "actions: the raw region forces"))
    if train.get("use_sde"):
        text += ", gSDE exploration"
    env = train.get("env") or {}
    if env.get("target_in_obs") or env.get("randomize_pose"):
        text += "; the policy observes the target map (env option)"
    if env.get("velocity_in_obs"):
        text += "; the policy observes the velocity map (env option)"
    if env.get("reward_shaping"):
        text += f"; reward with the distance shaping term (weight {env['reward_shaping']})"
    return text


def report_markdown(report: dict) -> str:
    kinds = report["held_out"]["kinds"]
    ev, env = report["eval_config"], report["env_config"]
    out = [f"# SwarmHand evaluation: {', '.join(report['runs'])}", "",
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
        cells = [s["trained_from"], s.get("learned_via") or "-",
                 f"{s['mean_iou']:.3f} ± {s['std_iou']:.3f} ({100 * s['success_rate']:.0f}%)"]
        cells += [f"{s['per_class'][k]:.3f} ± {s['per_class_std'][k]:.3f} "
                  f"({100 * s['per_class_success_rate'][k]:.0f}%)" for k in kinds]
        rows.append([f"**{name}**" if name == report["best_controller"] else name] + cells)
    out += [_md_table(["controller", "trained from", "learned via", "all"] + kinds, rows), ""]
    if report["skipped"]:
        out += ["Skipped: " + "; ".join(f"{n} ({why})" for n, why in report["skipped"].items()), ""]
    out += ["Controllers (trained from: reward = the env's reward alone, model-free (PPO) or through the "
            "simulator's gradients (APG); oracle = imitation of the privileged oracle; paper = the paper's "
            "training set; none = not learned):", ""]
    for name, s in report["controllers"].items():
        if name in ("ppo", "apg", "dagger"):
            text = f"{_policy_description(name, report['runs'].get(s['run']), s['trained_from'])} (from {s['run']})"
        else:
            text = CONTROLLER_DESCRIPTIONS[name]
        out.append(f"- **{name}** (trained from {TRAINED_FROM_TEXT[s['trained_from']]}): {text}.")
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



def write_run_report(out: Path, report: dict, results: dict[str, list[Episode]],
                     env_cfg: task.EnvConfig, video: bool) -> dict:
    """Write the held-out evaluation into out: formations.png, iou_curves.png, a video per class
    of the report's best controller (when video), report.json and report.md; print the table.

    report: swarm_env.agents.evaluation.evaluate.evaluate_run's summary; results: each controller's episodes (the
    first of each class recorded). Returns report with "figures" and "videos" added."""
    kinds, best = env_cfg.preshapes, report["best_controller"]
    recorded = {name: {e.spec.kind: e for e in eps if e.states is not None} for name, eps in results.items()}
    figures = {"formations": formation_grid(recorded, kinds, out / "formations.png").name,
               "iou_curves": iou_curves(results, kinds, env_cfg.step_seconds, out / "iou_curves.png").name}
    videos = {}
    if video:
        for kind, episode in recorded[best].items():
            frames = episode_frames(episode, env_cfg, f"{best} / {kind} a={episode.spec.aperture:.2f}")
            videos[kind] = write_video(frames, out / f"video_{best}_{kind}").name
    report = {**report, "figures": figures, "videos": videos}
    _write_json(out / "report.json", report)
    (out / "report.md").write_text(report_markdown(report))
    print("\n" + _md_table(["controller", "mean final IoU", "success"],
                           [[n, f"{s['mean_iou']:.3f} ± {s['std_iou']:.3f}", f"{100 * s['success_rate']:.0f}%"]
                            for n, s in report["controllers"].items()]), flush=True)
    print(f"wrote {out / 'report.md'}", flush=True)
    return report


def side_by_side(image: np.ndarray, info: dict, episode: Episode, height: int = 256) -> np.ndarray:
    """photo | vision stages (mask, edges, skeleton, branches) | target | final formation, BGR."""
    def fit(picture, label):
        if picture.ndim == 2:
            picture = cv2.cvtColor(picture, cv2.COLOR_GRAY2BGR)
        width = max(1, round(picture.shape[1] * height / picture.shape[0]))
        tile = cv2.resize(picture, (width, height), interpolation=cv2.INTER_AREA)
        tile[:24] = 255  # a white band, so that the label reads on dark pictures
        return _label(tile, label)

    target = (episode.target.mask[::-1] * 255).astype(np.uint8)
    target = cv2.resize(target, (height, height), interpolation=cv2.INTER_NEAREST)
    formation = cv2.cvtColor(episode.final_frame, cv2.COLOR_RGB2BGR)
    return np.hstack([fit(image, "photo"), fit(debug_picture(info), "mask | edges | skeleton | branches"),
                      fit(target, "target"), fit(formation, f"final IoU {episode.final_iou:.3f}")])


def write_image_report(out: Path, report: dict, info: dict, episode: Episode,
                       env_cfg: task.EnvConfig, video: bool) -> dict:
    """Write the photo pipeline's files into out: features_debug.png (the vision stages),
    formation.png, the video (when video) and image_report.json. Returns report with "files"."""
    if not cv2.imwrite(str(out / "features_debug.png"), debug_picture(info)):
        raise ValueError(f"could not write {out / 'features_debug.png'}")
    cv2.imwrite(str(out / "formation.png"), cv2.cvtColor(episode.final_frame, cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(out / "side_by_side.png"), side_by_side(info["image"], info, episode))
    video_name = None
    if video:
        name = report["controller"]
        frames = episode_frames(episode, env_cfg, f"photo -> {name}")
        video_name = write_video(frames, out / f"video_{name}").name
    report = {**report, "files": {"side_by_side": "side_by_side.png", "debug": "features_debug.png",
                                  "formation": "formation.png", "video": video_name}}
    _write_json(out / "image_report.json", report)
    print(f"final IoU {episode.final_iou:.3f}; wrote {out}", flush=True)
    return report
