"""Images of the paper's five hand preshapes, as clean masks or photo-like pictures.

A preshape is drawn from finger centre lines in a hand frame whose unit is the image size,
with the base of the hand at the origin and the fingers pointing up (+y). Fingers are three
phalanges in human proportions (proximal : middle : distal = 1 : 0.6 : 0.45); a curved finger
bends as three arcs of constant curvature that share its total flexion. The aperture (in
[0, 1], a fraction of the largest opening) sets the spread and curl of the fingers, so that
the gap between the finger tips grows strictly with it:

- ``line``: one straight finger (the flat hand seen edge-on); the aperture does not change it.
- ``u``: one smooth stroke with a bell-shaped curvature profile; its arms are parallel at
  aperture 0 and flare outward by up to 30 degrees each at aperture 1 while the bottom widens.
- ``v``: two straight fingers from a common vertex, opening angle 30 -> 85 degrees.
- ``two_curves``: two fingers from a common base curling toward each other (a pinch).
- ``line_curve``: a straight finger and a finger curling toward it (a C-shaped hand).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

PRESHAPES = ("line", "u", "v", "two_curves", "line_curve")
STYLES = ("mask", "photo")

_DEFAULT_SEED = 0
# Proximal, middle and distal phalanx lengths relative to each other (index finger, rounded).
_PHALANX_RATIOS = (1.0, 0.6, 0.45)
# Share of a curled finger's flexion taken by each phalanx's arc (PIP and DIP flex most).
_FLEXION_SPLIT = (0.3, 0.4, 0.3)
# Points per finger centre line: dense enough that the drawn arcs look smooth at 1024 px.
_FINGER_SAMPLES = 60
# Canonical stroke thickness as a fraction of the image size (a few hundred particles fill it).
_CANONICAL_THICKNESS = 0.075
# The drawn hand (with its stroke radius) must fit inside this fraction of the image.
_MAX_EXTENT = 0.92
# Skin chroma box in YCrCb (Chai & Ngan 1999): photo hands are drawn inside it, backgrounds outside.
SKIN_CR = (133, 173)
SKIN_CB = (77, 127)


def _lerp(lo: float, hi: float, t: float) -> float:
    return lo + (hi - lo) * t


def _finger(base, heading, length, flexion, ratios):
    """Centre line of one finger as an (n, 2) float array in hand units.

    The finger starts at ``base`` pointing along ``heading`` (radians, counter-clockwise from +x)
    and turns by ``flexion`` radians in total (positive = counter-clockwise), phalanx i turning
    by ``flexion * _FLEXION_SPLIT[i]`` along an arc of length ``length * ratios[i] / sum(ratios)``.
    """
    ratios = np.asarray(ratios, dtype=np.float64)
    seg_len = length * ratios / ratios.sum()
    n_per = max(2, _FINGER_SAMPLES // 3)
    ds = np.concatenate([np.full(n_per, seg_len[i] / n_per) for i in range(3)])
    dtheta = np.concatenate([np.full(n_per, flexion * _FLEXION_SPLIT[i] / n_per) for i in range(3)])
    # Midpoint rule: each step moves along the heading halfway through its turn.
    theta = heading + np.cumsum(dtheta) - 0.5 * dtheta
    steps = np.stack([np.cos(theta) * ds, np.sin(theta) * ds], axis=1)
    return np.vstack([np.asarray(base, dtype=np.float64)[None, :], base + np.cumsum(steps, axis=0)])


def _u_stroke(length, aperture, spread):
    """The U as one (n, 2) centre line, symmetric about the y axis, bottom at the origin.

    Curvature along each half is a Gaussian bump centred on the bottom with standard deviation
    ``spread * length`` (in arc length); each half turns by 90 degrees minus the flare
    (0 -> 30 degrees with the aperture), so the arms are parallel at aperture 0.
    """
    half_turn = math.radians(90.0 - 30.0 * aperture)
    n = 3 * _FINGER_SAMPLES // 2
    s = np.linspace(0.0, 0.5 * length, n + 1)
    ds = s[1] - s[0]
    bump = np.exp(-0.5 * (s[1:] - 0.5 * ds) ** 2 / (spread * length) ** 2)
    theta = half_turn * (np.cumsum(bump) - 0.5 * bump) / bump.sum()
    right = np.vstack([[0.0, 0.0], np.cumsum(np.stack([np.cos(theta), np.sin(theta)], 1) * ds, 0)])
    left = right[::-1] * np.array([-1.0, 1.0])
    return np.vstack([left[:-1], right])


def _uncurl_until_clear(make, curl, clearance):
    """Fingers ``make(curl)``, curled less (3 degrees at a time) until the outer 60% of one
    finger stays ``clearance`` (centre-line distance, hand units) away from the other's, so
    the tips never touch and the opening is always visible."""
    step = math.radians(3.0)
    while True:
        a, b = make(curl)
        outer_a, outer_b = a[int(0.4 * len(a)):], b[int(0.4 * len(b)):]
        gap = np.sqrt(((outer_a[:, None, :] - outer_b[None, :, :]) ** 2).sum(-1)).min()
        if gap >= clearance or curl <= step:
            return [a, b]
        curl -= step


def _params(kind, aperture, rng, canonical):
    """Finger strokes (list of (n, 2) arrays), per-stroke thickness (hand units) and palm or None."""
    if canonical:
        def jitter(lo, hi):
            return 0.5 * (lo + hi)

        thickness = _CANONICAL_THICKNESS
        ratios = _PHALANX_RATIOS
    else:
        def jitter(lo, hi):
            return float(rng.uniform(lo, hi))

        thickness = jitter(0.045, 0.09)
        ratios = tuple(r * jitter(0.92, 1.08) for r in _PHALANX_RATIOS)
    up = 0.5 * math.pi
    if kind == "line":
        strokes = [_finger((0.0, 0.0), up, 0.62 * jitter(0.85, 1.15), 0.0, ratios)]
    elif kind == "u":
        spread = _lerp(0.16, 0.26, aperture) * jitter(0.9, 1.1)
        strokes = [_u_stroke(1.05 * jitter(0.85, 1.1), aperture, spread)]
    elif kind == "v":
        half = 0.5 * math.radians(_lerp(30.0, 85.0, aperture))
        strokes = [
            _finger((0.0, 0.0), up + half, 0.55 * jitter(0.88, 1.12), 0.0, ratios),
            _finger((0.0, 0.0), up - half, 0.55 * jitter(0.88, 1.12), 0.0, ratios),
        ]
    elif kind == "two_curves":
        splay = math.radians(_lerp(64.0, 72.0, aperture) + jitter(-3.0, 3.0))
        curl = math.radians(_lerp(138.0, 110.0, aperture) * jitter(0.95, 1.05))
        len_a, len_b = 0.68 * jitter(0.9, 1.1), 0.68 * jitter(0.9, 1.1)

        def make(c):
            return [_finger((0.0, 0.0), up + splay, len_a, -c, ratios),
                    _finger((0.0, 0.0), up - splay, len_b, c, ratios)]
    elif kind == "line_curve":
        splay = math.radians(_lerp(75.0, 88.0, aperture) + jitter(-3.0, 3.0))
        curl = math.radians(_lerp(145.0, 90.0, aperture) * jitter(0.95, 1.05))
        len_a, len_b = 0.6 * jitter(0.9, 1.1), 0.68 * jitter(0.9, 1.1)

        def make(c):
            return [_finger((0.0, 0.0), up, len_a, 0.0, ratios),
                    _finger((0.0, 0.0), up - splay, len_b, c, ratios)]
    else:
        raise ValueError(f"unknown preshape kind {kind!r}; expected one of {PRESHAPES}")
    widths = [thickness * (1.0 if canonical else jitter(0.9, 1.1)) for _ in range(
        1 if kind in ("line", "u") else 2)]
    if kind in ("two_curves", "line_curve"):
        strokes = _uncurl_until_clear(make, curl, 2.0 * max(widths))
    palm = None
    if not canonical and rng.random() < 0.5:
        radius = thickness * jitter(1.1, 1.6)
        # Centred below the base on the hand's axis, so the palm does not bend any finger.
        palm = (np.array([0.0, -0.6 * radius]), radius, radius * jitter(1.0, 1.3))
    return strokes, widths, palm


def _place(strokes, widths, palm, size, rng, canonical):
    """Map hand units to pixel coordinates (x right, y down): rotate, scale, centre, translate."""
    angle = 0.0 if canonical else math.radians(float(rng.uniform(-20.0, 20.0)))
    scale = 1.0 if canonical else float(rng.uniform(0.75, 1.0))
    rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    flip = np.array([1.0, -1.0])  # hand frame is y-up, images are y-down
    pts = [(s @ rot.T) * flip for s in strokes]
    palm_pts = None
    if palm is not None:
        centre, rx, ry = palm
        t = np.linspace(0.0, 2.0 * math.pi, 48, endpoint=False)
        ring = centre + np.stack([rx * np.cos(t), ry * np.sin(t)], 1)
        palm_pts = (ring @ rot.T) * flip
    allp = np.vstack(pts + ([palm_pts] if palm_pts is not None else []))
    pad = 0.5 * max(widths)
    lo, hi = allp.min(0) - pad, allp.max(0) + pad
    extent = float((hi - lo).max())
    if extent * scale > _MAX_EXTENT:
        scale = _MAX_EXTENT / extent
    centre = 0.5 * (lo + hi)
    offset = np.zeros(2)
    if not canonical:
        room = np.maximum(0.0, 0.5 * (_MAX_EXTENT - (hi - lo) * scale))
        offset = rng.uniform(-room, room)

    def to_px(p):
        return ((p - centre) * scale + 0.5 + offset) * size

    return [to_px(p) for p in pts], [w * scale * size for w in widths], (
        None if palm_pts is None else to_px(palm_pts))


def _draw(shape_px, widths_px, palm_px, size, line_type):
    """Filled silhouette as uint8 {0, 255} (or anti-aliased 0..255 with cv2.LINE_AA)."""
    shift = 4  # sub-pixel vertex precision: coordinates are multiplied by 2**shift
    img = np.zeros((size, size), np.uint8)
    for pts, w in zip(shape_px, widths_px):
        fixed = np.round(pts * (1 << shift)).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(img, [fixed], False, 255, max(1, int(round(w))), line_type, shift)
    if palm_px is not None:
        fixed = np.round(palm_px * (1 << shift)).astype(np.int32).reshape(-1, 1, 2)
        cv2.fillPoly(img, [fixed], 255, line_type, shift)
    return img


def _non_skin_chroma_pair(rng):
    """Two (Cr, Cb) background chromas on the same side of the skin box, 12 levels clear of it.

    Both lie in one half-plane outside the box, so every blend of them (the background's colour
    gradient) stays outside it too.
    """
    side = int(rng.integers(4))
    lo_cr, hi_cr, lo_cb, hi_cb = 90, 200, 50, 200
    if side == 0:
        hi_cr = SKIN_CR[0] - 12
    elif side == 1:
        lo_cr = SKIN_CR[1] + 12
    elif side == 2:
        hi_cb = SKIN_CB[0] - 12
    else:
        lo_cb = SKIN_CB[1] + 12
    return [(float(rng.uniform(lo_cr, hi_cr)), float(rng.uniform(lo_cb, hi_cb))) for _ in range(2)]


def _background(size, rng, xx, yy):
    """Textured non-skin background, (size, size, 3) float32 BGR.

    Texture is in luma only, so the chroma gradient alone decides the colour; a draw whose
    colours leave the chroma box after the conversion to BGR (clipping out of gamut) is redrawn.
    """
    while True:
        (cr0, cb0), (cr1, cb1) = _non_skin_chroma_pair(rng)
        t = np.clip(xx * rng.uniform(-1, 1) + yy * rng.uniform(-1, 1) + 0.5, 0, 1)
        coarse = rng.normal(0.0, 1.0, (8, 8)).astype(np.float32)
        blobs = cv2.resize(coarse, (size, size), interpolation=cv2.INTER_CUBIC)
        luma = np.clip(rng.uniform(70.0, 190.0) + 22.0 * blobs, 16, 235)
        ycc = np.stack([luma, cr0 * (1 - t) + cr1 * t, cb0 * (1 - t) + cb1 * t], -1)
        bg = cv2.cvtColor(np.clip(ycc + 0.5, 0, 255).astype(np.uint8), cv2.COLOR_YCrCb2BGR)
        back = cv2.cvtColor(bg, cv2.COLOR_BGR2YCrCb).astype(np.int32)
        near_skin = ((back[..., 1] >= SKIN_CR[0] - 8) & (back[..., 1] <= SKIN_CR[1] + 8)
                     & (back[..., 2] >= SKIN_CB[0] - 8) & (back[..., 2] <= SKIN_CB[1] + 8))
        if not near_skin.any():
            return bg.astype(np.float32)


def _skin_bgr(y, cr, cb):
    ycc = np.array([[[y, cr, cb]]], dtype=np.uint8)
    return cv2.cvtColor(ycc, cv2.COLOR_YCrCb2BGR).reshape(3).astype(np.float32)


def _photo(shape_px, widths_px, palm_px, size, rng, canonical):
    """Skin-coloured hand over a textured background, with noise, blur and JPEG artefacts."""
    alpha = _draw(shape_px, widths_px, palm_px, size, cv2.LINE_AA).astype(np.float32) / 255.0
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32) / size
    if canonical:
        bg = np.broadcast_to(np.array([150.0, 120.0, 90.0], np.float32), (size, size, 3)).copy()
        bg *= (0.85 + 0.3 * yy)[..., None]
        skin = _skin_bgr(160, 152, 108)
        hand = np.broadcast_to(skin, (size, size, 3)) * (0.95 + 0.1 * xx)[..., None]
    else:
        bg = _background(size, rng, xx, yy)
        skin = _skin_bgr(int(rng.integers(90, 210)), int(rng.integers(142, 164)),
                         int(rng.integers(92, 118)))
        gx, gy = rng.uniform(-0.12, 0.12, size=2)
        shade = (1.0 + gx * (xx - 0.5) * 2 + gy * (yy - 0.5) * 2)[..., None]
        hand = np.broadcast_to(skin, (size, size, 3)) * shade
    img = bg * (1 - alpha[..., None]) + hand * alpha[..., None]
    if canonical:
        img = cv2.GaussianBlur(img, (0, 0), 0.7)
        return np.clip(img + 0.5, 0, 255).astype(np.uint8)
    img = img + rng.normal(0.0, rng.uniform(3.0, 10.0), img.shape).astype(np.float32)
    img = cv2.GaussianBlur(img, (0, 0), float(rng.uniform(0.5, 1.5)))
    img = np.clip(img + 0.5, 0, 255).astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(35, 86))])
    if not ok:
        raise RuntimeError("OpenCV failed to JPEG-encode the photo")
    return cv2.imdecode(buf, cv2.IMREAD_COLOR)


def render_preshape(kind: str, aperture: float, *, size: int = 256, style: str = "mask",
                    rng: np.random.Generator | None = None, canonical: bool = False) -> np.ndarray:
    """Draw one hand preshape.

    Args:
        kind: one of ``PRESHAPES``.
        aperture: opening in [0, 1] as a fraction of the largest opening (ignored by ``line``).
        size: image side in pixels (>= 32).
        style: ``"mask"`` -> (size, size) uint8 with values {0, 255}; ``"photo"`` -> (size, size, 3)
            uint8 BGR: a skin-coloured hand on a textured, noisy, blurred, JPEG-compressed background.
        rng: source of every random choice (pose, thickness, proportions, palm, noise); None uses
            a fixed default seed, so the call is deterministic.
        canonical: draw the nominal hand, centred and upright, with fixed scale, thickness and
            proportions and no noise, so that only the aperture changes the image.
    """
    if kind not in PRESHAPES:
        raise ValueError(f"unknown preshape kind {kind!r}; expected one of {PRESHAPES}")
    try:
        aperture = float(aperture)
    except (TypeError, ValueError):
        raise ValueError(f"aperture must be a number in [0, 1], got {aperture!r}") from None
    if not (0.0 <= aperture <= 1.0):  # also rejects NaN
        raise ValueError(f"aperture must be in [0, 1], got {aperture}")
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 32:
        raise ValueError(f"size must be an integer >= 32, got {size!r}")
    if style not in STYLES:
        raise ValueError(f"unknown style {style!r}; expected one of {STYLES}")
    if rng is None:
        rng = np.random.default_rng(_DEFAULT_SEED)
    elif not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator or None, got {type(rng).__name__}")
    size = int(size)
    strokes, widths, palm = _params(kind, aperture, rng, canonical)
    shape_px, widths_px, palm_px = _place(strokes, widths, palm, size, rng, canonical)
    if style == "photo":
        return _photo(shape_px, widths_px, palm_px, size, rng, canonical)
    img = _draw(shape_px, widths_px, palm_px, size, cv2.LINE_8)
    if not canonical:
        # Salt-and-pepper specks, as left by a thresholded real camera mask.
        specks = rng.random((size, size)) < rng.uniform(0.0, 0.004)
        img[specks] = 255 - img[specks]
    return img
