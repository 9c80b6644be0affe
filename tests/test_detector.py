"""Independent tests of the streaming detector (``flowportrait.detect.Detector``).

The truth comes from outside the code under test: a real texture
(scikit-image's camera photo) warped by a known motion, so that the frame at
which the motion changes, the focus of expansion of a zoom and the ratio of
two speeds are known exactly; the labelled synthetic escape scene and the UMN
clips scored with ``sklearn.metrics.roc_auc_score``.
"""

from __future__ import annotations

import itertools
from collections import deque

import cv2
import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

from flowportrait.detect import Detector
from flowportrait.detect.presets import get_preset
from flowportrait.errors import FlowPortraitError, InputError

FPS = 30.0
SIZE = (320, 240)  # (W, H): 40 x 30 field, 4 x 3 windows with the presets
OFFSET = (300.0, 300.0)  # where the frame's top-left pixel sits in the texture at t = 0


@pytest.fixture(scope="module")
def tex() -> np.ndarray:
    """The camera photo mirror-tiled to 1024x1024: frames never show past its border, so the
    motion is exactly the intended one everywhere in every frame (no reflected bands)."""
    from skimage import data

    t = data.camera()
    return np.ascontiguousarray(np.block([[t, t[:, ::-1]], [t[::-1], t[::-1, ::-1]]]))


# --------------------------------------------------------------------------- #
# Synthetic videos: a real texture moved by a known motion
# --------------------------------------------------------------------------- #


def translated(tex, velocities, size=SIZE):
    """Frames of ``tex`` whose content moves by ``velocities[t]`` px from frame t to t+1.

    Frame t shows ``tex(x + OFFSET - p_t)`` with ``p_t`` the cumulative
    displacement, so the true flow from frame t to t+1 is ``velocities[t]``
    everywhere (dx > 0 right, dy > 0 down).
    """
    p = np.concatenate([[[0.0, 0.0]], np.cumsum(np.asarray(velocities, float), 0)])
    out = []
    for px, py in p:
        M = np.float32([[1, 0, px - OFFSET[0]], [0, 1, py - OFFSET[1]]])
        out.append(cv2.warpAffine(tex, M, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT101))
    return out


def zoomed(tex, scales, foe, size=SIZE):
    """Frames of ``tex`` scaled by ``scales[t]`` about the frame point ``foe``.

    Frame t maps the texture point ``c = foe + OFFSET`` to ``foe`` and scales
    by ``z_t``; the flow from frame t to t+1 is ``(z_{t+1}/z_t - 1) (p - foe)``:
    a star node (source for z increasing) with its critical point at ``foe``.
    """
    c = np.asarray(foe, float) + np.asarray(OFFSET)
    out = []
    for z in scales:
        M = np.float32([[z, 0, foe[0] - z * c[0]], [0, z, foe[1] - z * c[1]]])
        out.append(cv2.warpAffine(tex, M, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT101))
    return out


def run(frames, config="default", flow="dis", fps=FPS, **kw):
    det = Detector(config, flow=flow, fps=fps, **kw)
    res = [det.update(f) for f in frames]
    s = np.array([r.score for r in res])
    a = np.array([r.anomaly for r in res], dtype=bool)
    return det, res, s, a


ONSET = 80  # first frame scored from the new motion (flow from frame 79 to 80)
N = 140


def _sudden(tex, kind):
    if kind == "translation":
        v = np.zeros((N - 1, 2))
        v[ONSET - 1:] = (3.0, 1.0)
        return translated(tex, v)
    # expansion: still until ONSET - 1, then zoom 2 % per frame about an off-centre point
    z = np.ones(N)
    z[ONSET:] = 1.02 ** np.arange(1, N - ONSET + 1)
    return zoomed(tex, z, foe=(170.0, 110.0))


@pytest.mark.parametrize("kind", ["translation", "expansion"])
def test_sudden_motion_after_still_scene_jumps_at_onset_and_stays_high(tex, kind):
    """The whole view starts to move (preset reference: no ego-motion compensation)."""
    _, res, s, a = run(_sudden(tex, kind), config="reference")
    assert len(res) == N and [r.frame for r in res] == list(range(N))
    assert s[0] == 0.0 and not a[0]
    # nothing before the onset: the texture is still
    assert not a[:ONSET].any(), np.flatnonzero(a[:ONSET])
    assert s[:ONSET].max() < 0.5
    # the jump is at the known frame (allow 2 frames of smoothing latency, plus the
    # confirm_s during which the evidence must stay above 1) ...
    first = int(np.flatnonzero(a)[0])
    confirm = get_preset("default").frames(get_preset("default").confirm_s, FPS)
    assert ONSET <= first <= ONSET + 2 + confirm, first
    assert (s[ONSET + 2:first] > 1.0).all()  # the score is already up while the state is confirmed
    # ... and the anomaly does not become the new normal: flagged for the whole abnormal span
    assert a[first:].all(), np.flatnonzero(~a[first:]) + first
    assert s[first:].min() >= 1.0


