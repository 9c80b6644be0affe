"""Tests for flowportrait.evaluate.metrics against sklearn.metrics and hand-computed cases."""

from __future__ import annotations

import doctest

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq
from scipy.stats import mannwhitneyu
from sklearn import metrics as skm

from flowportrait.errors import FlowPortraitError
from flowportrait.evaluate import metrics
from flowportrait.evaluate.metrics import (
    auc,
    block_predictions,
    confusion_matrix,
    eer,
    macro_auc,
    micro_auc,
    partial_auc,
    roc_curve,
)

# --------------------------------------------------------------------------- strategies


@st.composite
def labelled_scores(draw, ties: bool, min_size: int = 2, max_size: int = 60):
    n = draw(st.integers(min_size, max_size))
    y = np.array(draw(st.lists(st.integers(0, 1), min_size=n, max_size=n)), dtype=np.int64)
    # Force both classes.
    i, j = draw(st.lists(st.integers(0, n - 1), min_size=2, max_size=2, unique=True))
    y[i], y[j] = 0, 1
    if ties:
        s = draw(st.lists(st.integers(0, 4), min_size=n, max_size=n))
        s = np.array(s, dtype=float) / 4
    else:
        s = draw(
            st.lists(
                st.floats(-1e3, 1e3, allow_nan=False, allow_subnormal=False),
                min_size=n,
                max_size=n,
                unique=True,
            )
        )
        s = np.array(s)
    return y, s


any_scores = st.one_of(labelled_scores(ties=True), labelled_scores(ties=False))

# --------------------------------------------------------------------------- hand-computed

# Negatives score 0.1, 0.6; positives 0.4, 0.9. Of the 4 (pos, neg) pairs, 3 are
# ranked correctly: AUC = 3/4. ROC points (thresholds inf, .9, .6, .4, .1):
# (0,0) (0,.5) (.5,.5) (.5,1) (1,1); FPR = FNR = .5 at the point (.5,.5).
Y4 = [0, 0, 1, 1]
S4 = [0.1, 0.6, 0.4, 0.9]


def test_hand_four_frames_roc():
    fpr, tpr, thr = roc_curve(Y4, S4)
    np.testing.assert_array_equal(fpr, [0, 0, 0.5, 0.5, 1])
    np.testing.assert_array_equal(tpr, [0, 0.5, 0.5, 1, 1])
    np.testing.assert_array_equal(thr, [np.inf, 0.9, 0.6, 0.4, 0.1])


def test_hand_four_frames_scores():
    assert auc(Y4, S4) == pytest.approx(0.75)
    assert eer(Y4, S4) == pytest.approx(0.5)
    # Area over FPR in [0, .5] is .5 * .5 = .25; / .5 = .5.
    assert partial_auc(Y4, S4, max_fpr=0.5) == pytest.approx(0.5)
    # McClish: .5 * (1 + (.25 - .125) / (.5 - .125)) = 2/3.
    assert partial_auc(Y4, S4, max_fpr=0.5, standardized=True) == pytest.approx(2 / 3)
    # Over FPR in [0, .1] the curve is at TPR .5 throughout.
    assert partial_auc(Y4, S4, max_fpr=0.1) == pytest.approx(0.5)


def test_perfect_and_reversed_ranking():
    y = np.r_[np.zeros(7), np.ones(5)]
    s = np.arange(12.0)
    assert auc(y, s) == 1.0
    assert eer(y, s) == 0.0
    assert partial_auc(y, s) == pytest.approx(1.0)
    assert partial_auc(y, s, standardized=True) == pytest.approx(1.0)
    assert auc(y, -s) == 0.0
    assert eer(y, -s) == 1.0
    assert partial_auc(y, -s) == 0.0


def test_all_tied_is_chance():
    y = [0, 1, 0, 1, 1]
    s = [3.0] * 5
    assert auc(y, s) == pytest.approx(0.5)
    assert eer(y, s) == pytest.approx(0.5)
    # Raw partial area of the diagonal over [0, m] is m^2/2, / m = m/2.
    assert partial_auc(y, s, max_fpr=0.2) == pytest.approx(0.1)
    assert partial_auc(y, s, max_fpr=0.2, standardized=True) == pytest.approx(0.5)


