"""Flow backends: registry contract, parameter validation, and flow recovered
from a real texture (skimage's camera photo) warped by a known motion."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from flowportrait.errors import FlowPortraitError, InputError, MissingOptionalDependency
from flowportrait.flow import DEFAULT_PARAMS, PARAMS, compute_flow, get_method, methods

W, H = 320, 240
BORDER = 24  # ignore a border where warped content leaves or enters the frame

# (name, params, median end-point-error tolerance (px) for the translation case)
FRAME_METHODS = [
    ("farneback", {}, 0.1),
    ("dis", {"preset": "ultrafast"}, 0.5),
    ("dis", {"preset": "fast"}, 0.3),
    ("dis", {"preset": "medium"}, 0.15),
]
try:
    get_method("tvl1")
    FRAME_METHODS.append(("tvl1", {}, 0.2))
except MissingOptionalDependency:
    pass
IDS = [f"{n}-{p.get('preset', '')}".rstrip("-") for n, p, _ in FRAME_METHODS]


@pytest.fixture(scope="module")
def base(texture) -> np.ndarray:
    return cv2.resize(texture, (W, H), interpolation=cv2.INTER_AREA)


@pytest.fixture(scope="module")
def textured(base) -> np.ndarray:
    """Flat bool mask of interior pixels with local image texture (about half of them)."""
    grad = cv2.magnitude(cv2.Sobel(base, cv2.CV_32F, 1, 0), cv2.Sobel(base, cv2.CV_32F, 0, 1))
    return (cv2.GaussianBlur(interior(grad), (0, 0), 4) > 40).ravel()


def warp(img: np.ndarray, M: np.ndarray) -> np.ndarray:
    """next = img moved by the affine map p -> M p (so flow(p) = M p - p)."""
    return cv2.warpAffine(img, M.astype(np.float64), (img.shape[1], img.shape[0]),
                          flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)


def true_flow(M: np.ndarray, shape) -> np.ndarray:
    yy, xx = np.mgrid[: shape[0], : shape[1]].astype(np.float64)
    dx = M[0, 0] * xx + M[0, 1] * yy + M[0, 2] - xx
    dy = M[1, 0] * xx + M[1, 1] * yy + M[1, 2] - yy
    return np.stack([dx, dy], axis=-1)


def interior(a: np.ndarray) -> np.ndarray:
    return a[BORDER:-BORDER, BORDER:-BORDER]


def test_registry_lists_builtin_methods():
    assert methods() == ["dis", "farneback", "file", "tvl1"]
    assert set(DEFAULT_PARAMS) >= set(methods())


def test_unknown_method_lists_valid_names():
    with pytest.raises(FlowPortraitError, match="dis, farneback, file, tvl1"):
        get_method("lucas-kanade")


def test_farneback_defaults_are_opencv_classic():
    assert DEFAULT_PARAMS["farneback"] == dict(
        pyr_scale=0.5, levels=3, winsize=15, iterations=3, poly_n=5, poly_sigma=1.2, flags=0
    )
    m = get_method()
    assert m.name == "farneback" and m.params == DEFAULT_PARAMS["farneback"]


@pytest.mark.parametrize(
    "name, params, match",
    [
        ("farneback", {"window": 3}, "allowed: pyr_scale, levels"),
        ("farneback", {"pyr_scale": 1.0}, r"`pyr_scale` must be a number > 0 and < 1, got 1.0"),
        ("farneback", {"levels": 0}, "`levels` must be an int >= 1"),
        ("farneback", {"poly_n": 6}, "`poly_n` must be one of 5, 7, got 6"),
        ("farneback", {"winsize": 2.5}, "`winsize` must be an int"),
        ("farneback", {"winsize": True}, "`winsize` must be an int"),
        ("dis", {"preset": "slow"}, "one of 'ultrafast', 'fast', 'medium'"),
        ("dis", {"patch_size": 1}, "`patch_size` must be an int >= 3"),
        ("dis", {"use_spatial_propagation": 1}, "True or False"),
        ("dis", {"patch_size": 8, "patch_stride": 9}, "`patch_stride` must be <= `patch_size`"),
        ("file", {"path": "x"}, r"allowed: \(none\)"),
    ],
)
def test_bad_parameters_raise_naming_allowed(name, params, match):
    with pytest.raises(FlowPortraitError, match=match):
        get_method(name, **params)


def test_params_are_complete_and_json_serialisable():
    for name in ("farneback", "dis", "file"):
        m = get_method(name)
        assert set(m.params) == set(PARAMS[name])
        assert json.loads(json.dumps(m.params)) == m.params
    dis = get_method("dis", preset="medium", patch_size=12)
    # preset values resolved from OpenCV, override kept
    assert dis.params["patch_size"] == 12 and dis.params["finest_scale"] == 1
    assert None not in dis.params.values()


def test_dis_overrides_change_the_result(base):
    nxt = warp(base, np.array([[1, 0, 2.0], [0, 1, -1.0]]))
    a = get_method("dis", preset="fast")(base, nxt)
    b = get_method("dis", preset="fast", variational_refinement_iterations=0)(base, nxt)
    assert not np.allclose(a, b)


def test_tvl1_missing_contrib_is_a_named_error():
    if hasattr(cv2, "optflow"):
        pytest.skip("opencv-contrib is installed")
    with pytest.raises(MissingOptionalDependency, match="opencv-contrib-python-headless") as ei:
        get_method("tvl1")
    assert "flowportrait[tvl1]" in str(ei.value)
    assert isinstance(ei.value, ImportError) and isinstance(ei.value, FlowPortraitError)


@pytest.mark.parametrize("name, params, tol", FRAME_METHODS, ids=IDS)
def test_translation_recovered_with_sign_convention(base, name, params, tol):
    dx, dy = 2.0, -1.0  # content moves right and up
    nxt = warp(base, np.array([[1, 0, dx], [0, 1, dy]]))
    m = get_method(name, **params)
    flow = m(base, nxt)
    assert flow.dtype == np.float32 and flow.shape == (H, W, 2)
    f = interior(flow)
    assert np.median(f[..., 0]) == pytest.approx(dx, abs=0.1)
    assert np.median(f[..., 1]) == pytest.approx(dy, abs=0.1)
    epe = np.hypot(f[..., 0] - dx, f[..., 1] - dy)
    assert np.median(epe) < tol
    # reversed order gives the opposite motion
    back = interior(m(nxt, base))
    assert np.median(back[..., 0]) == pytest.approx(-dx, abs=0.15)
    assert np.median(back[..., 1]) == pytest.approx(-dy, abs=0.15)


@pytest.mark.parametrize("name, params, tol", FRAME_METHODS, ids=IDS)
def test_affine_motion_recovered(base, textured, name, params, tol):
    # rotation by 1.5 deg (clockwise on screen, y down) and 2 % expansion about (150, 110)
    M = cv2.getRotationMatrix2D((150.0, 110.0), -1.5, 1.02)
    nxt = warp(base, M)
    truth = interior(true_flow(M, base.shape))
    f = interior(get_method(name, **params)(base, nxt))
    epe = np.hypot(*(f - truth).transpose(2, 0, 1))
    assert np.median(epe) < 2 * tol + 0.1
    # the recovered field has the expansion's divergence and the rotation's curl:
    # fit flow = A p + b by least squares over the textured interior (pixels
    # chosen from the image gradient alone; the flat sky carries no motion)
    yy, xx = np.mgrid[BORDER:H - BORDER, BORDER:W - BORDER]
    X = np.column_stack([xx.ravel(), yy.ravel(), np.ones(xx.size)])
    coef, *_ = np.linalg.lstsq(X[textured], f.reshape(-1, 2)[textured].astype(np.float64), rcond=None)
    A = coef[:2].T  # rows: d(dx)/d(x,y), d(dy)/d(x,y)
    A_true = M[:, :2] - np.eye(2)  # trace 0.039, curl 0.053
    assert np.trace(A) == pytest.approx(np.trace(A_true), abs=0.008)
    assert A[1, 0] - A[0, 1] == pytest.approx(A_true[1, 0] - A_true[0, 1], abs=0.008)


def test_zero_motion_gives_near_zero_flow(base):
    for name, params, _ in FRAME_METHODS:
        f = interior(get_method(name, **params)(base, base))
        assert np.abs(np.median(f, axis=(0, 1))).max() < 0.05, name


def test_frames_are_validated():
    m = get_method("farneback")
    a = np.zeros((40, 50), np.uint8)
    with pytest.raises(InputError, match=r"`prev` must be a uint8 grayscale frame \(H, W\), got float64"):
        m(a.astype(float), a)
    with pytest.raises(InputError, match=r"`next` must be a uint8 grayscale frame"):
        m(a, np.zeros((40, 50, 3), np.uint8))
    with pytest.raises(InputError, match=r"one shape, got \(40, 50\) and \(40, 60\)"):
        m(a, np.zeros((40, 60), np.uint8))


def test_opencv_failure_becomes_input_error():
    tiny = np.zeros((6, 6), np.uint8)
    with pytest.raises(InputError, match="flow method 'dis' failed on 6x6 frames"):
        get_method("dis")(tiny, tiny)


def test_iter_flows_pairs_consecutive_frames(base):
    shifts = [0.0, 1.0, 2.5, 1.5]  # cumulative x position of the content
    frames = [warp(base, np.array([[1, 0, s], [0, 1, 0.0]])) for s in shifts]
    flows = list(get_method("farneback").iter_flows(frames))
    assert len(flows) == len(frames) - 1
    got = [float(np.median(interior(f)[..., 0])) for f in flows]
    np.testing.assert_allclose(got, np.diff(shifts), atol=0.1)


def test_compute_flow_matches_method(base):
    nxt = warp(base, np.array([[1, 0, 1.0], [0, 1, 0.5]]))
    np.testing.assert_array_equal(compute_flow(base, nxt), get_method("farneback")(base, nxt))


class _FakeFlowSource:
    kind = "flow"

    def __init__(self, flows):
        self.flows = flows

    def __iter__(self):
        return iter(self.flows)


def test_file_method_is_identity_over_flow_source(rng):
    flows = [rng.normal(size=(8, 10, 2)).astype(np.float32) for _ in range(3)]
    m = get_method("file")
    assert m.from_source is True and m.params == {}
    out = list(m.iter_flows(_FakeFlowSource(flows)))
    assert len(out) == 3 and all(a is b for a, b in zip(out, flows))
    with pytest.raises(FlowPortraitError, match="cannot compute flow from two frames"):
        m(np.zeros((8, 10), np.uint8), np.zeros((8, 10), np.uint8))
    with pytest.raises(FlowPortraitError, match="needs a source of precomputed flows"):
        list(m.iter_flows([np.zeros((8, 10), np.uint8)]))
    with pytest.raises(FlowPortraitError, match="use flow method 'file'"):
        list(get_method("dis").iter_flows(_FakeFlowSource(flows)))
    assert get_method("farneback").from_source is False
