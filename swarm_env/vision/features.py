"""The paper's vision pipeline (section III.B): a hand image in, six features out.

``extract_features(image)`` returns float32 ``[line_edge, u_fit, v_fit, two_curves_fit,
one_curve_fit, aperture]``, each in [0, 1], following the pattern of the paper's matrix P:
line -> [1 0 0 0 0 0], u -> [0 1 0 0 0 a], v -> [0 0 1 0 0 b], two_curves -> [0 0 0 1 1 c],
line_curve -> [1 0 0 0 1 d].

Pipeline (every stage is in ``analyse``, which the debugging CLI draws):

1. Load and validate (uint8, uint16, bool or float in [0, 1]; 1, 3 or 4 channels); rescale so
   the longer side is ``WORK_SIZE`` pixels.
2. Segment. Grayscale or binary: Otsu, the hand being the class that touches the image
   border least. Colour photo (``_segment_photo``): a small learned U-Net (``segmenter``,
   weights shipped with the package, made by ``python -m swarm_env.vision.make_segmenter``
   from the independent renderer's dev-split photos and some of the project renderer's) gives
   P(hand) per pixel, and the hand is
   the largest region of P > 1/2. Where that reading is unsure the hand-made cues
   (``_photo_candidates``) are asked too and win where they are surer, and where it finds no
   hand-sized region they decide alone: seeds are the regions Canny edges bound,
   the components of Chai & Ngan's YCrCb skin box and k-means regions of one chromaticity,
   ranked by a skin model (the box and an illumination-invariant rg-chromaticity locus that
   spans light to dark skin); each seed, and each seed grown by the hand's own colour model
   (median chromaticity, a plane of log intensity for the illumination gradient, robust
   tolerances, which drops touching objects of another skin tone), is a candidate; the most
   hand-like (skin, far from convex, at most one border contact, its outline on image edges,
   one colour) wins, and GrabCut seeded from its inscribed interior re-cuts its outline.
   Then: reject noise, median filter, opening, the largest component, pinholes filled.
3. Forearm: where the mask meets the image border, a walk along the skeleton's ridge from the
   border stops at the wrist (where the stroke narrows to a finger, or at the palm's first
   branch point; the outline's bumps are pruned from the skeleton it walks); the arm's skeleton
   and its inscribed disks, cut straight across the arm at the wrist, are removed, unless the walk
   would cut a finger off (a palm at the border, its arm out of view) or ran through a
   stroke no wider than the rest (a finger cut by the border).
4. Sobel edges give the perimeter P; the mean stroke width is w = 2 A / P (A = hand area).
   The Zhang-Suen skeleton's longest path is the main stroke (tip to tip), trimmed by w/2 at
   each tip, smoothed on the scale of w and resampled to ``PATH_POINTS`` points.
5. Finger base: where the stroke passes a palm (its inscribed radius clearly above the
   stroke's median) the base is the palm; else the corner no smooth branch fits (two
   least-squares parabolas), or, where both branches then read curved, the corner where a
   straight stretch from a tip stops (a straight finger meeting a curled one bare). Each branch's sagitta (largest distance from its chord, over its
   length), judged beyond the base (the palm's radius), says whether it is straight or curved;
   beside a mildly curved partner a branch must be straighter to count as straight.
6. Scores: the stroke is one straight line, or two straight branches (V), one straight and
   one curved (line + curve), or two curved branches whose total turning tells a U (tips
   parallel or flaring, 180 degrees or less) from two curves bending toward each other (more).
   Each test is a logistic of its margin, so entries are near 0 or 1 when the shape is clear.
   The aperture is the tip gap over the stroke length, the stroke carried on along its end
   tangents to the outline (the skeleton stops about a radius short of each fingertip); where both
   branches are curved (a U, two curves), the mean of that gap and the gap of an arc turning as
   the stroke does, the turning carried on over those last stretches at the stroke's mean rate.
7. Confidence (``analyse(...)["confidence"]``, in [0, 1]): how sure the segmentation is
   (for a photo: how few of the segmenter's pixels away from the hand's outline are unsure
   and how small any second region is; from the hand-made cues, the chosen region's margin over the runner-up times
   the share of its outline on image edges) times how decided the least decided indicator entry is
   (2 |entry - 0.5|). Below ``LOW_CONFIDENCE`` the reading is unsure.
"""

from __future__ import annotations

import argparse
import math
import os
import sys

import cv2
import numpy as np

from swarm_env.vision import segmenter
from swarm_env.vision.kernels import (best_branch_split, foreground_pixels, outline_tip, prune_spurs,
                                      skeleton_longest_path, walk_from_tip, zhang_suen_thin)

FEATURE_NAMES = ("line_edge", "u_fit", "v_fit", "two_curves_fit", "one_curve_fit", "aperture")
INDICATOR_PATTERN = {
    "line": (1, 0, 0, 0, 0),
    "u": (0, 1, 0, 0, 0),
    "v": (0, 0, 1, 0, 0),
    "two_curves": (0, 0, 0, 1, 1),
    "line_curve": (1, 0, 0, 0, 1),
}
"""The paper's indicator entries (features 0-4) of each class (matrix P); see pattern_class."""

