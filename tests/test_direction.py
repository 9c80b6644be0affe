"""Direction and portrait-type criteria of the scene scorer (detect/_direction.py).

Truth comes from construction: textured patches cut from a real photograph
(scikit-image's ``camera``) moved by known whole-pixel steps over another real
photograph (``brick``), seen through Farneback flow by the full detector; and
hand-computed frequencies and Wilson score bounds.
"""

from __future__ import annotations

import numpy as np
import pytest

from flowportrait.detect import Detector, get_preset
from statistics import NormalDist

from sklearn.metrics import roc_auc_score

from flowportrait.detect._direction import (
    N_SECTORS,
    PRIOR,
    DirectionReference,
    TurnTracker,
    line_significance,
    line_surprise,
    spot_motion,
    turn_evidence,
    type_surprise,
    wilson_upper,
)

FPS = 30.0
W, H = 256, 128
LANE_Y = 48  # top row of the lane's patches
SPEED = 2  # px / frame, whole pixels: the patches move exactly


def _images():
    from skimage import data

    bg = data.brick().astype(np.float32)[:H, :W]
    src = data.camera().astype(np.float32)
    return bg, src


def _frames(n_frames, movers):
    """Frames of patches (y, x0, v, t0, t1: visible in [t0, t1)) pasted over the background."""
    bg, src = _images()
    out = np.empty((n_frames, H, W), np.uint8)
    for t in range(n_frames):
        f = bg.copy()
        for k, (y, x0, v, t0, t1) in enumerate(movers):
            if not t0 <= t < t1:
                continue
            x = int(x0 + v * (t - t0))
            if -24 < x < W:
                patch = src[40 + 30 * k % 400:40 + 30 * k % 400 + 16, 100 + 7 * k % 300:100 + 7 * k % 300 + 24]
                a, b = max(x, 0), min(x + 24, W)
                f[y:y + 16, a:b] = patch[:, a - x:b - x]
        out[t] = np.clip(f, 0, 255)
    return out


def _lane(n_frames, two_way):
    """A lane of patches every 60 px moving right; with ``two_way`` every other one moves left, 22 px lower."""
    movers = []
    for k, t0 in enumerate(range(-150, n_frames, 30)):
        if two_way and k % 2:
            movers.append((LANE_Y + 22, W, -SPEED, t0, n_frames))
        else:
            movers.append((LANE_Y, -24, SPEED, t0, n_frames))
    return movers


def _run(frames, **over):
    det = Detector(get_preset("default", criteria="direction", **over), fps=FPS)
    res = list(det.run(frames))
    return np.array([r.anomaly for r in res]), np.array([r.components["direction"] for r in res])


@pytest.fixture(scope="module")
def lanes():
    """A patch walking left from the first frame: in a one-way lane going right, and on the left-going line of
    a two-way walkway (the other line 22 px above it)."""
    n = 160
    counter = (LANE_Y + 22, 200, -SPEED, 0, n)  # in view from the first frame, leaving at about frame 100
    one_way = [(y + 22, x0, v, t0, t1) for y, x0, v, t0, t1 in _lane(n, False)]  # the lane on the patch's line
    labels = np.array([-24 < 200 - SPEED * t for t in range(n)], int)  # in view
    return labels, _run(_frames(n, one_way + [counter])), _run(_frames(n, _lane(n, True) + [counter]))


def test_a_patch_against_a_lane_ranks_above_the_lane_alone_from_the_first_frame(lanes):
    """In view from the first frame (no reference can hold the lane without it): its line holds the lane."""
    labels, (a, d), _ = lanes
    assert roc_auc_score(labels[10:], d[10:]) > 0.95
    assert np.median(d[10:90]) > 0.5 and d[120:].max() < 0.2  # the lane alone: nothing against it on its line
    assert not a.any()  # a lane of 256 px holds too few walkers for a rare direction at 95 % confidence


def test_the_same_patch_in_two_way_traffic_is_normal(lanes):
    labels, _, (a, d) = lanes
    assert not a.any()
    assert d[10:].max() < 0.5  # its line holds its own direction