def test_eer_interpolated_by_hand():
    # pos .9, neg .5, pos .5 (tie). ROC: (0,0) -> (0,.5) -> (1,1). FPR - FNR is
    # -.5 at (0,.5) and +1 at (1,1): the crossing is 1/3 along the segment,
    # FPR = 1/3, TPR = .5 + .5/3 = 2/3, FNR = 1/3.
    y = [1, 0, 1]
    s = [0.9, 0.5, 0.5]
    assert eer(y, s) == pytest.approx(1 / 3)
    value, thr = eer(y, s, return_threshold=True)
    assert thr == 0.5
    assert auc(y, s) == pytest.approx(0.75)  # 1 pair right, 1 tied: (1 + .5) / 2


def test_doctests():
    res = doctest.testmod(metrics)
    assert res.attempted > 0 and res.failed == 0


# --------------------------------------------------------------------------- vs sklearn


@settings(max_examples=150, deadline=None)
@given(any_scores)
def test_auc_matches_sklearn(data):
    y, s = data
    assert auc(y, s) == pytest.approx(skm.roc_auc_score(y, s), abs=1e-12)
    # And the Mann-Whitney statistic (ties count 1/2).
    u = mannwhitneyu(s[y == 1], s[y == 0]).statistic
    assert auc(y, s) == pytest.approx(u / ((y == 1).sum() * (y == 0).sum()), abs=1e-12)


@settings(max_examples=100, deadline=None)
@given(any_scores, st.booleans())
def test_roc_curve_matches_sklearn(data, drop):
    y, s = data
    fpr, tpr, thr = roc_curve(y, s, drop_intermediate=drop)
    efpr, etpr, ethr = skm.roc_curve(y, s, drop_intermediate=drop)
    np.testing.assert_allclose(fpr, efpr)
    np.testing.assert_allclose(tpr, etpr)
    np.testing.assert_array_equal(thr, ethr)


@settings(max_examples=100, deadline=None)
@given(any_scores, st.sampled_from([0.05, 0.1, 0.25, 0.5, 1.0]))
def test_partial_auc_matches_sklearn(data, m):
    y, s = data
    mcclish = skm.roc_auc_score(y, s, max_fpr=m) if m < 1 else skm.roc_auc_score(y, s)
    assert partial_auc(y, s, m, standardized=True) == pytest.approx(mcclish, abs=1e-9)
    # Undo the McClish map to get sklearn's raw area, then normalise by m.
    lo, hi = 0.5 * m * m, m
    raw = lo + (2 * mcclish - 1) * (hi - lo)
    assert partial_auc(y, s, m) == pytest.approx(raw / m, abs=1e-9)


@settings(max_examples=100, deadline=None)
@given(any_scores)
def test_eer_bracketed_by_roc_points(data):
    # Truth from sklearn's curve: the EER lies between the best and worst of the
    # two error rates at the ROC points on either side of the crossing.
    y, s = data
    fpr, tpr, _ = skm.roc_curve(y, s, drop_intermediate=False)
    fnr = 1 - tpr
    e = eer(y, s)
    assert np.max(np.minimum(fpr, fnr)) - 1e-12 <= e <= np.min(np.maximum(fpr, fnr)) + 1e-12


@settings(max_examples=60, deadline=None)
@given(labelled_scores(ties=False, min_size=4))
def test_eer_matches_brentq_recipe(data):
    # The common recipe: root of 1 - x - TPR(x) on sklearn's interpolated curve.
    y, s = data
    fpr, tpr, _ = skm.roc_curve(y, s)
    ref = brentq(lambda x: 1.0 - x - np.interp(x, fpr, tpr), 0.0, 1.0, xtol=1e-12)
    assert eer(y, s) == pytest.approx(ref, abs=1e-6)


@settings(max_examples=50, deadline=None)
@given(st.lists(any_scores, min_size=1, max_size=4))
def test_micro_and_macro_match_sklearn(seqs):
    ys = [y for y, _ in seqs]
    ss = [s for _, s in seqs]
    assert micro_auc(ys, ss) == pytest.approx(
        skm.roc_auc_score(np.concatenate(ys), np.concatenate(ss)), abs=1e-12
    )
    res = macro_auc(ys, ss)
    per = [skm.roc_auc_score(y, s) for y, s in seqs]
    assert res.value == pytest.approx(np.mean(per), abs=1e-12)
    assert res.skipped == ()
    assert [res.per_sequence[str(i)] for i in range(len(seqs))] == pytest.approx(per)