WORK_SIZE = 256  # the longer image side during analysis, pixels
PATH_POINTS = 64  # points of the resampled main stroke
MIN_SIDE = 8  # smallest accepted input side, pixels
MIN_HAND_FRACTION = 0.003  # the hand covers at least this fraction of the working image
MAX_HAND_FRACTION = 0.85  # ... and at most this (else there is no figure/ground split)
MAX_NOISE_FLIPS = 0.12  # a 5x5 median filter may change at most this fraction of the pixels
MIN_CONTRAST = 16  # grey levels between the darkest and brightest pixel
# Skin chroma box in YCrCb (Chai & Ngan 1999).
SKIN_CR = (133, 173)
SKIN_CB = (77, 127)
# Skin locus in normalised (r, g) chromaticity: centre and half-axes of an ellipse wide enough
# for every human skin tone from very light to very dark (a region's skin-likeness is a
# Gaussian of its mean's distance in these units).
SKIN_RG = (0.44, 0.315)
SKIN_RG_HALF = (0.095, 0.035)
MAX_SEED_FRACTION = 0.5  # a photo region larger than this share of the image is background
MAX_GROWTH = 5.0  # the colour model may grow the seed region to at most this multiple
MAX_CANDIDATES = 4  # edge-bounded photo regions that seed the colour model, by colour and size
BOX_CANDIDATES = 2  # skin-box components that seed it
CLUSTER_CANDIDATES = 3  # single-colour regions (see _chroma_regions) that seed it
CLUSTERS = 8
CLUSTER_GRID = 48
CLUSTER_INTENSITY_WEIGHT = 0.03  # log intensity against chromaticity in the clustering
SPREAD_SCALE = 0.01  # chromaticity spread (MAD) of a region that costs a factor e in its score
EDGE_SIGMA = 1.2  # Gaussian smoothing before the Canny edges of a photo [px]
EDGE_THRESHOLDS = (20, 50)  # Canny's hysteresis thresholds (L2 gradient of the smoothed photo)
# A photo whose Canny edges cover more than this share is noise (cluttered scenes: <= 0.08).
MAX_EDGE_DENSITY = 0.2
# The hand's colour model (see _hand_colour_region): core pixels lie this deep in the seed
# region [px]; a pixel is hand within COLOUR_K robust standard deviations of the model in r,
# g and log intensity, or within the floors.
CORE_DEPTH = 2.5
COLOUR_K = 4.0
COLOUR_FLOOR = (0.02, 0.012, 0.35)
RIVAL_OVERLAP = 0.5  # a photo region overlapping the chosen one this much (IoU) is no rival
LOW_CONFIDENCE = 0.3
"""Below this ``analyse(...)["confidence"]`` the reading is unsure: on 1,000 images of the dev
split of ``handgen`` (seed 0) 3.1 % fall below it and 35 % of those are misread, against 2.4 % of
the rest (``python -m swarm_env.agents.evaluation.vision_sweep --set dev --n 1000`` reports a
split's figures)."""
# Learned segmentation (_segment_photo): a pixel with P(hand) inside this band is unsure unless
# it lies within UNSURE_RIM pixels of the hand region's outline (where even a clean reading
# passes from 0 to 1), and this many unsure pixels per hand pixel cost the segmentation's
# margin a factor e.
UNSURE_BAND = (0.1, 0.9)
UNSURE_RIM = 2
UNSURE_SCALE = 0.1
# Below SECOND_OPINION_MARGIN the learned segmentation asks the hand-made cues
# (_photo_candidates) too, and theirs wins where their margin exceeds both the network's and
# CUES_SURE: a safety net for photos unlike those the network was trained on, which it reads
# unsurely (on cluttered scenes it knows, the cues are often sure and wrong). Tuned on the dev
# split, seeds 2 and 4 (500 photos of the independent renderer and 100 of the project's each);
# (UNSURE_RIM, UNSURE_SCALE, SECOND_OPINION_MARGIN, CUES_SURE) -> independent / project photos
# read right, share of photos on which the cues run, confidence AUROC on the independent ones:
# network alone 0.916 / 0.995, 0 %, 0.88; cues alone 0.833 / 1.0; (0, 0.5, 0.7, 0.8), the rule
# of the segmenter trained on handgen only, 0.878 / 1.0, 87 %, 0.68; (2, 0.1, 0.7, 0.8) 0.917 /
# 1.0, 9 %, 0.91; (2, 0.1, 0.7, 0.95) 0.921 / 1.0, 9 %, 0.90; (2, 0.1, 0.9, 0.8) 0.909 / 1.0, 17 %,
# 0.89; (1, 0.3, 0.6, 0.9) 0.923 / 1.0, 10 %, 0.87 (a 700-rule grid's best, within the 1-point
# noise of 1,000 photos). The rule kept: the best AUROC. CUES_SURE 0.8 rather than 0.95: with the
# segmenter trained on handgen only, only then did every project photo of
# tests/vision/test_features.py keep its aperture rising with the true one. Re-checked for the
# weights of 14,000 photos x 22 epochs and for the shipped ones, 16,000 x 26 (the same seeds, a
# 300-rule grid): the rule kept reads 0.934 / 1.0, AUROC 0.87, and 0.936 / 1.0, AUROC 0.90; the
# grids' best 0.94 (within the noise of 500 photos), so it stays.
SECOND_OPINION_MARGIN = 0.7
CUES_SURE = 0.8
# The cues' region wins only where the network's mean P over it is at least CUES_AGREE. On the
# dev split (seeds 21 and 22, 1,500 photos each) the cues won on 40 photos of each seed, 5 of
# them a clutter object the network gave a mean P of at most 0.02 (IoU with the hand 0); photos read
# right (without the test -> mean P >= 0.1 / 0.3 / 0.5): 0.955 -> 0.959 / 0.959 / 0.957 (seed 21),
# 0.957 -> 0.959 / 0.961 / 0.961 (seed 22); the network alone 0.955 / 0.959. With the weights
# trained with hard clutter (make_segmenter's hard_share): 0.963 -> 0.966 / 0.966 / 0.966 and
# 0.960 -> 0.961 / 0.962 / 0.963, the network alone 0.963 / 0.963.
CUES_AGREE = 0.3
# GrabCut's refinement of the chosen photo region (see _grabcut_refine).
GRABCUT_CORE = 0.25
GRABCUT_BAND = 0.04
GRABCUT_ITERATIONS = 1
GRABCUT_SCALE = 1.0  # 0.5: twice as fast a cut, 2 % fewer dev photos right
PALM_WIDENING = 1.45  # the stroke is this much wider than its median at a palm
MIN_HAND_SHARE = 0.3  # the hand keeps at least this share of the skeleton when an arm is cut off,
ARM_WIDENING = 1.6  # ... unless the walk's stroke is this much wider than the hand's (an arm is)
# A piece the arm's walk cuts off the skeleton (beside the hand kept) above this share of it is a
# finger: the walk ran from a palm at the border into a finger, and there is no arm to cut.
CUT_FINGER_SHARE = 0.2
WRIST_DROP = 0.62  # the forearm ends where the stroke narrows below this share of its width
# The wrist is a straight cut across the arm's axis, WRIST_CUT_SHIFT of the arm's radius beyond
# the last inscribed disk's centre (dev seeds 5-8, 4,000 images: 0 -> 96.98 %, 0.5 -> 97.10 %,
# 1 -> 96.85 % read right), reaching WRIST_CUT_PAD beyond the palm's and the arm's radii [px].
WRIST_CUT_SHIFT = 0.5
WRIST_CUT_PAD = 2.0
SPUR_FLOOR = 3.0  # the forearm's walk ignores skeleton spurs shorter than this [px] (or the radius)
PINHOLE_FRACTION = 0.02  # holes below this fraction of the hand's area are filled
BRIDGE_CUT = 2  # width of the cut that opens a hole in a photo's region [px] (_open_bridged_tips)
# Decision margins (dimensionless) and the logistic widths that soften them.
LINE_SAG = 0.1  # whole stroke: sagitta / length below this -> one straight line
LINE_SAG_WIDTH = 0.015
BRANCH_SAG = 0.05  # one branch: sagitta / length below this -> straight
BRANCH_SAG_WIDTH = 0.01
# A straight finger beside a curved one (line + curve) is a contrast: beside a partner that is
# only mildly curved (its sagitta below BRANCH_CONTRAST_TOP) a branch must be straighter to count
# as straight, its margin lowered by BRANCH_CONTRAST_SLOPE x (BRANCH_CONTRAST_TOP - the partner's
# sagitta), in proportion to how curved the partner reads. A U's two arms, both mildly curved,
# then read as a U when one of them comes out a little straighter (dev seeds 5-8, chosen there).
BRANCH_CONTRAST_TOP = 0.14
BRANCH_CONTRAST_SLOPE = 0.3
# Palm-less base (the fingers meet bare at a corner): a straight stretch from one tip that holds
# (every point within BRANCH_SAG of its length, or STRAIGHT_FLOOR widths, of its chord) over
# at least CORNER_REACH of the stroke and then turns by at least CORNER_TURN within
# CORNER_SPAN widths is a straight finger; the base is where it stops.
STRAIGHT_FLOOR = 0.2
CORNER_REACH = 0.25
CORNER_TURN = math.radians(60.0)
CORNER_SPAN = 1.5
# Total turning along the stroke above this -> the tips bend toward each other (a U's parallel
# or flaring arms turn by 180 degrees or less).
INWARD_TURN = math.radians(190.0)
INWARD_TURN_WIDTH = math.radians(3.0)


_DISK3 = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
_DISK5 = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
_RIM_DISK = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * UNSURE_RIM + 1, 2 * UNSURE_RIM + 1))


def _logistic(x: float) -> float:
    return 1.0 / (1.0 + math.exp(-max(-60.0, min(60.0, x))))


