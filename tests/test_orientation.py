"""Tests for the dominant orientation field (METHOD 2; thesis eq. 4.1-4.2).

Truth comes from outside the code: blocks computed by hand, and a slow
reference that follows METHOD 2 literally (per-pixel angles with ``atan2``,
Python loops over blocks), which the vectorised code does not use.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flowportrait.errors import FlowPortraitError, InputError
from flowportrait.field import OrientationField, dominant_orientation


def _block(vectors, B):
    """A (B, B, 2) flow whose pixels, row-major, are ``vectors``."""
    return np.asarray(vectors, dtype=np.float64).reshape(B, B, 2)


def _reference(flow, B, T):
    """METHOD 2 written out literally, one block at a time."""
    H, W = flow.shape[:2]
    h, w = H // B, W // B
    out = {k: np.zeros((h, w)) for k in ("theta", "direction", "rho", "coh", "weight")}
    for i in range(h):
        for j in range(w):
            blk = flow[i * B:(i + 1) * B, j * B:(j + 1) * B].reshape(-1, 2)
            blk = blk[np.isfinite(blk).all(1)]
            if len(blk) == 0:
                continue
            G = np.hypot(blk[:, 0], blk[:, 1])
            th = np.arctan2(blk[:, 1], blk[:, 0])
            t_hat = 0.5 * math.atan2(np.sum(G**2 * np.sin(2 * th)), np.sum(G**2 * np.cos(2 * th)))
            proj = G * np.cos(th - t_hat)
            rho = np.abs(proj).sum() / len(blk)
            direction = t_hat + (np.pi if proj.sum() < 0 else 0.0)
            out["theta"][i, j] = t_hat % np.pi
            out["direction"][i, j] = math.atan2(math.sin(direction), math.cos(direction))
            out["rho"][i, j] = rho
            out["coh"][i, j] = np.abs(proj).sum() / G.sum() if G.sum() > 0 else 0.0
            out["weight"][i, j] = float(rho > T)
    return out


def _angle_diff_mod(a, b, period):
    d = np.mod(a - b, period)
    return np.minimum(d, period - d)


# --------------------------------------------------------------------------- hand-computed blocks


def test_hand_computed_2x2_block():
    # (1,0), (1,0), (0,1), (-1,0): sum G^2 cos 2t = 1 + 1 - 1 + 1 = 2, sum G^2 sin 2t = 0
    # -> theta_hat = 0; |G cos(t - 0)| = 1, 1, 0, 1 -> rho = 3/4; sum G = 4 -> coherence 3/4;
    # signed sum G cos = 1 + 1 + 0 - 1 = 1 > 0 -> direction 0.
    f = dominant_orientation(_block([(1, 0), (1, 0), (0, 1), (-1, 0)], 2), block=2)
    assert f.shape == (1, 1)
    assert f.theta[0, 0] == pytest.approx(0.0, abs=1e-12)
    assert f.magnitude[0, 0] == pytest.approx(0.75)
    assert f.coherence[0, 0] == pytest.approx(0.75)
    assert f.direction[0, 0] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(f.vectors[0, 0], [0.75, 0.0], atol=1e-12)
    assert f.weights[0, 0] == 1.0 and f.valid[0, 0]


def test_hand_computed_unequal_magnitudes():
    # (2,0) twice and (0,1) twice: sum G^2 cos 2t = 4 + 4 - 1 - 1 = 6, sin part 0 -> theta 0;
    # |proj| = 2, 2, 0, 0 -> rho = 1; sum G = 6 -> coherence 2/3.
    f = dominant_orientation(_block([(2, 0), (0, 1), (0, 1), (2, 0)], 2), block=2)
    assert f.theta[0, 0] == pytest.approx(0.0, abs=1e-12)
    assert f.magnitude[0, 0] == pytest.approx(1.0)
    assert f.coherence[0, 0] == pytest.approx(2.0 / 3.0)
    assert f.direction[0, 0] == pytest.approx(0.0, abs=1e-12)


def test_hand_computed_oblique_block():
    # (1,1) twice (t = pi/4, G^2 = 2) and (2,0) twice (t = 0, G^2 = 4):
    # sum G^2 cos 2t = 2*(0) + 2*(4) = 8, sum G^2 sin 2t = 2*(2) + 0 = 4 -> theta = atan(1/2) / 2.
    th = 0.5 * math.atan2(4.0, 8.0)
    rho = (2 * math.sqrt(2) * math.cos(math.pi / 4 - th) + 2 * 2 * math.cos(th)) / 4
    coh = rho * 4 / (2 * math.sqrt(2) + 4)
    f = dominant_orientation(_block([(1, 1), (2, 0), (2, 0), (1, 1)], 2), block=2)
    assert f.theta[0, 0] == pytest.approx(th, abs=1e-12)
    assert f.magnitude[0, 0] == pytest.approx(rho, rel=1e-12)
    assert f.coherence[0, 0] == pytest.approx(coh, rel=1e-12)
    assert f.direction[0, 0] == pytest.approx(th, abs=1e-12)


def test_doubled_angle_opposite_vectors():
    # +v and -v, two each: the orientation is v's (mod pi), the projected magnitude |v|,
    # coherence 1 -- a plain vector mean would be 0 with no orientation at all.
    v = np.array([3.0, 4.0])
    f = dominant_orientation(_block([v, -v, -v, v], 2), block=2)
    assert f.theta[0, 0] == pytest.approx(math.atan2(4, 3), abs=1e-12)
    assert f.magnitude[0, 0] == pytest.approx(5.0)
    assert f.coherence[0, 0] == pytest.approx(1.0)
    # Signed sum is 0: the direction is one of the two senses of the orientation.
    assert _angle_diff_mod(f.direction[0, 0], math.atan2(4, 3), np.pi) < 1e-12
    np.testing.assert_allclose(np.abs(f.vectors[0, 0]), np.abs(v), atol=1e-12)


def test_doubled_angle_majority_decides_direction():
    # Three -v, one +v: orientation of v, rho = |v| (projected, not the mean vector |v|/2),
    # direction restored to -v's.
    v = np.array([3.0, 4.0])
    f = dominant_orientation(_block([-v, -v, v, -v], 2), block=2)
    assert f.theta[0, 0] == pytest.approx(math.atan2(4, 3), abs=1e-12)
    assert f.magnitude[0, 0] == pytest.approx(5.0)
    assert f.direction[0, 0] == pytest.approx(math.atan2(-4, -3), abs=1e-12)
    np.testing.assert_allclose(f.vectors[0, 0], -v, atol=1e-12)


@pytest.mark.parametrize(
    "vec, theta, direction",
    [
        ((-2.0, 0.0), 0.0, np.pi),
        ((0.0, -1.0), np.pi / 2, -np.pi / 2),
        ((0.0, 1.0), np.pi / 2, np.pi / 2),
        ((1.0, -1.0), 3 * np.pi / 4, -np.pi / 4),
        ((-1.0, 1.0), 3 * np.pi / 4, 3 * np.pi / 4),
    ],
)
def test_direction_restored(vec, theta, direction):
    flow = np.broadcast_to(np.array(vec, np.float32), (16, 24, 2)).copy()
    f = dominant_orientation(flow, block=8)
    assert f.shape == (2, 3)
    np.testing.assert_allclose(f.theta, theta, atol=1e-7)
    assert 0.0 <= f.theta.min() and f.theta.max() < np.pi
    assert _angle_diff_mod(f.direction, direction, 2 * np.pi).max() < 1e-7
    np.testing.assert_allclose(f.vectors, np.broadcast_to(vec, (2, 3, 2)), atol=1e-6)
    # float32 flow is reduced in float32: agreement to its precision
    np.testing.assert_allclose(f.magnitude, np.hypot(*vec), rtol=1e-6)
    np.testing.assert_allclose(f.coherence, 1.0, rtol=1e-6)


def test_block_1_is_the_field_itself():
    rng = np.random.default_rng(3)
    flow = rng.normal(size=(7, 9, 2))
    f = dominant_orientation(flow, block=1)
    np.testing.assert_allclose(f.vectors, flow, atol=1e-12)
    np.testing.assert_allclose(f.magnitude, np.hypot(flow[..., 0], flow[..., 1]), rtol=1e-12)
    np.testing.assert_allclose(f.coherence, 1.0, rtol=1e-12)


def test_matches_literal_reference_with_nans():
    rng = np.random.default_rng(0)
    flow = rng.normal(size=(23, 17, 2)) + np.array([0.5, -0.3])
    flow[rng.random((23, 17)) < 0.15] = np.nan
    flow[0:3, 0:3] = np.nan  # one fully masked block
    flow[5, 5, 0] = np.inf  # one component only
    ref = _reference(flow, 3, 0.4)
    f = dominant_orientation(flow, block=3, noise_threshold=0.4)
    assert f.shape == (7, 5)
    assert _angle_diff_mod(f.theta, ref["theta"], np.pi).max() < 1e-9
    assert _angle_diff_mod(f.direction, ref["direction"], 2 * np.pi).max() < 1e-9
    np.testing.assert_allclose(f.magnitude, ref["rho"], atol=1e-12)
    np.testing.assert_allclose(f.coherence, ref["coh"], atol=1e-12)
    np.testing.assert_array_equal(f.weights, ref["weight"])
    for arr in (f.theta, f.direction, f.magnitude, f.coherence, f.weights, f.vectors):
        assert np.isfinite(arr).all()


@pytest.mark.parametrize("where", ["outside", "inside", "none"])
def test_float32_masked_flow_matches_literal_reference(where):
    """OpenCV's float32 flow with an ROI mask and invalid vectors: the mask and every
    non-finite vector (NaN, inf, or too large to square) count as missing pixels."""
    rng = np.random.default_rng(1)
    flow = (rng.normal(size=(48, 40, 2)) + np.array([0.8, -0.4])).astype(np.float32)
    mask = np.zeros((48, 40), bool)
    mask[:10, :17] = True  # a caption: two whole blocks and parts of others
    bad = np.zeros((48, 40), bool)
    if where == "outside":
        bad[rng.random((48, 40)) < 0.05] = True
        bad[:10] &= False
        flow[30, 30] = (3e38, 3e38)  # finite, but its square is not
    elif where == "inside":
        bad[:10, :17] = rng.random((10, 17)) < 0.5
    flow[bad] = np.nan
    flow[20, 5, 1] = np.inf if where == "outside" else flow[20, 5, 1]
    literal = flow.astype(np.float64)
    literal[mask] = np.nan
    literal[30, 30] = np.nan if where == "outside" else literal[30, 30]
    ref = _reference(literal, 8, 0.3)
    for _ in range(2):  # the second call reuses the mask's per-block share
        with np.errstate(over="ignore"):  # 3e38 + 3e38
            f = dominant_orientation(flow, block=8, noise_threshold=0.3, mask=mask)
        assert _angle_diff_mod(f.theta, ref["theta"], np.pi).max() < 1e-5
        np.testing.assert_allclose(f.magnitude, ref["rho"], atol=1e-5)
        np.testing.assert_allclose(f.coherence, ref["coh"], atol=1e-5)
        np.testing.assert_array_equal(f.weights, ref["weight"])
        assert f.valid[0, 0] is np.False_ and f.valid[0, 1] is np.False_ and f.valid[0, 2]


def test_float32_paths_agree_bit_for_bit_and_match_the_reference(monkeypatch):
    """The cos/sin upsampled as one stack or plane by plane give the same field, and the reused
    work planes of one frame size carry nothing into the next frame (sizes and masks alternating)."""
    from flowportrait.field import orientation

    rng = np.random.default_rng(5)
    cases = []
    for shape, B in (((48, 40), 8), ((35, 29), 5), ((48, 40), 8), ((16, 24), 4)):
        flow = (rng.normal(size=shape + (2,)) + np.array([0.3, 0.6])).astype(np.float32)
        flow[rng.random(shape) < 0.03] = np.nan
        mask = rng.random(shape) < 0.2 if B != 4 else None
        cases.append((flow, B, mask))
    stacked = [dominant_orientation(f, block=B, noise_threshold=0.2, mask=m) for f, B, m in cases]
    monkeypatch.setattr(orientation, "_stacked_nearest", lambda h, w, block: False)
    planes = [dominant_orientation(f, block=B, noise_threshold=0.2, mask=m) for f, B, m in cases]
    for (flow, B, mask), a, b in zip(cases, stacked, planes):
        for name in ("theta", "direction", "magnitude", "coherence", "weights", "valid"):
            assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), name
        literal = flow.astype(np.float64)
        if mask is not None:
            literal[mask] = np.nan
        ref = _reference(literal, B, 0.2)
        assert _angle_diff_mod(a.theta, ref["theta"], np.pi).max() < 1e-5
        np.testing.assert_allclose(a.magnitude, ref["rho"], atol=1e-5)
        np.testing.assert_allclose(a.coherence, ref["coh"], atol=1e-5)


def test_a_fixed_mask_of_rectangles_masks_as_the_same_mask_writeable():
    """A read-only mask (a stream's: its rectangles are cached) gives the field of the same mask as a
    plain array, and of the NaN-masked flow; also when it is not a few rectangles."""
    rng = np.random.default_rng(6)
    flow = (rng.normal(size=(67, 83, 2)) + np.array([0.4, -0.2])).astype(np.float32)
    rects = np.zeros((67, 83), bool)
    rects[:13, :37] = True
    rects[5:30, 20:50] = True   # overlapping the first
    rects[60:, 70:] = True      # partly in the dropped remainder
    speckle = rng.random((67, 83)) < 0.1
    for m in (rects, speckle):
        fixed = m.copy()
        fixed.flags.writeable = False
        for _ in range(2):  # the second call reuses the cached rectangles
            a = dominant_orientation(flow, block=8, noise_threshold=0.1, mask=fixed)
            b = dominant_orientation(flow, block=8, noise_threshold=0.1, mask=m.copy())
            for name in ("theta", "direction", "magnitude", "coherence", "weights", "valid"):
                assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), name
        literal = flow.astype(np.float64)
        literal[m] = np.nan
        ref = _reference(literal, 8, 0.1)
        np.testing.assert_allclose(a.magnitude, ref["rho"], atol=1e-5)
        np.testing.assert_array_equal(a.weights, ref["weight"])


def test_mask_changed_in_place_is_seen():
    flow = np.ones((16, 16, 2), np.float32)
    mask = np.zeros((16, 16), bool)
    mask[:, :4] = True
    assert dominant_orientation(flow, block=8, mask=mask).valid.all()  # half of each left block left
    mask[:8, :8] = True  # the same array, now covering a whole block
    assert dominant_orientation(flow, block=8, mask=mask).valid.tolist() == [[False, True], [True, True]]
    np.testing.assert_array_equal(dominant_orientation(flow, block=8, mask=mask.copy()).valid,
                                  dominant_orientation(flow, block=8, mask=mask).valid)


# --------------------------------------------------------------------------- remainder, NaN, threshold


def test_remainder_rows_and_columns_dropped():
    flow = np.zeros((13, 10, 2))
    flow[:12, :8] = (1.0, 0.0)
    flow[12:, :] = (1e6, -1e6)  # the last H % B = 1 row
    flow[:, 8:] = (-1e6, 1e6)  # the last W % B = 2 columns
    f = dominant_orientation(flow, block=4)
    assert f.shape == (3, 2)
    assert f.input_shape == (13, 10)
    np.testing.assert_allclose(f.vectors, np.broadcast_to([1.0, 0.0], (3, 2, 2)), atol=1e-12)
    # positions stop at the last full block
    assert f.positions()[-1, -1].tolist() == [1.5 + 4, 1.5 + 8]


def test_nan_cells_ignored():
    blk = np.full((4, 4, 2), np.nan)
    blk[0, 0] = (2.0, 0.0)
    blk[3, 2] = (2.0, 0.0)
    f = dominant_orientation(blk, block=4)
    # mean over the valid pixels only
    assert f.magnitude[0, 0] == pytest.approx(2.0)
    assert f.coherence[0, 0] == pytest.approx(1.0)
    assert f.valid[0, 0] and f.weights[0, 0] == 1.0


def test_fully_masked_block_has_no_motion():
    flow = np.ones((4, 8, 2))
    flow[:, :4] = np.nan
    f = dominant_orientation(flow, block=4)
    assert f.valid.tolist() == [[False, True]]
    assert f.weights.tolist() == [[0.0, 1.0]]
    assert f.magnitude[0, 0] == 0.0 and f.coherence[0, 0] == 0.0
    assert np.isfinite(f.vectors).all()


def test_noise_threshold_to_weights():
    flow = np.zeros((2, 8, 2))
    flow[:, 0:2] = (0.5, 0.0)  # rho = 0.5
    flow[:, 2:4] = (0.0, 0.25)  # rho = 0.25
    flow[:, 4:6] = (0.0, 0.0)  # no motion at all
    flow[:, 6:8] = (-3.0, 4.0)  # rho = 5
    f = dominant_orientation(flow, block=2, noise_threshold=0.25)
    # weight 1 strictly above the threshold, 0 at or below it
    assert f.weights.tolist() == [[1.0, 0.0, 0.0, 1.0]]
    assert f.noise_threshold == 0.25
    f0 = dominant_orientation(flow, block=2)  # default 0: only motionless blocks are dropped
    assert f0.weights.tolist() == [[1.0, 1.0, 0.0, 1.0]]
    f5 = dominant_orientation(flow, block=2, noise_threshold=0.5)
    assert f5.weights.tolist() == [[0.0, 0.0, 0.0, 1.0]]


@pytest.mark.parametrize("B", [1, 2, 3, 8])
def test_positions_are_block_centres_in_input_px(B):
    f = dominant_orientation(np.ones((5 * B + B - 1, 7 * B, 2), np.float32), block=B)
    pos = f.positions()
    assert pos.shape == (5, 7, 2)
    for k in range(5):
        for j in range(7):
            assert pos[k, j, 0] == pytest.approx((B - 1) / 2 + j * B)  # x = column
            assert pos[k, j, 1] == pytest.approx((B - 1) / 2 + k * B)  # y = row
    # a block centre is the mean of its pixel coordinates
    ys, xs = np.mgrid[0:B, 0:B]
    assert pos[0, 0].tolist() == pytest.approx([xs.mean(), ys.mean()])


def test_thesis_shape_240x320():
    f = dominant_orientation(np.ones((240, 320, 2), np.float32), block=8)
    assert f.shape == (30, 40)
    assert isinstance(f, OrientationField)
    for arr in (f.theta, f.direction, f.magnitude, f.coherence, f.weights, f.valid):
        assert arr.shape == (30, 40)
    assert f.vectors.shape == (30, 40, 2)


# --------------------------------------------------------------------------- properties


@settings(max_examples=40, deadline=None)
@given(
    angle=st.floats(-math.pi, math.pi),
    mag=st.floats(0.01, 100.0),
    B=st.sampled_from([1, 2, 3, 5]),
)
def test_uniform_field_property(angle, mag, B):
    vec = mag * np.array([math.cos(angle), math.sin(angle)])
    flow = np.broadcast_to(vec, (2 * B, 3 * B, 2))
    f = dominant_orientation(flow, block=B)
    np.testing.assert_allclose(f.vectors, np.broadcast_to(vec, (2, 3, 2)), atol=1e-9 * mag)
    assert _angle_diff_mod(f.theta, angle, np.pi).max() < 1e-9
    np.testing.assert_allclose(f.magnitude, mag, rtol=1e-9)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), phi=st.floats(-math.pi, math.pi), B=st.sampled_from([2, 3, 4]))
def test_rotating_every_vector_rotates_the_orientation(seed, phi, B):
    rng = np.random.default_rng(seed)
    flow = rng.normal(size=(2 * B, 2 * B, 2)) + rng.normal(size=2)
    R = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
    f = dominant_orientation(flow, block=B)
    g = dominant_orientation(flow @ R.T, block=B)
    blocks = flow.reshape(2, B, 2, B, 2).transpose(0, 2, 1, 3, 4).reshape(2, 2, -1, 2)
    z = (blocks[..., 0] + 1j * blocks[..., 1]) ** 2  # G^2 exp(2 i theta)
    ok = np.abs(z.sum(-1)) > 0.05 * np.abs(z).sum(-1)  # orientation well defined
    assert _angle_diff_mod(g.theta, f.theta + phi, np.pi)[ok].max() < 1e-6
    np.testing.assert_allclose(g.magnitude, f.magnitude, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(g.coherence, f.coherence, rtol=1e-9, atol=1e-12)
    u = np.stack([np.cos(f.theta), np.sin(f.theta)], -1)
    signed = (blocks.sum(2) * u).sum(-1)  # sum G cos(theta - theta_hat)
    sure = ok & (np.abs(signed) > 0.05 * B * B * f.magnitude)  # direction well defined
    np.testing.assert_allclose(g.vectors[sure], (f.vectors @ R.T)[sure], atol=1e-6)


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    "flow",
    [
        np.zeros((8, 8)),
        np.zeros((8, 8, 3)),
        np.zeros((8, 8, 2, 1)),
        np.zeros((0, 8, 2)),
        np.zeros((8, 8, 2), dtype=np.int32),
        np.zeros((8, 8, 2), dtype=np.uint8),
        np.zeros((8, 8, 2), dtype=bool),
    ],
    ids=["2d", "3ch", "4d", "empty", "int32", "uint8", "bool"],
)
def test_bad_flow_raises(flow):
    with pytest.raises(InputError):
        dominant_orientation(flow, block=2)


@pytest.mark.parametrize("block", [0, -1, 9, 100, 2.5, "2", None, True])
def test_bad_block_raises(block):
    with pytest.raises(FlowPortraitError) as exc:
        dominant_orientation(np.zeros((8, 12, 2)), block=block)
    msg = str(exc.value)
    assert "block" in msg and "\n" not in msg


def test_block_equal_to_the_smaller_side_is_allowed():
    f = dominant_orientation(np.ones((8, 12, 2)), block=8)
    assert f.shape == (1, 1)


@pytest.mark.parametrize("T", [-1.0, float("nan"), "x"])
def test_bad_noise_threshold_raises(T):
    with pytest.raises(FlowPortraitError):
        dominant_orientation(np.zeros((8, 8, 2)), block=2, noise_threshold=T)


def test_result_is_frozen():
    f = dominant_orientation(np.ones((4, 4, 2)), block=2)
    with pytest.raises(Exception):
        f.block = 3  # type: ignore[misc]
