"""The streaming detector: frames (or flows) in, one :class:`FrameResult` per frame out.

Pipeline per frame (METHOD 1-7): dense flow -> mask -> dominant orientation
field -> temporal average over ``average`` frames -> window fits (any
registered method) and one whole-frame fit -> classification ->
:class:`~flowportrait.detect.features.FrameFeatures` -> the preset's scorer
(change criteria against the stream's own reference) -> score and decision.

Memory is bounded: the detector keeps the previous frame, a ring buffer of
``average`` reduced fields and the scorer's own bounded state.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._numeric import by_identity, fixed, mean
from ..classify import PORTRAIT_TYPES, classify
from ..classify._types import STILL
from ..errors import InputError
from ..field import OrientationField, dominant_orientation, make_windows
from ..fits import get_method as get_fit_method
from .features import FrameFeatures

__all__ = ["Detector", "FrameResult", "STAGES"]

#: Stages timed by the detector (seconds summed over the run).
STAGES = ("decode", "flow", "field", "fit", "score")


@dataclass(frozen=True)
class FrameResult:
    """The detector's output for one input frame.

    Attributes
    ----------
    frame : int
        0-based input frame index; frame ``i`` is scored from the flow between
        frames ``i - 1`` and ``i`` (frame 0 scores 0).
    time_s : float
        ``frame / fps`` (NaN when the frame rate is unknown).
    score : float
        Continuous anomaly score, higher = more anomalous.
    anomaly : bool
        The binary decision.
    components : dict of str to float
        The change criteria's components (CSV columns).
    global_critical_point : (2,) float64
        Critical point of the whole-frame fit (NaN when there is none).
    global_type : str or None
        Portrait type of the whole-frame fit.
    features : FrameFeatures or None
        Per-window detail (None for frame 0 and for held frames).
    predicted : bool
        True when the fits were recomputed at this frame (see
        ``predict_every``); held frames repeat the last prediction.
    window_changed : (n,) bool or None
        Windows the criteria flagged as changed at this frame.
    field : OrientationField or None
        The (averaged) dominant orientation field this frame was analysed
        from (None for frame 0).
    """

    frame: int
    time_s: float
    score: float
    anomaly: bool
    components: dict[str, float]
    global_critical_point: np.ndarray
    global_type: str | None
    features: FrameFeatures | None
    predicted: bool
    window_changed: np.ndarray | None = None
    field: OrientationField | None = None


class _Rows:
    """The rows ``idx`` of a stacked per-window result (FitResult or Portraits), sliced when read.

    Every per-window array of ``obj`` read through it is ``array[idx]``; other
    attributes pass through. Only what the caller reads is sliced.
    """

    __slots__ = ("_obj", "_idx", "_n")

    def __init__(self, obj, idx: slice):
        self._obj = obj
        self._idx = idx
        self._n = len(obj.type) if hasattr(obj, "type") else len(obj.status)

    def __getattr__(self, name):
        v = getattr(self._obj, name)
        if isinstance(v, np.ndarray) and v.ndim and v.shape[0] == self._n:
            return v[self._idx]
        if isinstance(v, dict):
            return {k: a[self._idx] if isinstance(a, np.ndarray) and a.ndim and a.shape[0] == self._n else a
                    for k, a in v.items()}
        return v


def _window_rects(data) -> np.ndarray:
    """(n, 4) ``x, y, width, height`` of the windows; read-only and cached for a cached (fixed) layout."""
    return _layout_rects(data.x, data)


@by_identity
def _layout_rects(x, data) -> np.ndarray:
    """:func:`_window_rects`, keyed by the layout's ``x`` (its ``y``, ``width`` and ``height`` come with it)."""
    rects = np.stack([x, data.y, data.width, data.height], -1)
    if fixed(x):  # cached: shared by every frame of the layout
        rects.flags.writeable = False
    return rects


def _fit_options(method: str) -> dict:
    """Fixed options of a fit method in the detector (a fixed seed for the randomised ones)."""
    return {"rng": 0} if method in ("cmaes", "linear", "lm") else {}


def _make_scorer(config, fps):
    from .criteria import make_scorer

    return make_scorer(config, fps)


@dataclass
class _Timer:
    totals: dict[str, float] = field(default_factory=lambda: {s: 0.0 for s in STAGES})
    counts: dict[str, int] = field(default_factory=lambda: {s: 0 for s in STAGES})

    def add(self, stage: str, seconds: float) -> None:
        self.totals[stage] += seconds
        self.counts[stage] += 1