def test_spot_motion_keeps_coherent_spots_only():
    m = np.zeros((6, 6))
    d = np.zeros((6, 6))
    m[1:4, 1:4] = 1.0  # a 3x3 block moving right
    sec, v = spot_motion(m, d, 0.1, 0.8)
    assert sec[2, 2] == 0 and v[2, 2] == pytest.approx(1.0)
    d[1:4, 1:4] = np.where(np.arange(3) % 2, 0.0, np.pi)[None, :]  # columns alternately right and left: limbs
    sec, v = spot_motion(m, d, 0.1, 0.8)
    assert sec[2, 2] == -1 and v[2, 2] == 0.0
    d[1:4, 1:4] = -np.pi / 2  # up on screen (dy < 0): sector 6 of 8
    sec, _ = spot_motion(m, d, 0.1, 0.8)
    assert sec[2, 2] == 6


def test_direction_reference_counts_late_and_in_passages():
    ref = DirectionReference((3, 3), capacity=4, lag=2, spot_size=24.0)
    sec = np.full((3, 3), -1, np.int8)
    sec[1, 1] = 2
    speed = np.zeros((3, 3))
    speed[1, 1] = 12.0  # half a spot per frame
    for _ in range(2):
        ref.push(sec, speed)
    assert ref.counts.sum() == 0  # still waiting out the lag
    ref.push(sec, speed)
    assert ref.counts[1, 1, 2] == pytest.approx(0.5)
    for _ in range(10):
        ref.push(sec, speed)
    assert ref.counts[1, 1, 2] == pytest.approx(4 * 0.5)  # only the last `capacity` counted frames
    # surprise of the opposite sector at the centre, by hand: own evidence 2 passages / 9 (pooled), the scene's
    # frequency of sector 6 is PRIOR / (2 + 8 PRIOR), the prior weighs 2 passages; the frequency's upper bound
    # at 95 % over those 2 2/9 observations (Wilson score) is far above 5 %: a handful is no evidence
    s = np.full((3, 3), -1, np.int8)
    s[1, 1] = 6
    p_scene = PRIOR / (2.0 + N_SECTORS * PRIOR)
    got = ref.surprise(s, 2.0, 0.05, 0.95)
    assert got[1, 1] == pytest.approx(np.log(_wilson(2.0 * p_scene, 2.0 / 9.0 + 2.0)) / np.log(0.05))
    assert 0.0 < got[1, 1] < 0.5
    assert got[0, 0] == 0.0


def _wilson(n, N, conf=0.95):
    """The upper Wilson score bound, written out."""
    z = NormalDist().inv_cdf(conf)
    p = n / N
    return (p + z * z / (2 * N) + z * np.sqrt(p * (1 - p) / N + z * z / (4 * N * N))) / (1 + z * z / N)


def test_wilson_upper_bound():
    z2 = NormalDist().inv_cdf(0.95) ** 2
    assert wilson_upper(0, 5, 0.95) == pytest.approx(z2 / (5 + z2))  # 0 of 5: 0.35
    assert wilson_upper(0, 50, 0.95) == pytest.approx(0.0513, abs=1e-4)  # 0 of 50: about the rare frequency
    assert wilson_upper(3, 10, 0.95) == pytest.approx(_wilson(3, 10))
    assert wilson_upper(0, 0, 0.95) == 1.0


def test_line_significance_is_the_binomial_tail_against_an_eighth():
    from scipy.stats import binom

    for n, N in ((0, 11), (1, 20), (3, 40), (7, 30)):
        p = binom.cdf(n, N, 1 / 8)  # at most n of N places going the spot's way, were its share one sector's
        assert line_significance(n, N, 0.95) == pytest.approx(np.log(p) / np.log(0.05), rel=1e-9)
    assert line_significance(0, 23, 0.95) > 1.0 > line_significance(0, 22, 0.95)  # rejected at 95 % from 23 on
    assert line_significance(0.0, 0.0, 0.95) == 0.0  # no evidence
    a, b = line_significance(np.array([2.0, 2.5, 3.0]), 30.0, 0.95)[:2], line_significance(3.0, 30.0, 0.95)
    assert a[0] > a[1] > b  # continuous and decreasing in the places going its way


