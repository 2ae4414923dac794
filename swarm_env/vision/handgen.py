"""An independent hand renderer: the held-out source the vision pipeline is measured on.

It shares no geometry code with ``swarm_env.vision.preshapes`` (the project's own renderer,
which the feature extractor's thresholds and the paper MLP were built on): a hand here is an
articulated model. Each finger is a chain of three phalanges (proximal, middle, distal) drawn
as tapered capsules; its pose is its base point, its base heading and the flexion of its
three joints (MCP, PIP, DIP). The fingers meet on an elliptical palm, a wrist and forearm may
enter from the image border (or, in a share ``NO_PALM_SHARE`` of the hands of every class, no
palm shows: the fingers meet bare at their base, a corner between a straight and a curved
finger, and no forearm), and the whole hand is rotated, mirrored (left / right hand),
stretched, scaled and placed at random.

The five classes of the paper, each with a true aperture ``a`` in [0, 1] that widens the tip
gap (the meaning it has in ``swarm_env.vision.preshapes`` and the paper's matrix P):

- ``line``: one straight finger (the flat hand edge-on); ``a`` does not change it.
- ``u``: two fingers leave the base sideways and bend up (thumb and index as a U); the arms
  end parallel at a = 0 and flare out by up to 30 degrees each at a = 1, the bottom widening.
- ``v``: two straight fingers from one base, opening 28 -> 90 degrees.
- ``two_curves``: two fingers splayed from the base (60 -> 68 degrees each) and curling toward
  each other (a pinch; 108 -> 78 degrees), uncurled further where their tips would touch.
- ``line_curve``: one straight finger and one splayed 65 -> 85 degrees from it and curling toward
  it (a C; 145 -> 65 degrees), uncurled where the tips would touch.

Styles: ``mask`` (a binary silhouette, white on black or inverted, ragged edges and specks)
and ``photo`` (skin tones across the human range from very light to very dark, cylindrical
shading, cluttered backgrounds whose objects may be skin-like and touch the hand, an
illumination gradient, a cast shadow, blur, sensor noise and JPEG artefacts).

``sample_set("dev" | "test", n, seed)`` draws the two disjoint splits: the seeds of each split
are keyed by its name, so tuning on ``dev`` never sees a ``test`` image.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

KINDS = ("line", "u", "v", "two_curves", "line_curve")
STYLES = ("mask", "photo")
SPLITS = {"dev": 0x0DE5, "test": 0x7E57}
"""Each split's key in its images' seed sequences ([key, seed, index])."""

# Phalanx lengths of an index finger, proximal : middle : distal (share of the finger).
_PHALANGES = np.array([0.45, 0.30, 0.25])
# Reference skin tones (sRGB) from very light to very dark; a tone is drawn between neighbours.
_SKIN_RGB = np.array([[250, 224, 205], [236, 192, 160], [224, 172, 135], [198, 140, 100],
                      [160, 105, 70], [120, 75, 48], [88, 54, 36], [58, 38, 28]], np.float64)
_SUB = 16  # sub-pixel precision of the drawing calls (coordinates * 2**4)
NO_PALM_SHARE = 1.0 / 3.0  # hands drawn without a palm (fingers only: cropped or occluded)
HARD_SKIN_SHARE = 0.6  # hard clutter: share of the objects in the hand's own skin tone
HARD_TOUCH_SHARE = 0.8  # hard clutter: share of the objects that touch the hand


@dataclass(frozen=True)
class HandImage:
    """One rendered hand: the image and its truth.

    image: uint8 (S, S) mask or (S, S, 3) BGR photo; silhouette: uint8 (S, S) {0, 255} of the
    hand with its forearm; hand: the same without the forearm; kind, aperture: the class and
    its true aperture; style; forearm: whether a forearm enters from the border; params: the
    drawn variation (for failure analysis), ``drawn_gap``, the drawn fingers' tip gap over their
    stroke length, and ``drawn_turning_deg``, their total turning from tip to tip (both None for
    a line): how far the aperture's rank can be read from the image at all, since the camera's
    stretch, the rotation, the finger proportions and flexions move them too.
    """

    image: np.ndarray
    silhouette: np.ndarray
    hand: np.ndarray
    kind: str
    aperture: float
    style: str
    forearm: bool
    params: dict


def _unit(angle):
    return np.array([math.cos(angle), math.sin(angle)])


def _chain(base, heading, length, flexions, radius, taper):
    """Joint points (4, 2) and radii (4,) of one finger: phalanx i turns by flexions[i] at its
    proximal joint, then runs straight for its share of ``length`` (hand units, y up)."""
    points = [np.asarray(base, np.float64)]
    angle = heading
    for share, flex in zip(_PHALANGES, flexions):
        angle += flex
        points.append(points[-1] + length * share * _unit(angle))
    radii = radius * np.linspace(1.0, taper, 4)
    return np.array(points), radii


def _tips_clear(fingers, clearance):
    """Whether the outer two phalanges of each finger stay ``clearance`` from every other."""
    for i, (pa, _) in enumerate(fingers):
        for pb, _ in fingers[i + 1:]:
            a = np.linspace(pa[1], pa[3], 12)
            b = np.linspace(pb[1], pb[3], 12)
            if np.sqrt(((a[:, None] - b[None]) ** 2).sum(-1)).min() < clearance:
                return False
    return True


def _fingers(kind, a, rng, radius):
    """The fingers of one class in the hand frame (base near the origin, pointing up, y up)."""
    up = 0.5 * math.pi
    deg = math.radians

    def straight_flex():
        return rng.uniform(-deg(4.0), deg(4.0), 3)

    def shares():
        s = rng.uniform(0.25, 0.45, 3)
        return s / s.sum()

    def length():
        return float(rng.uniform(0.9, 1.1))

    def slant():
        return float(rng.uniform(-deg(5.0), deg(5.0)))

    base_gap = float(rng.uniform(0.0, 0.6)) * radius
    taper = float(rng.uniform(0.7, 0.95))
    if kind == "line":
        return [_chain((0, 0), up + slant(), length(), straight_flex(), radius, taper)]
    if kind == "v":
        half = 0.5 * deg(28.0 + 62.0 * a)
        return [_chain((-base_gap, 0), up + half + slant(), length(), straight_flex(), radius, taper),
                _chain((base_gap, 0), up - half + slant(), length(), straight_flex(), radius, taper)]
    if kind == "u":
        bottom = 0.15 + 0.25 * a + float(rng.uniform(-0.04, 0.04))
        turn = deg(90.0 - 30.0 * a)
        fingers = []
        for side in (-1.0, 1.0):
            # The right arm (heading 0) turns counter-clockwise to point up, the left one
            # (heading pi) clockwise.
            flex = side * (turn + float(rng.uniform(-deg(5.0), deg(5.0)))) * shares()
            heading = (0.0 if side > 0 else math.pi) + float(rng.uniform(-deg(6.0), deg(6.0)))
            # The first phalanx runs along the U's bottom; its share follows the bottom width.
            fingers.append(_chain((0, 0), heading, length() * (0.55 + bottom), flex, radius, taper))
        return fingers
    if kind in ("two_curves", "line_curve"):
        # A curling finger flexes mostly at PIP and DIP.
        def curl_shares():
            s = np.array([rng.uniform(0.1, 0.25), rng.uniform(0.35, 0.5), rng.uniform(0.3, 0.45)])
            return s / s.sum()

        if kind == "two_curves":
            splay = deg(60.0 + 8.0 * a) + slant()
            curl = deg(108.0 - 30.0 * a) * float(rng.uniform(0.97, 1.03))
        else:
            splay = deg(65.0 + 20.0 * a) + slant()
            curl = deg(145.0 - 80.0 * a) * float(rng.uniform(0.97, 1.03))
        shares_a, shares_b = curl_shares(), curl_shares()
        len_a, len_b, tilt, flex = length(), length(), slant(), straight_flex()
        while True:
            if kind == "two_curves":
                fingers = [_chain((-base_gap, 0), up + splay, len_a, -curl * shares_a, radius, taper),
                           _chain((base_gap, 0), up - splay + tilt, len_b, curl * shares_b, radius,
                                  taper)]
            else:
                fingers = [_chain((-base_gap, 0), up + tilt, 0.9 * len_a, flex, radius, taper),
                           _chain((base_gap, 0), up - splay, len_b, curl * shares_b, radius, taper)]
            # Uncurl (3 degrees at a time) until the tips do not touch.
            if _tips_clear(fingers, 3.0 * radius) or curl < deg(20.0):
                return fingers
            curl -= deg(3.0)
    raise ValueError(f"unknown hand kind {kind!r}; expected one of {KINDS}")


def _capsules(canvas, points, radii, value):
    """Draw a chain of tapered capsules (points (n, 2) px, radii (n,) px) onto canvas."""
    for i in range(len(points) - 1):
        p, q = points[i], points[i + 1]
        rp, rq = radii[i], radii[i + 1]
        d = q - p
        norm = float(np.hypot(*d))
        if norm > 1e-9:
            n = np.array([-d[1], d[0]]) / norm
            quad = np.array([p + n * rp, q + n * rq, q - n * rq, p - n * rp])
            cv2.fillConvexPoly(canvas, np.round(quad * _SUB).astype(np.int32), value, cv2.LINE_AA, 4)
    for p, r in zip(points, radii):
        cv2.circle(canvas, tuple(int(v) for v in np.round(p * _SUB)), int(round(r * _SUB)), value,
                   -1, cv2.LINE_AA, 4)


def _ellipse(canvas, centre, axes, angle_deg, value):
    cv2.ellipse(canvas, tuple(int(v) for v in np.round(np.asarray(centre) * _SUB)),
                tuple(max(1, int(round(v * _SUB))) for v in axes), angle_deg, 0, 360, value, -1,
                cv2.LINE_AA, 4)


def _geometry(kind, a, rng, size):
    """Pixel geometry of one hand: a list of (points, radii) finger chains, the palm outline
    or None, the forearm polygon or None, and the drawn parameters."""
    radius = 0.5 * float(rng.uniform(0.09, 0.24))  # finger radius in hand units (length ~ 1)
    fingers = _fingers(kind, a, rng, radius)
    palm_r = radius * float(rng.uniform(2.0, 3.2))
    palm_aspect = float(rng.uniform(0.8, 1.3))
    palm_c = np.array([float(rng.uniform(-0.3, 0.3)) * radius, -0.55 * palm_r * palm_aspect])
    forearm = bool(rng.random() < 0.5)
    arm_dir = -0.5 * math.pi + math.radians(float(rng.uniform(-20.0, 20.0)))
    # A forearm is over twice as wide as a finger.
    arm_r = max(palm_r * float(rng.uniform(0.75, 0.95)), 2.2 * radius)
    mirror = bool(rng.random() < 0.5)
    rotation = math.radians(float(rng.uniform(-30.0, 30.0)))
    stretch = float(rng.uniform(0.8, 1.25))  # aspect of the camera pixels
    palm = bool(rng.random() >= NO_PALM_SHARE)
    forearm = forearm and palm  # a forearm ends in a palm

    # Hand frame -> pixels: mirror, rotate, stretch, flip y; then scale and place.
    def frame(p):
        p = np.atleast_2d(np.asarray(p, np.float64)) * np.array([-1.0 if mirror else 1.0, 1.0])
        c, s = math.cos(rotation), math.sin(rotation)
        p = p @ np.array([[c, -s], [s, c]]).T
        return p * np.array([stretch, -1.0 / stretch])

    t = np.linspace(0, 2 * math.pi, 32, endpoint=False)
    ring = palm_c + np.stack([palm_r * np.cos(t), palm_r * palm_aspect * np.sin(t)], 1)
    outline = np.vstack(([frame(ring)] if palm else []) + [frame(p) for p, _ in fingers])
    pad = 1.05 * radius * max(stretch, 1.0 / stretch)
    lo, hi = outline.min(0) - pad, outline.max(0) + pad
    extent = float((hi - lo).max())
    # Pixels per hand unit: the hand spans 25 - 90 % of the image and a finger is 3 - 15 % of
    # it wide; where the two ranges do not meet (thick fingers on a large hand) the hand fits.
    low = max(0.25 * size / extent, 0.03 * size / (2.0 * radius))
    high = min(0.9 * size / extent, 0.15 * size / (2.0 * radius))
    px = float(rng.uniform(low, high)) if low <= high else min(low, 0.9 * size / extent)
    room = np.maximum(0.0, size - 4.0 - (hi - lo) * px)
    origin = 2.0 + rng.uniform(0.0, 1.0, 2) * room - lo * px

    def to_px(p):
        return frame(p) * px + origin

    chains = [(to_px(p), r * px) for p, r in fingers]
    palm_ring = to_px(ring) if palm else None
    arm = None
    if forearm:
        start = palm_c + np.array([0.0, -0.3 * palm_r * palm_aspect])
        far = start + 4.0 * size / px * _unit(arm_dir)
        axis = far - start
        normal = np.array([-axis[1], axis[0]]) / np.hypot(*axis)
        wrist = arm_r * 0.85
        arm = to_px(np.array([start + normal * wrist, far + normal * arm_r * 1.2,
                              far - normal * arm_r * 1.2, start - normal * wrist]))
    params = {"finger_width_px": 2.0 * radius * px, "hand_extent_px": extent * px,
              "rotation_deg": math.degrees(rotation), "mirror": mirror, "stretch": stretch,
              "palm": palm, "palm_ratio": palm_r / radius if palm else 0.0,
              "drawn_gap": _drawn_gap(chains), "drawn_turning_deg": _drawn_turning(chains)}
    return chains, palm_ring, arm, params


def _drawn_gap(chains):
    """The tip gap of the drawn fingers over their stroke length (both fingers' joint chains and
    the distance between their bases), in pixels, so after the camera's stretch and rotation:
    what the aperture feature measures on an exact silhouette. None for one finger (line)."""
    if len(chains) != 2:
        return None
    (a, _), (b, _) = chains
    length = sum(float(np.hypot(*np.diff(p, axis=0).T).sum()) for p in (a, b)) + float(np.hypot(*(a[0] - b[0])))
    return float(np.hypot(*(a[-1] - b[-1]))) / length


def _drawn_turning(chains):
    """The total turning [degrees] of the drawn fingers' joint chains from one tip to the other,
    through their bases (joined by a straight step where they are apart), in pixels, so after the
    camera's stretch and rotation: what analyse's turning measures on an exact silhouette. None
    for one finger (line)."""
    if len(chains) != 2:
        return None
    (a, _), (b, _) = chains
    joined = float(np.hypot(*(a[0] - b[0]))) < 1e-9
    path = np.vstack([a[::-1], b[1:] if joined else b])
    heading = np.arctan2(*np.diff(path, axis=0).T[::-1])
    turn = np.diff(heading)
    return abs(math.degrees(float(np.sum((turn + np.pi) % (2 * np.pi) - np.pi))))


def _silhouettes(chains, palm_ring, arm, size):
    hand = np.zeros((size, size), np.uint8)
    for points, radii in chains:
        _capsules(hand, points, radii, 255)
    if palm_ring is not None:
        cv2.fillPoly(hand, [np.round(palm_ring * _SUB).astype(np.int32)], 255, cv2.LINE_AA, 4)
    whole = hand.copy()
    if arm is not None:
        cv2.fillConvexPoly(whole, np.round(arm * _SUB).astype(np.int32), 255, cv2.LINE_AA, 4)
    return hand, whole


def _skin_bgr(rng):
    t = float(rng.uniform(0.0, len(_SKIN_RGB) - 1))
    i = min(int(t), len(_SKIN_RGB) - 2)
    rgb = _SKIN_RGB[i] * (1 - (t - i)) + _SKIN_RGB[i + 1] * (t - i)
    rgb = rgb * rng.uniform(0.93, 1.07, 3)
    return np.clip(rgb[::-1], 0, 255)


def _clutter(img, rng, size, hand_alpha, own_skin=None):
    """Rectangles, ellipses and bars of random colours; some skin-like, some touching the hand.
    Given the hand's own skin tone (BGR), the clutter is hard (``render_hand(hard_clutter=True)``):
    HARD_SKIN_SHARE of the objects take that tone, a brightness of 0.8-1.2 times it (the person's
    other hand or arm), and HARD_TOUCH_SHARE touch the hand."""
    ys, xs = np.nonzero(hand_alpha > 0.5)
    skin_share, touch_share = (0.3, 0.4) if own_skin is None else (HARD_SKIN_SHARE, HARD_TOUCH_SHARE)
    for _ in range(int(rng.integers(2, 8))):
        if rng.random() < skin_share:
            # Skin-like: another skin tone (another person's arm, wood, cardboard), or in hard
            # clutter the hand's own (this person's other hand or arm).
            tone = _skin_bgr(rng) if own_skin is None else own_skin
            colour = np.clip(tone * rng.uniform(0.8, 1.2), 0, 255)
        else:
            colour = rng.uniform(0, 255, 3)
        layer = np.zeros((size, size), np.uint8)
        if xs.size and rng.random() < touch_share:
            # Touch the hand: anchor the object on a point of its outline.
            j = int(rng.integers(xs.size))
            cx, cy = xs[j] + rng.normal(0, 0.05 * size), ys[j] + rng.normal(0, 0.05 * size)
        else:
            cx, cy = rng.uniform(0, size, 2)
        w, h = rng.uniform(0.05, 0.35, 2) * size
        shape = int(rng.integers(3))
        if shape == 0:
            box = cv2.boxPoints(((float(cx), float(cy)), (float(w), float(h)),
                                 float(rng.uniform(0, 180))))
            cv2.fillConvexPoly(layer, np.round(box * _SUB).astype(np.int32), 255, cv2.LINE_AA, 4)
        elif shape == 1:
            _ellipse(layer, (cx, cy), (0.5 * w, 0.5 * h), float(rng.uniform(0, 180)), 255)
        else:
            angle = rng.uniform(0, math.pi)
            d = np.array([math.cos(angle), math.sin(angle)]) * size
            p, q = np.array([cx, cy]) - d, np.array([cx, cy]) + d
            cv2.line(layer, tuple(int(v) for v in np.round(p * _SUB)),
                     tuple(int(v) for v in np.round(q * _SUB)), 255,
                     max(1, int(rng.uniform(0.01, 0.06) * size)), cv2.LINE_AA, 4)
        alpha = (layer.astype(np.float32) / 255.0)[..., None]
        img[:] = img * (1 - alpha) + colour.astype(np.float32) * alpha


def _photo(hand_sil, rng, size, hard_clutter=False):
    """A photo of the hand silhouette (uint8 alpha, forearm included); hard_clutter: see _clutter."""
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32) / size
    base = rng.uniform(0, 255, 3).astype(np.float32)
    other = rng.uniform(0, 255, 3).astype(np.float32)
    t = np.clip(xx * rng.uniform(-1, 1) + yy * rng.uniform(-1, 1) + 0.5, 0, 1)[..., None]
    img = base * (1 - t) + other * t
    coarse = cv2.resize(rng.normal(0, 1, (6, 6)).astype(np.float32), (size, size),
                        interpolation=cv2.INTER_CUBIC)
    img = img + (18.0 * coarse)[..., None]
    alpha = hand_sil.astype(np.float32) / 255.0
    skin = _skin_bgr(rng)
    _clutter(img, rng, size, alpha, skin if hard_clutter else None)
    # Cylindrical shading: darker toward the outline (distance to the edge over the finger radius).
    dist = cv2.distanceTransform((hand_sil > 127).astype(np.uint8), cv2.DIST_L2, 5)
    depth = np.clip(dist / max(1.0, float(np.percentile(dist[dist > 0], 60)) if (dist > 0).any()
                               else 1.0), 0, 1)
    shade = (0.72 + 0.28 * np.sqrt(depth))[..., None]
    tint = rng.normal(0, 4, (size, size, 1)).astype(np.float32)
    hand = skin.astype(np.float32) * shade + tint
    img = img * (1 - alpha[..., None]) + hand * alpha[..., None]
    # Illumination gradient over the scene and a soft cast shadow.
    g = rng.uniform(-0.35, 0.35, 2)
    light = 1.0 + g[0] * (xx - 0.5) * 2 + g[1] * (yy - 0.5) * 2
    if rng.random() < 0.6:
        shadow = np.zeros((size, size), np.uint8)
        c = rng.uniform(0, size, 2)
        _ellipse(shadow, c, rng.uniform(0.15, 0.5, 2) * size, float(rng.uniform(0, 180)), 255)
        shadow = cv2.GaussianBlur(shadow.astype(np.float32) / 255.0, (0, 0), 0.03 * size)
        light = light * (1.0 - float(rng.uniform(0.2, 0.45)) * shadow)
    img = img * light[..., None]
    img = cv2.GaussianBlur(img, (0, 0), float(rng.uniform(0.3, 1.8)))
    img = img + rng.normal(0, rng.uniform(2.0, 12.0), img.shape).astype(np.float32)
    img = np.clip(img + 0.5, 0, 255).astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(30, 95))])
    if not ok:
        raise RuntimeError("OpenCV failed to JPEG-encode the photo")
    return cv2.imdecode(buf, cv2.IMREAD_COLOR)


def _mask_style(sil, rng, size):
    """A thresholded camera mask: ragged edges, specks, maybe inverted."""
    mask = (sil > 127).astype(np.uint8) * 255
    ragged = cv2.GaussianBlur(rng.normal(0, 1, (size, size)).astype(np.float32), (0, 0), 1.0)
    edge = cv2.morphologyEx(mask, cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)) > 0
    flip = edge & (ragged > 0.35)
    mask[flip] = 255 - mask[flip]
    specks = rng.random((size, size)) < rng.uniform(0.0, 0.003)
    mask[specks] = 255 - mask[specks]
    if rng.random() < 0.3:
        mask = 255 - mask
    return mask


def render_hand(kind: str, aperture: float, rng: np.random.Generator, *, size: int = 256,
                style: str = "mask", hard_clutter: bool = False) -> HandImage:
    """Draw one hand of class ``kind`` at true ``aperture`` in [0, 1] with every variation
    drawn from ``rng``. style: "mask" or "photo"; size >= 64 pixels. hard_clutter (photos only;
    the splits never set it, the segmenter's training does for a share of its photos): most
    clutter objects take the hand's own skin tone and touch it, the scene where a finger is
    lost against an object of its colour."""
    if kind not in KINDS:
        raise ValueError(f"unknown hand kind {kind!r}; expected one of {KINDS}")
    if not 0.0 <= float(aperture) <= 1.0:
        raise ValueError(f"aperture must be in [0, 1], got {aperture!r}")
    if style not in STYLES:
        raise ValueError(f"unknown style {style!r}; expected one of {STYLES}")
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 64:
        raise ValueError(f"size must be an integer >= 64, got {size!r}")
    if hard_clutter and style != "photo":
        raise ValueError(f"hard_clutter draws a photo's clutter; style is {style!r}")
    size = int(size)
    chains, palm_ring, arm, params = _geometry(kind, float(aperture), rng, size)
    hand, whole = _silhouettes(chains, palm_ring, arm, size)
    image = _photo(whole, rng, size, hard_clutter) if style == "photo" else _mask_style(whole, rng, size)
    return HandImage(image, (whole > 127).astype(np.uint8) * 255, (hand > 127).astype(np.uint8) * 255,
                     kind, float(aperture), style, arm is not None, params)


def sample_set(split: str, n: int, seed: int = 0, *, size: int = 256):
    """Yield ``n`` HandImages of one split ("dev" or "test"): image i shows class i mod 5 in
    style (i // 5) mod 2 at an aperture drawn uniformly, all from
    ``np.random.default_rng([SPLITS[split], seed, i])``."""
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; expected one of {tuple(SPLITS)}")
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    for i in range(int(n)):
        rng = np.random.default_rng([SPLITS[split], int(seed), i])
        yield render_hand(KINDS[i % len(KINDS)], float(rng.uniform(0.0, 1.0)), rng, size=size,
                          style=STYLES[(i // len(KINDS)) % len(STYLES)])