def test_macro_skips_single_class_sequences():
    seqs = {
        "a": ([0, 0, 1, 1], [0.1, 0.6, 0.4, 0.9]),  # 0.75
        "allnormal": ([0, 0, 0], [0.2, 0.3, 0.9]),
        "b": ([1, 0], [1.0, 0.0]),  # 1.0
        "allabnormal": ([1, 1], [0.5, 0.5]),
    }
    ys = {k: v[0] for k, v in seqs.items()}
    ss = {k: v[1] for k, v in seqs.items()}
    res = macro_auc(ys, ss)
    assert res.value == pytest.approx(0.875)
    assert res.skipped == ("allnormal", "allabnormal")
    assert np.isnan(res.per_sequence["allnormal"])
    assert res.per_sequence["a"] == pytest.approx(0.75)
    # Micro pools: a single class inside one sequence is fine.
    pooled_y = np.concatenate([np.asarray(v[0]) for v in seqs.values()])
    pooled_s = np.concatenate([np.asarray(v[1]) for v in seqs.values()])
    assert micro_auc(ys, ss) == pytest.approx(skm.roc_auc_score(pooled_y, pooled_s))


def test_macro_all_single_class_raises():
    with pytest.raises(FlowPortraitError, match="single class"):
        macro_auc([[0, 0], [1, 1]], [[0.1, 0.2], [0.3, 0.4]])


# --------------------------------------------------------------------------- errors


@pytest.mark.parametrize("fn", [auc, eer, partial_auc, roc_curve])
def test_errors(fn):
    with pytest.raises(FlowPortraitError, match="same length, got 3 and 2"):
        fn([0, 1, 1], [0.1, 0.2])
    with pytest.raises(FlowPortraitError, match="binary"):
        fn([0, 1, 2], [0.1, 0.2, 0.3])
    with pytest.raises(FlowPortraitError, match="binary"):
        fn([0, 0.5, 1], [0.1, 0.2, 0.3])
    with pytest.raises(FlowPortraitError, match="finite.*frame 1"):
        fn([0, 1, 1], [0.1, np.nan, 0.3])
    with pytest.raises(FlowPortraitError, match="undefined.*normal"):
        fn([0, 0, 0], [0.1, 0.2, 0.3])
    with pytest.raises(FlowPortraitError, match="undefined.*abnormal"):
        fn([True, True], [0.1, 0.2])
    with pytest.raises(FlowPortraitError, match="1-D"):
        fn([[0, 1]], [[0.1, 0.2]])
    with pytest.raises(FlowPortraitError, match="empty"):
        fn([], [])


def test_partial_auc_bad_max_fpr():
    for bad in (0, -0.1, 1.5, "x", float("nan")):
        with pytest.raises(FlowPortraitError, match="max_fpr"):
            partial_auc(Y4, S4, max_fpr=bad)


def test_sequence_errors_name_the_sequence():
    with pytest.raises(FlowPortraitError, match="sequence b: .*same length"):
        micro_auc({"a": [0, 1], "b": [0, 1]}, {"a": [0.0, 1.0], "b": [0.5]})
    with pytest.raises(FlowPortraitError, match="same sequences"):
        micro_auc({"a": [0, 1]}, {"c": [0.0, 1.0]})
    with pytest.raises(FlowPortraitError, match="same number"):
        macro_auc([[0, 1]], [[0.0, 1.0], [0.0, 1.0]])


# --------------------------------------------------------------------------- blocks


