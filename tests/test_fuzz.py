"""Fuzzing the readers, parsers and public functions with hypothesis.

Whatever the input (damaged files, NaN/inf/huge/empty/odd-shaped arrays,
odd option strings), a function either returns a result of the documented form
or raises :class:`~flowportrait.errors.FlowPortraitError` with a one-line
message; no other exception escapes. The example counts are bounded so that the
whole module runs in a few seconds; ``benchmarks/fuzz.py`` runs the long
campaign.
"""

from __future__ import annotations

import io
import json
import struct
import tokenize

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from flowportrait import classify_matrices, dominant_orientation, fit_field
from flowportrait.cli._config import load_config_file, parse_assignments
from flowportrait.cli.report import read_labels
from flowportrait.detect.detector import Detector
from flowportrait.detect.presets import get_preset
from flowportrait.errors import FlowPortraitError
from flowportrait.io.flowfile import read_flow, write_flow
from flowportrait.io.video import parse_mask, parse_resize

FUZZ = settings(max_examples=40, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def _one_line(exc: FlowPortraitError) -> None:
    assert str(exc).strip() and "\n" not in str(exc), repr(str(exc))


def _valid_flow(out) -> None:
    assert isinstance(out, np.ndarray) and out.dtype == np.float32 and out.ndim == 3 and out.shape[2] == 2
    finite = np.isfinite(out)
    assert (finite[..., 0] == finite[..., 1]).all()  # unknown vectors are NaN in both components


def _read_back(path, data: bytes) -> None:
    """Write ``data`` to ``path`` and read it as a flow: a valid flow or a one-line error."""
    path.write_bytes(data)
    try:
        out = read_flow(path)
    except FlowPortraitError as exc:
        _one_line(exc)
        return
    _valid_flow(out)


def _seed_bytes(tmp_path, ext: str) -> bytes:
    y, x = np.mgrid[0:6, 0:8].astype(np.float32)
    flow = np.stack([0.1 * (y - 3), -0.1 * (x - 4)], axis=-1).astype(np.float32)
    p = tmp_path / f"seed{ext}"
    write_flow(p, flow)
    return p.read_bytes()


# --------------------------------------------------------------------------- byte-level mutations
@st.composite
def mutated(draw, seed: bytes):
    b = bytearray(seed)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["flip", "set32", "setf32", "truncate", "append", "delete"]))
        n = len(b)
        if n == 0:
            break
        k = draw(st.integers(0, n - 1))
        if op == "flip":
            b[k] ^= 1 << draw(st.integers(0, 7))
        elif op == "set32" and n >= 4:
            k = min(k, n - 4)
            b[k:k + 4] = struct.pack("<i", draw(st.sampled_from([0, -1, 1, 2**31 - 1, -(2**31), 100_001])))
        elif op == "setf32" and n >= 4:
            k = min(k, n - 4) & ~3
            b[k:k + 4] = struct.pack("<f", draw(st.sampled_from([np.nan, np.inf, -np.inf, 3.4e38, 1e10, -0.0])))
        elif op == "truncate":
            del b[k:]
        elif op == "append":
            b += draw(st.binary(min_size=1, max_size=40))
        else:
            del b[k:k + draw(st.integers(1, 16))]
    return bytes(b)


@pytest.mark.parametrize("ext", [".flo", ".npy", ".png"])
def test_read_flow_of_damaged_files(tmp_path, ext):
    seed = _seed_bytes(tmp_path, ext)

    @FUZZ
    @given(data=mutated(seed))
    def check(data):
        _read_back(tmp_path / f"damaged{ext}", data)

    check()


_HEADER_TOKENS = st.sampled_from(["(", ")", "'", '"', "{", "}", ",", ":", "[", "\\", "\n", "1e999", "-1", "#",
                                  "'<i4'", "'O'", "True", "lambda", "((((", "'''", "(3,)", "(0, 4, 2)", "2**64"])


def _npy_with_header(header: str, payload: bytes) -> bytes:
    head = header.encode("latin1")
    head += b" " * ((-(10 + len(head) + 1)) % 64) + b"\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(head)) + head + payload


