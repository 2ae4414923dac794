"""Frames of the swarm for ``render_mode="rgb_array"`` (OpenCV drawing, works headless)."""

from __future__ import annotations

import cv2
import numpy as np

from swarm_env.task import EnvConfig, Target, rasterise_target

FRAME_SIZE = 384
_TARGET_RGB = np.array([215, 215, 230], np.uint8)
_ARROW_RGB = (40, 40, 40)


def render_frame(cfg: EnvConfig, target: Target, pos: np.ndarray, vel: np.ndarray,
                 action: np.ndarray, size: int = FRAME_SIZE) -> np.ndarray:
    """RGB uint8 (size, size, 3): the target silhouette (light grey-blue), the particles
    coloured by speed (dark blue at rest to yellow at the terminal speed) and an arrow per
    region for its body force (full length = half a region at max_force).

    pos, vel: float64 (N, 2) [m], [m/s]; action: the last clipped action (action_dim,).
    """
    frame = np.full((size, size, 3), 255, np.uint8)
    covered = rasterise_target(target.silhouette, target.transform, cfg.box_size, size, supersample=1)[::-1] >= 0.5
    frame[covered] = _TARGET_RGB
    px_per_m = size / cfg.box_size
    # Arrows first, so particles stay visible on top of them.
    rows, cols = cfg.region_grid
    forces = action.reshape(rows, cols, 2)
    region = np.array([cfg.box_size / cols, cfg.box_size / rows])
    reach = 0.5 * min(region) * px_per_m
    for j in range(rows):
        for i in range(cols):
            cx, cy = (i + 0.5) * region[0], (j + 0.5) * region[1]
            start = (int(cx * px_per_m), int((cfg.box_size - cy) * px_per_m))
            fx, fy = forces[j, i]
            if fx * fx + fy * fy < 1e-6:
                continue
            end = (int(start[0] + fx * reach / np.sqrt(2)), int(start[1] - fy * reach / np.sqrt(2)))
            cv2.arrowedLine(frame, start, end, _ARROW_RGB, 1, cv2.LINE_AA, tipLength=0.3)
    speed = np.linalg.norm(vel, axis=1) / cfg.max_speed
    levels = np.clip(speed * 255, 0, 255).astype(np.uint8).reshape(-1, 1)
    colours = cv2.applyColorMap(levels, cv2.COLORMAP_VIRIDIS).reshape(-1, 3)[:, ::-1]
    radius = max(1, int(round(0.5 * cfg.dx * px_per_m)))
    for (x, y), colour in zip(pos, colours):
        centre = (int(x * px_per_m), int((cfg.box_size - y) * px_per_m))
        cv2.circle(frame, centre, radius, tuple(int(c) for c in colour), -1, cv2.LINE_AA)
    return frame

