"""Frame-level detection metrics: ROC, AUC, EER, partial AUC, block confusion matrices.

Pure numpy. Conventions: ``labels`` are binary (0 = normal, 1 = abnormal, the
positive class); ``scores`` are anomaly scores, higher meaning more abnormal; a
frame is predicted abnormal at threshold ``t`` when ``score >= t``. Tied scores
are handled as :mod:`sklearn.metrics` handles them: tied frames enter the ROC
curve together, as one diagonal segment (half credit for each tied
positive/negative pair in the AUC).

The metrics used for the UMN protocol (thesis Table 5.1 / Fig. 5.3 and the
frame-level AUC customary since Mehran et al., CVPR 2009):

- :func:`micro_auc`: all frames of all sequences pooled into one ROC;
- :func:`macro_auc`: the mean of per-sequence AUCs (sequences with one class skipped);
- :func:`eer`: the equal error rate, where FPR = FNR = 1 - TPR;
- :func:`partial_auc`: the area for FPR <= ``max_fpr``;
- :func:`block_predictions` + :func:`confusion_matrix`: one decision per block of
  ``K`` frames, summarised by a 2x2 matrix normalised per true class.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..errors import FlowPortraitError

__all__ = [
    "roc_curve",
    "auc",
    "eer",
    "partial_auc",
    "micro_auc",
    "macro_auc",
    "MacroAUC",
    "block_predictions",
    "confusion_matrix",
    "BLOCK_RULES",
]


# --------------------------------------------------------------------------- validation
def _as_labels(labels, what: str = "labels") -> np.ndarray:
    arr = np.asarray(labels)
    if arr.ndim != 1:
        raise FlowPortraitError(f"`{what}` must be a 1-D array, got shape {arr.shape}")
    if arr.size == 0:
        raise FlowPortraitError(f"`{what}` must not be empty")
    if arr.dtype == bool:
        return arr.astype(np.int8)
    if not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
        raise FlowPortraitError(
            f"`{what}` must be binary numbers (0 = normal, 1 = abnormal), got dtype {arr.dtype}"
        )
    bad = ~np.isin(arr, (0, 1))
    if bad.any():
        vals = np.unique(arr[bad])[:5]
        raise FlowPortraitError(
            f"`{what}` must be binary (0 = normal, 1 = abnormal), got values {vals.tolist()}"
        )
    return arr.astype(np.int8)


def _as_scores(scores, n: int, what: str = "scores") -> np.ndarray:
    arr = np.asarray(scores)
    if arr.ndim != 1:
        raise FlowPortraitError(f"`{what}` must be a 1-D array, got shape {arr.shape}")
    if arr.shape[0] != n:
        raise FlowPortraitError(
            f"`labels` and `{what}` must have the same length, got {n} and {arr.shape[0]}"
        )
    if not (
        arr.dtype == bool
        or np.issubdtype(arr.dtype, np.integer)
        or np.issubdtype(arr.dtype, np.floating)
    ):
        raise FlowPortraitError(f"`{what}` must be real numbers, got dtype {arr.dtype}")
    arr = arr.astype(np.float64)
    finite = np.isfinite(arr)
    if not finite.all():
        i = int(np.flatnonzero(~finite)[0])
        raise FlowPortraitError(
            f"`{what}` must be finite, got {int((~finite).sum())} NaN/inf values "
            f"(first at frame {i}: {arr[i]})"
        )
    return arr


def _check_pair(labels, scores, *, need_both: bool = True) -> tuple[np.ndarray, np.ndarray]:
    y = _as_labels(labels)
    s = _as_scores(scores, y.shape[0])
    if need_both:
        npos = int(y.sum())
        if npos == 0 or npos == y.size:
            only = "abnormal (1)" if npos else "normal (0)"
            raise FlowPortraitError(
                f"the ROC/AUC is undefined when every label is {only} "
                f"({y.size} frames); both classes are needed"
            )
    return y, s


def _roc(y: np.ndarray, s: np.ndarray, drop_intermediate: bool = False):
    """ROC on validated arrays (both classes present)."""
    order = np.argsort(-s, kind="mergesort")
    s = s[order]
    y = y[order]
    # Last index of each run of tied scores: all tied frames enter together.
    distinct = np.flatnonzero(np.diff(s))
    idx = np.r_[distinct, y.size - 1]
    tps = np.cumsum(y, dtype=np.int64)[idx]
    fps = (idx + 1) - tps
    thresholds = s[idx]
    if drop_intermediate and tps.size > 2:
        # Same rule as sklearn: drop points collinear with their neighbours.
        keep = np.flatnonzero(
            np.r_[True, np.logical_or(np.diff(fps, 2), np.diff(tps, 2)), True]
        )
        tps, fps, thresholds = tps[keep], fps[keep], thresholds[keep]
    tps = np.r_[0, tps]
    fps = np.r_[0, fps]
    thresholds = np.r_[np.inf, thresholds]
    return fps / fps[-1], tps / tps[-1], thresholds


def _trapezoid(x: np.ndarray, y: np.ndarray) -> float:
    return float(np.sum(np.diff(x) * (y[1:] + y[:-1]) * 0.5))


# --------------------------------------------------------------------------- ROC metrics
def roc_curve(labels, scores, *, drop_intermediate: bool = False):
    """Receiver operating characteristic of anomaly ``scores`` against binary ``labels``.

    Parameters
    ----------
    labels : (n,) array_like of {0, 1} or bool
        Ground truth per frame, 1 = abnormal (the positive class).
    scores : (n,) array_like of float
        Anomaly score per frame, higher = more abnormal. Must be finite.
    drop_intermediate : bool, optional
        Drop ROC points collinear with their neighbours (sklearn's default);
        the area is unchanged. Default False: one point per distinct score.

    Returns
    -------
    fpr : (m,) float64
        False positive rate at each threshold, non-decreasing from 0 to 1.
    tpr : (m,) float64
        True positive rate at each threshold, non-decreasing from 0 to 1.
    thresholds : (m,) float64
        Decreasing thresholds; a frame is predicted abnormal when
        ``score >= threshold``. ``thresholds[0]`` is ``inf`` (nothing predicted).

    Raises
    ------
    FlowPortraitError
        Lengths differ, labels are not binary, scores are NaN/inf, or only one
        class is present (the ROC is undefined).

    Examples
    --------
    >>> fpr, tpr, thr = roc_curve([0, 0, 1, 1], [0.1, 0.6, 0.4, 0.9])
    >>> fpr.tolist(), tpr.tolist()
    ([0.0, 0.0, 0.5, 0.5, 1.0], [0.0, 0.5, 0.5, 1.0, 1.0])
    """
    y, s = _check_pair(labels, scores)
    return _roc(y, s, drop_intermediate)


def auc(labels, scores) -> float:
    """Area under the ROC curve (frame-level AUC).

    Equals the probability that a random abnormal frame scores higher than a
    random normal frame, ties counting one half (the Mann-Whitney U statistic
    divided by ``n_pos * n_neg``); identical to ``sklearn.metrics.roc_auc_score``.

    Parameters
    ----------
    labels : (n,) array_like of {0, 1} or bool
    scores : (n,) array_like of float

    Returns
    -------
    float
        In [0, 1]; 0.5 for uninformative scores, 1 for a perfect ranking.

    Raises
    ------
    FlowPortraitError
        As :func:`roc_curve`.

    Examples
    --------
    >>> auc([0, 0, 1, 1], [0.1, 0.6, 0.4, 0.9])
    0.75
    """
    fpr, tpr, _ = roc_curve(labels, scores)
    return _trapezoid(fpr, tpr)


def eer(labels, scores, *, return_threshold: bool = False):
    """Equal error rate: the error where FPR = FNR (= 1 - TPR) on the ROC curve.

    The ROC curve is taken as piecewise linear between its points (the same
    curve whose area is :func:`auc`); the EER is where it crosses the line
    ``FPR = 1 - TPR``, interpolated linearly inside the segment that crosses it.

    Parameters
    ----------
    labels : (n,) array_like of {0, 1} or bool
    scores : (n,) array_like of float
    return_threshold : bool, optional
        Also return the threshold of the first ROC point at or past the
        crossing (the operating point with FPR >= FNR closest to it).

    Returns
    -------
    eer : float
        In [0, 1]; 0 for a perfect ranking, 1 for a reversed one.
    threshold : float
        Only with ``return_threshold=True``.

    Raises
    ------
    FlowPortraitError
        As :func:`roc_curve`.

    Examples
    --------
    >>> eer([0, 0, 1, 1], [0.1, 0.6, 0.4, 0.9])
    0.5
    """
    fpr, tpr, thr = roc_curve(labels, scores)
    fnr = 1.0 - tpr
    d = fpr - fnr  # non-decreasing from -1 (at thr=inf) to +1
    i = int(np.argmax(d >= 0))  # first point at or past the crossing; i >= 1
    d0, d1 = d[i - 1], d[i]
    t = -d0 / (d1 - d0)  # d0 < 0 <= d1
    value = float(fpr[i - 1] + t * (fpr[i] - fpr[i - 1]))
    if return_threshold:
        return value, float(thr[i])
    return value


def partial_auc(labels, scores, max_fpr: float = 0.1, *, standardized: bool = False) -> float:
    """Area under the ROC curve for FPR <= ``max_fpr``.

    Parameters
    ----------
    labels : (n,) array_like of {0, 1} or bool
    scores : (n,) array_like of float
    max_fpr : float, optional
        Upper FPR limit, in (0, 1]. Default 0.1.
    standardized : bool, optional
        False (default): the raw partial area divided by ``max_fpr``, i.e. the
        mean TPR over FPR in [0, max_fpr]; 1 for a perfect ranking, ``max_fpr/2``
        for a random one. True: the McClish standardisation, which maps the
        random-ranking area to 0.5 and a perfect one to 1, the value
        ``sklearn.metrics.roc_auc_score(..., max_fpr=max_fpr)`` returns.

    Returns
    -------
    float

    Notes
    -----
    With ``A`` the raw area over ``[0, m]`` (``m = max_fpr``), the raw value is
    ``A / m`` and the standardised one (McClish 1989) is

    .. math:: \\tfrac12 \\left(1 + \\frac{A - m^2/2}{m - m^2/2}\\right).

    At ``max_fpr = 1`` both equal :func:`auc`.

    References
    ----------
    D. K. McClish, "Analyzing a portion of the ROC curve", Medical Decision
    Making 9(3), 1989.

    Examples
    --------
    >>> partial_auc([0, 0, 1, 1], [0.1, 0.6, 0.4, 0.9], max_fpr=0.5)
    0.5
    """
    try:
        m = float(max_fpr)
    except (TypeError, ValueError):
        m = float("nan")
    if not (0.0 < m <= 1.0):
        raise FlowPortraitError(f"`max_fpr` must be a number in (0, 1], got {max_fpr!r}")
    fpr, tpr, _ = roc_curve(labels, scores)
    # Include every point with fpr <= m (whole vertical segments at fpr == m),
    # then the interpolated point at fpr == m, as sklearn does.
    stop = int(np.searchsorted(fpr, m, side="right"))
    if stop < fpr.size:
        y_m = np.interp(m, fpr[stop - 1 : stop + 1], tpr[stop - 1 : stop + 1])
        x = np.r_[fpr[:stop], m]
        y = np.r_[tpr[:stop], y_m]
    else:
        x, y = fpr, tpr
    area = _trapezoid(x, y)
    if not standardized:
        return area / m
    min_area = 0.5 * m * m
    return float(0.5 * (1.0 + (area - min_area) / (m - min_area)))


# --------------------------------------------------------------------------- over sequences
def _pairs(seq_labels, seq_scores) -> tuple[list[str], list[np.ndarray], list[np.ndarray]]:
    if isinstance(seq_labels, Mapping) or isinstance(seq_scores, Mapping):
        if not (isinstance(seq_labels, Mapping) and isinstance(seq_scores, Mapping)):
            raise FlowPortraitError(
                "`seq_labels` and `seq_scores` must both be mappings (name -> array) "
                "or both be sequences of arrays"
            )
        if set(seq_labels) != set(seq_scores):
            diff = sorted(map(str, set(seq_labels) ^ set(seq_scores)))
            raise FlowPortraitError(
                f"`seq_labels` and `seq_scores` must name the same sequences; "
                f"not in both: {', '.join(diff)}"
            )
        names = [str(k) for k in seq_labels]
        labs = [seq_labels[k] for k in seq_labels]
        scs = [seq_scores[k] for k in seq_labels]
    else:
        if isinstance(seq_labels, np.ndarray) and seq_labels.ndim == 1:
            raise FlowPortraitError(
                "`seq_labels` must be a list of per-sequence arrays (or a name -> array "
                "mapping), got one 1-D array; use auc() for a single sequence"
            )
        labs, scs = list(seq_labels), list(seq_scores)
        if len(labs) != len(scs):
            raise FlowPortraitError(
                f"`seq_labels` and `seq_scores` must hold the same number of sequences, "
                f"got {len(labs)} and {len(scs)}"
            )
        names = [str(i) for i in range(len(labs))]
    if not names:
        raise FlowPortraitError("no sequences given")
    ys, ss = [], []
    for name, lab, sc in zip(names, labs, scs):
        try:
            y = _as_labels(lab)
            s = _as_scores(sc, y.shape[0])
        except FlowPortraitError as exc:
            raise FlowPortraitError(f"sequence {name}: {exc}") from None
        ys.append(y)
        ss.append(s)
    return names, ys, ss


def micro_auc(seq_labels, seq_scores) -> float:
    """Frame-level AUC with the frames of all sequences pooled into one ROC.

    Parameters
    ----------
    seq_labels : list of (n_i,) arrays, or mapping name -> (n_i,) array
        Binary labels per sequence.
    seq_scores : same structure as ``seq_labels``
        Scores per sequence; each as long as its labels.

    Returns
    -------
    float

    Raises
    ------
    FlowPortraitError
        Mismatched structure or lengths (the message names the sequence), or a
        single class over all pooled frames.
    """
    _, ys, ss = _pairs(seq_labels, seq_scores)
    return auc(np.concatenate(ys), np.concatenate(ss))


@dataclass(frozen=True)
class MacroAUC:
    """Result of :func:`macro_auc`.

    Attributes
    ----------
    value : float
        Mean AUC over the sequences that have both classes.
    per_sequence : dict str -> float
        AUC per sequence name; NaN for a skipped sequence.
    skipped : tuple of str
        Names of the sequences skipped because they hold a single class.
    """

    value: float
    per_sequence: dict[str, float] = field(default_factory=dict)
    skipped: tuple[str, ...] = ()

    def __float__(self) -> float:
        return float(self.value)


def macro_auc(seq_labels, seq_scores) -> MacroAUC:
    """Mean of per-sequence AUCs, skipping sequences with a single class.

    Parameters
    ----------
    seq_labels : list of (n_i,) arrays, or mapping name -> (n_i,) array
        Binary labels per sequence. With a list, sequences are named by their
        index (``"0"``, ``"1"``, ...).
    seq_scores : same structure as ``seq_labels``

    Returns
    -------
    MacroAUC
        ``value`` (the mean), ``per_sequence`` (name -> AUC, NaN if skipped)
        and ``skipped`` (names of single-class sequences).

    Raises
    ------
    FlowPortraitError
        Mismatched structure or lengths, or every sequence has a single class.
    """
    names, ys, ss = _pairs(seq_labels, seq_scores)
    per: dict[str, float] = {}
    skipped: list[str] = []
    for name, y, s in zip(names, ys, ss):
        npos = int(y.sum())
        if npos == 0 or npos == y.size:
            per[name] = float("nan")
            skipped.append(name)
        else:
            fpr, tpr, _ = _roc(y, s)
            per[name] = _trapezoid(fpr, tpr)
    if len(skipped) == len(names):
        raise FlowPortraitError(
            f"macro AUC is undefined: all {len(names)} sequences hold a single class"
        )
    vals = [v for k, v in per.items() if k not in skipped]
    return MacroAUC(value=float(np.mean(vals)), per_sequence=per, skipped=tuple(skipped))


# --------------------------------------------------------------------------- block decisions
#: Rules turning a block of K binary frame values into one value.
BLOCK_RULES = ("majority", "any", "all")


def _reduce(values: np.ndarray, starts: np.ndarray, counts: np.ndarray, rule: str, what: str):
    sums = np.add.reduceat(values.astype(np.int64), starts)
    if rule == "majority":
        return (2 * sums > counts).astype(np.int8)
    if rule == "any":
        return (sums > 0).astype(np.int8)
    if rule == "all":
        return (sums == counts).astype(np.int8)
    raise FlowPortraitError(
        f"unknown `{what}` {rule!r}; choose one of: {', '.join(BLOCK_RULES)}"
    )


def block_predictions(
    labels,
    predictions,
    every: int = 30,
    *,
    rule: str = "majority",
    label_rule: str = "majority",
    drop_partial: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """One label and one decision per block of ``every`` frames (thesis Fig. 5.3).

    The thesis makes one prediction every K in {10, 20, 30} frames. Frames are
    cut into consecutive blocks ``[0, K), [K, 2K), ...`` of one sequence (call
    this per sequence and concatenate, so that no block spans two sequences).

    Parameters
    ----------
    labels : (n,) array_like of {0, 1}
        Ground truth per frame.
    predictions : (n,) array_like of {0, 1}
        The detector's binary decision per frame (a detector that decides once
        per block repeats its decision over the block; every rule then returns it).
    every : int, optional
        Block length K in frames. Default 30.
    rule : {"majority", "any", "all"}, optional
        How a block's frame decisions become its prediction: strictly more than
        half of its frames abnormal (default), at least one, or all.
    label_rule : {"majority", "any", "all"}, optional
        The same for the block's label. Default "majority" (strictly more than
        half; a tie, possible for even K, counts as normal).
    drop_partial : bool, optional
        Drop a last block shorter than ``every``; by default it is kept and the
        rules apply to its own length.

    Returns
    -------
    block_labels : (n_blocks,) int8
    block_preds : (n_blocks,) int8

    Examples
    --------
    >>> y = [0] * 25 + [1] * 35
    >>> p = [0] * 30 + [1] * 30
    >>> block_predictions(y, p, every=10)
    (array([0, 0, 0, 1, 1, 1], dtype=int8), array([0, 0, 0, 1, 1, 1], dtype=int8))
    """
    y = _as_labels(labels)
    p = _as_labels(predictions, "predictions")
    if p.shape[0] != y.shape[0]:
        raise FlowPortraitError(
            f"`labels` and `predictions` must have the same length, "
            f"got {y.shape[0]} and {p.shape[0]}"
        )
    if isinstance(every, bool) or not isinstance(every, (int, np.integer)) or every < 1:
        raise FlowPortraitError(f"`every` must be a positive int (frames per block), got {every!r}")
    for r, what in ((rule, "rule"), (label_rule, "label_rule")):
        if r not in BLOCK_RULES:
            raise FlowPortraitError(
                f"unknown `{what}` {r!r}; choose one of: {', '.join(BLOCK_RULES)}"
            )
    n = y.shape[0]
    k = int(every)
    n_blocks = n // k if drop_partial else -(-n // k)
    if n_blocks == 0:
        raise FlowPortraitError(
            f"no complete block of `every`={k} frames in a sequence of {n} frames"
        )
    starts = np.arange(n_blocks) * k
    counts = np.minimum(starts + k, n) - starts
    end = int(starts[-1] + counts[-1])
    yb = _reduce(y[:end], starts, counts, label_rule, "label_rule")
    pb = _reduce(p[:end], starts, counts, rule, "rule")
    return yb, pb


def confusion_matrix(y_true, y_pred, normalize: str | None = "true") -> np.ndarray:
    """2x2 confusion matrix, rows = true (normal, abnormal), columns = predicted.

    Parameters
    ----------
    y_true : (n,) array_like of {0, 1}
    y_pred : (n,) array_like of {0, 1}
    normalize : {"true", "pred", "all", None}, optional
        "true" (default, thesis Fig. 5.3): each row divided by its count, so
        ``C[1, 1]`` is the true positive rate and ``C[0, 1]`` the false
        positive rate. "pred": each column divided by its count. "all": divided
        by ``n``. None: raw counts (int64).

    Returns
    -------
    (2, 2) ndarray
        ``C[i, j]`` = (share of) frames of true class ``i`` predicted ``j``. A
        row (or column) with no frames is NaN under "true" ("pred"), where
        sklearn would report zeros.

    Examples
    --------
    >>> confusion_matrix([0, 0, 0, 1], [0, 1, 0, 1])
    array([[0.66666667, 0.33333333],
           [0.        , 1.        ]])
    """
    t = _as_labels(y_true, "y_true")
    p = _as_labels(y_pred, "y_pred")
    if p.shape[0] != t.shape[0]:
        raise FlowPortraitError(
            f"`y_true` and `y_pred` must have the same length, got {t.shape[0]} and {p.shape[0]}"
        )
    cm = np.bincount(2 * t.astype(np.int64) + p, minlength=4).reshape(2, 2)
    if normalize is None:
        return cm
    if normalize not in ("true", "pred", "all"):
        raise FlowPortraitError(
            f"unknown `normalize` {normalize!r}; choose one of: true, pred, all, None"
        )
    cmf = cm.astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        if normalize == "true":
            den = cmf.sum(axis=1, keepdims=True)
        elif normalize == "pred":
            den = cmf.sum(axis=0, keepdims=True)
        else:
            den = cmf.sum()
        out = cmf / den
    return np.where(den == 0, np.nan, out)