def test_read_flow_of_damaged_npy_headers(tmp_path):
    good = "{'descr': '<f4', 'fortran_order': False, 'shape': (6, 8, 2), }"
    payload = np.zeros((6, 8, 2), np.float32).tobytes()

    @FUZZ
    @given(edits=st.lists(st.tuples(st.integers(0, len(good)), st.integers(0, 4), _HEADER_TOKENS), min_size=1,
                          max_size=4))
    def check(edits):
        h = good
        for at, cut, tok in edits:
            h = h[:at] + tok + h[at + cut:]
        _read_back(tmp_path / "damaged.npy", _npy_with_header(h, payload))

    check()


@pytest.mark.parametrize("header, numpy_raises", [
    ("{'descr': '<f4', 'fortran_order': False, 'shape': (6, 8, 2), '''}", tokenize.TokenError),
    ("{'descr': '<f4', 'fortran_order': False, 'shape': (6, 8, 2) lambda: 1}", SyntaxError),
    ("{'descr': '<f4', 'fortran_order': False, 'shape': (6, 8, 2), ((((", (tokenize.TokenError, SyntaxError)),
])
def test_npy_headers_numpy_itself_chokes_on(tmp_path, header, numpy_raises):
    """Headers on which numpy raises something that is not a ValueError: one line from us."""
    data = _npy_with_header(header, np.zeros((6, 8, 2), np.float32).tobytes())
    try:
        np.load(io.BytesIO(data))
    except FlowPortraitError:  # pragma: no cover - numpy knows nothing of us
        raise
    except Exception as exc:  # noqa: BLE001 - what numpy raises is the point
        assert isinstance(exc, numpy_raises) or isinstance(exc, ValueError), type(exc)
    p = tmp_path / "x.npy"
    p.write_bytes(data)
    with pytest.raises(FlowPortraitError, match=r"cannot read '.*x\.npy' as a \.npy array: damaged or not an \.npy file") as ei:
        read_flow(p)
    _one_line(ei.value)


def test_npy_header_claiming_a_huge_array_is_refused_without_allocating(tmp_path):
    data = _npy_with_header("{'descr': '<f8', 'fortran_order': False, 'shape': (90000, 90000, 2), }", b"\0" * 64)
    p = tmp_path / "huge.npy"
    p.write_bytes(data)
    with pytest.raises(FlowPortraitError, match="truncated .npy file .*needs 129600000000 data bytes, got 64"):
        read_flow(p)


# --------------------------------------------------------------------------- arrays into the public functions
_VALUES = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=32),
                    st.sampled_from([0.0, 1e30, -1e30, 3.4e38, np.nan, np.inf]))


def _flows(min_side=0, max_side=12):
    shapes = st.tuples(st.integers(min_side, max_side), st.integers(min_side, max_side), st.just(2))
    return hnp.arrays(np.float32, shapes, elements=_VALUES)


_ODD = st.one_of(
    hnp.arrays(np.float32, st.sampled_from([(5, 5), (5, 5, 3), (5, 5, 2, 1), (0, 4, 2), (4, 0, 2), (2,)]),
               elements=st.floats(-2, 2, width=32)),
    hnp.arrays(np.int32, (4, 4, 2), elements=st.integers(-5, 5)),
    st.just(np.zeros((3, 3, 2), dtype=np.complex64)),
)


@FUZZ
@given(flow=st.one_of(_flows(), _ODD), block=st.sampled_from([1, 2, 4]),
       method=st.sampled_from(["lsq", "irls", "linear"]))
def test_fit_field_never_raises_anything_else(flow, block, method):
    opts = {"rng": 0} if method == "linear" else {}
    try:
        ff = fit_field(flow, method=method, block=block, **opts)
    except FlowPortraitError as exc:
        _one_line(exc)
        return
    doc = ff.to_dict()
    json.dumps(doc, allow_nan=False)  # a result that serialises: no NaN sneaks into it
    assert doc["field"]["height"] == flow.shape[0] and doc["field"]["width"] == flow.shape[1]


