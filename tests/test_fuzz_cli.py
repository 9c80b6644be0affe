"""Damaged inputs through the command line: one line, the right exit status, no noise.

- a damaged input (file, config, labels, option value) prints one line
  ``error: FILE: what is wrong`` and exits with 2;
- an exception that is not the package's own is a bug: one line that says so
  and names ``--debug`` (exit 1); ``--debug`` gives the traceback;
- a damaged frame in the middle of a stream is skipped and counted in
  ``summary.json``, and the run goes on;
- OpenCV's and FFmpeg's own log lines reach the terminal only with ``--debug``.
"""

from __future__ import annotations

import json
import os
import random
import subprocess
import sys

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from flowportrait.io.flowfile import write_flow


def cli(*args):
    from flowportrait.cli.main import _register_commands, cli as group

    _register_commands()
    return CliRunner().invoke(group, [str(a) for a in args], catch_exceptions=True)


def _error_line(res, code=2):
    assert res.exit_code == code, res.output
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    assert "Traceback" not in res.output
    return lines[0]


def _texture(h=48, w=64, n=12):
    rng = np.random.default_rng(0)
    base = cv2.GaussianBlur((rng.random((h + 8, w + 8 + n)) * 255).astype(np.uint8), (0, 0), 1.2)
    return [np.ascontiguousarray(base[4:4 + h, n - k:n - k + w]) for k in range(n)]


def _video(path, fourcc="MJPG", n=30):
    frames = _texture(n=n)
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), 30, (64, 48), isColor=False)
    for f in frames:
        vw.write(f)
    vw.release()
    return path


