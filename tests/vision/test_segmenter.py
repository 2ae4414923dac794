"""The learned photo segmenter: its shipped weights, the script that makes them, its masks on
test-split photos it was not trained or tuned on."""

import cv2
import numpy as np
import pytest

from swarm_env.vision import features, handgen, make_segmenter, segmenter

TINY = dict(images=16, val_images=4, epochs=1, batch=8, project_share=0.25)


def test_shipped_weights_load_and_say_how_they_were_made():
    net, record = segmenter.load()
    assert record["made_by"] == "python -m swarm_env.vision.make_segmenter"
    cfg = make_segmenter.SegmenterConfig(**record["config"])  # a config this version accepts
    assert cfg == make_segmenter.SegmenterConfig()  # the script's defaults remake the shipped file
    assert record["validation_iou"]["median"] >= 0.9, record["validation_iou"]
    assert sum(p.numel() for p in net.parameters()) < 500_000  # small: it ships in the package


def test_masks_of_test_photos_match_their_silhouettes():
    """Photos of the test split (never drawn by make_segmenter): the photo segmentation covers the
    true silhouette (forearm included) better than the hand-made cues alone. On these 20 photos,
    with the shipped weights (trained with a quarter of hard-clutter photos): IoU mean 0.935, median
    0.957 (the cues: 0.767, 0.877; without the hard clutter, when this was written: 0.937, 0.951; the
    weights of 14,000 photos x 22 epochs: 0.924, 0.952; 12,000 x 20: 0.920, 0.943; the first
    segmenter, trained on handgen only, with the margin counting the outline: 0.867, 0.911)."""
    ious = {"segmentation": [], "cues": []}
    for hand in handgen.sample_set("test", 40, seed=3):
        if hand.style != "photo":
            continue
        img = features._load(hand.image)
        truth = hand.silhouette > 0
        for name, segment in (("segmentation", features._segment_photo), ("cues", features._photo_candidates)):
            region = segment(img)[0] > 0
            ious[name].append(np.count_nonzero(region & truth) / np.count_nonzero(region | truth))
    learned, cues = np.array(ious["segmentation"]), np.array(ious["cues"])
    assert learned.size == 20
    assert learned.mean() >= cues.mean() + 0.1 and np.median(learned) >= 0.92, (learned.round(3), cues.round(3))


def test_probability_has_the_image_shape_and_is_deterministic():
    hand = handgen.render_hand("v", 0.5, np.random.default_rng(0), style="photo")
    for shape in ((256, 256), (256, 180), (100, 256)):
        img = np.ascontiguousarray(hand.image[:shape[0], :shape[1]])
        prob = segmenter.hand_probability(img)
        assert prob.shape == shape and prob.dtype == np.float32
        assert np.all((prob >= 0) & (prob <= 1))
        np.testing.assert_array_equal(prob, segmenter.hand_probability(img.copy()))


def test_make_segmenter_is_reproducible_and_writes_a_loadable_file(tmp_path):
    paths = []
    for k in range(2):
        paths.append(tmp_path / f"seg{k}.npz")
        assert make_segmenter.main([f"--{key.replace('_', '-')}={value}" for key, value in TINY.items()]
                                   + ["--out", str(paths[-1])]) == 0
    first, second = np.load(paths[0]), np.load(paths[1])
    assert first.files == second.files and len(first.files) > 10
    for key in first.files:
        if key != "record":  # the record holds the training's wall time too
            np.testing.assert_array_equal(first[key], second[key])
    net, record = segmenter.load(str(paths[0]))
    assert record["config"]["images"] == TINY["images"]
    assert set(record["validation_iou"]) == {"median", "mean", "above_0.9", "handgen", "project"}


@pytest.mark.parametrize("change, match", [
    ({"images": 0}, "images must be a positive integer"),
    ({"epochs": 1.5}, "epochs must be a positive integer"),
    ({"lr": 0.0}, "lr must be positive"),
    ({"dice_weight": -1.0}, "dice_weight must be >= 0"),
    ({"project_share": 1.5}, "project_share must be in"),
    ({"hard_share": -0.1}, "hard_share must be in"),
])
def test_bad_configs_are_named(change, match):
    with pytest.raises(ValueError, match=match):
        make_segmenter.SegmenterConfig(**change)


def test_missing_or_foreign_weights_are_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="are missing: make them with"):
        segmenter.load(str(tmp_path / "none.npz"))
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, record=np.array('{"made_by": "x"}'), **{"w/head.weight": np.zeros((1, 3, 1, 1), np.float32)})
    with pytest.raises(ValueError, match="do not fit the network"):
        segmenter.load(str(foreign))


def test_an_unsure_segmentation_asks_the_hand_made_cues(monkeypatch):
    """Below SECOND_OPINION_MARGIN the cues' region replaces the network's where their margin
    exceeds the network's and CUES_SURE and the network's mean P over it reaches CUES_AGREE;
    above it, where theirs is smaller, or on a region the network rules out, the network's stands."""
    img = np.zeros((256, 256, 3), np.uint8)
    prob = np.zeros((256, 256), np.float32)
    prob[60:200, 100:150] = 1.0  # 7,000 hand pixels
    rows = round(0.4 * features.UNSURE_SCALE * 7000 / 20)
    prob[100:100 + rows, 115:135] = 0.6  # unsure inside, far from the outline: margin about e^-0.4 = 0.67
    on_hand = np.zeros((256, 256), np.uint8)
    on_hand[60:130, 100:150] = 1  # the upper half of the network's region: mean P above 0.9
    off_hand = np.zeros((256, 256), np.uint8)
    off_hand[50:100, 30:80] = 1  # where the network's P is 0
    monkeypatch.setattr(segmenter, "hand_probability", lambda image: prob.copy())
    monkeypatch.setattr(features, "CUES_SURE", 0.8)
    for cues, cue_margin, threshold, wins in ((on_hand, 0.9, 0.6, False), (on_hand, 0.9, 0.7, True),
                                              (on_hand, 0.75, 0.7, False), (on_hand, 0.5, 0.7, False),
                                              (off_hand, 0.9, 0.7, False)):
        monkeypatch.setattr(features, "SECOND_OPINION_MARGIN", threshold)
        monkeypatch.setattr(features, "_photo_candidates", lambda image: (cues, cue_margin))
        region, margin = features._segment_photo(img)
        assert region[60:200, 100:150].any() and region[:, :90].sum() == 0
        assert (region[150, 125] == 0) == wins and (margin == cue_margin) == wins, (cue_margin, threshold)


