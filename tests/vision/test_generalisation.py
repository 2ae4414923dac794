"""The vision pipeline on hands it was not built on (swarm_env.vision.handgen), a CI-sized
sample of the dev and test splits at fixed seeds; the full sweep is
``python -m swarm_env.agents.evaluation.vision_sweep --json``."""

import itertools

import numpy as np
import pytest

from swarm_env.agents.evaluation.vision_sweep import independent_samples, measure, project_samples
from swarm_env.agents.training.paper_mlp import train_paper_mlp

N = 100  # images per split here (20 per class, half masks, half photos)


@pytest.fixture(scope="module")
def model():
    return train_paper_mlp(seed=0)


@pytest.fixture(scope="module", params=["dev", "test"])
def figures(request, model):
    result = measure(independent_samples(request.param, N, seed=0), model)
    result.pop("failures")
    result["split"] = request.param
    return result


def test_no_exception_on_valid_images(figures):
    assert figures["exceptions"] == 0, figures["exception_messages"]


def test_masks_meet_the_targets(figures):
    per = figures["pattern_right_per_class_and_style"]
    masks = [per[f"{k}/mask"] for k in ("line", "u", "v", "two_curves", "line_curve")]
    assert np.mean(masks) >= 0.97 and min(masks) >= 0.83, per


def test_reached_levels_hold(figures):
    """Regression guard a margin below the levels reached with the shipped photo segmenter, on
    these 100 images of each split: right 0.98 / 0.99 (dev / test), photos 0.96 / 0.98, paper
    MLP 0.98 / 0.98 with its noisy training copies, the forearm cut's straight wrist and the
    branch contrast (before the branch contrast 0.98 / 0.98, 0.96 / 0.96, 0.98 / 0.98; before
    the straight wrist 0.96 / 0.97, 0.94 / 0.96, 0.96 / 0.97); fitted on the 13 preshapes alone
    0.98 / 0.95 before the branch contrast (before the straight wrist 0.94 / 0.93;
    test_paper_mlp tells the two fits apart). With the segmenters before and the MLP fitted on
    the 13 preshapes alone (right, photos, MLP): 14,000 photos x 22 epochs 0.97 / 0.98, 0.96 / 0.98,
    0.96 / 0.92; 12,000 x 20 0.95 / 0.94, 0.92 / 0.90, 0.94 / 0.90; the first segmenter, trained
    on handgen only, 0.97 / 0.92, 0.96 / 0.86, 0.96 / 0.88; the hand-made cues alone 0.90 / 0.86,
    0.82 / 0.74, 0.88 / 0.81, which fail these floors. The full test split's figures are below
    the issue's targets."""
    right, photo, mlp = {"dev": (0.96, 0.92, 0.96), "test": (0.95, 0.92, 0.95)}[figures["split"]]
    assert figures["pattern_right"] >= right, figures["pattern_right_per_class_and_style"]
    assert figures["pattern_right_per_style"]["photo"] >= photo
    assert figures["mlp_class_right"] >= mlp
    for kind, rho in figures["aperture_spearman_per_style"]["mask"].items():
        assert rho is not None and rho >= 0.25, (kind, rho)  # 10 images a class: coarse


def test_tip_gap_follows_the_drawn_gap_on_masks(figures):
    """On masks the measured tip gap (analyse's "gap", the aperture feature's first reading) ranks
    the hands as the drawn fingers' tip gap over their length does (measured on these 10 masks a
    class, dev / test: u 0.90 / 0.93, v 0.99 / 0.98, two_curves 0.99 / 1.0, line_curve 0.99 /
    0.96); the drawn gap's own rank correlation with the true aperture, the ceiling of any reading
    of the gap, is reported beside it and stays below 1 (the camera's stretch, the rotation and the
    finger proportions move the gap too)."""
    for kind, rho in figures["aperture_spearman_tip_gap_vs_drawn"]["mask"].items():
        assert rho is not None and rho >= 0.8, (kind, rho)
    ceiling = figures["aperture_spearman_drawn_ceiling"]
    assert set(ceiling) == {"u", "v", "two_curves", "line_curve"}
    assert all(rho is not None and 0.0 < rho < 1.0 for rho in ceiling.values()), ceiling


