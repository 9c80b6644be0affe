"""Change criteria (METHOD 6-7) and the frame score, one frame at a time.

Two scorers share one interface, ``scorer.update(features) -> FrameScore``,
with bounded memory and no look-ahead:

* :class:`ThesisScorer` (preset ``thesis``, Table 5.1): each prediction is
  compared with the previous one; anomalous when at least
  ``min_changed_windows`` windows changed portrait type *and* the mean
  magnitude changed by ``thesis_magnitude_ratio``.
* :class:`ReferenceScorer` (preset ``default``): every criterion is measured
  against the stream's own reference of normal motion (a ring buffer of the
  last ``reference_s`` seconds judged normal, never fed while an anomaly is
  on), and an anomalous *state* persists until normal-looking motion has been
  seen again for as long as the reference is long.

Rules of the reference scorer (all per frame, causal; see Notes of
:class:`ReferenceScorer`):

1. Smoothing: each window's magnitude and the whole-frame divergence are
   averaged over the last ``smooth_s`` seconds (1-frame flow glitches, codec
   flicker and cut artefacts cannot trigger).
2. Magnitude criterion: ``d_w = log2(max(x_w, S) / max(r_w, S))`` with ``r_w``
   the window's median magnitude in the reference and ``S`` the
   ``scene_quantile`` quantile of all ``r_w``; the criterion is the mean of
   the top ``top_fraction`` of ``d_w`` divided by ``log2(magnitude_ratio)``, so
   1 means "the most-changed quarter of the scene moves twice as fast as it
   normally does". A window is *changed* when ``d_w >= log2(magnitude_ratio)``.
3. Divergence criterion: ``tr A`` of the whole-frame fit (a source: people
   running away from each other), robust z against the reference, positive
   part, divided by ``divergence_z``.
4. Critical-point shift (METHOD 7): distance of the whole-frame critical point
   from its reference median in frame diagonals, divided by ``cp_shift``;
   in the score when the reference's median whole-frame fit ``C`` is at
   least ``cp_min_fit`` (the whole frame is one portrait, as for a moving
   camera), or always with ``use_cp_shift``.
5. Evidence ``E`` = max of the criteria in the score; ``E > 1`` enters the
   anomalous state. Inside it the score is at least 1 and decays only with
   accumulated *normal-motion evidence* (every criterion below 1/2 and the
   motion at least its normal level; an emptied scene gives none), so the
   state lasts for the whole anomaly, the emptied scene included.

Type changes and fit changes are measured and reported (CSV columns) by both
scorers; on crowd video the window types flip between consecutive frames in
~45 % of the windows of normal motion, so the reference scorer keeps them out
of its score.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..classify._types import PORTRAIT_TYPES, STILL
from .presets import DetectorConfig
from .._numeric import median, quantile
from .reference import RingBuffer, _nanmedian, robust_location_scale

__all__ = ["FrameScore", "ReferenceScorer", "ThesisScorer", "make_scorer"]

_N_TYPES = len(PORTRAIT_TYPES)
#: Criteria below this fraction of their threshold count as normal-looking.
NORMAL_LEVEL = 0.5
#: Critical-point distances are capped at this many frame diagonals.
CP_CAP = 4.0
#: Whole-frame types without a located critical point.
_NO_LOCATION = tuple(PORTRAIT_TYPES.index(t) for t in ("still", "uniform", "degenerate"))


@dataclass(frozen=True)
class FrameScore:
    """The scorer's verdict on one frame.

    Attributes
    ----------
    score : float
        Continuous anomaly score, higher = more anomalous; >= 1 exactly when
        ``anomaly`` (reference scorer) or when both thesis conditions hold.
    anomaly : int
        1 when the frame is anomalous, else 0.
    components : dict of str to float
        The criteria (CSV columns), in :attr:`component_names` order.
    window_changed : (n,) bool
        Windows flagged as changed at this frame.
    """

    score: float
    anomaly: int
    components: dict[str, float]
    window_changed: np.ndarray = field(repr=False)


def _diag(features) -> float:
    w, h = features.frame_size
    return float(np.hypot(w, h))


def _global_divergence(features) -> float:
    A = np.asarray(features.global_A, dtype=float)
    if features.global_type == STILL or not np.isfinite(A).all():
        return np.nan
    return float(A[0, 0] + A[1, 1])


class ThesisScorer:
    """Table 5.1: compare each prediction with the previous one.

    Parameters
    ----------
    config : DetectorConfig
    fps : float, optional
        Unused (kept for the common signature).

    Notes
    -----
    With ``n_c`` windows whose type changed, ``r = log2(m / m_prev)`` the change
    of the mean window magnitude and ``t = log2(thesis_magnitude_ratio)``::

        score   = (n_c / min_changed_windows) * min(1, |r| / t)
        anomaly = n_c >= min_changed_windows and |r| >= t

    so ``score >= 1`` exactly when the frame is anomalous. The first prediction
    has nothing to compare with and scores 0.
    """

    component_names = ("type_changes", "magnitude", "cp_shift", "fit_change")

    def __init__(self, config: DetectorConfig, fps: float | None = None):
        self.config = config
        self._prev = None

    def reset(self) -> None:
        self._prev = None

    def update(self, features) -> FrameScore:
        cfg = self.config
        n = features.n_windows
        prev, self._prev = self._prev, features
        if prev is None or prev.n_windows != n:
            return FrameScore(0.0, 0, {k: 0.0 for k in self.component_names}, np.zeros(n, bool))
        changed = np.asarray(features.type) != np.asarray(prev.type)
        n_c = int(changed.sum())
        m, mp = float(np.mean(features.magnitude)), float(np.mean(prev.magnitude))
        tiny = 1e-9
        r = 0.0 if max(m, mp) <= tiny else float(np.log2(max(m, tiny) / max(mp, tiny)))
        t = float(np.log2(cfg.thesis_magnitude_ratio))
        mag = abs(r) / t
        cp = _cp_distance(features.global_critical_point, prev.global_critical_point, _diag(features))
        with np.errstate(invalid="ignore"):
            dfit = np.abs(np.asarray(features.fit, float) - np.asarray(prev.fit, float))
        fitc = float(np.nanmean(dfit)) / cfg.fit_change if np.isfinite(dfit).any() else 0.0
        anomaly = int(n_c >= cfg.min_changed_windows and mag >= 1.0)
        score = (n_c / cfg.min_changed_windows) * min(1.0, mag)
        comps = {"type_changes": float(n_c), "magnitude": mag, "cp_shift": cp / cfg.cp_shift, "fit_change": fitc}
        return FrameScore(float(score), anomaly, comps, changed)


def _located_critical_point(features) -> np.ndarray:
    """The whole-frame critical point where it locates something, else NaN.

    A still, uniform or degenerate whole-frame portrait has none, and a point
    more than one frame size outside the frame is the ill-conditioned critical
    point of a near-translation (a panning camera): its position carries no
    information, so it takes no part in the critical-point criterion.
    """
    cp = np.asarray(features.global_critical_point, dtype=float)
    if int(features.global_type) in _NO_LOCATION or not np.isfinite(cp).all():
        return np.full(2, np.nan)
    W, H = features.frame_size
    if not (-W <= cp[0] <= 2 * W and -H <= cp[1] <= 2 * H):
        return np.full(2, np.nan)
    return cp


def _cp_distance(p, q, diag: float) -> float:
    """Distance between two critical points in frame diagonals (capped; 0 when either is missing)."""
    p = np.asarray(p, float)
    q = np.asarray(q, float)
    if not (np.isfinite(p).all() and np.isfinite(q).all()):
        return 0.0
    return float(min(np.hypot(*(p - q)) / diag, CP_CAP))


def magnitude_criterion(x, ref, cfg, floor: float = 1e-9) -> tuple[float, np.ndarray, float]:
    """The magnitude-change criterion of the windows' magnitudes ``x`` against rows ``ref``.

    ``floor`` bounds the scene floor ``S`` from below (motion below it is none).

    Returns the criterion (1 = the most-changed ``top_fraction`` of the windows
    move ``magnitude_ratio`` times faster than their normal level), the windows
    that changed, and the scene floor ``S`` of the normal levels.
    """
    r = median(ref, axis=0)  # finite by construction
    S = max(float(quantile(r, cfg.scene_quantile)), floor)
    t = float(np.log2(cfg.magnitude_ratio))
    d = np.log2(np.maximum(x, S) / np.maximum(r, S))
    k = max(1, int(round(cfg.top_fraction * len(x))))
    return float(np.mean(np.partition(d, len(d) - k)[-k:])) / t, d >= t, S


def divergence_criterion(dv: float, ref, S: float, features, cfg, noise: float = 0.0) -> float:
    """The whole-frame divergence ``dv`` as a robust z-score against ``ref``, positive part, over ``divergence_z``.

    ``noise`` is the flow error the field may carry (px / frame; with the camera's motion removed, the
    error that grows with the camera's speed): the divergence's scale is never taken below
    ``noise`` over the half diagonal, the divergence such an error spread over the frame makes.
    """
    if cfg.divergence_z <= 0 or not np.isfinite(dv):
        return 0.0
    L = 0.5 * _diag(features)
    loc, scale = robust_location_scale(ref, floor=max(0.1 * S, float(noise)) / L)
    if not np.isfinite(loc):
        return 0.0
    return max(0.0, (dv - float(loc)) / float(scale)) / cfg.divergence_z


def cp_criterion(cp, ref, features, cfg) -> float:
    """The critical point's distance from its reference median, in units of ``cp_shift`` frame diagonals.

    The reference critical point exists when most normal frames had one.
    """
    if len(ref) == 0 or np.isfinite(ref).all(-1).mean() < 0.5:
        return 0.0
    cref = _nanmedian(ref, axis=0)
    return _cp_distance(cp, cref, _diag(features)) / cfg.cp_shift


class ReferenceScorer:
    """Change criteria against the stream's own reference of normal motion.

    Parameters
    ----------
    config : DetectorConfig
    fps : float, optional
        Frame rate of the stream (30 when None); durations in the config are
        seconds. With ``predict_every = K`` the scorer sees ``fps / K`` updates
        per second.

    Notes
    -----
    Memory: ring buffers of ``reference_s * fps`` rows of the ``n`` window
    magnitudes and types, plus a few scalars per row, and ``smooth_s * fps``
    rows of smoothing history. No look-ahead.

    State machine (``E`` = max of the criteria in the score):

    * warm-up: until the reference holds ``warmup_s`` seconds, score 0 and
      every frame is added to the reference (the stream must start normal);
    * normal: ``score = E``; frames with ``E <= 1`` are added to the reference;
      ``E > 1`` enters the anomalous state with peak ``P = E``;
    * anomalous: nothing is added to the reference. Normal-motion evidence
      ``e`` in [0, 1] (0 unless every criterion is below 1/2; then
      ``1 + log2(g / g_ref) / log2(activity_band)`` clipped, ``g`` the mean
      window magnitude) accumulates, ``A += e``; ``P = max(P, E)``; the score is
      ``max(E, 1 + (P - 1) (1 - A / R))`` with ``R`` the reference length in
      frames. The state ends when ``A >= R``, or after ``relearn_s`` seconds,
      when the reference is cleared and relearnt.
    """

    component_names = (
        "magnitude", "divergence", "cp_shift", "type_changes", "fit_change", "normal_evidence", "windows_changed",
    )

    def __init__(self, config: DetectorConfig, fps: float | None = None):
        self.config = config
        rate = (float(fps) if fps else 30.0) / config.predict_every
        self._rate = rate
        sec = lambda s: max(1, int(round(s * rate)))  # noqa: E731
        self._R = sec(config.reference_s)
        self._warmup = min(self._R, int(round(config.warmup_s * rate)))
        self._smooth = sec(config.smooth_s) if config.smooth_s > 0 else 1
        self._relearn = int(round(config.relearn_s * rate)) if config.relearn_s > 0 else None
        self._confirm = max(1, int(round(config.confirm_s * rate)))
        self._n = None

    # ------------------------------------------------------------------ state
    def _allocate(self, n: int) -> None:
        self._n = n
        self._mag = RingBuffer(self._R, (n,))
        self._typ = RingBuffer(self._R, (n,))
        self._fit = RingBuffer(self._R, (n,))
        self._div = RingBuffer(self._R)
        self._cp = RingBuffer(self._R, (2,))
        self._gfit = RingBuffer(self._R)
        self._act = RingBuffer(self._R)
        self._type_counts = np.zeros((n, _N_TYPES))
        self._hist = RingBuffer(self._smooth, (n,))
        self._dhist = RingBuffer(self._smooth)
        self._state = False
        self._above = 0
        self._peak = 0.0
        self._acc = 0.0
        self._time_in = 0

    def reset(self) -> None:
        """Forget everything (the next update starts a new warm-up)."""
        self._n = None

    def _clear_reference(self) -> None:
        for rb in (self._mag, self._typ, self._fit, self._div, self._cp, self._gfit, self._act):
            rb.clear()
        self._type_counts[:] = 0.0

    @property
    def in_anomaly(self) -> bool:
        return bool(self._n is not None and self._state)

    # ----------------------------------------------------------------- update
    def update(self, features) -> FrameScore:
        cfg = self.config
        n = features.n_windows
        if self._n != n:
            self._allocate(n)
        mag = np.asarray(features.magnitude, dtype=float)
        typ = np.asarray(features.type, dtype=float)
        fit = np.asarray(features.fit, dtype=float)
        cp = _located_critical_point(features)
        div = _global_divergence(features)

        self._hist.push(np.where(np.isfinite(mag), mag, 0.0))
        self._dhist.push(div)
        x = self._hist.values().mean(0)
        dv = float(np.nanmean(self._dhist.values())) if np.isfinite(self._dhist.values()).any() else np.nan
        g = float(x.mean())

        if len(self._mag) < max(1, self._warmup):
            self._push(x, typ, fit, dv, cp, g, features.global_fit)
            comps = {k: 0.0 for k in self.component_names}
            comps["normal_evidence"] = 1.0
            return FrameScore(0.0, 0, comps, np.zeros(n, bool))

        # -- criteria against the reference
        e_mag, changed, S = magnitude_criterion(x, self._mag.values(), cfg)
        e_div = divergence_criterion(dv, self._div.values(), S, features, cfg)
        e_cp = cp_criterion(cp, self._cp.values(), features, cfg)

        freq = self._type_counts / len(self._typ)  # (n, T) type frequencies in the reference
        cur = np.clip(typ.astype(np.int64), 0, _N_TYPES - 1)
        rare = freq[np.arange(n), cur] < 0.1
        type_changes = float(rare.mean())
        fref = _nanmedian(self._fit.values(), axis=0) if cfg.fit_change else None
        with np.errstate(invalid="ignore"):
            df = np.abs(fit - fref)
        fit_change = float(np.nanmean(df)) / cfg.fit_change if np.isfinite(df).any() else 0.0

        gf = self._gfit.values()
        one_portrait = bool(np.isfinite(gf).any() and float(_nanmedian(gf)) >= cfg.cp_min_fit)
        E = max(e_mag, e_div, e_cp if (cfg.use_cp_shift or one_portrait) else 0.0)

        # -- normal-motion evidence: everything quiet and motion at its normal level
        ne = 0.0
        if E < NORMAL_LEVEL:
            gref = float(_nanmedian(self._act.values()))
            if not np.isfinite(gref) or gref <= 1e-9:
                ne = 1.0
            else:
                ratio = max(g, 1e-12) / gref
                ne = float(np.clip(1.0 + np.log2(ratio) / np.log2(cfg.activity_band), 0.0, 1.0))

        # -- state machine
        if self._state:
            self._time_in += 1
            self._acc += ne
            self._peak = max(self._peak, E)
            score = max(E, 1.0 + (self._peak - 1.0) * max(0.0, 1.0 - self._acc / self._R))
            anomaly = 1
            if self._acc >= self._R:
                self._state = False
            elif self._relearn is not None and self._time_in >= self._relearn:
                self._state = False
                self._clear_reference()
        else:
            score = E
            anomaly = 0
            # frames above 1 count up, frames below count down: an oscillating
            # evidence enters once it has been above 1 for confirm_s more than below
            self._above = self._above + 1 if E > 1.0 else max(0, self._above - 1)
            if self._above >= self._confirm:
                self._above = 0
                self._state = True
                self._peak = E
                self._acc = 0.0
                self._time_in = 0
                anomaly = 1
        if not self._state and anomaly == 0 and E <= 1.0:
            self._push(x, typ, fit, dv, cp, g, features.global_fit)

        comps = {
            "magnitude": e_mag,
            "divergence": e_div,
            "cp_shift": e_cp,
            "type_changes": type_changes,
            "fit_change": fit_change,
            "normal_evidence": ne,
            "windows_changed": float(changed.sum()),
        }
        return FrameScore(float(score), int(anomaly), comps, changed)

    def _push(self, x, typ, fit, dv, cp, g, gfit) -> None:
        self._mag.push(x)
        old = self._typ.push(typ)
        idx = np.arange(self._n)
        self._type_counts[idx, np.clip(typ.astype(np.int64), 0, _N_TYPES - 1)] += 1
        if old is not None:
            self._type_counts[idx, np.clip(old.astype(np.int64), 0, _N_TYPES - 1)] -= 1
        self._fit.push(fit)
        self._div.push(dv)
        self._cp.push(cp)
        self._gfit.push(float(gfit) if np.isfinite(gfit) else np.nan)
        self._act.push(g)


def make_scorer(config: DetectorConfig, fps: float | None = None):
    """The scorer that ``config.scorer`` names, for a stream at ``fps`` (30 when None)."""
    if config.scorer == "vehicle":
        from .vehicle import VehicleScorer

        return VehicleScorer(config, fps=fps)
    from .scene import SceneScorer

    scorers = {"scene": SceneScorer, "reference": ReferenceScorer, "thesis": ThesisScorer}
    return scorers[config.scorer](config, fps=fps)