def test_without_a_hand_sized_region_the_hand_made_cues_decide(monkeypatch):
    """Where the network finds no region of a hand's size, the classic candidates segment the
    photo (the same region and margin as calling them directly)."""
    hand = handgen.render_hand("u", 0.4, np.random.default_rng(5), style="photo")
    img = features._load(hand.image)
    direct, direct_margin = features._photo_candidates(img)
    monkeypatch.setattr(segmenter, "hand_probability", lambda image: np.zeros(image.shape[:2], np.float32))
    region, margin = features._segment_photo(img)
    np.testing.assert_array_equal(region, direct)
    assert margin == direct_margin and 0.0 <= margin <= 1.0


def test_unsure_pixels_along_the_outline_leave_the_margin(monkeypatch):
    """Where P(hand) passes from 0 to 1 across the outline (within UNSURE_RIM pixels of it) a
    clean reading is unsure too: those pixels do not count; the same pixels further out do."""
    img = np.zeros((256, 256, 3), np.uint8)
    prob = np.zeros((256, 256), np.float32)
    prob[60:200, 100:140] = 1.0
    prob[60:200, 140] = 0.3  # just outside the outline
    prob[60:200, 99] = 0.7  # just inside it (P > 1/2: the region's own edge column)
    monkeypatch.setattr(segmenter, "hand_probability", lambda image: prob.copy())
    assert features._segment_photo(img)[1] == 1.0
    prob[60:200, 140] = 0.0
    prob[60:200, 141 + features.UNSURE_RIM] = 0.3  # beyond the rim
    assert features._segment_photo(img)[1] < 1.0


def test_the_margin_falls_with_unsure_pixels_and_a_rival_region(monkeypatch):
    img = np.zeros((256, 256, 3), np.uint8)
    prob = np.zeros((256, 256), np.float32)
    prob[60:200, 100:140] = 1.0  # a clean hand-sized region
    monkeypatch.setattr(segmenter, "hand_probability", lambda image: prob.copy())
    region, clean = features._segment_photo(img)
    assert np.array_equal(region > 0, prob > 0.5) and clean == 1.0
    prob[60:200, 140:150] = 0.6  # a band of unsure pixels, still hand
    _, unsure = features._segment_photo(img)
    prob[10:30, 10:40] = 1.0  # a second, smaller region
    region, rival = features._segment_photo(img)
    assert region[20, 20] == 0 and region[100, 120] == 1
    assert 0.0 <= rival < unsure < clean


def test_input_planes_follow_their_formulas():
    rng = np.random.default_rng(5)
    images = rng.integers(0, 256, (2, 16, 24, 3), dtype=np.uint8)
    images[0, 0, 0] = (0, 0, 0)
    images[0, 0, 1] = (255, 255, 255)
    planes = segmenter.input_tensor(images).numpy()
    assert planes.shape == (2, segmenter.IN_CHANNELS, 16, 24) and planes.dtype == np.float32
    x = images.astype(np.float32)
    total = x.sum(-1) + np.float32(3.0)
    expected = [x[..., c] / np.float32(255.0) - np.float32(0.5) for c in range(3)]
    expected += [np.float32(3.0) * x[..., c] / total - np.float32(1.0) for c in (1, 2)]
    expected += [np.log(total / np.float32(384.0))]
    for c, plane in enumerate(expected):
        np.testing.assert_array_equal(planes[:, c], plane)
    # black: colour -1/2, chromaticities 3 * 0 / 3 - 1, log(3 / 384); white: 1/2, 3 * 255 / 768 - 1, log 2
    white_chroma = 3 * 255 / 768 - 1
    np.testing.assert_allclose(planes[0, :, 0, 0], [-0.5, -0.5, -0.5, -1.0, -1.0, np.log(3 / 384)], rtol=1e-6)
    np.testing.assert_allclose(planes[0, :, 0, 1], [0.5, 0.5, 0.5, white_chroma, white_chroma, np.log(2.0)], rtol=1e-6)


def test_channels_last_inference_agrees_with_the_training_layout():
    import torch

    net = segmenter.load()[0]
    hand = next(h for h in handgen.sample_set("test", 12, 3) if h.style == "photo")
    img = features._load(hand.image)
    grid = segmenter.half_size(img)
    with torch.no_grad():
        channels_first = net(segmenter.input_tensor(grid[None]))[0].numpy()
    prob = 1.0 / (1.0 + np.exp(-np.clip(channels_first, -30.0, 30.0)))
    h, w = img.shape[:2]
    prob = cv2.resize(prob[:h // 2, :w // 2], (w, h), interpolation=cv2.INTER_LINEAR)
    served = segmenter.grid_probability(net, grid, img.shape[:2])
    np.testing.assert_allclose(served, prob, atol=1e-4)
    assert np.array_equal(served > 0.5, prob > 0.5)
