"""The default preset on a walker's U-turn in real footage: frame AUC against the arc.

Truth comes from outside the detector: the ``synth walker_uturn`` composite
(:func:`~flowportrait.synthetic.composites.make_composite`) adds two lanes of
textured walkers (crops of a real photograph), one each way, to real frames of
the CUHK Avenue training footage (``../shared/data/avenue-normal``), and one
walker who turns back from one lane into the other on a half circle at the
walking speed measured on those frames; a frame is abnormal while it is on its
arc (the convention of ``synth uturn``), from the first frame in the first
clip. AUCs by :func:`sklearn.metrics.roc_auc_score`.
"""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

from flowportrait.evaluate import evaluate

pytestmark = [pytest.mark.data, pytest.mark.slow]

#: The default preset without its turn criterion.
NO_TURN = {"criteria": "magnitude,speed,divergence,cp_shift"}


@pytest.fixture(scope="module")
def walker_uturn(avenue_composite):
    ds, out = avenue_composite("walker_uturn", n_clips=2, n_frames=150, seed=0)
    cache = out / "cache"  # the flow once, for both runs
    runs = {name: evaluate("csv", out, config="default", overrides=ov, plots=False, cache_dir=cache)
            for name, ov in (("default", None), ("no_turn", NO_TURN))}
    aucs = {}
    for name, res in runs.items():
        labels = np.concatenate([r.labels for r in res.sequences])
        scores = np.concatenate([r.scores for r in res.sequences])
        aucs[name] = roc_auc_score(labels, scores)
        assert aucs[name] == pytest.approx(res.metrics["micro_auc"])
    assert [c.info["present_from_start"] for c in ds.clips] == [True, False]
    return aucs


def test_the_turn_criterion_raises_the_frame_auc(walker_uturn):
    assert walker_uturn["default"] > walker_uturn["no_turn"]


@pytest.mark.xfail(strict=True, reason="the turn criterion follows a walker's arc on real footage in about one "
                                       "arc frame in eight (docs/detector.md): frame AUC about 0.4-0.7")
def test_walker_uturn_frame_auc_reaches_the_target(walker_uturn):
    assert walker_uturn["default"] >= 0.95
