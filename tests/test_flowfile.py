"""Tests for flowportrait.io.flowfile: .flo, KITTI PNG and .npy flow files."""

from __future__ import annotations

import struct

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flowportrait.errors import InputError
from flowportrait.io import FLOW_EXTENSIONS, read_flow, write_flow


def _flo_bytes(width: int, height: int, values) -> bytes:
    """A .flo file built by hand from the Middlebury spec."""
    head = struct.pack("<f", 202021.25) + struct.pack("<ii", width, height)
    return head + struct.pack(f"<{len(values)}f", *values)


def _random_flow(rng, h=7, w=5, amp=20.0):
    flow = rng.uniform(-amp, amp, size=(h, w, 2)).astype(np.float32)
    flow[1, 2] = np.nan  # a fully unknown cell
    flow[3, 0, 1] = np.nan  # half-unknown cell -> both NaN on read
    flow[4, 4, 0] = np.inf
    return flow


def _expected_mask(flow):
    return ~np.isfinite(flow).all(axis=-1)


# --------------------------------------------------------------------------- formats


def test_extensions_listed():
    assert set(FLOW_EXTENSIONS) == {".flo", ".png", ".npy"}


def test_hand_built_flo_values(tmp_path):
    # 3 wide, 2 high; row-major interleaved (u, v)
    vals = [
        0.5, -1.0,   1.25, 2.0,   -3.5, 4.0,
        1e10, 7.0,   float("nan"), 1.0,   -0.125, 8.0,
    ]
    p = tmp_path / "hand.flo"
    p.write_bytes(_flo_bytes(3, 2, vals))
    flow = read_flow(p)
    assert flow.shape == (2, 3, 2) and flow.dtype == np.float32
    np.testing.assert_array_equal(flow[0, 0], [0.5, -1.0])
    np.testing.assert_array_equal(flow[0, 1], [1.25, 2.0])
    np.testing.assert_array_equal(flow[0, 2], [-3.5, 4.0])
    np.testing.assert_array_equal(flow[1, 2], [-0.125, 8.0])
    # unknown (|u| > 1e9) and NaN cells are NaN in both components
    assert np.isnan(flow[1, 0]).all()
    assert np.isnan(flow[1, 1]).all()
    assert flow.flags.writeable


def test_flo_upper_case_extension(tmp_path):
    p = tmp_path / "A.FLO"
    p.write_bytes(_flo_bytes(1, 1, [2.0, 3.0]))
    np.testing.assert_array_equal(read_flow(str(p)), [[[2.0, 3.0]]])


def test_flo_writer_matches_spec_bytes(tmp_path):
    flow = np.array([[[1.0, 2.0], [np.nan, 5.0]]], dtype=np.float32)  # 1 row, 2 cols
    p = tmp_path / "w.flo"
    write_flow(p, flow)
    assert p.read_bytes() == _flo_bytes(2, 1, [1.0, 2.0, 1e10, 1e10])


@pytest.mark.parametrize("ext", [".flo", ".npy"])
def test_float_round_trip_exact(tmp_path, rng, ext):
    flow = _random_flow(rng)
    p = tmp_path / f"f{ext}"
    write_flow(p, flow)
    got = read_flow(p)
    assert got.dtype == np.float32 and got.shape == flow.shape
    bad = _expected_mask(flow)
    assert (np.isnan(got).all(axis=-1) == bad).all()
    assert not np.isnan(got[~bad]).any()
    np.testing.assert_array_equal(got[~bad], flow[~bad])


def test_kitti_round_trip(tmp_path, rng):
    flow = _random_flow(rng, amp=500.0)
    p = tmp_path / "k.png"
    write_flow(p, flow)
    got = read_flow(p)
    bad = _expected_mask(flow)
    assert got.dtype == np.float32
    assert (np.isnan(got).all(axis=-1) == bad).all()
    assert np.abs(got[~bad] - flow[~bad]).max() <= 1 / 128 + 1e-6
    # multiples of 1/64 round-trip exactly, including both range ends
    exact = (rng.integers(-(2**15), 2**15, size=(4, 6, 2)) / 64.0).astype(np.float32)
    exact[0, 0] = [-512.0, 511.984375]
    write_flow(p, exact)
    np.testing.assert_array_equal(read_flow(p), exact)


def test_kitti_decoding_formula(tmp_path):
    """A PNG written by cv2 directly (BGR = valid, V, U) decodes per the KITTI formula."""
    U = np.array([[0, 32768, 65535], [40000, 32800, 12345]], dtype=np.uint16)
    V = np.array([[32768, 100, 65535], [1, 32768, 54321]], dtype=np.uint16)
    valid = np.array([[1, 1, 1], [0, 1, 1]], dtype=np.uint16)
    p = tmp_path / "kitti.png"
    assert cv2.imwrite(str(p), np.dstack([valid, V, U]))
    flow = read_flow(p)
    u = (U.astype(np.float64) - 2**15) / 64.0
    v = (V.astype(np.float64) - 2**15) / 64.0
    ok = valid == 1
    np.testing.assert_array_equal(flow[..., 0][ok], u[ok])
    np.testing.assert_array_equal(flow[..., 1][ok], v[ok])
    assert np.isnan(flow[1, 0]).all()
    assert flow[0, 0, 0] == -512.0 and flow[0, 1, 0] == 0.0


