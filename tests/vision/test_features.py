import math

import cv2
import numpy as np
import pytest

from swarm_env.vision.features import (BRANCH_CONTRAST_TOP, BRANCH_SAG, FEATURE_NAMES, INDICATOR_PATTERN, INWARD_TURN,
                                      LINE_SAG, _open_bridged_tips, analyse, arc_gap, extract_features,
                                      indicator_entries, main, pattern_class)
from swarm_env.vision.preshapes import PRESHAPES, render_preshape

# The paper's pattern (Fig. 4 / matrix P) of the five indicator entries per class.
PATTERN = INDICATOR_PATTERN


def _pattern_ok(features, kind):
    return bool(np.all((features[:5] > 0.5) == np.array(PATTERN[kind], bool)))


def test_names():
    assert FEATURE_NAMES == ("line_edge", "u_fit", "v_fit", "two_curves_fit", "one_curve_fit",
                             "aperture")
    assert [INDICATOR_PATTERN[k] for k in PRESHAPES] == [
        (1, 0, 0, 0, 0), (0, 1, 0, 0, 0), (0, 0, 1, 0, 0), (0, 0, 0, 1, 1), (1, 0, 0, 0, 1)]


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
    # A photo's outline is its blurred rim: the U's flaring arm (sagitta 0.07 where the
    # straight/curved margin is 0.05) reads a little less decided than on the mask.
    tolerance = 0.1 if style == "mask" else 0.15
    for kind in PRESHAPES:
        f = extract_features(render_preshape(kind, 0.5, style=style, rng=np.random.default_rng(5)))
        assert np.max(np.abs(f[:5] - np.array(PATTERN[kind]))) < tolerance, (kind, f)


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


def _photo_hand(kind="v", seed=2):
    from swarm_env.vision.handgen import render_hand

    return render_hand(kind, 0.5, np.random.default_rng(seed), style="photo").image


def _cut_by_border():
    image = render_preshape("v", 0.6, size=256, canonical=True)
    return np.ascontiguousarray(image[:, 70:])  # a finger runs out of the picture


def _no_hand_scene():
    rng = np.random.default_rng(5)
    scene = np.full((256, 256, 3), (170, 110, 40), np.uint8)  # a blue-green wall
    cv2.rectangle(scene, (30, 40), (120, 200), (40, 160, 60), -1)
    return np.clip(scene + rng.normal(0, 6, scene.shape), 0, 255).astype(np.uint8)


def _huge():
    small = render_preshape("line_curve", 0.5, size=256, canonical=True)
    return cv2.resize(small, (10_000, 10_000), interpolation=cv2.INTER_NEAREST)


@pytest.mark.parametrize("make", [
    lambda: np.full((128, 128, 3), 90, np.uint8),                      # uniform
    lambda: np.random.default_rng(3).integers(0, 256, (256, 256, 3), dtype=np.uint8),  # noise
    _no_hand_scene,
    _cut_by_border,
    _huge,
    lambda: render_preshape("u", 0.5, canonical=True)[..., None],      # 1 channel
    lambda: cv2.cvtColor(_photo_hand(), cv2.COLOR_BGR2BGRA),           # RGBA
    lambda: _photo_hand().astype(np.uint16) * 257,                     # 16 bit
], ids=["uniform", "noise", "no-hand", "cut-by-border", "10000x10000", "1-channel", "rgba", "16-bit"])
def test_hard_inputs_give_an_answer_or_a_clear_error(make):
    image = make()
    try:
        features = extract_features(image)
    except ValueError as err:
        assert str(err)  # a clear message, nothing from deep inside numba or OpenCV
        return
    assert features.shape == (6,) and features.dtype == np.float32
    assert np.all((features >= 0) & (features <= 1))


def test_16_bit_and_rgba_read_as_their_8_bit_picture():
    photo = _photo_hand()
    f = extract_features(photo)
    np.testing.assert_array_equal(extract_features(photo.astype(np.uint16) * 257), f)
    np.testing.assert_array_equal(extract_features(cv2.cvtColor(photo, cv2.COLOR_BGR2BGRA)), f)



