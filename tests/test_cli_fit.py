"""Tests for ``flowportrait fit`` (CLI), run as a user would.

Files are written by hand (Middlebury header bytes, a KITTI PNG through
OpenCV, ``np.save``), not by the package's writer, and the expected systems
are the analytic ones the files were made from.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

import flowportrait.cli.commands  # noqa: F401  (registers the subcommands)
from flowportrait.cli.main import cli

WINDOW_KEYS = {"x", "y", "width", "height", "type", "stability", "rotation", "A", "b", "critical_point", "fit",
               "status"}


def _affine(A, b, H, W):
    ys, xs = np.mgrid[0:H, 0:W].astype(np.float64)
    A = np.asarray(A, float)
    return np.stack([A[0, 0] * xs + A[0, 1] * ys + b[0], A[1, 0] * xs + A[1, 1] * ys + b[1]], -1)


def _write_flo(path, flow):
    flow = np.asarray(flow, dtype="<f4")
    h, w = flow.shape[:2]
    with open(path, "wb") as fh:
        fh.write(b"PIEH")  # 202021.25 as little-endian float32
        fh.write(np.array([w, h], dtype="<i4").tobytes())
        fh.write(flow.tobytes())


def _write_kitti(path, flow):
    img = np.zeros(flow.shape[:2] + (3,), np.uint16)
    img[..., 2] = np.round(flow[..., 0] * 64 + 2**15).astype(np.uint16)  # R = u
    img[..., 1] = np.round(flow[..., 1] * 64 + 2**15).astype(np.uint16)  # G = v
    img[..., 0] = 1  # B = valid
    assert cv2.imwrite(str(path), img)


def _run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def _json(result):
    assert result.exit_code == 0, (result.stdout, result.stderr, result.exception)
    out = result.stdout
    assert out.count("\n") == 1 and out.endswith("\n"), out  # exactly one line, one object
    doc = json.loads(out)
    assert isinstance(doc, dict)
    return doc


def _assert_one_line_error(result):
    assert result.exit_code != 0
    err = result.stderr.strip()
    assert err.count("\n") == 0, err
    assert err.startswith("error:"), err
    assert "Traceback" not in result.stderr + result.stdout
    assert result.stdout == ""
    assert isinstance(result.exception, SystemExit)


SADDLE = np.array([[0.25, 0.5], [0.5, -0.25]])  # symmetric, det < 0; multiples of 1/4


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("fields")
    p0 = np.array([4.0, 6.0])
    flow = _affine(SADDLE, -SADDLE @ p0, 12, 16)  # exact multiples of 1/64
    out = {"p0": p0, "flow": flow}
    np.save(d / "saddle.npy", flow.astype(np.float32))
    _write_flo(d / "saddle.flo", flow)
    _write_kitti(d / "saddle.png", flow)
    out.update(npy=d / "saddle.npy", flo=d / "saddle.flo", png=d / "saddle.png", dir=d)
    return out


# --------------------------------------------------------------------------- JSON output


@pytest.mark.parametrize("fmt", ["npy", "flo", "png"])
def test_json_for_each_format(files, fmt):
    doc = _json(_run("fit", files[fmt], "--json"))
    assert {"field", "method", "windows"} <= set(doc)
    assert doc["field"] == {"width": 16, "height": 12}
    assert doc["method"] == "lsq"
    assert len(doc["windows"]) == 1
    w = doc["windows"][0]
    assert WINDOW_KEYS <= set(w)
    assert (w["x"], w["y"], w["width"], w["height"]) == (0, 0, 16, 12)
    assert w["type"] == "saddle" and w["status"] == "ok"
    assert w["stability"] is None and w["rotation"] is None
    np.testing.assert_allclose(w["A"], SADDLE, atol=1e-9)
    np.testing.assert_allclose(w["b"], -SADDLE @ files["p0"], atol=1e-8)
    np.testing.assert_allclose(w["critical_point"], files["p0"], atol=1e-8)
    assert w["fit"] == pytest.approx(1.0, abs=1e-9)


def test_text_table(files):
    r = _run("fit", files["npy"])
    assert r.exit_code == 0
    assert "saddle" in r.stdout and "(4.00, 6.00)" in r.stdout
    with pytest.raises(json.JSONDecodeError):
        json.loads(r.stdout)


@pytest.mark.parametrize("B", [2, 4])
def test_block_reports_input_pixels(tmp_path, B):
    # a 40x40 center and a saddle around (17.3, 22.1): with --block B --window 5
    # the windows are 5B px wide and the critical point stays in input px.
    p0 = np.array([17.3, 22.1])
    for A, kind in (([[0.0, -0.2], [0.2, 0.0]], "center"), ([[0.3, 0.1], [0.2, -0.25]], "saddle")):
        A = np.array(A)
        np.save(tmp_path / "f.npy", _affine(A, -A @ p0, 40, 40).astype(np.float32))
        doc = _json(_run("fit", tmp_path / "f.npy", "--block", B, "--window", 5, "--json"))
        assert doc["field"] == {"width": 40, "height": 40}
        n = 40 // (5 * B)
        rects = [(w["x"], w["y"], w["width"], w["height"]) for w in doc["windows"]]
        assert rects == [(5 * B * c, 5 * B * r, 5 * B, 5 * B) for r in range(n) for c in range(n)]
        for w in doc["windows"]:
            assert w["type"] == kind
            np.testing.assert_allclose(w["critical_point"], p0, atol=0.25)
            np.testing.assert_allclose(w["A"], A, atol=0.01)
            if kind == "center":
                assert w["rotation"] == "cw" and w["stability"] == "neutral"


def test_stride_and_window_counts(tmp_path):
    np.save(tmp_path / "f.npy", np.ones((40, 40, 2), np.float32))
    doc = _json(_run("fit", tmp_path / "f.npy", "--block", 4, "--window", 5, "--stride", 1, "--json"))
    assert len(doc["windows"]) == 36
    assert {w["type"] for w in doc["windows"]} == {"uniform"}
    assert all(w["critical_point"] is None for w in doc["windows"])
    assert doc["windows"][7]["x"] == 4 and doc["windows"][7]["y"] == 4  # grid (1, 1), stride 1 cell = 4 px


def test_tables_saddle_from_the_cli(tmp_path):
    A = np.array([[0.0, 1.0], [1.0, 0.0]])
    for N in (4, 8, 16):
        np.save(tmp_path / "t.npy", _affine(A, -A @ [-30.0, -30.0], N, N).astype(np.float32))
        w = _json(_run("fit", tmp_path / "t.npy", "--json"))["windows"][0]
        assert w["type"] == "saddle"
        np.testing.assert_allclose(w["critical_point"], [-30, -30], atol=1e-3)


def test_still_window_is_valid_json(tmp_path):
    flow = np.ones((10, 20, 2), np.float32)
    flow[:, :10] = np.nan
    np.save(tmp_path / "half.npy", flow)
    doc = _json(_run("fit", tmp_path / "half.npy", "--window", 10, "--json"))
    still, uni = doc["windows"]
    assert still["type"] == "still" and still["status"] == "too_few_cells"
    assert still["critical_point"] is None and still["fit"] is None
    assert uni["type"] == "uniform"


def test_kitti_invalid_cells_are_masked(tmp_path):
    flow = _affine(SADDLE, [1.0, -2.0], 8, 16)
    img = np.zeros((8, 16, 3), np.uint16)
    img[..., 2] = np.round(flow[..., 0] * 64 + 2**15)
    img[..., 1] = np.round(flow[..., 1] * 64 + 2**15)
    img[:, 8:, 0] = 1  # only the right half is valid
    img[:, :8, 1:] = 0  # the invalid half holds u = v = -512 px, which must not be used
    cv2.imwrite(str(tmp_path / "k.png"), img)
    doc = _json(_run("fit", tmp_path / "k.png", "--window", 8, "--json"))
    left, right = doc["windows"]
    assert left["type"] == "still" and left["cells"] == 0
    assert right["type"] == "saddle"
    np.testing.assert_allclose(right["A"], SADDLE, atol=1e-9)


def test_irls_method(files):
    doc = _json(_run("fit", files["npy"], "--method", "irls", "--json"))
    assert doc["method"] == "irls"
    assert doc["windows"][0]["type"] == "saddle"


# --------------------------------------------------------------------------- malformed files


def _malformed(d: Path):
    cases = {}
    good = np.ones((6, 5, 2), np.float32)
    p = d / "magic.flo"
    p.write_bytes(b"XXXX" + np.array([5, 6], "<i4").tobytes() + good.tobytes())
    cases["wrong magic"] = p
    p = d / "trunc.flo"
    p.write_bytes(b"PIEH" + np.array([5, 6], "<i4").tobytes() + good.tobytes()[:-8])
    cases["truncated flo"] = p
    p = d / "short.flo"
    p.write_bytes(b"PIEH\x05")
    cases["header-only flo"] = p
    p = d / "absurd.flo"
    p.write_bytes(b"PIEH" + np.array([-5, 6], "<i4").tobytes())
    cases["absurd header"] = p
    np.save(d / "shape.npy", np.ones((6, 5, 3), np.float32))
    cases["wrong shape"] = d / "shape.npy"
    np.save(d / "flat.npy", np.ones((6, 5), np.float32))
    cases["2d array"] = d / "flat.npy"
    np.save(d / "int.npy", np.ones((6, 5, 2), np.int32))
    cases["wrong dtype"] = d / "int.npy"
    np.save(d / "nan.npy", np.full((6, 5, 2), np.nan, np.float32))
    cases["all-NaN field"] = d / "nan.npy"
    _write_flo(d / "unknown.flo", np.full((6, 5, 2), 1e10, np.float32))
    cases["all-unknown flo"] = d / "unknown.flo"
    cv2.imwrite(str(d / "invalid.png"), np.full((6, 5, 3), 2**15, np.uint16) * np.array([0, 1, 1], np.uint16))
    cases["all-invalid kitti"] = d / "invalid.png"
    (d / "empty.npy").write_bytes(b"")
    cases["empty npy"] = d / "empty.npy"
    (d / "junk.npy").write_bytes(b"\x93NUMPY garbage")
    cases["corrupt npy"] = d / "junk.npy"
    cases["missing"] = d / "nope.npy"
    p = d / "field.txt"
    p.write_text("1 2 3")
    cases["unknown extension"] = p
    p = d / "noext"
    p.write_bytes(b"")
    cases["no extension"] = p
    cv2.imwrite(str(d / "u8.png"), np.zeros((6, 5, 3), np.uint8))
    cases["8-bit png"] = d / "u8.png"
    (d / "junk.png").write_bytes(b"not a png at all")
    cases["garbage png"] = d / "junk.png"
    (d / "adir.npy").mkdir(exist_ok=True)
    cases["directory"] = d / "adir.npy"
    return cases


@pytest.fixture(scope="module")
def malformed(tmp_path_factory):
    return _malformed(tmp_path_factory.mktemp("bad"))


CASES = ["wrong magic", "truncated flo", "header-only flo", "absurd header", "wrong shape", "2d array",
         "wrong dtype", "all-NaN field", "all-unknown flo", "all-invalid kitti", "empty npy", "corrupt npy", "missing", "unknown extension",
         "no extension", "8-bit png", "garbage png", "directory"]


@pytest.mark.parametrize("case", CASES)
def test_malformed_file_one_line_error(malformed, case):
    r = _run("fit", malformed[case], "--json")
    _assert_one_line_error(r)
    assert r.exit_code == 2


def test_debug_shows_the_exception(malformed):
    from flowportrait.errors import InputError

    r = _run("--debug", "fit", malformed["wrong magic"])
    assert r.exit_code != 0
    assert isinstance(r.exception, InputError)
    # and the flag does not stick to the next invocation
    _assert_one_line_error(_run("fit", malformed["wrong magic"]))


# --------------------------------------------------------------------------- options out of range


@pytest.mark.parametrize(
    "opts, word",
    [
        (["--block", "0"], "block"),
        (["--block", "-2"], "block"),
        (["--block", "13"], "block"),  # larger than the 16x12 field
        (["--window", "0"], "window"),
        (["--window", "13"], "window"),
        (["--block", "2", "--window", "7"], "window"),  # reduced field is 8x6
        (["--window", "3", "--stride", "0"], "stride"),
        (["--window", "3", "--stride", "-1"], "stride"),
        (["--noise-threshold", "-1"], "noise_threshold"),
        (["--noise-threshold", "nan"], "noise_threshold"),
        (["--method", "nope"], "lsq"),
    ],
)
def test_options_out_of_range(files, opts, word):
    r = _run("fit", files["npy"], "--json", *opts)
    _assert_one_line_error(r)
    assert word in r.stderr


def test_non_numeric_option_is_a_usage_error(files):
    r = _run("fit", files["npy"], "--block", "abc")
    assert r.exit_code == 2
    assert "Traceback" not in r.stderr


# --------------------------------------------------------------------------- real subprocesses


def _subprocess(*args):
    # the user's environment: default warning filters
    env = {k: v for k, v in os.environ.items() if k != "PYTHONWARNINGS"}
    return subprocess.run([sys.executable, "-m", "flowportrait", *map(str, args)], capture_output=True, text=True,
                          env=env, timeout=120)


def test_subprocess_json(files):
    r = _subprocess("fit", files["flo"], "--json")
    assert r.returncode == 0, r.stderr
    assert r.stdout.count("\n") == 1
    doc = json.loads(r.stdout)
    w = doc["windows"][0]
    assert w["type"] == "saddle"
    np.testing.assert_allclose(w["critical_point"], files["p0"], atol=1e-8)
    assert r.stderr == ""


def test_subprocess_still_window_prints_nothing_on_stderr(tmp_path):
    flow = np.ones((10, 20, 2), np.float32)
    flow[:, :10] = 0.0  # a window without motion
    np.save(tmp_path / "half.npy", flow)
    r = _subprocess("fit", tmp_path / "half.npy", "--window", 10, "--json")
    assert r.returncode == 0
    assert [w["type"] for w in json.loads(r.stdout)["windows"]] == ["still", "uniform"]
    assert r.stderr == ""


def test_subprocess_error_and_debug(malformed):
    r = _subprocess("fit", malformed["truncated flo"])
    assert r.returncode != 0
    assert r.stdout == ""
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and "truncated" in lines[0]
    r = _subprocess("--debug", "fit", malformed["truncated flo"])
    assert r.returncode != 0
    assert "Traceback" in r.stderr and "InputError" in r.stderr