def test_kitti_writer_encoding(tmp_path):
    flow = np.array([[[1.5, -2.0], [np.nan, np.nan]], [[0.0, 100.25], [-512.0, 3.0]]])
    p = tmp_path / "enc.png"
    write_flow(p, flow)
    img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
    assert img.dtype == np.uint16 and img.shape == (2, 2, 3)
    # B = valid, G = V, R = U
    np.testing.assert_array_equal(img[..., 0], [[1, 0], [1, 1]])
    assert img[0, 0, 2] == 32768 + 96 and img[0, 0, 1] == 32768 - 128
    assert img[1, 0, 1] == 32768 + 6416 and img[1, 1, 2] == 0


@settings(max_examples=30, deadline=None)
@given(
    h=st.integers(1, 6),
    w=st.integers(1, 6),
    seed=st.integers(0, 2**31 - 1),
    ext=st.sampled_from([".flo", ".npy"]),
)
def test_round_trip_property(tmp_path_factory, h, w, seed, ext):
    gen = np.random.default_rng(seed)
    flow = gen.normal(0, 50, size=(h, w, 2)).astype(np.float32)
    flow[gen.random((h, w)) < 0.2] = np.nan
    p = tmp_path_factory.mktemp("rt") / f"x{ext}"
    write_flow(p, flow)
    np.testing.assert_array_equal(read_flow(p), flow)  # NaN == NaN here


@pytest.mark.parametrize("dtype", [np.float16, np.float32, np.float64])
def test_npy_float_dtypes(tmp_path, dtype):
    arr = np.array([[[0.5, -1.5], [np.inf, 2.0]]], dtype=dtype)
    p = tmp_path / "d.npy"
    np.save(p, arr)
    got = read_flow(p)
    assert got.dtype == np.float32
    np.testing.assert_array_equal(got[0, 0], [0.5, -1.5])
    assert np.isnan(got[0, 1]).all()


def test_write_accepts_integer_flow(tmp_path):
    p = tmp_path / "i.flo"
    write_flow(p, np.ones((2, 3, 2), dtype=np.int64))
    np.testing.assert_array_equal(read_flow(p), np.ones((2, 3, 2), np.float32))


# --------------------------------------------------------------------------- bad input


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="not found"):
        read_flow(tmp_path / "nope.flo")


@pytest.mark.parametrize("name", ["a.txt", "noext", "a.flo.gz"])
def test_unknown_extension(tmp_path, name):
    p = tmp_path / name
    p.write_bytes(b"x")
    with pytest.raises(InputError, match=r"\.flo, \.png, \.npy"):
        read_flow(p)
    with pytest.raises(InputError, match=r"\.flo, \.png, \.npy"):
        write_flow(p, np.zeros((2, 2, 2)))


def test_wrong_magic(tmp_path):
    p = tmp_path / "m.flo"
    p.write_bytes(struct.pack("<f", 1.5) + struct.pack("<ii", 1, 1) + b"\0" * 8)
    with pytest.raises(InputError, match=r"read as 1\.5.*expected 202021\.25"):
        read_flow(p)


def test_truncated_flo(tmp_path):
    p = tmp_path / "t.flo"
    p.write_bytes(_flo_bytes(4, 3, [0.0] * 24)[:-5])  # needs 12 + 96 = 108
    with pytest.raises(InputError, match="expected 108 bytes, got 103"):
        read_flow(p)
    p.write_bytes(_flo_bytes(4, 3, [0.0] * 24) + b"\0\0\0\0")
    with pytest.raises(InputError, match="expected 108 bytes, got 112"):
        read_flow(p)
    p.write_bytes(struct.pack("<f", 202021.25) + b"\1\0")
    with pytest.raises(InputError, match="got 6"):
        read_flow(p)


@pytest.mark.parametrize("dims", [(0, 5), (5, -1), (10**6, 2), (-(2**31), 1)])
def test_absurd_flo_dims(tmp_path, dims):
    p = tmp_path / "big.flo"
    p.write_bytes(_flo_bytes(dims[0], dims[1], [0.0, 0.0]))
    with pytest.raises(InputError, match=f"width={dims[0]}, height={dims[1]}"):
        read_flow(p)