@pytest.mark.parametrize("name", ["bare_line_curve_240.png", "bare_line_curve_246.png"])
def test_line_meets_curve_at_a_bare_corner(name):
    """A short straight finger meeting a curled one at a bare corner (no palm; drawn by a crude
    third renderer): the two-parabola split lands inside the curve and reads two curves; the
    straight stretch from the tip finds the corner."""
    from pathlib import Path

    info = analyse(str(Path(__file__).parent / "data" / name))
    assert pattern_class(info["features"]) == "line_curve", (info["sagitta"], info["turning_deg"])


@pytest.mark.parametrize("sags, turning, kind", [
    ((LINE_SAG - 0.05, 0.01, 0.01), 0.5, "line"),
    ((LINE_SAG + 0.2, 0.01, BRANCH_SAG - 0.03), 1.0, "v"),
    ((LINE_SAG + 0.2, BRANCH_CONTRAST_TOP + 0.02, BRANCH_SAG - 0.03), 2.0, "line_curve"),
    ((LINE_SAG + 0.2, BRANCH_SAG + 0.05, BRANCH_SAG + 0.06), INWARD_TURN - 0.25, "u"),
    ((LINE_SAG + 0.2, BRANCH_SAG + 0.05, BRANCH_SAG + 0.06), INWARD_TURN + 0.25, "two_curves"),
])
def test_indicator_entries_decide_by_the_named_margins(sags, turning, kind):
    entries = indicator_entries(*sags, turning, 0.4)
    assert entries.dtype == np.float32 and entries.shape == (6,)
    assert pattern_class(entries) == kind
    assert np.min(np.abs(entries[:5] - 0.5)) > 0.4  # 3 or more logistic widths from every margin: decided
    # the aperture of a bent stroke: its tip gap, averaged with an arc's gap where both branches are curved
    aperture = {"line": 0.0, "v": 0.4, "line_curve": 0.4}.get(kind, 0.5 * (0.4 + arc_gap(turning)))
    assert entries[5] == pytest.approx(aperture, abs=0.02)


def test_arc_gap_is_the_chord_of_an_arc():
    assert arc_gap(0.0) == 1.0
    assert arc_gap(np.pi) == pytest.approx(2.0 / np.pi)
    assert arc_gap(2.0 * np.pi) == pytest.approx(0.0, abs=1e-12)
    # a unit-length arc of radius 1 / T: chord 2 sin(T / 2) / T, measured from its end points
    for turning in (0.3, 1.7, 3.9):
        ends = np.array([np.sin(turning), 1.0 - np.cos(turning)]) / turning
        assert arc_gap(turning) == pytest.approx(float(np.hypot(*ends)))
    assert np.all(np.diff([arc_gap(t) for t in np.linspace(0.0, 2.0 * np.pi, 50)]) < 0)


def test_a_curved_stroke_reads_its_aperture_from_its_gap_and_its_turning():
    """Two curved branches: the aperture rises with the tip gap and as the turning falls (the arms
    flare), and is the mean of the two readings; a V and a line + curve keep the tip gap."""
    curved = (LINE_SAG + 0.2, BRANCH_SAG + 0.05, BRANCH_SAG + 0.06)
    for turning in (2.0, 2.6, 3.0):
        assert indicator_entries(*curved, turning, 0.5)[5] == pytest.approx(0.5 * (0.5 + arc_gap(turning)), abs=1e-3)
        for straight_one in ((0.01, 0.01), (0.01, BRANCH_CONTRAST_TOP + 0.05)):
            assert indicator_entries(LINE_SAG + 0.2, *straight_one, turning, 0.5)[5] == pytest.approx(0.5, abs=0.01)
    assert indicator_entries(*curved, 2.6, 0.5)[5] > indicator_entries(*curved, 3.0, 0.5)[5]
    assert indicator_entries(*curved, 3.0, 0.6)[5] > indicator_entries(*curved, 3.0, 0.5)[5]
    # the arc reads arc_turning where one is given; the class reads the turning still
    carried = indicator_entries(*curved, 3.0, 0.5, arc_turning=3.4)
    assert carried[5] == pytest.approx(0.5 * (0.5 + arc_gap(3.4)), abs=1e-3)
    assert np.array_equal(carried[:5], indicator_entries(*curved, 3.0, 0.5)[:5])