def test_block_predictions_by_hand():
    # Labels: 25 normal then 35 abnormal; K = 10 -> blocks of frames 0-9 ... 50-59.
    # Block 2 (frames 20-29) has 5/5: a tie, normal under strict majority, abnormal
    # under "any", normal under "all".
    y = np.r_[np.zeros(25), np.ones(35)].astype(int)
    p = np.zeros(60, int)
    p[12] = 1  # a single false alarm in block 1
    p[33:60] = 1  # detection from frame 33: block 3 has 7/10
    yb, pb = block_predictions(y, p, every=10)
    np.testing.assert_array_equal(yb, [0, 0, 0, 1, 1, 1])
    np.testing.assert_array_equal(pb, [0, 0, 0, 1, 1, 1])
    _, pb_any = block_predictions(y, p, every=10, rule="any")
    np.testing.assert_array_equal(pb_any, [0, 1, 0, 1, 1, 1])
    _, pb_all = block_predictions(y, p, every=10, rule="all")
    np.testing.assert_array_equal(pb_all, [0, 0, 0, 0, 1, 1])
    yb_any, _ = block_predictions(y, p, every=10, label_rule="any")
    np.testing.assert_array_equal(yb_any, [0, 0, 1, 1, 1, 1])


def test_block_predictions_partial_last_block():
    # 23 frames, K = 10: blocks 0-9, 10-19 and the partial 20-22.
    y = np.r_[np.zeros(20), np.ones(3)].astype(int)
    p = np.r_[np.zeros(21), np.ones(2)].astype(int)
    yb, pb = block_predictions(y, p, every=10)
    np.testing.assert_array_equal(yb, [0, 0, 1])
    np.testing.assert_array_equal(pb, [0, 0, 1])  # 2 of 3 frames
    yb, pb = block_predictions(y, p, every=10, drop_partial=True)
    np.testing.assert_array_equal(yb, [0, 0])
    with pytest.raises(FlowPortraitError, match="no complete block"):
        block_predictions(y, p, every=30, drop_partial=True)


def test_block_predictions_errors():
    with pytest.raises(FlowPortraitError, match="`every` must be a positive int"):
        block_predictions([0, 1], [0, 1], every=0)
    with pytest.raises(FlowPortraitError, match="`every` must be a positive int"):
        block_predictions([0, 1], [0, 1], every=2.5)
    with pytest.raises(FlowPortraitError, match="unknown `rule`.*majority, any, all"):
        block_predictions([0, 1], [0, 1], every=1, rule="mean")
    with pytest.raises(FlowPortraitError, match="same length"):
        block_predictions([0, 1], [0], every=1)
    with pytest.raises(FlowPortraitError, match="predictions.*binary"):
        block_predictions([0, 1], [0, 0.7], every=1)


@settings(max_examples=100, deadline=None)
@given(
    st.lists(st.tuples(st.integers(0, 1), st.integers(0, 1)), min_size=1, max_size=80),
    st.sampled_from(["true", "pred", "all", None]),
)
def test_confusion_matrix_matches_sklearn(pairs, normalize):
    t = np.array([a for a, _ in pairs])
    p = np.array([b for _, b in pairs])
    cm = confusion_matrix(t, p, normalize=normalize)
    with np.errstate(all="ignore"):
        ref = skm.confusion_matrix(t, p, labels=[0, 1], normalize=normalize)
    assert cm.shape == (2, 2)
    # sklearn reports 0 for a row/column without samples; we report NaN there.
    defined = ~np.isnan(cm)
    np.testing.assert_allclose(cm[defined], ref[defined], atol=1e-12)
    if normalize == "true":
        assert (defined.all(axis=1) == np.isin([0, 1], t)).all()
        np.testing.assert_allclose(cm[defined.all(axis=1)].sum(axis=1), 1.0)


def test_confusion_matrix_by_hand_and_blocks():
    # 3 normal blocks (1 false alarm), 2 abnormal blocks (1 missed).
    cm = confusion_matrix([0, 0, 0, 1, 1], [0, 1, 0, 1, 0])
    np.testing.assert_allclose(cm, [[2 / 3, 1 / 3], [0.5, 0.5]])
    np.testing.assert_array_equal(
        confusion_matrix([0, 0, 0, 1, 1], [0, 1, 0, 1, 0], normalize=None), [[2, 1], [1, 1]]
    )
    cm = confusion_matrix([0, 0], [0, 1])
    assert np.isnan(cm[1]).all()
    np.testing.assert_allclose(cm[0], [0.5, 0.5])
    with pytest.raises(FlowPortraitError, match="normalize"):
        confusion_matrix([0, 1], [0, 1], normalize="rows")
    with pytest.raises(FlowPortraitError, match="y_true.*binary"):
        confusion_matrix([0, 3], [0, 1])
