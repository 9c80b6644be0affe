"""Parallel execution: ``detect --threads`` and ``evaluate --workers`` / ``--scheduler``.

The truth is the serial run: a threaded detection must write the very same
bytes, and an evaluation over several processes (or a Dask cluster) the very
same scores and metrics, as the run that does everything in turn on one core.
The inputs are the package's synthetic escape scenes written as MJPG videos.
"""

from __future__ import annotations

import csv
import hashlib
import json
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from flowportrait.cli.main import _register_commands, cli
from flowportrait.detect.run import run_detection
from flowportrait.errors import FlowPortraitError, InputError, MissingOptionalDependency
from flowportrait.evaluate.runner import evaluate
from flowportrait.synthetic.scenes import make_scene, write_scene

_register_commands()

SIZE = (160, 120)


@pytest.fixture(scope="module")
def scene_video(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("scene")
    return write_scene(make_scene("escape", n_frames=70, size=SIZE, seed=3), d)["video"]


@pytest.fixture(scope="module")
def csv_dataset(tmp_path_factory) -> Path:
    """Three escape scenes of different lengths, labelled by the scenes' own labels."""
    d = tmp_path_factory.mktemp("corpus")
    rows = []
    for k, n in enumerate((60, 75, 66)):
        p = write_scene(make_scene("escape", n_frames=n, size=SIZE, seed=10 + k), d / f"clip{k}")
        with open(p["labels"], newline="") as fh:
            labels = [int(r["label"] or 0) for r in csv.DictReader(fh)]
        rows += [[f"clip{k}/video.avi", i, v] for i, v in enumerate(labels)]
    with open(d / "labels.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["video", "frame", "label"])
        w.writerows(rows)
    return d


def _digest(frame) -> str:
    return hashlib.sha1(np.ascontiguousarray(frame).tobytes()).hexdigest()


# --------------------------------------------------------------------------- detect --threads
def test_threaded_detection_writes_the_serial_bytes(scene_video, tmp_path):
    seen = {}
    for threads in (1, 2, 3):
        frames = []
        r = run_detection(scene_video, tmp_path / f"t{threads}", threads=threads,
                          on_frame=lambda res, fr, frames=frames: frames.append((res.frame, _digest(fr))))
        assert r.status == "complete" and r.n_frames == 70
        assert r.summary["threads"] == threads
        seen[threads] = frames
    assert [f for f, _ in seen[1]] == list(range(70))
    for threads in (2, 3):
        for name in ("frames.csv", "windows.jsonl"):
            assert (tmp_path / f"t{threads}" / name).read_bytes() == (tmp_path / "t1" / name).read_bytes(), name
        assert seen[threads] == seen[1]  # the overlay hook gets the same frames, in order
    # the identity is not vacuous: the escape is scored
    scores = np.loadtxt(tmp_path / "t1" / "frames.csv", delimiter=",", skiprows=1, usecols=2)
    assert scores.max() > 0


def test_threaded_detection_stops_at_max_frames_and_keeps_valid_files(scene_video, tmp_path):
    before = (cv2.getNumThreads(), sys.getswitchinterval())
    r = run_detection(scene_video, tmp_path / "o", threads=2, max_frames=9)
    assert (cv2.getNumThreads(), sys.getswitchinterval()) == before  # the process's settings are given back
    assert r.n_frames == 9
    with open(tmp_path / "o" / "frames.csv", newline="") as fh:
        assert [int(row["frame"]) for row in csv.DictReader(fh)] == list(range(9))
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["frames"] == 9


def test_threaded_detection_raises_the_serial_error_at_the_same_frame(tmp_path):
    from skimage import data

    tex = data.camera()[:120, :160]
    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(6):
        img = np.roll(tex, i, axis=1)
        if i == 4:
            img = img[:100]
        cv2.imwrite(str(folder / f"{i:03d}.png"), img)
    messages = []
    for threads in (1, 2, 3):
        rows = []
        with pytest.raises(InputError) as exc:
            run_detection(folder, None, threads=threads, on_frame=lambda res, fr, rows=rows: rows.append(res.frame))
        messages.append(str(exc.value))
        assert rows == [0, 1, 2, 3]
    assert len(set(messages)) == 1 and "all frames must have one size" in messages[0]


def test_detect_threads_option(scene_video, tmp_path):
    res = CliRunner().invoke(cli, ["detect", str(scene_video), "--out", str(tmp_path / "o"), "--threads", "2",
                                   "--quiet", "--no-plots"], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    assert json.loads((tmp_path / "o" / "summary.json").read_text())["threads"] == 2
    res = CliRunner().invoke(cli, ["detect", str(scene_video), "--threads", "0"])
    assert res.exit_code == 2 and "--threads must be >= 1" in res.output
    with pytest.raises(InputError, match="threads must be >= 1"):
        run_detection(scene_video, None, threads=0)


# --------------------------------------------------------------------------- evaluate --workers
def _comparable(res) -> dict:
    """metrics.json without what depends on the run's machine time and place."""
    doc = res.to_json()
    doc.pop("timings")
    for v in doc["per_sequence"].values():
        v.pop("seconds")
    return doc


@pytest.fixture(scope="module")
def serial_eval(csv_dataset, tmp_path_factory):
    return evaluate("csv", csv_dataset, flow="dis", use_cache=False, plots=False, workers=1,
                    out_dir=tmp_path_factory.mktemp("serial"))


def test_workers_give_the_serial_metrics_and_share_the_cache(csv_dataset, serial_eval, tmp_path):
    lines = []
    par = evaluate("csv", csv_dataset, flow="dis", cache_dir=tmp_path / "cache", plots=False, workers=2,
                   out_dir=tmp_path / "o", echo=lines.append)
    assert [s.name for s in par.sequences] == [s.name for s in serial_eval.sequences]
    for a, b in zip(par.sequences, serial_eval.sequences):
        np.testing.assert_array_equal(a.scores, b.scores)
        np.testing.assert_array_equal(a.anomaly, b.anomaly)
        np.testing.assert_array_equal(a.baseline, b.baseline)
    assert _comparable(par) == _comparable(serial_eval)
    assert sorted(line.split(":")[0] for line in lines) == sorted(s.name for s in par.sequences)  # one per clip
    assert par.timings["workers"] == 2
    assert set(par.paths["scores"]) == {s.name for s in par.sequences}
    assert all(p.is_file() for p in par.paths["scores"].values())  # written as each clip finished
    # the workers wrote the one cache: a rerun computes no flow, in turn or side by side
    again = evaluate("csv", csv_dataset, flow="dis", cache_dir=tmp_path / "cache", plots=False, workers=2)
    assert {s.flow_source for s in again.sequences} == {"cache"}
    for a, b in zip(again.sequences, serial_eval.sequences):
        np.testing.assert_array_equal(a.scores, b.scores)


def test_dask_local_cluster_gives_the_serial_metrics(csv_dataset, serial_eval, tmp_path):
    pytest.importorskip("distributed")
    par = evaluate("csv", csv_dataset, flow="dis", use_cache=False, plots=False, scheduler="local", workers=2)
    assert par.timings["scheduler"] == "local"
    assert _comparable(par) == _comparable(serial_eval)
    for a, b in zip(par.sequences, serial_eval.sequences):
        np.testing.assert_array_equal(a.scores, b.scores)


def test_scheduler_without_dask_is_a_clear_error(csv_dataset, monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import fails as when it is not installed
    with pytest.raises(MissingOptionalDependency, match=r"flowportrait\[dask\]"):
        evaluate("csv", csv_dataset, flow="dis", use_cache=False, plots=False, scheduler="local")
    res = CliRunner().invoke(cli, ["evaluate", "csv", str(csv_dataset), "--scheduler", "local", "--no-cache",
                                   "--out", str(tmp_path / "o")])
    assert res.exit_code == 2
    assert res.output.strip().splitlines()[-1].startswith("error:") and "flowportrait[dask]" in res.output


@pytest.mark.parametrize("kw, message", [({"workers": 0}, "`workers` must be an int >= 1"),
                                         ({"scheduler": " "}, "`scheduler` must be a Dask scheduler address")])
def test_bad_parallel_options(csv_dataset, kw, message, tmp_path):
    with pytest.raises(FlowPortraitError, match=message):
        evaluate("csv", csv_dataset, flow="dis", use_cache=False, plots=False, **kw)
    if "workers" in kw:
        res = CliRunner().invoke(cli, ["evaluate", "csv", str(csv_dataset), "--workers", "0",
                                       "--out", str(tmp_path / "o")])
        assert res.exit_code == 2 and "--workers must be >= 1" in res.output


def test_a_workers_error_reaches_the_caller_as_in_the_serial_run(csv_dataset, tmp_path):
    """A clip whose table lists more frames than its video holds: the worker's error, word for word."""
    table = tmp_path / "labels.csv"
    rows = (csv_dataset / "labels.csv").read_text().splitlines()
    extra = [f"clip1/video.avi,{75 + i},1" for i in range(3)]  # clip1 has 75 frames
    table.write_text("\n".join(rows + extra) + "\n")
    for k in ("clip0", "clip1", "clip2"):
        (tmp_path / k).symlink_to(csv_dataset / k)
    messages = []
    for workers in (1, 2):
        with pytest.raises(InputError) as exc:
            evaluate("csv", table, flow="dis", use_cache=False, plots=False, workers=workers)
        messages.append(str(exc.value))
    assert messages[0] == messages[1] and "lists 78" in messages[0]


def test_a_missing_flow_backend_is_said_before_any_worker_starts(csv_dataset, monkeypatch):
    import flowportrait.evaluate.parallel as par

    monkeypatch.setattr(par, "_context", lambda: pytest.fail("a worker was started"))
    with pytest.raises(FlowPortraitError, match="unknown flow method|must be"):
        evaluate("csv", csv_dataset, flow="dis", flow_params={"preset": "warp"}, use_cache=False, plots=False,
                 workers=2)