def test_line_surprise_counts_the_motion_along_the_line_of_motion():
    """A band of cells moving right, one cell in it moving left: by hand, the left-mover's line (its row, pooled
    over the three rows) holds 13 places fully moving right and the two edge places two-thirds (zero padding),
    outside its own cells (2 steps either way); none moves left."""
    sec = np.zeros((3, 20), np.int8)
    sec[1, 10] = 4
    got = line_surprise(sec, 0.95)
    N = 13 + 2 * 6 / 9
    assert got[1, 10] == pytest.approx(N * np.log(7 / 8) / np.log(0.05))  # P(0 of N | an eighth): (7/8)^N
    assert got[1, 3] < 0.05  # the right-movers: their line holds their own direction
    sec[:] = -1
    sec[1, 10] = 4
    assert line_surprise(sec, 0.95)[1, 10] == 0.0  # alone on its line: no evidence, no surprise
    sec[1, :5] = 0  # ... and five right-movers: 0 of 5 / 3 places bounds the share at 0.62, no lane
    assert line_surprise(sec, 0.95)[1, 10] == 0.0
    wide = np.full((3, 30), -1, np.int8)
    wide[1, 20] = 4
    wide[:, :8] = 0  # 8 columns moving right, far from it: 8 - 1/3 places, 0 of them bounds the share at 0.26
    assert line_surprise(wide, 0.95)[1, 20] == 0.0  # not below a quarter (LINE_SHARE): no lane yet
    wide[:, :9] = 0  # 9 - 1/3 places: 0.24, a lane against it
    assert line_surprise(wide, 0.95)[1, 20] == pytest.approx((9 - 1 / 3) * np.log(7 / 8) / np.log(0.05))
    vertical = np.full((20, 3), 2, np.int8)
    vertical[10, 1] = 6  # up, in a column moving down: the same count on its line (the column)
    assert line_surprise(vertical, 0.95)[10, 1] == pytest.approx(got[1, 10])
    vertical[:] = 0
    vertical[10, 1] = 2  # down, in a column moving right: crossing motion says nothing of its line's way
    assert line_surprise(vertical, 0.95)[10, 1] == 0.0
    field = np.zeros((20, 20), np.int8)  # everything moving right ...
    field[10, 10] = 4  # ... one cell left: its line, the row, holds as many places as the diagonals through it
    against = line_surprise(field, 0.95)[10, 10]
    field[10, 10] = 3  # 45 degrees off the left: the right-movers on its line (the rising diagonal) weigh cos 45
    off = line_surprise(field, 0.95)[10, 10]
    assert 0.0 < off < against


def test_type_surprise_needs_evidence_and_counts_moving_frames_only():
    counts = np.zeros((2, 9))
    counts[:, 0] = 500.0  # many still frames: they say nothing about the portrait of a moving window
    counts[0, 1] = 40.0  # window 0 moved 40 frames, always uniform
    counts[1, 1] = 4.0  # window 1 moved 4 frames only
    typ = np.array([7, 7])  # both take a center now
    got = type_surprise(counts, typ, np.array([True, True]), evidence=20, rare_frequency=0.05)
    p = PRIOR / (40.0 + 8 * PRIOR)
    assert got[0] == pytest.approx(np.log(p) / np.log(0.05)) and got[0] > 1.0
    assert got[1] == 0.0  # not enough evidence
    assert type_surprise(counts, np.array([1, 7]), np.array([True, False]), 20, 0.05)[0] < 1.0


def _blob_stream(headings, speed=1.5, shape=(20, 20), rows=slice(8, 12), cols=slice(8, 12)):
    """Cell maps of an object (a 4x4-cell block at the centre) moving with the given heading (radians) in each frame."""
    for th in headings:
        m = np.zeros(shape)
        m[rows, cols] = speed
        yield m, np.full(shape, th)


