import math

import cv2
import numpy as np
import pytest

from swarm_env.vision.features import FEATURE_NAMES, analyse, extract_features, main
from swarm_env.vision.preshapes import PRESHAPES, render_preshape

# The paper's pattern (Fig. 4 / matrix P) of the five indicator entries per class.
PATTERN = {
    "line": (1, 0, 0, 0, 0),
    "u": (0, 1, 0, 0, 0),
    "v": (0, 0, 1, 0, 0),
    "two_curves": (0, 0, 0, 1, 1),
    "line_curve": (1, 0, 0, 0, 1),
}


def _pattern_ok(features, kind):
    return bool(np.all((features[:5] > 0.5) == np.array(PATTERN[kind], bool)))


def test_names():
    assert FEATURE_NAMES == ("line_edge", "u_fit", "v_fit", "two_curves_fit", "one_curve_fit",
                             "aperture")


@pytest.mark.parametrize("style", ["mask", "photo"])
def test_sweep_pattern(style):
    """30 seeded images per class: random aperture grid, rotation, thickness, proportions,
    palm, specks (mask) or texture, noise, blur and JPEG (photo)."""
    per_class = {}
    for kind in PRESHAPES:
        right = 0
        for i in range(30):
            rng = np.random.default_rng(10_000 + 97 * i)
            f = extract_features(render_preshape(kind, i / 29, style=style, rng=rng))
            assert f.shape == (6,) and f.dtype == np.float32
            assert np.all((f >= 0) & (f <= 1))
            right += _pattern_ok(f, kind)
        per_class[kind] = right / 30
    assert np.mean(list(per_class.values())) >= 0.95, per_class
    assert min(per_class.values()) >= 0.9, per_class


@pytest.mark.parametrize("style", ["mask", "photo"])
def test_indicators_are_confident(style):
    for kind in PRESHAPES:
        f = extract_features(render_preshape(kind, 0.5, style=style, rng=np.random.default_rng(5)))
        assert np.max(np.abs(f[:5] - np.array(PATTERN[kind]))) < 0.1, (kind, f)


@pytest.mark.parametrize("style", ["mask", "photo"])
@pytest.mark.parametrize("kind", PRESHAPES[1:])
def test_aperture_monotone(style, kind):
    grid = np.linspace(0.0, 1.0, 6)
    canon = [extract_features(render_preshape(kind, a, style=style, canonical=True))[5] for a in grid]
    assert np.all(np.diff(canon) > 0), canon
    rows = []
    for seed in range(6):  # the pose is drawn from the seed alone, the same for every aperture
        rows.append([extract_features(render_preshape(kind, a, style=style,
                                                      rng=np.random.default_rng(seed)))[5]
                     for a in grid])
    rows = np.array(rows)
    # Per image: never down by more than measurement noise, clearly up over the whole range.
    assert np.all(np.diff(rows, axis=1) > -0.02), rows
    assert np.all(rows[:, -1] - rows[:, 0] > 0.15), rows
    assert np.all(np.diff(rows.mean(axis=0)) > 0), rows


def test_line_has_no_aperture():
    for seed in range(4):
        f = extract_features(render_preshape("line", seed / 3, rng=np.random.default_rng(seed)))
        assert f[5] < 0.05


def test_paper_training_matrix_pattern():
    """13 preshapes (1 line, 3 u, 3 v, 3 two_curves, 3 line_curve) give the pattern of P."""
    shapes = [("line", 0.0)] + [(k, a) for k in PRESHAPES[1:] for a in (0.2, 0.5, 0.8)]
    P = np.stack([extract_features(render_preshape(k, a, canonical=True)) for k, a in shapes], 1)
    assert P.shape == (6, 13)
    expected = np.array([PATTERN[k] for k, _ in shapes], float).T
    assert np.max(np.abs(P[:5] - expected)) < 0.1, np.round(P, 2)
    assert P[5, 0] < 0.05
    for c in range(4):
        block = P[5, 1 + 3 * c: 4 + 3 * c]
        assert np.all(np.diff(block) > 0) and block[0] > 0.05, np.round(P, 2)


def _rect(img, p0, p1, t):
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    d = p1 - p0
    n = np.array([-d[1], d[0]]) / np.hypot(*d) * t / 2
    cv2.fillPoly(img, [np.round([p0 + n, p1 + n, p1 - n, p0 - n]).astype(np.int32)], 255)


def _handmade(kind, t):
    """The classes drawn another way: flat-ended bars and elliptic arcs, 400 x 400."""
    img = np.zeros((400, 400), np.uint8)
    if kind == "line":
        _rect(img, (200, 60), (200, 340), t)
    elif kind == "v":
        h = math.radians(20)
        for sign in (-1, 1):
            _rect(img, (200, 330), (200 + sign * 260 * math.sin(h), 330 - 260 * math.cos(h)), t)
    elif kind == "u":
        cv2.ellipse(img, (200, 150), (80, 170), 0, 0, 180, 255, t)
    elif kind == "two_curves":
        cv2.ellipse(img, (200, 200), (110, 140), 0, -50, 230, 255, t)
    else:
        _rect(img, (120, 340), (120, 80), t)
        cv2.ellipse(img, (120, 210), (150, 130), 0, -50, 90, 255, t)
    return img


