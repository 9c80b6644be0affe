"""The optional learned reference (detect/learn.py, `flowportrait learn`, `detect --reference`).

Truth: synthetic crowd-escape scenes with a known onset frame; the normal part
of one scene is the footage learned from, another scene's onset the anomaly.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from flowportrait.detect import Detector, get_preset
from flowportrait.detect.learn import learn_reference, load_reference
from flowportrait.errors import FlowPortraitError, InputError
from flowportrait.synthetic.scenes import make_scene

FPS = 30.0


def write_frames(folder, frames):
    folder.mkdir(parents=True, exist_ok=True)
    for i, f in enumerate(frames):
        cv2.imwrite(str(folder / f"{i:05d}.png"), f)
    return folder


@pytest.fixture(scope="module")
def learned(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("learn")
    normal = make_scene("escape", n_frames=240, seed=5)
    onset = normal.info["onset"]
    src = write_frames(tmp / "normal", normal.frames[: onset - 1])
    out = tmp / "scene.npz"
    meta = learn_reference([src], out, config="default", flow="dis", fps=FPS)
    return out, meta, onset


def test_learn_writes_every_normal_frame(learned):
    out, meta, onset = learned
    assert meta["frames_seen"] == onset - 1 and meta["frames_kept"] == onset - 2  # frame 0 has no flow
    rows, meta2 = load_reference(out, get_preset("default"))
    assert meta2 == meta and len(rows["mag"]) == meta["frames_kept"]


def test_learned_reference_detects_an_anomaly_before_a_warm_up_could(learned):
    out, _, _ = learned
    sc = make_scene("escape", n_frames=240, seed=6)
    start = sc.info["onset"] - 15  # the escape begins half a second into the stream
    frames = sc.frames[start:]
    cfg = get_preset("default")
    plain = [r.anomaly for r in map(Detector(cfg, flow="dis", fps=FPS).update, frames)]
    with_ref = [r.anomaly for r in map(Detector(cfg, flow="dis", fps=FPS, reference=out).update, frames)]
    warm = round(cfg.warmup_s * FPS)
    assert not any(plain[:warm])  # the training-free default cannot decide during its warm-up
    assert any(with_ref[15:warm]) and not any(with_ref[:15])


def test_a_reference_that_does_not_fit_is_refused(learned, tmp_path):
    out, _, _ = learned
    with pytest.raises(InputError, match="learned with block = 8"):
        Detector(get_preset("default", block=4), reference=out)
    with pytest.raises(FlowPortraitError, match="scene scorer"):
        Detector("thesis", reference=out)
    bad = tmp_path / "x.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(InputError, match="not a reference file"):
        load_reference(bad)
    with pytest.raises(InputError, match="does not exist"):
        load_reference(tmp_path / "missing.npz")


def _cli(*args):
    from click.testing import CliRunner

    from flowportrait.cli.main import _register_commands, cli as group

    _register_commands()
    return CliRunner().invoke(group, [str(a) for a in args], catch_exceptions=True)


def test_learn_and_detect_reference_on_the_command_line(learned, tmp_path):
    out, meta, _ = learned
    src = meta["inputs"][0]
    res = _cli("learn", src, "--out", tmp_path / "cli.npz", "--flow", "dis", "--fps", FPS, "--quiet")
    assert res.exit_code == 0, res.output
    assert f"learned {meta['frames_kept']} normal frames" in res.output
    res = _cli("detect", src, "--out", tmp_path / "run", "--flow", "dis", "--fps", FPS, "--quiet", "--no-plots",
               "--no-report", "--reference", tmp_path / "cli.npz")
    assert res.exit_code == 0, res.output
    import json

    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["parameters"]["reference"]["frames"] == meta["frames_kept"]
    assert summary["anomalous_frames"] == 0  # the footage it learned from is normal
    res = _cli("detect", src, "--out", tmp_path / "run2", "--quiet", "--reference", tmp_path / "missing.npz")
    assert res.exit_code == 2 and "does not exist" in res.output