@pytest.mark.parametrize("kind", ["translation", "expansion"])
def test_default_preset_takes_a_camera_that_starts_or_speeds_up_for_ego_motion(tex, kind):
    """The whole view starting to move, or a pan speeding up 3x, is the camera's own motion:
    the default preset removes it and flags nothing (the preset reference flags both, tests above)."""
    _, res, s, a = run(_sudden(tex, kind))
    assert not a.any(), np.flatnonzero(a)
    assert max(r.components["ego_motion"] for r in res[ONSET + 40:]) == 1.0
    v = np.tile([0.8, 0.3], (N - 1, 1))
    v[ONSET - 1:] *= 3.0
    _, res, s, a = run(translated(tex, v))
    assert not a.any(), np.flatnonzero(a)
    assert all(r.components["ego_motion"] == 1.0 for r in res[5:])


def test_thesis_preset_flags_the_first_prediction_after_onset_then_forgets(tex):
    """Table 5.1: fields averaged over K = 30, one prediction every 30 frames (1, 31, 61, 91, ...).

    Still until frame 79, then 3 px/frame: the prediction at 91 (first to see the motion)
    is anomalous and held to 120; by 151 the motion has become the reference (the
    thesis's own documented failure, 5.1.2), which the default preset fixes (test above).
    """
    v = np.zeros((179, 2))
    v[ONSET - 1:] = (3.0, 1.0)
    _, res, s, a = run(translated(tex, v), config="thesis")
    assert [r.frame for r in res if r.predicted] == [1, 31, 61, 91, 121, 151]
    assert not a[:91].any()
    assert a[91:121].all() and (s[91:121] == s[91]).all() and s[91] >= 1.0
    assert res[91].components["type_changes"] >= 7  # still -> moving in (almost) every window
    assert not a[151:].any()  # same speed as the prediction before: no magnitude change


def test_steady_normal_translation_gives_no_alarm(tex):
    """A long steady pan (every frame the same motion) is normal: no alarm at all.

    Fails while the critical-point-shift criterion enters the score for a
    whole-frame translation, whose critical point is ill-defined (``A ~ 0``,
    ``-A^-1 b`` far outside the frame and jumping), see the report.
    """
    v = np.tile([0.8, 0.3], (149, 1))
    _, res, s, a = run(translated(tex, v))
    comps = {k: max(r.components[k] for r in res) for k in res[-1].components}
    assert not a.any(), (int(a.sum()), np.flatnonzero(a)[:5], comps)
    assert s.max() < 1.0


def test_magnitude_only_change_counts(tex):
    """Same direction, 3x faster from ONSET on: the magnitude criterion alone flags it (preset reference)."""
    v = np.tile([0.8, 0.3], (N - 1, 1))
    v[ONSET - 1:] *= 3.0
    det, res, s, a = run(translated(tex, v), config="reference")  # the whole view: no ego-motion compensation
    mag = np.array([r.components["magnitude"] for r in res])
    assert mag[:ONSET].max() < 0.5  # the steady slow part is normal for this criterion
    # smoothing over smooth_s (10 frames at 30 fps) delays the decision by at most that
    first = ONSET + int(np.flatnonzero(mag[ONSET:] >= 1.0)[0])
    assert first <= ONSET + det.config.frames(det.config.smooth_s, FPS) + 2
    confirm = det.config.frames(det.config.confirm_s, FPS)
    assert a[first + confirm:].all() and s[first:].min() >= 1.0
    # the direction did not change: every window's type and the divergence criterion stay put
    assert max(r.components["divergence"] for r in res[ONSET:]) < 1.0
    # once the smoothing window holds only fast frames the criterion measures the ratio:
    # log2(3) / log2(magnitude_ratio)
    want = np.log2(3.0) / np.log2(det.config.magnitude_ratio)
    assert abs(np.median(mag[ONSET + 20:]) - want) < 0.25 * want


@pytest.mark.parametrize("rate", [1.015, 1 / 1.015])
def test_global_critical_point_is_the_focus_of_expansion(tex, rate):
    """Whole-frame fit of a zoom: the critical point is the known FOE (input px), tr A = 2 (s - 1)."""
    foe = (190.0, 100.0)
    frames = zoomed(tex, rate ** np.arange(40), foe=foe)
    _, res, _, _ = run(frames)
    cps = np.array([r.global_critical_point for r in res[1:]])
    assert np.isfinite(cps).all()
    med = np.median(cps, 0)
    assert np.hypot(*(med - foe)) < 3.0, med
    assert {r.global_type for r in res[1:]} <= {"star_node", "node", "improper_node"}
    tr = np.median([np.trace(r.features.global_A) for r in res[1:]])
    # expansion: a source (tr A > 0); contraction: a sink (tr A < 0)
    assert np.sign(tr) == np.sign(rate - 1.0)
    assert abs(tr - 2 * (rate - 1.0)) < 0.25 * abs(2 * (rate - 1.0))