def _load(image) -> np.ndarray:
    """Validated uint8 image, (H, W) or (H, W, 3) BGR, rescaled to a longer side of WORK_SIZE."""
    if isinstance(image, (str, os.PathLike)):
        path = os.fspath(image)
        if not os.path.isfile(path):
            raise ValueError(f"image path {path!r} does not exist or is not a file")
        img = cv2.imread(path, cv2.IMREAD_ANYCOLOR)
        if img is None:
            raise ValueError(f"{path!r} is not an image OpenCV can read")
    elif isinstance(image, np.ndarray):
        img = image
    else:
        raise ValueError(f"image must be a path or a numpy array, got {type(image).__name__}")
    if img.size == 0:
        raise ValueError(f"image is empty (shape {img.shape})")
    if img.dtype == np.bool_:
        img = img.astype(np.uint8) * 255
    elif np.issubdtype(img.dtype, np.floating):
        if not np.all(np.isfinite(img)):
            raise ValueError("float image contains NaN or infinite values")
        if img.min() < 0.0 or img.max() > 1.0:
            raise ValueError("float image values must lie in [0, 1]")
        img = np.round(img * 255.0).astype(np.uint8)
    elif img.dtype == np.uint16:
        img = (img // 257).astype(np.uint8)  # 16-bit PNG / camera data: the same picture, 8 bits
    elif img.dtype != np.uint8:
        raise ValueError(f"image dtype must be uint8, uint16, bool or float in [0, 1], got {img.dtype}")
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    elif img.ndim == 3 and img.shape[2] == 4:
        img = img[:, :, :3]  # BGRA: the alpha channel carries no hand colour
    if not (img.ndim == 2 or (img.ndim == 3 and img.shape[2] == 3)):
        raise ValueError(f"image must be (H, W) or (H, W, 1|3|4) channels, got shape {img.shape}")
    h, w = img.shape[:2]
    if min(h, w) < MIN_SIDE:
        raise ValueError(f"image is {h}x{w} pixels; at least {MIN_SIDE}x{MIN_SIDE} is needed")
    scale = WORK_SIZE / max(h, w)
    if scale != 1.0:
        size = (max(MIN_SIDE, round(w * scale)), max(MIN_SIDE, round(h * scale)))
        interp = cv2.INTER_AREA if scale < 1.0 else cv2.INTER_LINEAR
        img = cv2.resize(np.ascontiguousarray(img), size, interpolation=interp)
    return np.ascontiguousarray(img)


def _otsu_figure(gray: np.ndarray) -> np.ndarray:
    """Otsu threshold; the figure is the class that touches the image border least. uint8 {0,255}."""
    if int(gray.max()) - int(gray.min()) < MIN_CONTRAST:
        raise ValueError("no hand in the image: it is uniform (no contrast)")
    _, binary = cv2.threshold(gray, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    border = np.concatenate([binary[0], binary[-1], binary[:, 0], binary[:, -1]])
    if border.mean() > 127.5:
        binary = 255 - binary
    return binary


def _colour_planes(img: np.ndarray):
    """Normalised chromaticity r = R / (R + G + B), g = G / (R + G + B) of a box-blurred BGR
    image (illumination changes, brightness, gradients and shadows, do not move a pixel in
    it), its log intensity log(R + G + B + 1) and the pixel coordinates over the image size
    (x / W, y / H): five (H, W) float32."""
    f = cv2.blur(img, (5, 5)).astype(np.float32)
    total = f[..., 0] + f[..., 1] + f[..., 2] + 1.0
    h, w = total.shape
    x_frac = np.broadcast_to(np.arange(w, dtype=np.float32) / w, (h, w))
    y_frac = np.broadcast_to((np.arange(h, dtype=np.float32) / h)[:, None], (h, w))
    return f[..., 2] / total, f[..., 1] / total, np.log(total), x_frac, y_frac


def _hand_score(piece: np.ndarray) -> float:
    """How hand-like a binary region (uint8 {0, 1}) is: fingers make it far from convex, and
    a hand meets the image border at most where its forearm leaves it. Larger is better."""
    contours, _ = cv2.findContours(piece, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    contour = max(contours, key=cv2.contourArea)
    area = float(np.count_nonzero(piece))
    hull = max(cv2.contourArea(cv2.convexHull(contour)), 1.0)
    concavity = max(0.0, 1.0 - area / hull)
    h, w = piece.shape
    sides = [piece[0], piece[-1], piece[:, 0], piece[:, -1]]
    touched = sum(bool(side.any()) for side in sides)
    contact = sum(int(side.sum()) for side in sides) / float(max(h, w))
    border = 1.0 if touched == 0 else (0.7 if touched == 1 and contact < 0.35 else 0.02)
    return (concavity + 0.05) ** 2 * math.sqrt(area) * border


def _hand_colour_region(piece, colour):
    """Pixels of the hand's own colour around a seed region (uint8 {0, 1}).

    The hand is one material: its chromaticity (r, g) is nearly constant and its log intensity
    varies smoothly (illumination gradient, shading). The model is fitted on the region's core
    (pixels at least CORE_DEPTH from its edge, away from blur): the median and the median
    absolute deviation (MAD) of r and g, and a least-squares plane of log intensity over the
    image with its residual MAD. A pixel belongs to the hand when each of the three lies within
    COLOUR_K MADs (with floors COLOUR_FLOOR) of the model; the component holding most of the
    core is returned. A skin-coloured object touching the hand, of another tone, falls out.
    colour: (r, g, log intensity, x / W, y / H), (H, W) float32 each (``_colour_planes``).
    """
    r, g, log_i, x_frac, y_frac = colour
    core = cv2.distanceTransform(piece, cv2.DIST_L2, 3) >= CORE_DEPTH
    if np.count_nonzero(core) < 20:
        core = piece.astype(bool)
    ys, xs = np.nonzero(core)
    if ys.size > 4000:
        pick = np.linspace(0, ys.size - 1, 4000).astype(np.int64)
        ys, xs = ys[pick], xs[pick]
    design = np.stack([np.ones(ys.size), x_frac[ys, xs], y_frac[ys, xs]], 1).astype(np.float64)
    coef, *_ = np.linalg.lstsq(design, log_i[ys, xs], rcond=None)
    tolerances = []
    for values in (r[ys, xs], g[ys, xs], log_i[ys, xs] - design @ coef):
        centre = float(np.median(values))
        mad = float(np.median(np.abs(values - centre)))
        tolerances.append((centre, mad))
    plane = np.float32(coef[0]) + np.float32(coef[1]) * x_frac + np.float32(coef[2]) * y_frac
    inside = np.ones(piece.shape, bool)
    for (centre, mad), values, floor in zip(tolerances, (r, g, log_i - plane), COLOUR_FLOOR):
        inside &= np.abs(values - np.float32(centre)) <= np.float32(max(COLOUR_K * 1.4826 * mad, floor))
    region = cv2.morphologyEx(inside.astype(np.uint8), cv2.MORPH_OPEN, _DISK3)
    n, labels = cv2.connectedComponents(region, connectivity=8)
    if n < 2:
        return piece
    votes = np.bincount(labels[core], minlength=n)
    votes[0] = 0
    return (labels == int(np.argmax(votes))).astype(np.uint8)


def _skin_likeness(labels, n, r, g, in_box):
    """Per label of a region image: how skin-like the region is, and its area. Two skin models
    vote: the region's mean chromaticity against the rg locus (a Gaussian of its distance) and
    the share of its pixels inside Chai & Ngan's YCrCb box. Label 0 and regions too small or
    too large for a hand get 0."""
    flat = labels.ravel()
    area = np.bincount(flat, minlength=n).astype(np.float64)
    mean_r = np.bincount(flat, r.ravel(), n) / np.maximum(area, 1.0)
    mean_g = np.bincount(flat, g.ravel(), n) / np.maximum(area, 1.0)
    box_share = np.bincount(flat, in_box.ravel().astype(np.float64), n) / np.maximum(area, 1.0)
    locus = np.exp(-2.0 * (((mean_r - SKIN_RG[0]) / SKIN_RG_HALF[0]) ** 2
                           + ((mean_g - SKIN_RG[1]) / SKIN_RG_HALF[1]) ** 2))
    skin_like = 0.5 * (box_share + locus)
    skin_like[0] = 0.0
    skin_like[(area < MIN_HAND_FRACTION * labels.size) | (area > MAX_SEED_FRACTION * labels.size)] = 0.0
    return skin_like, area


def _chroma_regions(colour):
    """Connected regions of one colour: the photo's pixels clustered (k-means, CLUSTERS
    centres, fitted on a CLUSTER_GRID^2 subsample) in chromaticity (r, g) and, weakly, log
    intensity; each cluster's 4-connected components after a median filter. The hand is one
    material whose chromaticity shading and shadows do not move, so it is one region here
    even where spurious edges or a dark finger cut it up. Returns (count, int32 labels)."""
    r, g, log_i = colour[0], colour[1], colour[2]
    h, w = r.shape
    # Pixels are assigned on a half-resolution grid (time), the labels then upsampled.
    half = (max(1, w // 2), max(1, h // 2))
    feats = np.stack([cv2.resize(r, half, interpolation=cv2.INTER_AREA),
                      cv2.resize(g, half, interpolation=cv2.INTER_AREA),
                      CLUSTER_INTENSITY_WEIGHT * cv2.resize(log_i, half, interpolation=cv2.INTER_AREA)],
                     -1).reshape(-1, 3)
    sample = feats.reshape(half[1], half[0], 3)[::max(1, half[1] // CLUSTER_GRID),
                                                ::max(1, half[0] // CLUSTER_GRID)]
    sample = np.ascontiguousarray(sample.reshape(-1, 3))
    # Start from CLUSTERS quantiles of r (no random draw: the same photo, the same regions).
    start = (np.argsort(np.argsort(sample[:, 0])) * CLUSTERS // len(sample)).astype(np.int32)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 20, 1e-4)
    _, _, centres = cv2.kmeans(sample, CLUSTERS, start[:, None].copy(), criteria, 1,
                               cv2.KMEANS_USE_INITIAL_LABELS)
    # Nearest centre: |f - c|^2 = |c|^2 - 2 f.c + |f|^2, the last term the same for every c.
    nearest = np.argmin((centres ** 2).sum(1)[None] - 2.0 * feats @ centres.T, 1)
    nearest = cv2.medianBlur(nearest.reshape(half[1], half[0]).astype(np.uint8), 3)
    nearest = cv2.resize(nearest, (w, h), interpolation=cv2.INTER_NEAREST)
    labels = np.zeros((h, w), np.int32)
    count = 1
    for c in range(CLUSTERS):
        n, lab = cv2.connectedComponents((nearest == c).astype(np.uint8), connectivity=4)
        labels[lab > 0] = lab[lab > 0] + count - 1
        count += n - 1
    return count, labels


def _region_score(region, skin_like, colour, near_edges):
    """How hand-like a candidate photo region (uint8 {0, 1}) of the given skin-likeness is, and
    the share of its outline along an image edge (near_edges: bool, Canny edges dilated by a
    pixel). Score: skin-likeness times ``_hand_score`` times the edge support squared (the
    hand lies over everything, so all its outline is an edge: a background patch ends where
    the image does or fades out, a fragment of the hand ends inside the hand) times a Gaussian
    fall-off of its chromaticity spread (the hand is one material, a region spilling over
    several objects is not)."""
    rim = cv2.morphologyEx(region, cv2.MORPH_GRADIENT, _DISK3) > 0
    support = np.count_nonzero(rim & near_edges) / max(1, np.count_nonzero(rim))
    inside = region > 0
    spread = math.hypot(*(float(np.median(np.abs(v - np.median(v)))) for v in (colour[0][inside], colour[1][inside])))
    score = skin_like * _hand_score(region) * support ** 2 * math.exp(-spread / SPREAD_SCALE)
    return score, support


def _segment_photo(img: np.ndarray):
    """Hand region of a colour photo (uint8 {0, 1}, forearm included) and how sure it is, in [0, 1].

    The learned segmenter (``segmenter.hand_probability``: a small U-Net trained on the
    independent renderer's dev-split photos, 8 % of the project renderer's, and their exact
    silhouettes) gives P(hand) per
    pixel; the hand is the largest 8-connected component of P > 1/2. Its margin is
    exp(-u / UNSURE_SCALE) (1 - o): u the pixels whose P lies inside UNSURE_BAND, away from the
    outline of P > 1/2 by more than UNSURE_RIM pixels, per hand pixel (a clean reading is unsure
    only along its outline), o the other components' area per hand pixel (a second hand-like
    region is a rival), clipped to [0, 1]. Below SECOND_OPINION_MARGIN the
    hand-made cues (``_photo_candidates``) segment the photo too, and their region wins where
    their margin exceeds both this one and CUES_SURE and the network does not rule it out (its
    mean P over their region at least CUES_AGREE: the cues can be sure of a skin-coloured stick or
    box the network gives a P of about 0); where no component reaches MIN_HAND_FRACTION of the
    image, they decide alone."""
    prob = segmenter.hand_probability(img)
    fg = (prob > 0.5).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(fg, connectivity=8)
    areas = stats[1:, cv2.CC_STAT_AREA]
    if n < 2 or areas.max() < MIN_HAND_FRACTION * prob.size:
        return _photo_candidates(img)
    hand = 1 + int(np.argmax(areas))
    area = float(areas.max())
    rim = cv2.dilate(fg, _RIM_DISK) > cv2.erode(fg, _RIM_DISK)
    unsure = np.count_nonzero((prob > UNSURE_BAND[0]) & (prob < UNSURE_BAND[1]) & ~rim) / area
    others = (float(areas.sum()) - area) / area
    margin = math.exp(-unsure / UNSURE_SCALE) * max(0.0, 1.0 - others)
    region = (labels == hand).astype(np.uint8)
    if margin < SECOND_OPINION_MARGIN:
        other, other_margin = _photo_candidates(img)
        if (other is not None and other_margin > max(margin, CUES_SURE)
                and float(prob[other > 0].mean()) >= CUES_AGREE):
            return other, other_margin
    return region, margin


def _photo_candidates(img: np.ndarray):
    """Hand region of a colour photo (uint8 {0, 1}) and how sure it is, in [0, 1], from hand-made
    cues (asked where the learned segmenter is unsure or finds no hand-sized region): the margin
    of its choice, 1 - (the runner-up's score) / (its score), the runner-up being the best other
    region (overlapping it by less than RIVAL_OVERLAP), times the share of its outline on an
    image edge; (None, 0.0) when no skin-coloured region is found.

    Candidate seeds come from three partitions of the photo: the regions its Canny edges bound
    (the hand is drawn over everything, so its outline is an edge; this separates a hand from
    a skin-coloured object of another shade), the connected components of the skin-box pixels
    (robust where a blurred, low-contrast hand has weak edges) and the regions of one colour
    (``_chroma_regions``: whole where shading or a dark finger breaks the edges up). The most
    skin-like, largest seeds of each (``_skin_likeness``) are candidates, and so is each seed
    grown by the hand's colour model (``_hand_colour_region``, which recovers the parts
    spurious edges cut off and drops touching objects of another colour) unless it leaked;
    each grown back by the edge band's width, the one ``_region_score`` rates best is the
    hand."""
    colour = _colour_planes(img)
    r, g = colour[0], colour[1]
    ycc = cv2.cvtColor(img, cv2.COLOR_BGR2YCrCb)
    in_box = cv2.inRange(ycc, (0, SKIN_CR[0], SKIN_CB[0]), (255, SKIN_CR[1], SKIN_CB[1]))
    edges = cv2.Canny(cv2.GaussianBlur(img, (0, 0), EDGE_SIGMA), *EDGE_THRESHOLDS, L2gradient=True)
    if np.count_nonzero(edges) > MAX_EDGE_DENSITY * edges.size:
        raise ValueError("no hand in the image: it looks like noise (edges everywhere)")
    near_edges = cv2.dilate(edges, _DISK3)
    free = (near_edges == 0).astype(np.uint8)
    near_edges = near_edges > 0
    box = cv2.morphologyEx(cv2.medianBlur(in_box, 5), cv2.MORPH_OPEN, _DISK3) // 255
    partitions = [(cv2.connectedComponents(free, connectivity=4), MAX_CANDIDATES),
                  (cv2.connectedComponents(box, connectivity=4), BOX_CANDIDATES),
                  (_chroma_regions(colour), CLUSTER_CANDIDATES)]
    results = []
    for (n, labels), count in partitions:
        skin_like, area = _skin_likeness(labels, n, r, g, in_box > 0)
        for i in np.argsort(-skin_like * area ** 0.75)[:count]:
            if skin_like[i] <= 1e-3:
                continue
            seed = (labels == i).astype(np.uint8)
            core = cv2.erode(seed, _DISK5)
            grown = _hand_colour_region(core if np.count_nonzero(core) > 20 else seed, colour)
            size = np.count_nonzero(grown)
            # A colour model that grew past MAX_GROWTH times its seed leaked into a background
            # of the hand's colour.
            leaked = size > MAX_GROWTH * len(labels[labels == i]) or size > MAX_HAND_FRACTION * grown.size
            for region in [seed] + ([] if leaked else [grown]):
                region = cv2.dilate(region, _DISK3)
                results.append((*_region_score(region, float(skin_like[i]), colour, near_edges), region))
    results.sort(key=lambda item: -item[0])
    if not results or results[0][0] <= 0.0:
        return None, 0.0
    best_score, support, best = results[0]
    # The runner-up is the best region that is not mostly the winner again.
    rival = next((score for score, _, region in results[1:]
                  if np.count_nonzero(region & best) < RIVAL_OVERLAP * np.count_nonzero(region | best)), 0.0)
    return _grabcut_refine(img, best), (1.0 - rival / best_score) * support


def _grabcut_refine(img: np.ndarray, region: np.ndarray) -> np.ndarray:
    """The chosen photo region (uint8 {0, 1}) re-cut by GrabCut (``cv2.grabCut``: colour
    mixtures of hand and background fitted on this photo, and a graph cut along its edges),
    which trims what the region took of a touching object and recovers the hand's blurred or
    dark rim.

    Seeds: the region's interior deeper than GRABCUT_CORE of its largest inscribed radius (the
    fingers' and the palm's ridges) is hand; the rest of the region probably hand; a band of
    GRABCUT_BAND of the image size around it probably background; beyond it background. It
    runs on the band's bounding box. The region stays as it was where the cut loses part of
    the sure interior or grows past MAX_GROWTH times it. The cut runs at GRABCUT_SCALE of the
    resolution (its time; the outline is interpolated back).
    """
    h, w = region.shape
    band_px = max(2, int(GRABCUT_BAND * max(h, w)))
    ys, xs = np.nonzero(region)
    r0, r1 = max(0, ys.min() - band_px), min(h, ys.max() + band_px + 1)
    c0, c1 = max(0, xs.min() - band_px), min(w, xs.max() + band_px + 1)
    size = (max(8, round((c1 - c0) * GRABCUT_SCALE)), max(8, round((r1 - r0) * GRABCUT_SCALE)))
    seed = cv2.resize(region[r0:r1, c0:c1], size, interpolation=cv2.INTER_NEAREST)
    depth = cv2.distanceTransform(seed, cv2.DIST_L2, 3)
    band = cv2.dilate(seed, _DISK3, iterations=max(1, round(band_px * GRABCUT_SCALE)))
    labels = np.full(seed.shape, cv2.GC_BGD, np.uint8)
    labels[band > 0] = cv2.GC_PR_BGD
    labels[seed > 0] = cv2.GC_PR_FGD
    core = depth >= GRABCUT_CORE * float(depth.max())
    labels[core] = cv2.GC_FGD
    if not (labels == cv2.GC_BGD).any() or float(depth.max()) < 1.5:
        return region
    bgd, fgd = np.zeros((1, 65)), np.zeros((1, 65))
    cv2.setRNGSeed(0)  # GrabCut seeds its colour mixtures by k-means on OpenCV's global RNG
    cv2.grabCut(cv2.resize(img[r0:r1, c0:c1], size, interpolation=cv2.INTER_AREA), labels, None,
                bgd, fgd, GRABCUT_ITERATIONS, cv2.GC_INIT_WITH_MASK)
    cut = ((labels == cv2.GC_FGD) | (labels == cv2.GC_PR_FGD)).astype(np.uint8)
    if (np.count_nonzero(cut & core) < np.count_nonzero(core)
            or np.count_nonzero(cut) > MAX_GROWTH * GRABCUT_SCALE ** 2 * len(ys)):
        return region
    out = np.zeros_like(region)
    out[r0:r1, c0:c1] = cv2.resize(cut * 255, (c1 - c0, r1 - r0), interpolation=cv2.INTER_LINEAR) > 127
    return out


def _segment(img: np.ndarray):
    """Hand mask, uint8 {0, 1}: one component, pinholes filled (a photo's holes opened:
    ``_open_bridged_tips``); and how sure the segmentation
    is, in [0, 1]: for a photo that of its region (``_segment_photo``; 0 when
    no skin-coloured region was found and Otsu's threshold stood in), for a grayscale or binary
    image 1 less the share of MAX_NOISE_FLIPS its noise fills."""
    binary = None
    margin = 1.0
    photo = img.ndim == 3 and not (np.array_equal(img[..., 0], img[..., 1])
                                   and np.array_equal(img[..., 1], img[..., 2]))
    if photo:
        piece, margin = _segment_photo(img)
        if piece is not None:
            binary = piece * 255
        else:
            binary = _otsu_figure(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))
    else:
        binary = _otsu_figure(img if img.ndim == 2 else img[..., 0])
    smooth = cv2.medianBlur(binary, 5)
    flips = np.count_nonzero(smooth != binary) / (MAX_NOISE_FLIPS * binary.size)
    if flips > 1.0:
        raise ValueError("no hand in the image: it looks like noise (no coherent region)")
    if img.ndim == 2:
        margin = 1.0 - flips
    opened = cv2.morphologyEx(smooth, cv2.MORPH_OPEN, _DISK3)
    contours, hierarchy = cv2.findContours(opened, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        raise ValueError("no hand in the image: nothing is left after noise filtering")
    outer = [i for i in range(len(contours)) if hierarchy[0, i, 3] < 0]
    areas = [cv2.contourArea(contours[i]) for i in outer]
    best = outer[int(np.argmax(areas))]
    area = max(areas)
    if area < MIN_HAND_FRACTION * binary.size:
        raise ValueError("no hand in the image: the largest region is too small")
    if area > MAX_HAND_FRACTION * binary.size:
        raise ValueError("no hand in the image: the foreground fills the whole image")
    mask = np.zeros(binary.shape, np.uint8)
    cv2.drawContours(mask, contours, best, 1, cv2.FILLED)
    child = hierarchy[0, best, 2]
    while child >= 0:
        if cv2.contourArea(contours[child]) >= PINHOLE_FRACTION * area:
            cv2.drawContours(mask, contours, child, 0, cv2.FILLED)
        child = hierarchy[0, child, 0]
    if photo:
        mask = _open_bridged_tips(mask)
    return mask, margin


def _open_bridged_tips(mask: np.ndarray) -> np.ndarray:
    """A photo's hand region (uint8 {0, 1}) with each hole cut open through its thinnest wall.

    A hole left in a photo's region (pinholes are filled before) is two fingertips the
    segmentation joined: the network reads the photo at half size, where a gap of a pixel or
    two closes, and a ring's skeleton has no tips to read the aperture from. Each hole is
    opened by a line BRIDGE_CUT pixels wide from the point of its outline nearest the outer
    background to that background pixel. A mask keeps its holes: a drawn hole is the hand's.
    Measured on the dev split (seeds 21 and 22, 1,500 photos each; 10 holes opened in each):
    photos right 0.953 -> 0.955 and 0.955 -> 0.957, Spearman two_curves 0.80 -> 0.86 and
    0.80 -> 0.82, line_curve 0.72 -> 0.74 and 0.70 -> 0.76, u and v unchanged."""
    contours, hierarchy = cv2.findContours(mask, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    holes = [c for k, c in enumerate(contours) if hierarchy[0, k, 3] >= 0]
    if not holes:
        return mask
    filled = np.zeros_like(mask)
    cv2.drawContours(filled, [c for k, c in enumerate(contours) if hierarchy[0, k, 3] < 0], -1, 1, cv2.FILLED)
    # each outer background pixel is its own label, numbered in scan order from 1
    dist, labels = cv2.distanceTransformWithLabels(filled, cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL)
    background = np.argwhere(filled == 0)
    mask = mask.copy()
    for hole in holes:
        outline = hole[:, 0, :]  # (x, y) of the region's pixels along the hole
        x, y = outline[int(np.argmin(dist[outline[:, 1], outline[:, 0]]))]
        to_y, to_x = background[labels[y, x] - 1]
        cv2.line(mask, (int(x), int(y)), (int(to_x), int(to_y)), 0, BRIDGE_CUT)
    return mask


def _largest_component(binary: np.ndarray) -> np.ndarray:
    """The largest 8-connected component of a binary image, uint8 {0, 1}."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats(binary, connectivity=8)
    if n <= 2:
        return (binary != 0).astype(np.uint8)
    return (labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))).astype(np.uint8)


def _straighten_wrist(arm, side, contact, centre, radius, palm_radius):
    """Make the arm's cut at the wrist straight, in place.

    The arm's inscribed disks bite a round notch into a palm wider than the arm and leave the
    palm's sides as horns beside it, which the skeleton and the branch tests then read as
    fingers. Near the last disk (within palm_radius + radius + WRIST_CUT_PAD of its centre) the
    arm is instead what lies behind a line across the arm's axis, WRIST_CUT_SHIFT radii beyond
    the centre. The axis runs from the middle of the mask's contact with the border on the
    given side (0 top, 1 left, 2 bottom, 3 right: the walk's first steps follow one of the forks
    thinning leaves at the arm's cut end) to the centre.

    arm: uint8 (H, W) the arm's disks in the crop of the hand mask with its 2-pixel margin,
    changed; contact: the mask's pixels along that border (without the margin); centre: the
    last disk's (row, col) in the crop; radius, palm_radius: the arm's inscribed radius there
    and the stroke's at the walk's stop [px]."""
    r, c = int(centre[0]), int(centre[1])
    middle = float((np.flatnonzero(contact) + 2).mean())  # in the crop, past its margin
    entry = ((2.0, middle), (middle, 2.0), (arm.shape[0] - 3.0, middle), (middle, arm.shape[1] - 3.0))[side]
    axis = np.array([r - entry[0], c - entry[1]])
    norm = float(np.hypot(*axis))
    if norm == 0.0:
        return
    reach = palm_radius + radius + WRIST_CUT_PAD
    top, left = max(0, r - int(reach) - 1), max(0, c - int(reach) - 1)
    rr, cc = np.mgrid[top:min(arm.shape[0], r + int(reach) + 2), left:min(arm.shape[1], c + int(reach) + 2)]
    near = np.hypot(rr - r, cc - c) < reach
    behind = (rr - r) * axis[0] + (cc - c) * axis[1] < WRIST_CUT_SHIFT * radius * norm
    window = arm[top:top + rr.shape[0], left:left + rr.shape[1]]
    window[near] = behind[near]


def _cut_forearm(crop, skel, offset, shape):
    """Remove the forearm that enters the hand from the image border, at the wrist.

    crop: the hand mask cropped with a 2-pixel margin, skel its skeleton, offset the crop's
    (row, col) in the image of the given shape. From the skeleton pixel nearest the border
    (thinning leaves a fork, not always a tip, at the arm's cut end) the walk follows the
    arm's ridge inward (``walk_from_tip``, on the skeleton without its spurs, ``prune_spurs``)
    until the stroke narrows to a finger or the skeleton branches (the palm's fingers). Returns
    the skeleton without the walk (its largest component) and the mask without the arm's
    inscribed disks along the walk, cut straight at the wrist (``_straighten_wrist``); both unchanged
    when the mask does not touch the border, when the walk cut a finger's worth off beside
    what it keeps (CUT_FINGER_SHARE: a palm at the border, its arm out of view, whose walk
    ran into a finger), or when it kept less than MIN_HAND_SHARE of the skeleton along a
    stroke no wider than the rest (a finger cut by the border, no arm; ARM_WIDENING).
    On the dev split's masks with a forearm (1,346 of seeds 5-8) these two tests raise the
    share read right from 96.1 to 97.8 % (all 4,000 masks: 98.1 to 98.7 %), and on its photos
    with a forearm (673) from 88.9 to 90.2 % (all 2,000: 91.2 to 91.6 %). The spurs' pruning
    with the walk's step past one-pixel hooks, and then the straight wrist, raise the share of
    those 4,000 images (masks and photos) read right from 96.58 to 96.68 and 97.10 % (forearm:
    94.9 to 96.4 %); on seeds 0 and 3 (2,000, not tuned on) from 96.55 to 97.10 % (forearm:
    96.0 to 97.6 %), eleven images fixed and none broken; on seeds 10-13 (4,000, read after the
    change) from 96.18 to 96.65 % (forearm: 94.5 to 95.9 %). The project's renderer never touches
    the border, so its features (the env's observations) are unchanged."""
    h, w = shape
    r0, c0 = offset
    mask = crop[2:-2, 2:-2]
    touches = (r0 + 2 == 0, c0 + 2 == 0, r0 + crop.shape[0] - 2 == h, c0 + crop.shape[1] - 2 == w)
    if not any(touches):
        return skel, crop
    dist = cv2.distanceTransform(crop, cv2.DIST_L2, 3)
    # The walk follows the ridge without the traces of the outline's bumps: a ragged arm's
    # spurs read as branches, and the walk stopped on them short of the wrist.
    ridge = prune_spurs(skel, dist, SPUR_FLOOR)
    rows, cols = foreground_pixels(ridge)
    if rows.size < 3:
        return skel, crop
    # Each ridge pixel's distance to the image border on every side the mask touches (in the
    # order of touches: top, left, bottom, right); the walk starts nearest it.
    far = 10 ** 6
    to_sides = np.stack([np.where(touches[0], rows + r0, far), np.where(touches[1], cols + c0, far),
                         np.where(touches[2], h - 1 - rows - r0, far), np.where(touches[3], w - 1 - cols - c0, far)])
    start = int(np.argmin(to_sides.min(axis=0)))
    borders = (mask[0], mask[:, 0], mask[-1], mask[:, -1])
    # The arm's width where it crosses the border: the forks thinning leaves at its cut end
    # lie within that many steps, and are no wrist.
    contact = max(int(line.sum()) * touch for line, touch in zip(borders, touches))
    walk = walk_from_tip(ridge, dist, int(rows[start]), int(cols[start]), WRIST_DROP,
                         int(0.8 * contact) + 2, skel.shape[0] + skel.shape[1])
    if len(walk) < 3:
        return skel, crop
    cut_skel = skel.copy()
    cut_skel[walk[:-1, 0], walk[:-1, 1]] = 0
    _, labels, stats, _ = cv2.connectedComponentsWithStats(cut_skel, connectivity=8)
    pieces = np.sort(stats[1:, cv2.CC_STAT_AREA])
    skeleton_size = np.count_nonzero(skel)
    if pieces.size == 0 or (pieces.size > 1 and pieces[-2] > CUT_FINGER_SHARE * skeleton_size):
        return skel, crop
    cut_skel = (labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))).astype(np.uint8)
    radii = dist[walk[:, 0], walk[:, 1]]
    if (pieces[-1] < MIN_HAND_SHARE * skeleton_size
            and not np.median(radii) > ARM_WIDENING * np.median(dist[cut_skel > 0])):
        return skel, crop  # the walk ran through the whole shape: a finger cut by the border, no arm
    # The arm is the union of the walk's inscribed disks, up to one radius before the stop
    # (the stop lies in the palm or at a finger's base, which stay).
    last = len(walk) - 1 - int(radii[-1])
    arm = np.zeros_like(crop)
    for (r, c), rad in zip(walk[:max(last, 0)], radii[:max(last, 0)]):
        cv2.circle(arm, (int(c), int(r)), int(rad + 1.5), 1, -1)
    if last >= 2:
        side = int(np.argmin(to_sides[:, start]))  # the border the walk started from
        _straighten_wrist(arm, side, borders[side], walk[last - 1], float(radii[last - 1]), float(radii[-1]))
    hand = _largest_component(crop * (1 - arm))
    return cut_skel, hand


def _smooth_resample(path: np.ndarray, width: float) -> np.ndarray:
    """Trim, smooth and resample a pixel path ((n, 2) x, y) to PATH_POINTS points."""
    seg = np.hypot(*np.diff(path, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    length = s[-1]
    trim = 0.5 * width if length > 4.0 * width else 0.0
    grid = np.arange(trim, length - trim + 1e-9, 1.0)
    xy = np.stack([np.interp(grid, s, path[:, 0]), np.interp(grid, s, path[:, 1])], 1)
    sigma = max(1.0, width / 3.0)
    half = int(min(3.0 * sigma, (len(xy) - 1) // 2))
    if half >= 1:
        # Odd reflection about each tip keeps the ends on the stroke's straight continuation.
        padded = np.vstack([2 * xy[0] - xy[half:0:-1], xy, 2 * xy[-1] - xy[-2:-half - 2:-1]])
        t = np.arange(-half, half + 1)
        kern = np.exp(-0.5 * (t / sigma) ** 2)
        kern /= kern.sum()
        xy = np.stack([np.convolve(padded[:, 0], kern, "valid"),
                       np.convolve(padded[:, 1], kern, "valid")], 1)
    seg = np.hypot(*np.diff(xy, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    grid = np.linspace(0.0, s[-1], PATH_POINTS)
    return np.stack([np.interp(grid, s, xy[:, 0]), np.interp(grid, s, xy[:, 1])], 1)


def _sagitta(pts: np.ndarray) -> float:
    """Largest distance of the points from their end-to-end chord, over their arc length."""
    length = float(np.hypot(*np.diff(pts, axis=0).T).sum())
    chord = pts[-1] - pts[0]
    norm = float(np.hypot(*chord))
    rel = pts - pts[0]
    if norm < 1e-9:
        dist = np.hypot(rel[:, 0], rel[:, 1])
    else:
        dist = np.abs(rel[:, 0] * chord[1] - rel[:, 1] * chord[0]) / norm
    return float(dist.max()) / max(length, 1e-9)


def _straight_reach(pts: np.ndarray, width: float):
    """The longest straight stretch of a stroke from its first point, and the corner after it.

    pts: (n, 2) stroke points, pixels; width: the stroke width [px]. The stretch pts[:k+1]
    is straight while every point lies within max(BRANCH_SAG * its arc length, STRAIGHT_FLOOR *
    width) of its chord. Returns (k, its arc length, the turn in radians between its chord and
    the stroke's direction over the next CORNER_SPAN widths)."""
    n = len(pts)
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    chord = pts[1:] - pts[0]  # chord of pts[:k+1] is chord[k-1]
    norm = np.maximum(np.hypot(chord[:, 0], chord[:, 1]), 1e-9)
    rel = pts - pts[0]
    # dev[k-1, j]: distance of point j from the chord of pts[:k+1]; only j <= k counts.
    dev = np.abs(rel[None, :, 0] * chord[:, 1, None] - rel[None, :, 1] * chord[:, 0, None]) / norm[:, None]
    dev[np.arange(1, n)[:, None] < np.arange(n)[None, :]] = 0.0
    holds = dev.max(1) <= np.maximum(BRANCH_SAG * arc[1:], STRAIGHT_FLOOR * width)
    k = n - 1 if holds.all() else max(1, int(np.argmin(holds)))
    ahead = min(n - 1, int(np.searchsorted(arc, arc[k] + CORNER_SPAN * width)))
    if ahead <= k:
        return k, float(arc[k]), 0.0
    d0, d1 = pts[k] - pts[0], pts[ahead] - pts[k]
    cos = float(d0 @ d1) / max(float(np.hypot(*d0) * np.hypot(*d1)), 1e-9)
    return k, float(arc[k]), math.acos(max(-1.0, min(1.0, cos)))


def _outline_tip(crop: np.ndarray, end: np.ndarray, direction: np.ndarray):
    """Where the stroke leaves the mask (crop, uint8 {0, 1}) going on from its end point (x, y)
    along direction, in half-pixel steps (kernels.outline_tip); and how far that is [px]."""
    x, y, travelled = outline_tip(crop, float(end[0]), float(end[1]), float(direction[0]), float(direction[1]))
    return np.array([x, y]), travelled


def _straight(sag: float, margin: float = BRANCH_SAG) -> float:
    """How surely a branch of sagitta sag (over its length) is straight: a logistic of its
    margin below ``margin`` over BRANCH_SAG_WIDTH."""
    return _logistic((margin - sag) / BRANCH_SAG_WIDTH)


def _contrast_shift(partner_sag: float, partner_straight: float) -> float:
    """How far a branch's straightness margin (BRANCH_SAG) is lowered beside a partner branch of
    sagitta partner_sag that alone reads straight with probability partner_straight:
    BRANCH_CONTRAST_SLOPE x (BRANCH_CONTRAST_TOP - partner_sag) x (1 - partner_straight), so 0
    beside a straight partner and beside one curved beyond BRANCH_CONTRAST_TOP."""
    return BRANCH_CONTRAST_SLOPE * max(0.0, BRANCH_CONTRAST_TOP - partner_sag) * (1.0 - partner_straight)


def arc_gap(turning: float) -> float:
    """The end-to-end gap over the length of a circular arc that turns by ``turning`` [rad]:
    |2 sin(T/2)| / T (1 for a straight stroke, 2/pi for a half circle, 0 for a full one)."""
    return 1.0 if turning < 1e-9 else abs(2.0 * math.sin(0.5 * turning)) / turning


def indicator_entries(sag_total: float, sag_a: float, sag_b: float, turning: float, gap: float,
                      arc_turning: float | None = None) -> np.ndarray:
    """The six features from the stroke's measures (step 6 of the module doc): float32 (6,).

    sag_total: the whole stroke's sagitta over its length; sag_a, sag_b: each branch's, beyond
    the base; turning: the stroke's total turning [rad]; gap: the tip gap over the stroke
    length; arc_turning: the turning the aperture's arc reads [rad] (default: turning; analyse
    passes the turning carried on to the outline). Each class's score is a product of logistic
    tests: the stroke is straight (LINE_SAG) or bent, each branch straight or curved (BRANCH_SAG,
    lower beside a mildly curved partner: BRANCH_CONTRAST_TOP), and two curved branches are a U
    or two curves by the turning (INWARD_TURN). The aperture is the tip gap; where both branches
    are curved, the mean of the gap and arc_gap(arc_turning). These values are the env's
    observation of its targets: a change of any margin moves the features of every target
    (and with them the shipped policies' recorded figures)."""
    p_line = _logistic((LINE_SAG - sag_total) / LINE_SAG_WIDTH)
    straight_a = _straight(sag_a, BRANCH_SAG - _contrast_shift(sag_b, _straight(sag_b)))
    straight_b = _straight(sag_b, BRANCH_SAG - _contrast_shift(sag_a, _straight(sag_a)))
    inward = _logistic((turning - INWARD_TURN) / INWARD_TURN_WIDTH)
    bent = 1.0 - p_line
    p_v = bent * straight_a * straight_b
    p_lc = bent * (straight_a * (1 - straight_b) + straight_b * (1 - straight_a))
    curved_pair = (1 - straight_a) * (1 - straight_b)
    both_curved = bent * curved_pair
    p_tc = both_curved * inward
    p_u = both_curved * (1 - inward)
    # Two curved branches (a U, two curves): the tip gap is averaged with the gap an arc of the
    # stroke's turning would have. Both widen as the hand opens, and their errors are partly
    # independent (a finger's length moves the gap, its flexion the turning). A V turns at its
    # vertex, a line + curve partly at its base, not along an arc: they keep the tip gap.
    arc = turning if arc_turning is None else arc_turning
    aperture = gap + 0.5 * curved_pair * (arc_gap(arc) - gap)
    return np.clip(np.array([p_line + p_lc, p_u, p_v, p_tc, p_tc + p_lc, bent * min(1.0, aperture)],
                            dtype=np.float32), 0.0, 1.0)


def analyse(image) -> dict:
    """Run the pipeline; returns the features and every intermediate (for debugging)."""
    img = _load(image)
    mask, segmentation_margin = _segment(img)
    # the bounding box of the (non-empty) mask: cv2's scan, a twentieth of np.nonzero's time
    c0, r0, box_w, box_h = cv2.boundingRect(mask)
    r1, c1 = r0 + box_h, c0 + box_w
    crop = np.zeros((r1 - r0 + 4, c1 - c0 + 4), np.uint8)
    crop[2:-2, 2:-2] = mask[r0:r1, c0:c1]
    skel, crop = _cut_forearm(crop, zhang_suen_thin(crop), (int(r0) - 2, int(c0) - 2), mask.shape)
    mask = np.zeros_like(mask)
    mask[r0:r1, c0:c1] = crop[2:-2, 2:-2]
    area = np.count_nonzero(crop)
    fmask = crop.astype(np.float32)
    grad = np.hypot(cv2.Sobel(fmask, cv2.CV_32F, 1, 0), cv2.Sobel(fmask, cv2.CV_32F, 0, 1))
    edges = grad > 1.0
    # A step edge lights two pixel rows under the 3x3 Sobel, so the perimeter is half the count.
    perimeter = max(1.0, 0.5 * np.count_nonzero(edges))
    width = 2.0 * float(area) / perimeter
    path_rc = skeleton_longest_path(skel)
    if len(path_rc) < 4:
        raise ValueError("no hand-like shape in the image: the region has no elongated stroke")
    pts = _smooth_resample(path_rc[:, ::-1].astype(np.float64), width)
    length = float(np.hypot(*np.diff(pts, axis=0).T).sum())
    # The base of the fingers: the palm, where the stroke is widest, when it is clearly wider
    # than the fingers; else the corner no smooth branch fits (a V's vertex).
    dist = cv2.distanceTransform(crop, cv2.DIST_L2, 3)
    ix = np.clip(np.round(pts).astype(np.int64), 0, np.array(crop.shape[::-1]) - 1)
    profile = dist[ix[:, 1], ix[:, 0]]
    margin = PATH_POINTS // 8
    inner = profile[margin:PATH_POINTS - margin]
    palm = float(inner.max()) > PALM_WIDENING * float(np.median(profile))
    k = margin + int(np.argmax(inner)) if palm else best_branch_split(pts, margin)
    # Where two fingers merge, the skeleton forks above the true base and hooks into it: judge
    # each branch's straightness on its part at least one stroke width (or the palm's radius
    # and half a stroke width) away from the base.
    reach = float(profile[k]) + 0.5 * width if palm else width
    skip = min(int(math.ceil(reach * (PATH_POINTS - 1) / max(length, 1e-9))), k // 2,
               (PATH_POINTS - 1 - k) // 2)
    sag_total = _sagitta(pts)
    sag_a, sag_b = _sagitta(pts[: k + 1 - skip]), _sagitta(pts[k + skip:])
    if not palm and min(sag_a, sag_b) > BRANCH_SAG:
        # Both branches read curved, with no palm to anchor the base: a straight finger that
        # meets a curved one at a sharp corner fits no parabola, so the split above can land
        # inside the curve. Where a straight stretch from either tip ends at such a corner,
        # that is the base, and each part is judged on its own, one stroke width (the
        # corner's rounding) away from it.
        reaches = [_straight_reach(pts, width), _straight_reach(pts[::-1], width)]
        end = int(reaches[1][1] > reaches[0][1])
        reach_k, reach_len, corner = reaches[end]
        if reach_len >= CORNER_REACH * length and corner >= CORNER_TURN:
            k = reach_k if end == 0 else PATH_POINTS - 1 - reach_k
            skip = min(int(math.ceil(width * (PATH_POINTS - 1) / max(length, 1e-9))), k // 2,
                       (PATH_POINTS - 1 - k) // 2)
            sag_a, sag_b = _sagitta(pts[: k + 1 - skip]), _sagitta(pts[k + skip:])
    heading = np.arctan2(np.diff(pts[:, 1]), np.diff(pts[:, 0]))
    turn = np.diff(heading)
    turning = abs(float(np.sum((turn + np.pi) % (2 * np.pi) - np.pi)))
    # The skeleton stops about a radius short of each fingertip, and the path was trimmed: the
    # gap and the length are those of the stroke carried on to the outline along its end tangents.
    tip_a, reach_a = _outline_tip(crop, pts[0], pts[0] - pts[PATH_POINTS // 10])
    tip_b, reach_b = _outline_tip(crop, pts[-1], pts[-1] - pts[-1 - PATH_POINTS // 10])
    carried_length = length + reach_a + reach_b
    gap = float(np.hypot(*(tip_b - tip_a))) / max(carried_length, 1e-9)
    # The turning between the path's end tangents misses the bend in those last stretches (a
    # finger's last joint, on a stubby stroke): the aperture's arc carries the stroke's mean
    # turning per length over them too.
    arc_turning = turning * carried_length / max(length, 1e-9)

    features = indicator_entries(sag_total, sag_a, sag_b, turning, gap, arc_turning)
    # The reading is only as sure as its segmentation and its least decided indicator entry.
    decision_margin = float(2.0 * np.min(np.abs(features[:5] - 0.5)))
    return {
        "features": features,
        "confidence": float(segmentation_margin * decision_margin),
        "segmentation_margin": float(segmentation_margin), "decision_margin": decision_margin,
        "image": img, "mask": mask, "offset": (int(r0) - 2, int(c0) - 2), "edges": edges,
        "skeleton": skel, "path": pts, "split": k, "width": width, "length": length,
        "sagitta": (sag_total, sag_a, sag_b), "turning_deg": math.degrees(turning),
        "arc_turning_deg": math.degrees(arc_turning), "gap": gap,
    }


def pattern_class(features) -> str:
    """The class whose INDICATOR_PATTERN the rounded features 0-4 match, else "none"."""
    bits = tuple(int(v > 0.5) for v in np.asarray(features)[:5])
    for kind, pattern in INDICATOR_PATTERN.items():
        if bits == pattern:
            return kind
    return "none"


def extract_features(image) -> np.ndarray:
    """Six features of a hand image: float32 (6,) in [0, 1], ordered as FEATURE_NAMES.

    image: a path to an image file, a grayscale/binary array (H, W) (uint8, bool, or float in
    [0, 1]), or a BGR(A) photo (H, W, 3|4). Raises ValueError for an empty, too small, wrongly
    typed or shaped image, an unreadable path, or an image with no hand in it.
    """
    return analyse(image)["features"]


def debug_picture(info: dict) -> np.ndarray:
    """Mask, Sobel edges, skeleton and the fitted branches side by side, BGR uint8."""
    h, w = info["mask"].shape
    r0, c0 = info["offset"]

    def place(crop_img):
        full = np.zeros((h, w), np.uint8)
        ch, cw = crop_img.shape
        rr, cc = slice(max(r0, 0), min(r0 + ch, h)), slice(max(c0, 0), min(c0 + cw, w))
        full[rr, cc] = crop_img[rr.start - r0:rr.stop - r0, cc.start - c0:cc.stop - c0]
        return full

    panels = [cv2.cvtColor(info["mask"] * 255, cv2.COLOR_GRAY2BGR),
              cv2.cvtColor(place(info["edges"].astype(np.uint8) * 255), cv2.COLOR_GRAY2BGR),
              cv2.cvtColor(place(info["skeleton"] * 255), cv2.COLOR_GRAY2BGR)]
    fit = cv2.cvtColor(info["mask"] * 80, cv2.COLOR_GRAY2BGR)
    pts = info["path"] + np.array([c0, r0])
    k = info["split"]
    for branch, colour in ((pts[: k + 1], (0, 200, 255)), (pts[k:], (255, 160, 0))):
        cv2.polylines(fit, [np.round(branch).astype(np.int32).reshape(-1, 1, 2)], False, colour, 2)
        vx, vy, x0, y0 = cv2.fitLine(branch.astype(np.float32), cv2.DIST_L2, 0, 0.01, 0.01).ravel()
        half = 0.5 * float(np.hypot(*(branch[-1] - branch[0])))
        p0 = (int(x0 - vx * half), int(y0 - vy * half))
        p1 = (int(x0 + vx * half), int(y0 + vy * half))
        cv2.line(fit, p0, p1, (0, 255, 0), 1, cv2.LINE_AA)
    cv2.circle(fit, tuple(int(v) for v in np.round(pts[k])), 4, (0, 0, 255), -1)
    panels.append(fit)
    return np.hstack(panels)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m swarm_env.vision.features",
        description="Print the six preshape features of a hand image.")
    parser.add_argument("image", help="path to an image file (mask or photo)")
    parser.add_argument("--out", help="save mask | edges | skeleton | fitted branches here")
    args = parser.parse_args(argv)
    try:
        info = analyse(args.image)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    for name, value in zip(FEATURE_NAMES, info["features"]):
        print(f"{name:>15s} {value:.3f}")
    if args.out:
        if not cv2.imwrite(args.out, debug_picture(info)):
            print(f"error: could not write {args.out!r}", file=sys.stderr)
            return 2
        print(f"saved {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