@pytest.mark.parametrize("shape", [(2, 4, 5), (4, 5), (4, 5, 3), (0, 5, 2), (1, 4, 5, 2)])
def test_npy_wrong_shape(tmp_path, shape):
    p = tmp_path / "s.npy"
    np.save(p, np.zeros(shape, np.float32))
    with pytest.raises(InputError, match=r"\(H, W, 2\)"):
        read_flow(p)
    with pytest.raises(InputError, match=r"\(H, W, 2\)"):
        write_flow(tmp_path / "out.flo", np.zeros(shape))


@pytest.mark.parametrize("dtype", [np.int32, np.uint8, bool, np.complex64])
def test_npy_wrong_dtype(tmp_path, dtype):
    p = tmp_path / "d.npy"
    np.save(p, np.zeros((3, 3, 2), dtype=dtype))
    with pytest.raises(InputError, match="float16, float32 or float64"):
        read_flow(p)


def test_npy_object_and_garbage(tmp_path):
    p = tmp_path / "o.npy"
    np.save(p, np.array([[["a", 1]]], dtype=object), allow_pickle=True)
    with pytest.raises(InputError, match="cannot read"):
        read_flow(p)
    p.write_bytes(b"definitely not numpy")
    with pytest.raises(InputError, match="cannot read"):
        read_flow(p)
    np.savez(tmp_path / "z.npz", a=np.zeros((2, 2, 2)))
    (tmp_path / "z.npz").rename(p)
    with pytest.raises(InputError, match="cannot read"):
        read_flow(p)


@pytest.mark.parametrize(
    "img",
    [
        np.zeros((4, 5, 3), np.uint8),  # 8-bit colour
        np.zeros((4, 5), np.uint16),  # 16-bit grey
        np.zeros((4, 5, 4), np.uint16),  # 16-bit with alpha
    ],
)
def test_png_not_16bit_3channel(tmp_path, img):
    p = tmp_path / "bad.png"
    assert cv2.imwrite(str(p), img)
    with pytest.raises(InputError, match="16-bit .* 3 channels"):
        read_flow(p)


def test_unreadable_files(tmp_path):
    p = tmp_path / "junk.png"
    p.write_bytes(b"\x89PNG not really")
    with pytest.raises(InputError, match="cannot decode"):
        read_flow(p)
    (tmp_path / "empty.png").write_bytes(b"")
    with pytest.raises(InputError, match="cannot decode"):
        read_flow(tmp_path / "empty.png")
    d = tmp_path / "dir.flo"
    d.mkdir()
    with pytest.raises(InputError, match="not a regular file"):
        read_flow(d)
    with pytest.raises(InputError, match="str or os.PathLike"):
        read_flow(42)


def test_kitti_out_of_range(tmp_path):
    flow = np.zeros((2, 2, 2))
    flow[0, 1, 1] = 600.0
    with pytest.raises(InputError, match=r"\[-512.0, 511.984375\]"):
        write_flow(tmp_path / "r.png", flow)
    flow[0, 1, 1] = -512.01
    with pytest.raises(InputError, match="KITTI"):
        write_flow(tmp_path / "r.png", flow)
    assert not (tmp_path / "r.png").exists()
    flow[0, 1, 1] = np.nan  # unknown cells are not range-checked
    write_flow(tmp_path / "r.png", flow)


def test_write_unwritable_destination(tmp_path):
    for ext in FLOW_EXTENSIONS:
        with pytest.raises(InputError, match="cannot write"):
            write_flow(tmp_path / "no_such_dir" / f"f{ext}", np.zeros((2, 2, 2)))


def test_write_rejects_bad_dtype(tmp_path):
    with pytest.raises(InputError, match="dtype"):
        write_flow(tmp_path / "c.flo", np.zeros((2, 2, 2), complex))


# --------------------------------------------------------------------------- real data


def test_real_flo_files(shared_data):
    root = shared_data / "flow-gt-synthetic"
    files = sorted(root.rglob("*.flo"))
    if not files:
        pytest.skip("flow-gt-synthetic has no .flo files")
    # Mean |flow| as stated by the data set's README.md (independent of this code).
    expected_mean = {
        "0000000-gt.flo": (6.05, (384, 512, 2)),
        "0000000-flow_01.flo": (0.30, (50, 50, 2)),
        "00001_flow.flo": (1.78, (50, 50, 2)),
    }
    for f in files:
        flow = read_flow(f)
        assert flow.dtype == np.float32 and flow.ndim == 3 and flow.shape[2] == 2
        assert np.isfinite(flow).all(), f
        if f.name in expected_mean:
            mean, shape = expected_mean[f.name]
            assert flow.shape == shape
            assert abs(np.linalg.norm(flow, axis=-1).mean() - mean) < 0.006


def test_real_flo_rewrite_is_byte_identical(shared_data, tmp_path):
    f = shared_data / "flow-gt-synthetic" / "mmflow_testdata" / "00001_flow.flo"
    if not f.is_file():
        pytest.skip("00001_flow.flo not present")
    out = tmp_path / "copy.flo"
    write_flow(out, read_flow(f))
    assert out.read_bytes() == f.read_bytes()
