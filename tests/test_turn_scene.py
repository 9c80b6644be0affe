"""The turn criterion on the synthetic U-turn scene: a vehicle turning among straight traffic, real flow."""

import csv

import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

from flowportrait.evaluate import evaluate
from flowportrait.synthetic.scenes import make_scene, write_scene


@pytest.mark.slow
def test_default_preset_follows_a_noisy_u_turn_through_its_arc(tmp_path):
    """Seed 7: the vehicle's heading, measured from the flow, wanders by several degrees a frame on its arc.
    Neither that wander (within the residual of 7.5 degrees) nor the onset of the turn within a window (the
    steps' noise from their changes) stops the turn being followed, so the arc's frames rank above the
    straight traffic (frame AUC by sklearn; 0.66 when the turn was lost for 10 frames at its start)."""
    scene = make_scene("uturn", seed=7)
    write_scene(scene, tmp_path / "seed7")
    with open(tmp_path / "labels.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["video", "frame", "label"])
        w.writerows(("seed7/video.avi", i, int(v)) for i, v in enumerate(scene.labels))
    res = evaluate("csv", tmp_path, config="default", plots=False, cache_dir=tmp_path / "cache")
    (seq,) = res.sequences
    assert roc_auc_score(seq.labels, seq.scores) >= 0.85
    arc = np.flatnonzero(scene.labels)
    # past the first window of the arc (0.4 s), every frame carries the turn
    assert np.all(seq.scores[arc[14:]] >= 0.5)