@pytest.mark.parametrize("kind", PRESHAPES)
def test_other_drawings_rotations_and_polarity(kind):
    for t in (14, 28):
        base = _handmade(kind, t)
        for angle in (0, 37, 180, 250):
            rot = cv2.getRotationMatrix2D((200, 200), angle, 1.0)
            img = cv2.warpAffine(base, rot, (400, 400), flags=cv2.INTER_NEAREST)
            assert _pattern_ok(extract_features(img), kind), (kind, t, angle)
            assert _pattern_ok(extract_features(255 - img), kind), (kind, t, angle, "inverted")
        assert _pattern_ok(extract_features(np.fliplr(base).copy()), kind)


def test_input_forms_agree(tmp_path):
    mask = render_preshape("v", 0.5, canonical=True)
    ref = extract_features(mask)
    path = tmp_path / "v.png"
    assert cv2.imwrite(str(path), mask)
    assert np.array_equal(extract_features(str(path)), ref)
    assert np.array_equal(extract_features(path), ref)
    assert np.array_equal(extract_features(mask > 0), ref)
    assert np.array_equal(extract_features(mask.astype(np.float32) / 255.0), ref)
    assert np.array_equal(extract_features(mask[:, :, None]), ref)
    assert np.array_equal(extract_features(cv2.cvtColor(mask, cv2.COLOR_GRAY2BGR)), ref)
    assert np.array_equal(extract_features(cv2.cvtColor(mask, cv2.COLOR_GRAY2BGRA)), ref)


def test_deterministic():
    photo = render_preshape("two_curves", 0.4, style="photo", rng=np.random.default_rng(8))
    assert np.array_equal(extract_features(photo), extract_features(photo.copy()))


def test_huge_image_is_downscaled():
    big = render_preshape("line_curve", 0.5, size=2048, canonical=True)
    f = extract_features(big)
    assert _pattern_ok(f, "line_curve")
    assert analyse(big)["mask"].shape == (256, 256)
    small = extract_features(render_preshape("line_curve", 0.5, size=256, canonical=True))
    assert abs(f[5] - small[5]) < 0.03


def test_non_square_and_small_images():
    wide = np.zeros((200, 500), np.uint8)
    wide[40:160, 150:350] = render_preshape("u", 0.5, size=200, canonical=True)[40:160, :]
    assert _pattern_ok(extract_features(wide), "u")
    assert _pattern_ok(extract_features(render_preshape("v", 0.6, size=48, canonical=True)), "v")


def _noise_gray():
    return np.random.default_rng(0).integers(0, 256, (128, 128), dtype=np.uint8)


def _noise_colour():
    return np.random.default_rng(1).integers(0, 256, (128, 128, 3), dtype=np.uint8)


@pytest.mark.parametrize("image, match", [
    (np.zeros((0, 0), np.uint8), "empty"),
    (np.zeros((64, 0, 3), np.uint8), "empty"),
    (np.zeros((64, 64), np.int32), "dtype"),
    (np.zeros((64, 64), np.complex64), "dtype"),
    (np.full((64, 64), np.nan, np.float32), "NaN"),
    (np.full((64, 64), 2.0), r"\[0, 1\]"),
    (np.zeros((64, 64, 2), np.uint8), "channels"),
    (np.zeros((4, 64, 64, 3), np.uint8), "channels"),
    (np.zeros(64, np.uint8), "channels"),
    (np.zeros((1, 1), np.uint8), "1x1"),
    (np.zeros((64, 64), np.uint8), "no hand"),
    (np.full((64, 64), 255, np.uint8), "no hand"),
    (np.zeros((64, 64, 3), np.uint8), "no hand"),
    (np.full((64, 64, 3), 255, np.uint8), "no hand"),
    (_noise_gray(), "no hand"),
    (_noise_colour(), "no hand"),
    ([[0, 255], [255, 0]], "path or a numpy array"),
])
def test_bad_images(image, match):
    with pytest.raises(ValueError, match=match):
        extract_features(image)


def test_bad_paths(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        extract_features(tmp_path / "missing.png")
    text = tmp_path / "notes.png"
    text.write_text("not an image")
    with pytest.raises(ValueError, match="not an image"):
        extract_features(str(text))
    with pytest.raises(ValueError, match="does not exist"):
        extract_features(tmp_path)  # a directory


def test_cli(tmp_path, capsys):
    path = tmp_path / "hand.png"
    cv2.imwrite(str(path), render_preshape("two_curves", 0.5, style="photo",
                                           rng=np.random.default_rng(2)))
    out = tmp_path / "debug.png"
    assert main([str(path), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    for name in FEATURE_NAMES:
        assert name in printed
    debug = cv2.imread(str(out))
    assert debug is not None and debug.shape == (256, 4 * 256, 3)
    assert main([str(tmp_path / "missing.png")]) == 2
    assert "does not exist" in capsys.readouterr().err