@FUZZ
@given(flow=st.one_of(_flows(), _ODD), block=st.integers(-1, 9))
def test_dominant_orientation_never_raises_anything_else(flow, block):
    try:
        fld = dominant_orientation(flow, block=block)
    except FlowPortraitError as exc:
        _one_line(exc)
        return
    assert block >= 1 and flow.ndim == 3 and flow.shape[-1] == 2
    assert fld.shape == (-(-flow.shape[0] // block), -(-flow.shape[1] // block)) or fld.shape[0] >= 1


_MAT = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([0.0, 1e300, -1e300, 1e-300]))


@FUZZ
@given(A=hnp.arrays(np.float64, st.sampled_from([(2, 2), (3, 2, 2), (0, 2, 2), (2, 3), (4,)]), elements=_MAT),
       b=st.one_of(st.none(), hnp.arrays(np.float64, st.sampled_from([(2,), (3, 2), (1,)]), elements=_MAT)))
def test_classify_never_raises_anything_else(A, b):
    try:
        p = classify_matrices(A, b)
    except FlowPortraitError as exc:
        _one_line(exc)
        return
    n = int(np.prod(A.shape[:-2])) if A.ndim >= 2 else 0
    assert len(p.type) == n


@FUZZ
@given(flows=st.lists(st.one_of(_flows(1, 40), _ODD), min_size=1, max_size=4))
def test_detector_update_flow_never_raises_anything_else(flows):
    det = Detector(get_preset("default").replace(block=4, window=3, stride=3), flow="file")
    det.zero_frame()
    for f in flows:
        try:
            r = det.update_flow(f)
        except FlowPortraitError as exc:
            _one_line(exc)
            continue
        assert np.isfinite(r.score) and r.score >= 0


# --------------------------------------------------------------------------- text parsers
_TEXT = st.text(st.characters(blacklist_categories=("Cs",)), max_size=80)


@FUZZ
@given(text=st.one_of(_TEXT, st.sampled_from(['{"detector": "x"}', '{"masks": 5}', '{"masks": [[1, 2]]}',
                                               '{"flow": []}', '{"fps": "abc"}', '{"resize": [0, 1]}', "[1]",
                                               '{"detector": {"window": 1e999}}', '{"parameters": {"x": 1}}'])),
       suffix=st.sampled_from([".json", ".toml"]), raw=st.binary(max_size=8))
def test_config_files_never_raise_anything_else(tmp_path, text, suffix, raw):
    from flowportrait.cli._config import build_run_config

    p = tmp_path / f"c{suffix}"
    p.write_bytes(text.encode("utf-8") + raw)
    try:
        load_config_file(p)
        build_run_config(config_file=p)
    except FlowPortraitError as exc:
        _one_line(exc)
        assert str(p) in str(exc)  # error: FILE: what is wrong


@FUZZ
@given(rows=st.lists(st.tuples(st.sampled_from(["0", "1", "-1", "7", "1e9", "99999999999", "x", "", "2.5"]),
                               st.sampled_from(["0", "1", "2", "", "a"])), max_size=12),
       junk=st.binary(max_size=6))
def test_label_files_never_raise_anything_else(tmp_path, rows, junk):
    p = tmp_path / "labels.csv"
    p.write_bytes(("frame,label\n" + "".join(f"{a},{b}\n" for a, b in rows)).encode() + junk)
    try:
        labels = read_labels(p)
    except FlowPortraitError as exc:
        _one_line(exc)
        return
    assert labels.dtype == np.int8 and set(np.unique(labels)) <= {0, 1}


@FUZZ
@given(text=st.one_of(_TEXT, st.sampled_from(["0,0,1,1", "-1,0,1,1", "1,2,3", "99999999999999999999,0,1,1",
                                               "1x1", "0x5", "320X240", "١٢x٣٤", "=1", "window", "window=1e999"])))
def test_option_values_never_raise_anything_else(text):
    from flowportrait.cli._config import build_run_config

    for parse in (parse_mask, parse_resize, lambda t: build_run_config(overrides=parse_assignments([t], "--set"))):
        try:
            parse(text)
        except FlowPortraitError as exc:
            _one_line(exc)
