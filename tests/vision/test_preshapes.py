import math

import cv2
import numpy as np
import pytest

from swarm_env.vision.preshapes import PRESHAPES, SKIN_CB, SKIN_CR, render_preshape


def test_kinds_in_order():
    assert PRESHAPES == ("line", "u", "v", "two_curves", "line_curve")


@pytest.mark.parametrize("kind", PRESHAPES)
def test_mask_and_photo_types(kind):
    rng = np.random.default_rng(3)
    mask = render_preshape(kind, 0.4, size=128, rng=rng)
    assert mask.shape == (128, 128) and mask.dtype == np.uint8
    assert set(np.unique(mask)) <= {0, 255} and mask.max() == 255
    photo = render_preshape(kind, 0.4, size=96, style="photo", rng=rng)
    assert photo.shape == (96, 96, 3) and photo.dtype == np.uint8


@pytest.mark.parametrize("style", ["mask", "photo"])
def test_same_seed_same_bits(style):
    a = render_preshape("two_curves", 0.3, style=style, rng=np.random.default_rng(11))
    b = render_preshape("two_curves", 0.3, style=style, rng=np.random.default_rng(11))
    c = render_preshape("two_curves", 0.3, style=style, rng=np.random.default_rng(12))
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.array_equal(render_preshape("v", 0.5, style=style), render_preshape("v", 0.5, style=style))


def _components(mask):
    n, labels, stats, _ = cv2.connectedComponentsWithStats((mask > 0).astype(np.uint8), 8)
    return n - 1, stats[1:]


@pytest.mark.parametrize("kind", PRESHAPES)
@pytest.mark.parametrize("aperture", [0.0, 0.5, 1.0])
def test_canonical_silhouette(kind, aperture):
    size = 256
    mask = render_preshape(kind, aperture, size=size, canonical=True)
    # The rng is never consulted: the canonical hand is a function of the aperture alone.
    other = render_preshape(kind, aperture, size=size, canonical=True, rng=np.random.default_rng(99))
    assert np.array_equal(mask, other)
    count, stats = _components(mask)
    assert count == 1
    x, y, w, h, area = stats[0]
    assert 0.5 <= max(w, h) / size <= 0.85
    cx, cy = x + 0.5 * w, y + 0.5 * h
    assert abs(cx - size / 2) < 3 and abs(cy - size / 2) < 3
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    width = 2.0 * area / cv2.arcLength(contours[0], True)  # mean stroke width = 2 A / P
    assert width >= 0.06 * size


@pytest.mark.parametrize("kind", PRESHAPES)
def test_canonical_changes_only_with_aperture(kind):
    a0 = render_preshape(kind, 0.0, canonical=True)
    a1 = render_preshape(kind, 1.0, canonical=True)
    assert np.array_equal(a0, a1) == (kind == "line")


@pytest.mark.parametrize("kind", PRESHAPES)
def test_random_hand_stays_inside_and_connected(kind):
    for seed in range(8):
        mask = render_preshape(kind, seed / 7, rng=np.random.default_rng(seed))
        mask = cv2.medianBlur(mask, 3)  # drop the salt-and-pepper specks
        count, stats = _components(mask)
        x, y, w, h, _ = stats[np.argmax(stats[:, 4])]
        assert x > 0 and y > 0 and x + w < mask.shape[1] and y + h < mask.shape[0]
        assert count == 1


def test_random_poses_differ_from_canonical():
    canon = render_preshape("v", 0.5, canonical=True)
    poses = [render_preshape("v", 0.5, rng=np.random.default_rng(s)) for s in range(4)]
    assert all(not np.array_equal(p, canon) for p in poses)
    assert len({p.tobytes() for p in poses}) == 4


@pytest.mark.parametrize("canonical", [True, False])
def test_photo_hand_is_skin_and_background_is_not(canonical):
    for seed in range(4):
        mask = render_preshape("line_curve", 0.5, style="mask", canonical=canonical,
                               rng=np.random.default_rng(seed))
        photo = render_preshape("line_curve", 0.5, style="photo", canonical=canonical,
                                rng=np.random.default_rng(seed))
        ycc = cv2.cvtColor(photo, cv2.COLOR_BGR2YCrCb)
        skin = cv2.inRange(ycc, (0, SKIN_CR[0], SKIN_CB[0]), (255, SKIN_CR[1], SKIN_CB[1])) > 0
        # Same seed, same pose (the style only changes how the silhouette is painted); the
        # mask's specks are drawn after the pose, so compare against its median-filtered copy.
        hand = cv2.medianBlur(mask, 3) > 0
        inter = np.count_nonzero(skin & hand)
        union = np.count_nonzero(skin | hand)
        assert inter / union > 0.8


@pytest.mark.parametrize("kwargs, match", [
    (dict(kind="fist", aperture=0.5), "unknown preshape kind"),
    (dict(kind="u", aperture=-0.01), "aperture"),
    (dict(kind="u", aperture=1.01), "aperture"),
    (dict(kind="u", aperture=math.nan), "aperture"),
    (dict(kind="u", aperture="wide"), "aperture"),
    (dict(kind="u", aperture=0.5, size=16), "size"),
    (dict(kind="u", aperture=0.5, size=128.0), "size"),
    (dict(kind="u", aperture=0.5, size=True), "size"),
    (dict(kind="u", aperture=0.5, style="sketch"), "style"),
    (dict(kind="u", aperture=0.5, rng=42), "rng"),
])
def test_bad_arguments(kwargs, match):
    kind = kwargs.pop("kind")
    aperture = kwargs.pop("aperture")
    with pytest.raises(ValueError, match=match):
        render_preshape(kind, aperture, **kwargs)