def _turn_out(stream, frames=12):
    tr = TurnTracker((20, 20), frames)
    return [tr.update(m, d, 0.5, 0.8) for m, d in stream]


@pytest.mark.parametrize("rate_deg", [0.0, 4.0])
def test_turn_tracker_measures_a_steady_turn(rate_deg):
    """Heading turning 4 degrees a frame for 40 frames: the turn since the first window, 39 x 4 = 156 degrees."""
    out = _turn_out(_blob_stream(np.radians(rate_deg) * np.arange(40)))
    assert np.degrees(out[-1].max()) == pytest.approx(rate_deg * 39, abs=0.5)


def test_turn_tracker_adds_up_a_whole_u_turn_and_drops_when_it_ends():
    """20 frames east, a U-turn of 4 degrees a frame (45 frames, 180 degrees), 20 frames west: the whole turn
    (not the 48 degrees of one 12-frame window) while it turns, nothing from two frames after its end (the last
    quarter of the window turned less than half the window's rate; the last half still turned more)."""
    heading = np.radians(4.0) * np.clip(np.arange(85) - 20, 0, 45)
    out = [o.max() for o in _turn_out(_blob_stream(heading))]
    assert np.degrees(out[65]) == pytest.approx(180.0, abs=1.0)  # frame 65: the last step of the turn
    assert np.degrees(out[40]) == pytest.approx(80.0, abs=1.0)  # on the way: the heading so far
    assert max(out[:22]) == 0.0  # straight, and a turn within the direction error (4 degrees)
    assert np.degrees(out[66]) == pytest.approx(180.0, abs=1.0)  # one frame after: still turning in the flow's terms
    assert max(out[67:]) == 0.0  # two frames after its end
    # the criterion: octaves above the direction error, 1 at turn_angle, the U-turn log(36) / log(12) at 60
    assert turn_evidence(out[65], np.radians(60.0)) == pytest.approx(np.log(180.0 / 5.0) / np.log(12.0), rel=0.01)


def test_turn_evidence_is_a_log_ratio_above_the_direction_error():
    a = np.radians([2.0, 5.0, 20.0, 60.0, 120.0])
    got = turn_evidence(a, np.radians(60.0))
    assert got == pytest.approx([0.0, 0.0, np.log(4.0) / np.log(12.0), 1.0, np.log(24.0) / np.log(12.0)])


def test_turn_tracker_ignores_jitter_and_a_change_of_object():
    rng = np.random.default_rng(0)
    jitter = np.radians(20.0) * rng.standard_normal(60)  # a walker's gait: the heading swings, not steadily
    assert max(o.max() for o in _turn_out(_blob_stream(jitter))) < np.radians(1.0)
    jump = np.where(np.arange(60) < 30, 0.0, np.pi / 2)  # one object going east, then another going north
    assert max(o.max() for o in _turn_out(_blob_stream(jump))) < np.radians(1.0)
    slow = [(m * 0.1, d) for m, d in _blob_stream(np.radians(4.0) * np.arange(40))]  # below the speed floor
    assert max(o.max() for o in _turn_out(slow)) < np.radians(1.0)


def test_turn_tracker_follows_objects_with_room_around_them_inside_the_field():
    """A body that fills every 7x7-cell neighbourhood (a face close to the camera) turning as steadily as a
    U-turn: no turn; an object at the field's border: only neighbourhoods that lie inside the field follow it;
    the same object in the open: the turn."""
    heading = np.radians(4.0) * np.arange(40)
    assert max(o.max() for o in _turn_out(_blob_stream(heading, rows=slice(0, 20), cols=slice(0, 20)))) == 0.0
    edge = _turn_out(_blob_stream(heading, rows=slice(8, 12), cols=slice(0, 2)))[-1]
    assert edge[:, :3].max() == 0.0 and np.degrees(edge[:, 3:].max()) > 150.0
    assert np.degrees(_turn_out(_blob_stream(heading))[-1].max()) > 150.0