@pytest.mark.parametrize("total_deg", [150.0, 180.0])
def test_the_arc_turning_carries_the_bend_on_to_the_outline(total_deg):
    """A thin circular stroke turning by total_deg: the path's end tangents, a radius and the trim
    short of each end, miss about 20 degrees of it; carried on to the outline at the stroke's
    mean rate, the turning misses less than half as much (4 and 8 degrees measured)."""
    img = np.zeros((256, 256), np.uint8)
    t = np.radians(np.linspace(-90.0 - total_deg / 2, -90.0 + total_deg / 2, 200))
    centre_line = np.stack([128 + 70 * np.cos(t), 110 - 70 * np.sin(t)], 1)
    cv2.polylines(img, [np.round(centre_line * 16).astype(np.int32)], False, 255, 10, cv2.LINE_AA, 4)
    info = analyse(img)
    shortfall = total_deg - info["turning_deg"]
    assert shortfall > 10.0
    assert abs(info["arc_turning_deg"] - total_deg) < 0.5 * shortfall


def test_a_branch_beside_a_mildly_curved_partner_must_be_straighter():
    """A branch of sagitta 0.04 reads straight beside a clearly curved partner (a line + curve) and
    curved beside a mildly curved one (a U whose arm came out a little straighter), where the
    margin alone (BRANCH_SAG, 0.05) would call it straight both times."""
    beside_curved = indicator_entries(LINE_SAG + 0.2, BRANCH_CONTRAST_TOP + 0.02, 0.04, 2.0, 0.4)
    beside_mild = indicator_entries(LINE_SAG + 0.2, 0.07, 0.04, 2.0, 0.4)
    assert pattern_class(beside_curved) == "line_curve"
    assert pattern_class(beside_mild) == "u"
    assert pattern_class(indicator_entries(LINE_SAG + 0.2, 0.04, 0.07, 2.0, 0.4)) == "u"  # either branch


@pytest.mark.parametrize("name, kind, rule", [
    # a small hand on a long, wide forearm: the hand keeps under MIN_HAND_SHARE of the skeleton
    ("forearm_small_hand_line_curve.png", "line_curve", "ARM_WIDENING"),
    # a palm cut by the border, its arm out of view: the walk from the border runs into a finger
    ("palm_at_border_two_curves.png", "two_curves", "CUT_FINGER_SHARE"),
    ("palm_at_border_v.png", "v", "CUT_FINGER_SHARE"),
])
def test_forearm_cut_keeps_the_fingers(name, kind, rule, monkeypatch):
    """Masks of handgen's dev split (seeds 5 and 7) that the forearm cut misread before each rule."""
    from pathlib import Path

    from swarm_env.vision import features

    path = str(Path(__file__).parent / "data" / name)
    assert pattern_class(analyse(path)["features"]) == kind
    monkeypatch.setattr(features, rule, {"ARM_WIDENING": 1e9, "CUT_FINGER_SHARE": 1.0}[rule])
    assert pattern_class(analyse(path)["features"]) != kind  # the rule is what reads it right


@pytest.mark.parametrize("name, kind, part", [
    # an arm whose ragged outline left a skeleton spur: the walk stopped on it short of the wrist
    ("forearm_spur_line.png", "line", "prune_spurs"),
    # a palm wider than the arm: the disks' round notch left two horns beside the wrist
    ("forearm_wide_palm_u.png", "u", "_straighten_wrist"),
])
def test_forearm_walk_and_wrist_cut(name, kind, part, monkeypatch):
    """Masks of handgen's dev split (seeds 5 and 3) that the forearm cut misread before each part.
    The branch contrast (BRANCH_CONTRAST_SLOPE) reads the wide palm's U right on its own too, so it
    is held off here to show each part's effect alone."""
    from pathlib import Path

    from swarm_env.vision import features

    path = str(Path(__file__).parent / "data" / name)
    monkeypatch.setattr(features, "BRANCH_CONTRAST_SLOPE", 0.0)
    assert pattern_class(analyse(path)["features"]) == kind
    monkeypatch.setattr(features, part, {"prune_spurs": lambda skel, dist, floor: skel.copy(),
                                         "_straighten_wrist": lambda *args: None}[part])
    assert pattern_class(analyse(path)["features"]) != kind  # the part is what reads it right