def test_the_drawn_turning_ranks_a_u_better_than_its_gap(figures):
    """The drawn fingers' turning ranks the true aperture too, below 1 like the gap, and for a U
    far better than the gap (on these 20 hands a class, dev / test: 0.91 / 0.85 against 0.74 /
    0.46; on 2,000 dev images of seed 20, 0.90 against 0.71): why a U's aperture entry reads its
    turning beside its tip gap. The pipeline's reading of each image's exact silhouette is reported
    per style beside the image's own."""
    turning = figures["aperture_spearman_drawn_turning_ceiling"]
    assert set(turning) == {"u", "v", "two_curves", "line_curve"}
    assert all(rho is not None and 0.0 < rho < 1.0 for rho in turning.values()), turning
    assert turning["u"] > figures["aperture_spearman_drawn_ceiling"]["u"] + 0.1
    exact = figures["aperture_spearman_exact_silhouette"]
    assert set(exact) == {"mask", "photo"}
    assert all(rho is not None for per in exact.values() for rho in per.values()), exact


@pytest.mark.xfail(strict=True, raises=AssertionError,  # any other error is a failure, not the expected one
                   reason="issues 10 and 25's aperture target is not reached: the aperture's "
                          "Spearman stays below 0.9 (for v and line_curve so do the drawn gap's and "
                          "turning's ceilings on this renderer); the rest hold on 2,000 test images: "
                          "pattern 97.75 %, MLP 97.8 %, every class x style cell >= 93.5 %, at most "
                          "1.5 % of a class read as line_curve (README)")
def test_issue_targets(figures):
    assert figures["pattern_right"] >= 0.97
    assert min(figures["pattern_right_per_class"].values()) >= 0.93
    assert min(figures["pattern_right_per_style"].values()) >= 0.93
    assert figures["mlp_class_right"] >= 0.97
    # None: fewer than 3 apertures read in a class, the target not reached (min() would raise TypeError)
    assert all(rho is not None and rho >= 0.9 for rho in figures["aperture_spearman"].values()), \
        figures["aperture_spearman"]


def test_project_renderer_stays_right(model):
    result = measure(project_samples(100, seed=0), model)
    assert result["exceptions"] == 0, result["exception_messages"]
    assert result["pattern_right"] >= 0.99, result["confusion_pattern"]
    assert result["mlp_class_right"] >= 0.97


@pytest.fixture(scope="module")
def both_splits():
    """The pipeline's figures on the dev and the test images above together: misreads are few
    (7 of 200 when this was written), too few in one split to rank."""
    result = measure(itertools.chain(independent_samples("dev", N, seed=0), independent_samples("test", N, seed=0)))
    result.pop("failures")
    return result


def test_confidence_ranks_misreads(both_splits):
    """The confidence ranks misread images below right ones (the full test split: see the
    README); at this size a coarse floor, and the LOW_CONFIDENCE flag stays rare. Measured when
    this was written: AUROC 0.97 on 3 misreads, 1 % of the images flagged (both read right).
    Before the branch contrast: AUROC 0.96, misread below LOW_CONFIDENCE 62 % against 1.0 % above
    (the segmenter's weights of 14,000 photos x 22 epochs: 0.79, 29 % / 1.6 %, on 5 misreads;
    12,000 x 20: 0.94, 64 % / 1.6 %, on 10); with a handful of misreads, the shares below and
    above the flag are left to the full split."""
    assert both_splits["n_images"] == 2 * N
    assert both_splits["confidence_auroc"] is not None and both_splits["confidence_auroc"] >= 0.65
    assert both_splits["low_confidence"]["share"] <= 0.1