def _damage_middle(path, seed=3, flips=40):
    data = bytearray(path.read_bytes())
    r = random.Random(seed)
    for _ in range(flips):
        data[r.randrange(len(data) // 4, 3 * len(data) // 4)] ^= 0xFF
    path.write_bytes(bytes(data))
    return path


SMALL = ["--quiet", "--no-plots", "--flow", "dis", "--set", "block=4", "--set", "window=5"]


def test_damaged_npy_header_is_one_line(tmp_path):
    p = tmp_path / "damaged.npy"
    np.save(p, np.zeros((6, 8, 2), np.float32))
    data = p.read_bytes().replace(b"'shape': (6, 8, 2), }", b"'shape': (6, 8, 2), '''")
    p.write_bytes(data)
    line = _error_line(cli("fit", p))
    assert str(p) in line and "damaged" in line


@pytest.mark.parametrize("text, needle", [
    ('{"detector": {"window": 0}', "cannot parse the config file"),
    ('{"detector": {"window": 0}}', "`window` must be an integer"),
    ('{"detector": "fast"}', "`detector` must be a table"),
    ('{"masks": [[1, 2]]}', "a mask must be 'x,y,w,h'"),
    ('{"resize": "huge"}', "`resize` must be WIDTHxHEIGHT"),
    ('{"fps": "thirty"}', "`fps` must be a number"),
    ('{"flow": {"name": 3}}', "`flow.name` must be"),
    ('{"colour": 1}', "unknown key(s) colour"),
])
def test_hand_damaged_config_files(tmp_path, text, needle):
    video = _video(tmp_path / "v.avi", n=6)
    cfg = tmp_path / "c.json"
    cfg.write_text(text)
    line = _error_line(cli("detect", video, "--out", tmp_path / "out", *SMALL, "--config", cfg))
    assert line.startswith(f"error: {cfg}: ") and needle in line


def test_binary_config_and_labels(tmp_path):
    video = _video(tmp_path / "v.avi", n=6)
    junk = tmp_path / "c.toml"
    junk.write_bytes(b"\xff\xfe\x00garbage")
    assert "not a text config file" in _error_line(cli("detect", video, *SMALL, "--config", junk))
    labels = tmp_path / "l.csv"
    labels.write_bytes(b"frame,label\n0,0\n1,\x001\n")
    assert _error_line(cli("detect", video, "--out", tmp_path / "o", *SMALL, "--labels", labels)).startswith(
        f"error: {labels}: ")
    labels.write_text("frame,label\n0,0\n99999999999,1\n")
    assert "at most" in _error_line(cli("detect", video, *SMALL, "--labels", labels))


@pytest.mark.parametrize("opt, value", [("--mask", "1,2,3"), ("--mask", "0,0,9999,10"), ("--resize", "0x10"), ("--resize", "1000000000x1"),
                                        ("--set", "window=-1"), ("--set", "=3"), ("--set", "nope=1"),
                                        ("--set", 'confirm_s="0.5"'), ("--set", "confirm_s=inf")])
def test_bad_option_values(tmp_path, opt, value):
    """Refused before the run starts (a number given as a string once passed, then broke the run)."""
    video = _video(tmp_path / "v.avi", n=6)
    out = tmp_path / "o"
    _error_line(cli("detect", video, "--out", out, *SMALL, opt, value))
    if opt == "--set":  # checked with the rest of the configuration, before anything is written
        assert not (out / "frames.csv").exists()


def test_labels_covering_more_frames_than_the_run(tmp_path):
    """A sound labels file longer than a --max-frames run shades what the run has (it was an error)."""
    video = _video(tmp_path / "v.avi", n=12)
    labels = tmp_path / "l.csv"
    labels.write_text("frame,label\n" + "".join(f"{i},{int(i >= 6)}\n" for i in range(12)))
    out = tmp_path / "o"
    res = cli("detect", video, "--out", out, "--quiet", "--flow", "dis", "--set", "block=4", "--set", "window=5",
              "--no-report", "--max-frames", "8", "--labels", labels)
    assert res.exit_code == 0, res.output
    assert (out / "timeline.png").stat().st_size > 0


@pytest.mark.parametrize("fps", ["1e308", "0", "-5", "nan"])
def test_synth_absurd_frame_rates_are_refused(tmp_path, fps):
    """1e308 fps once reached OpenCV's MJPG encoder, which asserts (a bug line, exit 1)."""
    line = _error_line(cli("synth", "escape", "--out", tmp_path / "s", "--frames", "60", "--size", "128x96",
                           "--fps", fps))
    assert "fps" in line


def test_a_bug_is_one_line_and_debug_gives_the_traceback(tmp_path, monkeypatch):
    import flowportrait.pipeline as pipeline

    def broken(*a, **k):
        return {}["no such key"]  # a programming error, not the user's

    monkeypatch.setattr(pipeline, "fit_field", broken)
    p = tmp_path / "f.flo"
    write_flow(p, np.zeros((6, 8, 2), np.float32))
    line = _error_line(cli("fit", p), code=1)
    assert "internal error" in line and "bug" in line and "KeyError" in line and "--debug" in line
    res = cli("--debug", "fit", p)
    assert isinstance(res.exception, KeyError)  # the traceback, as asked


def test_damaged_image_in_a_frame_folder_is_skipped_and_counted(tmp_path):
    d = tmp_path / "frames"
    d.mkdir()
    frames = _texture(n=8)
    for k, f in enumerate(frames):
        cv2.imwrite(str(d / f"{k:02d}.png"), f)
    good = (d / "04.png").read_bytes()
    (d / "04.png").write_bytes(good[: len(good) // 2])  # truncated in the middle of the folder
    out = tmp_path / "out"
    res = cli("detect", d, "--out", out, *SMALL)
    assert res.exit_code == 0, res.output
    assert "warning:" in res.stderr and "1 damaged frame(s) skipped" in res.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "complete" and summary["skipped_frames"] == 1
    assert summary["frames"] == 7 and "04.png" in summary["warnings"][0] and "input frame 4" in summary["warnings"][0]
    rows = (out / "frames.csv").read_text().splitlines()
    assert len(rows) == 1 + 7


def test_damaged_flow_file_in_a_flow_folder_is_skipped_and_counted(tmp_path):
    d = tmp_path / "flows"
    d.mkdir()
    for k in range(5):
        write_flow(d / f"{k:02d}.flo", np.full((24, 32, 2), 0.5, np.float32))
    (d / "02.flo").write_bytes((d / "02.flo").read_bytes()[:100])
    out = tmp_path / "out"
    res = cli("detect", d, "--out", out, "--quiet", "--no-plots", "--set", "block=4", "--set", "window=5")
    assert res.exit_code == 0, res.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["skipped_frames"] == 1 and "02.flo" in summary["warnings"][0]
    assert summary["frames"] == 5  # 4 flows read: 5 frames


def _run(args, **kw):
    env = dict(os.environ)
    env.pop("OPENCV_FFMPEG_LOGLEVEL", None)
    env.pop("OPENCV_LOG_LEVEL", None)
    return subprocess.run([sys.executable, "-m", "flowportrait", *map(str, args)], capture_output=True, text=True,
                          errors="replace", env=env, timeout=300, **kw)


@pytest.mark.slow
def test_ffmpeg_noise_stays_off_the_terminal_unless_debug(tmp_path):
    video = _damage_middle(_video(tmp_path / "v.mp4", "mp4v"))
    args = ["detect", video, "--out", tmp_path / "out", *SMALL]
    quiet = _run(args)
    assert quiet.returncode == 0, quiet.stderr
    assert [ln for ln in quiet.stderr.splitlines() if ln.strip() and not ln.startswith("warning:")] == []
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["skipped_frames"] >= 1  # the damaged frames, counted; the run went on past them
    assert summary["frames"] + summary["skipped_frames"] == 30
    loud = _run(["--debug", *args])
    assert "@ 0x" in loud.stderr  # FFmpeg's own lines ("[mpeg4 @ 0x...] ...") are there with --debug
    # a file that is no video at all: one line, no FFmpeg chatter
    bad = tmp_path / "bad.mp4"
    bad.write_bytes(video.read_bytes()[:300])
    res = _run(["detect", bad, "--out", tmp_path / "o2", *SMALL])
    assert res.returncode == 2
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"error: {bad}: "), res.stderr