def test_forearm_walk_leaves_a_hooked_cut_end():
    """A U mask of handgen's dev split (seed 3) whose arm's cut end thinned to a one-pixel hook:
    the walk from the border stepped into it and stopped, and the arm stayed on (read as a line);
    kernels' test_walk_from_tip_stops_at_the_branch_and_not_in_a_hook has the rule on its own."""
    from pathlib import Path

    info = analyse(str(Path(__file__).parent / "data" / "forearm_hooked_end_u.png"))
    assert pattern_class(info["features"]) == "u"
    assert not info["mask"][-1].any()  # the arm that entered from the bottom border is cut off


def test_confidence():
    """In [0, 1]; every canonical preshape reads sure; a shape between two classes (a V whose
    arms bend a little: straight or curved?) reads less sure than the clear V."""
    from swarm_env.vision.features import LOW_CONFIDENCE

    for kind in PRESHAPES:
        for a in (0.0, 0.5, 1.0):
            info = analyse(render_preshape(kind, a, canonical=True))
            assert LOW_CONFIDENCE < info["confidence"] <= 1.0, (kind, a, info["confidence"])
    clear = analyse(render_preshape("v", 0.5, canonical=True))["confidence"]
    rng = np.random.default_rng(0)
    photo = analyse(render_preshape("v", 0.5, style="photo", rng=rng))
    assert 0.0 <= photo["confidence"] <= 1.0
    assert 0.0 <= photo["segmentation_margin"] <= 1.0 and 0.0 <= photo["decision_margin"] <= 1.0
    img = np.zeros((256, 256), np.uint8)
    for end in ((60, 60), (196, 60)):  # two arms that bend by about the straight/curved margin
        pts = np.array([(128 + t * (end[0] - 128), 200 + t * (end[1] - 200) + 14 * math.sin(math.pi * t))
                        for t in np.linspace(0, 1, 30)])
        cv2.polylines(img, [np.round(pts).astype(np.int32)], False, 255, 14)
    assert analyse(img)["confidence"] < clear


def test_outline_tip_runs_to_the_mask_edge():
    from swarm_env.vision.features import _outline_tip
    bar = np.zeros((20, 60), np.uint8)
    bar[8:13, 10:51] = 1  # a bar from x = 10 to x = 50
    tip, travelled = _outline_tip(bar, np.array([40.0, 10.0]), np.array([3.0, 0.0]))
    assert abs(tip[0] - 50.0) <= 0.5 and abs(tip[1] - 10.0) < 1e-9 and abs(travelled - 10.0) <= 0.5
    tip, travelled = _outline_tip(bar, np.array([20.0, 10.0]), np.array([0.0, -1.0]))
    assert abs(tip[1] - 8.0) <= 0.5 and travelled <= 2.5
    tip, travelled = _outline_tip(bar, np.array([20.0, 10.0]), np.zeros(2))  # no direction
    assert np.array_equal(tip, [20.0, 10.0]) and travelled == 0.0


def test_a_photo_region_with_a_hole_is_opened_through_its_thinnest_wall():
    """Two fingertips the segmentation joined leave a ring: _open_bridged_tips cuts it open where
    its wall is thinnest (the bridge), so the skeleton has two tips again; a region without a
    hole is returned as it is."""
    ring = np.zeros((80, 80), np.uint8)
    cv2.circle(ring, (40, 40), 25, 1, -1)
    cv2.circle(ring, (40, 44), 17, 0, -1)  # the hole sits low: the wall is thinnest at the bottom
    opened = _open_bridged_tips(ring)
    contours, hierarchy = cv2.findContours(opened, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_NONE)
    assert all(h[3] < 0 for h in hierarchy[0])  # no hole left
    cut = np.argwhere((ring == 1) & (opened == 0))
    assert 0 < len(cut) < 20 and cut[:, 0].min() > 60  # a few pixels, in the bottom wall
    solid = np.zeros((80, 80), np.uint8)
    cv2.circle(solid, (40, 40), 25, 1, -1)
    assert _open_bridged_tips(solid) is solid
