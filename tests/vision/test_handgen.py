"""The independent hand renderer: independence from the project's renderer, splits, truth."""

import ast
from pathlib import Path

import cv2
import numpy as np
import pytest

from swarm_env.vision import handgen
from swarm_env.vision.preshapes import PRESHAPES


def test_shares_no_code_with_the_project_renderer():
    tree = ast.parse(Path(handgen.__file__).read_text())
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            imported.add(node.module or "")
    assert not any(name.startswith("swarm_env") for name in imported), imported
    assert handgen.KINDS == PRESHAPES


def test_splits_are_deterministic_and_disjoint():
    dev = [h.image for h in handgen.sample_set("dev", 6)]
    again = [h.image for h in handgen.sample_set("dev", 6)]
    test = [h.image for h in handgen.sample_set("test", 6)]
    assert all(np.array_equal(a, b) for a, b in zip(dev, again))
    assert not any(np.array_equal(a, b) for a, b in zip(dev, test))
    other_seed = [h.image for h in handgen.sample_set("dev", 6, seed=1)]
    assert not any(np.array_equal(a, b) for a, b in zip(dev, other_seed))


def test_drawn_turning_follows_the_class_geometry():
    """The drawn fingers' turning from tip to tip (params["drawn_turning_deg"]), median of 30 hands
    of one seed each at aperture 0 and 1: a U's arms end parallel (180 degrees) and flare by up to
    30 degrees each (120), a V opens from 28 to 90 degrees (turning 152 -> 90), and every class
    turns less as the hand opens, each hand at both apertures drawn with the same variation. The
    medians were 179 / 122, 149 / 84, 268 / 199 and 213 / 157 when this was written; a line has
    none."""
    def turning(kind, aperture):
        return np.array([handgen.render_hand(kind, aperture, np.random.default_rng([9, s])).params["drawn_turning_deg"]
                         for s in range(30)])

    assert handgen.render_hand("line", 0.5, np.random.default_rng(0)).params["drawn_turning_deg"] is None
    closed, opened = turning("u", 0.0), turning("u", 1.0)
    assert abs(np.median(closed) - 180.0) < 8.0 and abs(np.median(opened) - 120.0) < 8.0
    closed, opened = turning("v", 0.0), turning("v", 1.0)
    assert abs(np.median(closed) - 152.0) < 8.0 and abs(np.median(opened) - 90.0) < 8.0
    for kind in ("two_curves", "line_curve"):
        closed, opened = turning(kind, 0.0), turning(kind, 1.0)
        assert np.median(closed) - np.median(opened) > 40.0, kind
        assert np.mean(opened < closed) >= 0.9, kind


def test_truth_and_styles():
    hands = list(handgen.sample_set("dev", 40))
    assert [h.kind for h in hands[:5]] == list(PRESHAPES)
    assert {h.style for h in hands} == {"mask", "photo"}
    assert any(h.forearm for h in hands) and not all(h.forearm for h in hands)
    for h in hands:
        assert 0.0 <= h.aperture <= 1.0
        assert h.image.dtype == np.uint8 and h.image.shape[:2] == (256, 256)
        assert h.image.ndim == (3 if h.style == "photo" else 2)
        assert set(np.unique(h.silhouette)) <= {0, 255} and set(np.unique(h.hand)) <= {0, 255}
        hand = h.hand > 0
        border = np.concatenate([hand[0], hand[-1], hand[:, 0], hand[:, -1]])
        assert not border.any(), "the hand itself lies inside the image"
        sil = h.silhouette > 0
        touches = np.concatenate([sil[0], sil[-1], sil[:, 0], sil[:, -1]]).any()
        assert touches == h.forearm, "a forearm enters from the border"
        assert np.all(sil[hand])
        assert 0.03 * 256 - 1e-6 <= h.params["finger_width_px"] <= 0.15 * 256 + 1e-6
        assert 0.25 * 256 - 1e-6 <= h.params["hand_extent_px"] <= 0.9 * 256 + 1e-6


def test_tip_gap_grows_with_the_aperture():
    for kind in PRESHAPES[1:]:
        gaps = []
        for a in (0.0, 0.5, 1.0):
            rng = np.random.default_rng(3)
            fingers = handgen._fingers(kind, a, rng, 0.05)
            gaps.append(float(np.hypot(*(fingers[0][0][-1] - fingers[1][0][-1]))))
        assert gaps[0] < gaps[1] < gaps[2], (kind, gaps)


def test_hard_clutter_takes_the_hands_tone_beside_it():
    """The same hand drawn with hard clutter: the same geometry, and the ring of pixels just
    outside its silhouette is more often near the hand's colour (the segmenter's training's hard
    case; when written, 19 % of those pixels within 40 of the hand's median BGR, against 5.7 %)."""
    near = {False: [], True: []}
    for i in range(24):
        hands = {hard: handgen.render_hand(handgen.KINDS[i % 5], 0.5, np.random.default_rng([7, i]),
                                           size=128, style="photo", hard_clutter=hard) for hard in near}
        np.testing.assert_array_equal(hands[False].silhouette, hands[True].silhouette)
        inside = cv2.erode(hands[False].silhouette, np.ones((3, 3), np.uint8)) > 0
        ring = (cv2.dilate(hands[False].silhouette, np.ones((9, 9), np.uint8)) > 0) & (hands[False].silhouette == 0)
        for hard, hand in hands.items():
            image = hand.image.astype(np.float64)
            tone = np.median(image[inside], axis=0)
            near[hard].append(np.mean(np.linalg.norm(image[ring] - tone, axis=1) < 40.0))
    assert np.mean(near[True]) > 2.0 * np.mean(near[False]), (np.mean(near[True]), np.mean(near[False]))


@pytest.mark.parametrize("call, match", [
    (lambda: handgen.render_hand("fist", 0.5, np.random.default_rng(0)), "unknown hand kind"),
    (lambda: handgen.render_hand("v", 1.5, np.random.default_rng(0)), "aperture"),
    (lambda: handgen.render_hand("v", 0.5, np.random.default_rng(0), style="x"), "style"),
    (lambda: handgen.render_hand("v", 0.5, np.random.default_rng(0), size=16), "size"),
    (lambda: handgen.render_hand("v", 0.5, np.random.default_rng(0), hard_clutter=True), "hard_clutter"),
    (lambda: list(handgen.sample_set("train", 2)), "split"),
    (lambda: list(handgen.sample_set("dev", 0)), "positive"),
])
def test_bad_arguments(call, match):
    with pytest.raises(ValueError, match=match):
        call()


@pytest.mark.parametrize("split", ["dev", "test"])
def test_every_class_comes_with_and_without_a_palm(split):
    hands = list(handgen.sample_set(split, 60))
    for kind in PRESHAPES:
        palms = {h.params["palm"] for h in hands if h.kind == kind}
        assert palms == {True, False}, (kind, palms)
    assert not any(h.forearm for h in hands if not h.params["palm"])