class Detector:
    """Streaming motion-anomaly detector.

    Parameters
    ----------
    config : DetectorConfig or str, optional
        A config or a preset name (``"default"``, ``"thesis"``); default
        ``"default"``.
    flow : str or FlowMethod, optional
        Flow backend name (``farneback``, ``dis``, ``tvl1``) or a built
        method; default ``config.flow``. Ignored by :meth:`update_flow`.
    flow_params : dict, optional
        Parameters of the flow backend.
    masks : list of (x, y, w, h), optional
        Rectangles (frame pixels) whose pixels contribute no flow.
    fps : float, optional
        Frame rate for ``time_s``.
    reference : path, optional
        A learned reference (``flowportrait learn``, :mod:`.learn`) the scene
        scorer starts from instead of a warm-up.

    Examples
    --------
    >>> import numpy as np
    >>> det = Detector("default", fps=30)
    >>> frames = [np.full((240, 320), 128, np.uint8)] * 3
    >>> [round(r.score, 3) for r in map(det.update, frames)]
    [0.0, 0.0, 0.0]
    """

    def __init__(self, config=None, *, flow=None, flow_params=None, masks=None, fps=None, reference=None):
        from .presets import DetectorConfig, get_preset

        if config is None:
            config = get_preset("default")
        elif isinstance(config, str):
            config = get_preset(config)
        elif not isinstance(config, DetectorConfig):
            raise TypeError(f"config must be a DetectorConfig or a preset name, got {type(config).__name__}")
        self.config = config
        self._fit = get_fit_method(config.method)
        self._fit_options = _fit_options(config.method)
        self._frame_method = config.frame_method or config.method
        self._frame_fit = get_fit_method(self._frame_method)
        self._frame_fit_options = _fit_options(self._frame_method)
        self._flow_spec = flow if flow is not None else config.flow
        self._flow_params = dict(flow_params or {})
        self._flow = None
        self.masks = [tuple(int(v) for v in m) for m in (masks or [])]
        self.fps = float(fps) if fps else None
        self.timer = _Timer()
        self.reference = None
        self._reference_rows = None
        if reference is not None:
            from ..errors import FlowPortraitError
            from .learn import load_reference

            if config.scorer != "scene":
                raise FlowPortraitError(f"a learned reference needs the scene scorer (preset 'default'), "
                                        f"not the {config.scorer!r} scorer")
            self._reference_rows, meta = load_reference(reference, config)
            self.reference = {"path": str(reference), "frames": meta.get("frames_kept"),
                              "inputs": meta.get("inputs")}
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the stream: the next frame is frame 0."""
        self._prev = None
        self._shape = None
        self._mask = None
        self._index = 0
        self._buffer: deque = deque(maxlen=max(1, int(self.config.average)))
        self._sum = self._cnt = None
        self._last: FrameResult | None = None
        self._scorer = _make_scorer(self.config, self.fps)
        if self._reference_rows is not None:
            self._scorer.use_reference(self._reference_rows)
        self._residual = None  # the photometric check of the flow being analysed (None: no frames)
        self._ego = None
        if self.config.ego_motion:
            from .ego import EgoCompensator

            self._ego = EgoCompensator(self.fps)

    @property
    def last_frame(self) -> np.ndarray | None:
        """The last input frame fed to :meth:`update` (None before the first)."""
        return self._prev

    @property
    def component_names(self) -> tuple[str, ...]:
        """Names of the criteria components, in CSV column order."""
        return tuple(self._scorer.component_names)

    @property
    def flow_method(self):
        if self._flow is None:
            from ..flow import FlowMethod, get_method

            spec = self._flow_spec
            self._flow = spec if isinstance(spec, FlowMethod) else get_method(spec, **self._flow_params)
        return self._flow

    def parameters(self) -> dict[str, Any]:
        """Every parameter in use (enough to rerun exactly)."""
        flow = None
        try:
            fm = self.flow_method
            flow = {"name": fm.name, "params": fm.params}
        except Exception:  # pragma: no cover - flow unavailable is reported when used
            flow = {"name": str(self._flow_spec), "params": self._flow_params}
        out = {"detector": self.config.to_dict(), "flow": flow, "masks": [list(m) for m in self.masks], "fps": self.fps}
        if self.reference is not None:
            out["reference"] = self.reference
        return out

    # ----------------------------------------------------------------- inputs
    def _check_shape(self, shape: tuple[int, int], what: str) -> None:
        if self._shape is None:
            self._shape = shape
            if self.masks:
                from ..io.video import build_mask

                self._mask = build_mask(shape, self.masks)
                self._mask.flags.writeable = False  # fixed for the stream: the reductions' caches need no check
            B = self.config.block
            h, w = shape[0] // B, shape[1] // B
            if h < 1 or w < 1:
                raise InputError(
                    f"frames of {shape[1]}x{shape[0]} px are smaller than one block of {B} px"
                )
        elif shape != self._shape:
            raise InputError(
                f"{what} {self._index} is {shape[1]}x{shape[0]} px but the stream started at "
                f"{self._shape[1]}x{self._shape[0]} px; all frames must have one size"
            )

    def update(self, frame: np.ndarray) -> FrameResult:
        """Feed the next uint8 grayscale frame ``(H, W)``; returns its result."""
        frame = np.asarray(frame)
        if frame.dtype != np.uint8 or frame.ndim != 2:
            raise InputError(f"frames must be uint8 grayscale (H, W), got {frame.dtype} {frame.shape}")
        self._check_shape(frame.shape, "frame")
        if self._prev is None:
            self._prev = frame
            return self._emit_zero()
        t0 = time.perf_counter()
        flow = self.flow_method(self._prev, frame)
        self.timer.add("flow", time.perf_counter() - t0)
        prev, self._prev = self._prev, frame
        return self._process(flow, self._check(prev, frame, flow))

    def update_flow(self, flow: np.ndarray, frames=None) -> FrameResult:
        """Feed a precomputed flow from the previous frame to the next one.

        A flow stream starts with :meth:`zero_frame` (frame 0, no flow yet);
        each flow then scores the next frame. ``frames``, the ``(previous,
        next)`` frames the flow was computed from, lets the detector check how
        well the flow explains their change (:mod:`._reliability`).
        """
        flow = np.asarray(flow)
        if flow.ndim != 3 or flow.shape[-1] != 2 or not np.issubdtype(flow.dtype, np.floating):
            raise InputError(f"flows must be float (H, W, 2), got {flow.dtype} {flow.shape}")
        self._check_shape(flow.shape[:2], "flow")
        if self._index == 0:
            raise RuntimeError("call zero_frame() before the first update_flow()")
        return self._process(flow, None if frames is None else self._check(frames[0], frames[1], flow))

    def zero_frame(self) -> FrameResult:
        """Emit frame 0 (no flow yet) of a flow stream."""
        return self._emit_zero()

    # --------------------------------------------------------------- analysis
    def _emit_zero(self) -> FrameResult:
        res = FrameResult(
            frame=self._index,
            time_s=self._time(self._index),
            score=0.0,
            anomaly=False,
            components={k: 0.0 for k in self.component_names},
            global_critical_point=np.full(2, np.nan),
            global_type=None,
            features=None,
            predicted=False,
        )
        self._index += 1
        return res

    def _time(self, i: int) -> float:
        return i / self.fps if self.fps else float("nan")

    def _accumulate(self, fld: OrientationField) -> None:
        """Add a frame's reduced field to the running sums of the last ``average`` frames."""
        if self.config.average <= 1:
            return
        vec = np.where(fld.valid[..., None], fld.vectors, 0.0)
        cnt = fld.valid.astype(np.float64)
        if self._sum is None:
            self._sum, self._cnt = np.zeros_like(vec), np.zeros_like(cnt)
        if len(self._buffer) == self._buffer.maxlen:
            old_vec, old_cnt = self._buffer[0]
            self._sum -= old_vec
            self._cnt -= old_cnt
        self._buffer.append((vec, cnt))
        self._sum += vec
        self._cnt += cnt

    def _averaged_field(self, fld: OrientationField) -> OrientationField:
        """The mean vector field over the last ``average`` frames (the thesis's K)."""
        if self.config.average <= 1:
            return fld
        n = np.rint(self._cnt)
        mean = self._sum / np.maximum(n, 1.0)[..., None]
        return OrientationField.from_vectors(
            mean, block=fld.block, input_shape=fld.input_shape, noise_threshold=self.config.noise_threshold,
            valid=n > 0,
        )

    def reduce(self, flow: np.ndarray) -> OrientationField:
        """Mask a dense flow and reduce it to the dominant orientation field (no averaging)."""
        if self._shape is None:  # first flow of the stream: fixes the frame size and builds the masks
            self._check_shape(tuple(np.shape(flow)[:2]), "flow")
        return dominant_orientation(flow, block=self.config.block, noise_threshold=self.config.noise_threshold,
                                    mask=self._mask)

    def update_field(self, field: OrientationField, residual=None) -> FrameResult:
        """Feed the next frame's precomputed (masked) orientation field, e.g. from a cache.

        The field must come from :meth:`reduce` (same block size and masks);
        its weights are recomputed with this detector's noise threshold. As
        with :meth:`update_flow`, a stream starts with :meth:`zero_frame`.
        ``residual`` is the flow's photometric check (:meth:`check_flow`), when known.
        """
        if field.block != self.config.block:
            raise InputError(f"the field has block {field.block} but the detector uses block {self.config.block}")
        if self._index == 0:
            raise RuntimeError("call zero_frame() before the first update_field()")
        self._check_shape(tuple(field.input_shape), "field")
        ok = residual is not None and np.isfinite(np.asarray(residual, float)).any()
        return self._process_field(field.with_threshold(self.config.noise_threshold),
                                   residual=np.asarray(residual, float) if ok else None)

    def check_flow(self, prev: np.ndarray, nxt: np.ndarray, flow: np.ndarray) -> np.ndarray:
        """How well ``flow`` explains the change from ``prev`` to ``nxt`` (masks applied; :mod:`._reliability`)."""
        from ._reliability import flow_residual

        return flow_residual(prev, nxt, flow, self.config.block, mask=self._mask)

    def _check(self, prev, nxt, flow):
        """The photometric check when the scorer reads it (the scene scorer's cut rule), else None."""
        if self.config.scorer != "scene":
            return None
        t0 = time.perf_counter()
        prev, nxt = np.asarray(prev), np.asarray(nxt)
        res = self.check_flow(prev, nxt, flow) if (prev.shape == nxt.shape == tuple(np.shape(flow)[:2])
                                                   and prev.dtype == nxt.dtype == np.uint8) else None
        self.timer.totals["flow"] += time.perf_counter() - t0  # part of the flow stage (not a call of its own)
        return res

    def _process(self, flow: np.ndarray, residual=None) -> FrameResult:
        t0 = time.perf_counter()
        fld = self.reduce(flow)
        return self._process_field(fld, reduce_s=time.perf_counter() - t0, residual=residual)

    def _process_field(self, fld: OrientationField, reduce_s: float = 0.0, residual=None) -> FrameResult:
        cfg = self.config
        self._residual = residual
        i = self._index
        t0 = time.perf_counter()
        self._accumulate(fld)
        predict = (i - 1) % max(1, cfg.predict_every) == 0 or self._last is None
        if predict:
            fld = self._averaged_field(fld)
        t1 = time.perf_counter()
        self.timer.add("field", reduce_s + (t1 - t0))  # one call per frame: reduction + averaging
        if not predict:
            # The decision is held, but the whole-frame portrait is fitted every
            # frame so that its critical point is tracked frame by frame (METHOD 7).
            last = self._last
            _, _, gpt = self._whole_frame(fld)
            gtype, gcp = PORTRAIT_TYPES[int(gpt.type[0])], gpt.critical_point[0]
            self.timer.add("fit", time.perf_counter() - t1)
            res = FrameResult(
                frame=i, time_s=self._time(i), score=last.score, anomaly=last.anomaly,
                components=dict(last.components), global_critical_point=gcp,
                global_type=gtype, features=last.features, predicted=False,
                window_changed=last.window_changed, field=fld,
            )
            self._index += 1
            return res
        feats = self._features(fld, i)
        t2 = time.perf_counter()
        self.timer.add("fit", t2 - t1)
        fs = self._scorer.update(feats)
        self.timer.add("score", time.perf_counter() - t2)
        res = FrameResult(
            frame=i,
            time_s=self._time(i),
            score=float(fs.score),
            anomaly=bool(fs.anomaly),
            components={k: float(v) for k, v in fs.components.items()},
            global_critical_point=feats.global_critical_point,
            global_type=PORTRAIT_TYPES[feats.global_type],
            features=feats,
            predicted=True,
            window_changed=getattr(fs, "window_changed", None),
            field=fld,
        )
        self._last = res
        self._index += 1
        return res

    def field_fit(self, fld: OrientationField):
        """The window fits of one orientation field as this detector makes them.

        Returns a :class:`~flowportrait.pipeline.FieldFit` (windows, fit
        result, portraits) for plots and inspection.
        """
        from ..pipeline import FieldFit

        data = self._window_data(fld)
        res, pt = self._fit_and_classify(data)
        return FieldFit(field=fld, windows=data, result=res, portraits=pt)

    def _whole_frame(self, fld: OrientationField):
        """One fit over the whole field (``frame_method``): its window, fit result and portrait (METHOD 7)."""
        whole = make_windows(fld, None)
        res = self._frame_fit(whole, **self._frame_fit_options)
        return whole, res, classify(res)

    def _window_data(self, fld: OrientationField):
        cfg = self.config
        h, w = fld.shape
        return make_windows(fld, (min(cfg.window, h), min(cfg.window, w)), cfg.stride, cover=cfg.cover)

    def _fits(self, fld: OrientationField, raw: OrientationField, residual: bool):
        """Window fits of ``fld``, the whole-frame fit of ``raw`` and (``residual``) of ``fld``.

        Each as ``(windows, result, portraits)``; the windows by ``method``,
        the whole frame by ``frame_method``. The groups fitted by ``lsq`` are
        one stacked fit and one classification (row for row the numbers of
        separate calls), and each group's result and portraits are row views
        of the stacked ones (:class:`_Rows`).
        """
        data = self._window_data(fld)
        frames = [make_windows(raw, None)] + ([make_windows(fld, None)] if residual else [])
        if self.config.method == "lsq" and self._frame_method == "lsq":
            return self._stacked([data] + frames)
        out = [(data, *self._fit_and_classify(data))]
        if self._frame_method == "lsq":
            return out + self._stacked(frames)
        for g in frames:
            res = self._frame_fit(g, **self._frame_fit_options)
            out.append((g, res, classify(res)))
        return out

    @staticmethod
    def _stacked(groups) -> list:
        """``lsq`` fits of ``groups`` as one stacked fit: ``(windows, result rows, portrait rows)`` each."""
        from ..classify import classify_types
        from ..fits._lsq import fit_lsq_stacked

        res = fit_lsq_stacked(groups)
        pt = classify_types(res)  # the types and critical points: all the detector reads of them
        out, start = [], 0
        for g in groups:
            idx = slice(start, start + g.n_windows)
            start = idx.stop
            out.append((g, _Rows(res, idx), _Rows(pt, idx)))
        return out

    def _fit_and_classify(self, data):
        res = self._fit(data, **self._fit_options)
        return res, classify(res)

    def _features(self, fld: OrientationField, i: int) -> FrameFeatures:
        ego = None
        raw = fld
        if self._ego is not None:
            fld, ego = self._ego.update(fld)
        compensated = ego is not None and ego.applied
        fits = self._fits(fld, raw, compensated)
        data, res, pt = fits[0]
        whole, gres, gpt = fits[1]
        residual_A = gres.A[0]
        if compensated:  # the camera's motion removed: the residual's own whole-frame fit
            _, rres, rpt = fits[2]
            residual_A = rres.A[0] if int(rpt.type[0]) != STILL else np.zeros((2, 2))
        moving = (data.weights > 0).astype(np.float64)  # 1 / 0: one cast where each use below made its own
        mag = data.magnitude * moving
        fitted = pt.type != STILL
        A = res.A
        H, W = fld.input_shape
        return FrameFeatures(
            frame=i,
            type=pt.type,
            critical_point=pt.critical_point,
            fit=res.fit,
            magnitude=mean(mag, 1),
            active=mean(moving, 1),
            status=res.status,
            A=A,
            b=res.b,
            divergence=np.where(fitted, A[:, 0, 0] + A[:, 1, 1], 0.0),
            curl=np.where(fitted, A[:, 1, 0] - A[:, 0, 1], 0.0),
            window_rects=_window_rects(data),
            global_type=int(gpt.type[0]),
            global_critical_point=gpt.critical_point[0],
            global_fit=float(gres.fit[0]),
            global_magnitude=float(mean(whole.magnitude * (whole.weights > 0))),
            global_A=gres.A[0],
            global_b=gres.b[0],
            frame_size=(W, H),
            cell_magnitude=fld.magnitude,
            cell_direction=fld.direction,
            cell_moving=fld.weights > 0,
            residual_A=residual_A,
            ego=ego,
            egomotion=self._egomotion(raw),
            flow_residual=self._residual,
        )

    def _egomotion(self, fld: OrientationField):
        """The camera motion of the field when the scorer needs it (vehicle preset), else None."""
        if self.config.scorer != "vehicle":
            return None
        from .vehicle import egomotion_of

        return egomotion_of(fld, self.config)

    # ---------------------------------------------------------------- streams
    def run(self, source: Iterable[np.ndarray], *, from_flows: bool = False) -> Iterator[FrameResult]:
        """Yield one result per frame of ``source`` (frames, or flows with ``from_flows``)."""
        it = iter(source)
        if from_flows:
            yield self.zero_frame()
        while True:
            t0 = time.perf_counter()
            try:
                item = next(it)
            except StopIteration:
                return
            self.timer.add("decode", time.perf_counter() - t0)
            yield self.update_flow(item) if from_flows else self.update(item)