@pytest.mark.parametrize("method", ["linear", "irls"])
def test_whole_frame_fit_measures_the_zoom_whatever_the_window_method(tex, method):
    """The window fit method leaves the whole-frame fit (``frame_method = lsq``) measuring the zoom in px:
    tr A = 2 (s - 1) with its sign, and the same fits and critical points as with ``lsq``. With ``frame_method = ""`` (the thesis preset's choice) an
    orientation-only fit's A has no scale, so the same check fails: it is what the default avoids."""
    rate, foe = 1.015, (190.0, 100.0)
    frames = zoomed(tex, rate ** np.arange(12), foe=foe)
    cfg = get_preset("default").replace(method=method)
    _, res, _, _ = run(frames, cfg)
    tr = np.median([np.trace(r.features.global_A) for r in res[1:]])
    assert abs(tr - 2 * (rate - 1.0)) < 0.25 * abs(2 * (rate - 1.0)), tr
    _, ref, _, _ = run(frames)  # lsq everywhere: the same whole-frame fits, row for row
    np.testing.assert_allclose([r.features.global_A for r in res[1:]], [r.features.global_A for r in ref[1:]])
    np.testing.assert_allclose([r.global_critical_point for r in res[1:]], [r.global_critical_point for r in ref[1:]])
    if method == "linear":
        _, res, _, _ = run(frames, cfg.replace(frame_method=""))
        tr = np.median([np.trace(r.features.global_A) for r in res[1:]])
        assert abs(tr - 2 * (rate - 1.0)) > 0.25 * abs(2 * (rate - 1.0)), tr


def test_frame_method_is_validated():
    with pytest.raises(FlowPortraitError, match="unknown fit method 'nope'"):
        Detector(get_preset("default").replace(frame_method="nope"))
    assert get_preset("thesis").frame_method == ""


def test_zero_frame_and_held_predictions(tex):
    """Frame 0 scores 0; with predict_every K the fits run at frames 1, K+1, ... and are held between."""
    K = 5
    v = np.tile([1.0, 0.0], (39, 1))
    v[20:] = (4.0, 0.0)
    cfg = get_preset("default", predict_every=K, warmup_s=0.2)
    _, res, s, _ = run(translated(tex, v), config=cfg)
    assert res[0].score == 0.0 and res[0].features is None and not res[0].predicted
    for r in res[1:]:
        i = r.frame
        assert r.predicted == ((i - 1) % K == 0), i
        if not r.predicted:
            j = 1 + K * ((i - 1) // K)
            assert r.score == res[j].score and r.anomaly == res[j].anomaly
            assert r.components == res[j].components
    assert np.ptp(s[1:]) > 0  # not trivially constant


def test_time_s_and_frame_index(tex):
    frames = translated(tex, np.tile([1.0, 0.0], (9, 1)))
    det = Detector("default", flow="dis", fps=25)
    res = [det.update(f) for f in frames]
    assert [r.frame for r in res] == list(range(10))
    np.testing.assert_allclose([r.time_s for r in res], np.arange(10) / 25)
    det2 = Detector("default", flow="dis")
    assert np.isnan(det2.update(frames[0]).time_s)


def test_update_flow_equals_update(tex):
    """Feeding the flows that the backend computes, with the frames they came from (for the flow's
    photometric check), gives the same results as feeding the frames."""
    v = np.tile([1.0, 0.5], (79, 1))
    v[60:] *= 4
    frames = translated(tex, v, size=(160, 120))
    cfg = get_preset("default", warmup_s=1.0, ego_motion=False)  # the pan speeding up scores
    _, res, s, _ = run(frames, config=cfg, flow="farneback")
    det = Detector(cfg, fps=FPS)
    flows = [
        cv2.calcOpticalFlowFarneback(a, b, None, 0.5, 3, 15, 3, 5, 1.2, 0) for a, b in zip(frames[:-1], frames[1:])
    ]
    res2 = [det.zero_frame()] + [det.update_flow(f, frames=(a, b))
                                 for f, a, b in zip(flows, frames[:-1], frames[1:])]
    assert len(res2) == len(res) == len(flows) + 1
    np.testing.assert_allclose([r.score for r in res2], s, rtol=1e-6, atol=1e-9)
    assert s.max() > 1.0


def test_update_rejects_bad_frames(tex):
    det = Detector("default", flow="dis")
    det.update(tex[:240, :320].copy())
    with pytest.raises(InputError, match="320x240"):
        det.update(tex[:120, :160].copy())
    with pytest.raises(InputError, match="uint8"):
        Detector("default").update(tex.astype(np.float32))
    with pytest.raises(InputError, match="uint8"):
        Detector("default").update(np.dstack([tex] * 3))
    with pytest.raises(InputError, match="block"):
        Detector("default").update(np.zeros((4, 4), np.uint8))
    with pytest.raises(InputError):
        Detector("default").update_flow(np.zeros((8, 8), np.float32))


# --------------------------------------------------------------------------- #
# Labelled videos: the synthetic escape scene and the UMN clips
# --------------------------------------------------------------------------- #


def test_escape_scene_auc_default_preset():
    from flowportrait.synthetic.scenes import make_scene

    sc = make_scene("escape", n_frames=180, seed=0)
    onset = sc.info["onset"]
    assert 0 < onset < sc.n_frames and sc.labels[onset] == 1 and sc.labels[onset - 1] == 0
    _, res, s, a = run(sc.frames, config="default", flow=None, fps=sc.fps)  # default flow: farneback
    assert len(res) == sc.n_frames
    auc = roc_auc_score(sc.labels, s)
    assert auc > 0.9, auc
    assert a[:onset].sum() <= 0.02 * onset, np.flatnonzero(a[:onset])
    assert a[onset:].mean() > 0.8  # the emptied scene at the end stays anomalous


def _chain(*sources):
    for src in sources:
        with src:
            yield from src


def test_umn_escape_scores_above_normal(umn_root):
    """UMN seq 1: the last 250 normal frames then the escape clip, one stream, caption masked."""
    from flowportrait.io.video import open_source

    train = open_source(umn_root / "scene1" / "train1.avi")
    test = open_source(umn_root / "scene1" / "test1.avi")
    n_train, n_test = len(train), len(test)
    skip = max(0, n_train - 250)
    frames = itertools.chain(itertools.islice(_chain(train), skip, None), _chain(test))
    det = Detector("default", flow="dis", flow_params={"preset": "fast"}, masks=[(0, 0, 173, 33)], fps=30)
    res = [det.update(f) for f in frames]
    n_norm = n_train - skip
    assert len(res) == n_norm + n_test
    s = np.array([r.score for r in res])
    a = np.array([r.anomaly for r in res])
    y = np.r_[np.zeros(n_norm), np.ones(n_test)]
    auc = roc_auc_score(y, s)
    assert auc > 0.9, auc
    assert a[:n_norm].mean() <= 0.05
    assert a[n_norm:].mean() > 0.6


# --------------------------------------------------------------------------- #
# Bounded memory
# --------------------------------------------------------------------------- #


def _container_sizes(obj, prefix="", depth=0, seen=None):
    """Sizes of every container (list, deque, dict, set, ndarray) reachable from ``obj``'s attributes."""
    seen = set() if seen is None else seen
    out = {}
    if id(obj) in seen or depth > 3:
        return out
    seen.add(id(obj))
    attrs = getattr(obj, "__dict__", None)
    if attrs is None:
        return out
    for k, v in attrs.items():
        name = f"{prefix}{k}"
        if isinstance(v, np.ndarray):
            out[name] = v.size
        elif isinstance(v, (list, tuple, deque, dict, set)):
            out[name] = len(v)
            if isinstance(v, deque):
                assert v.maxlen is not None and len(v) <= v.maxlen, name
        elif hasattr(v, "__dict__") and type(v).__module__.startswith("flowportrait"):
            out.update(_container_sizes(v, name + ".", depth + 1, seen))
    return out


@pytest.mark.parametrize("preset", ["default", "thesis"])
def test_memory_is_bounded_over_a_long_stream(tex, preset):
    """1500 frames per preset (3000 in all) of 64x48 px: no internal buffer grows after the first 500."""
    cfg = get_preset(preset, window=3, stride=3)
    det = Detector(cfg, flow="dis", flow_params={"preset": "ultrafast"}, fps=FPS)
    small = cv2.resize(tex, (128, 128), interpolation=cv2.INTER_AREA)

    def frames(n):
        x = 0.0
        for t in range(n):
            x += 0.5 if (t // 200) % 3 else 2.5  # alternate normal and fast phases
            M = np.float32([[1, 0, -(x % 60)], [0, 1, -30]])
            yield cv2.warpAffine(small, M, (64, 48), borderMode=cv2.BORDER_REFLECT101)

    sizes = {}
    for r in det.run(frames(1500)):
        if r.frame in (500, 1499):
            sizes[r.frame] = _container_sizes(det)
    assert sizes[500], "found no buffers to check"
    assert sizes[1499] == sizes[500]
    assert len(det._buffer) <= cfg.average
    sc = det._scorer
    for name, rb in vars(sc).items():
        if hasattr(rb, "capacity"):
            assert len(rb) <= rb.capacity, name
