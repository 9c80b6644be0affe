"""Mutation fuzzing of every reader, parser and ``flowportrait`` command.

    python benchmarks/fuzz.py N [--seed S] [--workers W] [--subprocess-every K] [--json OUT]

Seed files are generated in a scratch folder (flows in every format, small
videos, frame and flow folders, config files, a real run's ``summary.json``,
label tables, UMN/UCSD/CSV dataset layouts) and, where present, small real
files from ``../shared/data`` (ground-truth ``.flo`` files, real video frames,
real video files, UMN's ``clips.csv``) are used as seeds in place: they are read,
never copied into the repository. Input ``i`` picks a target round-robin,
mutates one of its seeds (flipped bytes, truncation, extreme header values, NaN
and inf written into float fields, damaged ``.npy`` header text, damaged CSV /
JSON / TOML / MATLAB text, odd option strings) and runs it:

- reader targets call the library (``read_flow`` then ``fit_field`` and
  ``Detector.update_flow``, ``open_source`` and a full pass, the config,
  label and dataset loaders, the option parsers);
- CLI targets run a ``flowportrait`` command in-process (click's CliRunner)
  and, every K-th one, as a real subprocess whose stderr must hold nothing
  but ``error:``/``warning:`` lines.

A *crash* is an exception that is not a ``FlowPortraitError`` (reader
targets), an exit status other than 0/2, a traceback or an "internal error"
line (CLI targets), a hang (over 60 s), or a worker process killed by a signal.
*Noise* is anything a C library wrote to descriptor 2. The script prints the
inputs tried, the crashes (with the input saved under the scratch folder so it
can be replayed) and a per-target table. Exit status 1 when anything crashed.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("FLOWPORTRAIT_DATA", REPO.parent / "shared" / "data"))
if not SHARED.is_dir():
    SHARED = Path("/work/shared/data")

H, W = 48, 64  # seed frame size: small, so that a command on it runs in well under a second


# --------------------------------------------------------------------------- seeds
def _frames(n: int, *, real: np.ndarray | None = None) -> list[np.ndarray]:
    """Textured frames moving right 1 px per frame (real texture when given)."""
    rng = np.random.default_rng(0)
    base = real if real is not None else (rng.random((H + 8, W + 8 + n)) * 255).astype(np.uint8)
    import cv2

    base = cv2.GaussianBlur(base, (0, 0), 1.0)
    return [np.ascontiguousarray(base[4:4 + H, n - k:n - k + W]) for k in range(n)]


def _real_texture() -> np.ndarray | None:
    """A real frame from the shared data (UMN), cropped; None when absent."""
    import cv2

    for p in sorted((SHARED / "umn-unusual-crowd").glob("scene*/*.avi"))[:1]:
        cap = cv2.VideoCapture(str(p))
        ok, fr = cap.read()
        cap.release()
        if ok:
            g = cv2.cvtColor(fr, cv2.COLOR_BGR2GRAY)
            return np.ascontiguousarray(g[60:60 + H + 8, 100:100 + W + 8 + 12])
    return None


def _write_video(path: Path, frames, fourcc: str, fps: float = 30.0) -> None:
    import cv2

    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps, (W, H), isColor=False)
    for f in frames:
        vw.write(f)
    vw.release()


def _analytic_flow(kind: int) -> np.ndarray:
    y, x = np.mgrid[0:24, 0:32].astype(np.float32)
    cx, cy = 15.5, 11.5
    A = [np.array([[0, -0.1], [0.1, 0]]), np.array([[0.1, 0], [0, 0.1]]), np.array([[0.1, 0.05], [0.02, -0.1]])][kind % 3]
    dx = A[0, 0] * (x - cx) + A[0, 1] * (y - cy)
    dy = A[1, 0] * (x - cx) + A[1, 1] * (y - cy)
    return np.stack([dx, dy], axis=-1).astype(np.float32)


def build_seeds(root: Path) -> dict:
    """Write every seed file under ``root``; return {target: [seed paths]} and the fixed layouts."""
    import cv2

    from flowportrait.io.flowfile import write_flow

    root.mkdir(parents=True, exist_ok=True)
    s: dict[str, list] = {}
    flows = [_analytic_flow(k) for k in range(3)]
    flows[2][3:6, 4:9] = np.nan
    fl = root / "flows"
    fl.mkdir(exist_ok=True)
    for k, f in enumerate(flows):
        for ext in (".flo", ".npy", ".png"):
            write_flow(fl / f"f{k}{ext}", f)
    with open(fl / "v2.npy", "wb") as fh:  # a version 2.0 header
        np.lib.format.write_array(fh, flows[0], version=(2, 0))
    np.save(fl / "f64.npy", flows[1].astype(np.float64))
    np.save(fl / "f16.npy", flows[1].astype(np.float16))
    real_flo = sorted((SHARED / "flow-gt-synthetic" / "mmflow_testdata").glob("*.flo"))
    s["flo"] = [fl / "f0.flo", fl / "f1.flo", fl / "f2.flo", *real_flo]
    s["npy"] = [fl / "f0.npy", fl / "f2.npy", fl / "v2.npy", fl / "f64.npy", fl / "f16.npy"]
    s["kitti_png"] = [fl / "f0.png", fl / "f2.png"]

    tex = _real_texture()
    frames = _frames(12)
    vids = root / "videos"
    vids.mkdir(exist_ok=True)
    _write_video(vids / "syn.avi", frames, "MJPG")
    _write_video(vids / "syn.mp4", frames, "mp4v")
    _write_video(vids / "ffv1.avi", frames, "FFV1")
    s["video"] = [vids / "syn.avi", vids / "syn.mp4", vids / "ffv1.avi"]
    if tex is not None:
        _write_video(vids / "real.avi", _frames(12, real=tex), "MJPG")
        s["video"].append(vids / "real.avi")
    real_videos = [p for p in [SHARED / "ordinary-videos" / "tree.avi", SHARED / "ordinary-videos" / "box.mp4"]
                   if p.is_file()]
    s["real_video"] = real_videos or [vids / "syn.avi"]

    # frame folders: one image of the folder is the mutated one
    ff = root / "frame_folder"
    ff.mkdir(exist_ok=True)
    src_frames = _frames(6, real=tex)
    for k, f in enumerate(src_frames):
        cv2.imwrite(str(ff / f"{k:03d}.png"), f)
    cv2.imwrite(str(ff / "jpg.jpg"), src_frames[0])
    cv2.imwrite(str(ff / "tif.tif"), src_frames[0])
    cv2.imwrite(str(ff / "bmp.bmp"), src_frames[0])
    s["frame_image"] = [ff / "002.png", ff / "jpg.jpg", ff / "tif.tif", ff / "bmp.bmp"]
    kitti = SHARED / "kitti-odometry-gray-sample" / "image_l"
    s["frame_image"] += sorted(kitti.glob("*.png"))[:2] if kitti.is_dir() else []
    s["_frame_folder"] = [ff / f"{k:03d}.png" for k in range(6)]

    # config files, a real run's summary.json
    cfgd = root / "configs"
    cfgd.mkdir(exist_ok=True)
    (cfgd / "c.json").write_text(json.dumps({
        "preset": "default", "masks": [[0, 0, 10, 8]], "fps": 30, "resize": [64, 48],
        "detector": {"predict_every": 1, "window": 5, "block": 4}, "flow": {"name": "dis", "params": {"preset": "ultrafast"}}}))
    (cfgd / "c.toml").write_text('preset = "thesis"\nmasks = [[0, 0, 10, 8]]\nfps = 25\n[detector]\nblock = 4\n'
                                 'window = 5\naverage = 2\npredict_every = 2\n[flow]\nname = "farneback"\n')
    from flowportrait.detect.run import run_detection

    run_detection(vids / "syn.avi", root / "run", config=_small_config(), flow="dis", max_frames=8)
    shutil.copy(root / "run" / "summary.json", cfgd / "summary.json")
    s["_run_dir"] = [root / "run"]
    s["config"] = [cfgd / "c.json", cfgd / "c.toml", cfgd / "summary.json"]

    # labels
    lab = root / "labels"
    lab.mkdir(exist_ok=True)
    (lab / "labels.csv").write_text("frame,label\n" + "".join(f"{i},{int(i >= 6)}\n" for i in range(12)))
    (lab / "nohdr.csv").write_text("".join(f"{i},{int(i % 5 == 0)}\n" for i in range(12)))
    s["labels"] = [lab / "labels.csv", lab / "nohdr.csv"]

    # UMN layout: tiny videos, our clips.csv and the real one's text
    umn = root / "umn"
    (umn / "scene1").mkdir(parents=True, exist_ok=True)
    _write_video(umn / "scene1" / "train1.avi", _frames(8), "MJPG")
    _write_video(umn / "scene1" / "test1.avi", _frames(6), "MJPG")
    (umn / "clips.csv").write_text(
        "umn_clip,scene,normal_file,normal_frames,onset_file,onset_frames,burned_label_first,"
        "burned_label_last,thirdparty_gt_start,thirdparty_gt_end\n1,lawn,scene1/train1.avi,8,scene1/test1.avi,6,2,5,10,13\n")
    s["clips"] = [umn / "clips.csv"]
    if (SHARED / "umn-unusual-crowd" / "clips.csv").is_file():
        s["clips"].append(SHARED / "umn-unusual-crowd" / "clips.csv")

    # UCSD layout: TestNNN folders of tif frames and the MATLAB ground truth
    ucsd = root / "ucsd" / "UCSDped1" / "Test"
    for t in (1, 2):
        d = ucsd / f"Test{t:03d}"
        d.mkdir(parents=True, exist_ok=True)
        for k, f in enumerate(_frames(6)):
            cv2.imwrite(str(d / f"{k + 1:03d}.tif"), f)
    (ucsd / "UCSDped1.m").write_text("TestDataset = struct('gt', []);\n% ground truth\n"
                                     "TestDataset.gt{1} = [2:4];\nTestDataset.gt{2} = [1:2, 5:6];\n")
    s["ucsd_m"] = [ucsd / "UCSDped1.m"]

    # CSV dataset: video,frame,label
    cd = root / "csvdata"
    cd.mkdir(exist_ok=True)
    _write_video(cd / "a.avi", _frames(8), "MJPG")
    (cd / "table.csv").write_text("video,frame,label,scene\n" + "".join(f"a.avi,{i},{int(i >= 5)},s\n" for i in range(8)))
    s["csv_table"] = [cd / "table.csv"]

    # KITTI odometry layout: image_0/ frames, poses.txt, calib.txt, times.txt (real text when present)
    kd = root / "kitti"
    (kd / "image_0").mkdir(parents=True, exist_ok=True)
    for k, f in enumerate(_frames(4, real=tex)):
        cv2.imwrite(str(kd / "image_0" / f"{k:06d}.png"), f)
    real_k = SHARED / "kitti-odometry-00"
    poses = [ln for ln in (real_k / "poses.txt").read_text().splitlines()[:4]] if (real_k / "poses.txt").is_file() \
        else [" ".join(map(str, [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0.8 * k])) for k in range(4)]
    (kd / "poses.txt").write_text("\n".join(poses) + "\n")
    calib = (real_k / "calib.txt").read_text() if (real_k / "calib.txt").is_file() else \
        "P0: 60 0 32 0 0 60 24 0 0 0 1 0\n"
    (kd / "calib.txt").write_text(calib)
    (kd / "times.txt").write_text("".join(f"{0.1 * k:.6e}\n" for k in range(4)))
    s["kitti_text"] = [kd / "poses.txt", kd / "calib.txt", kd / "times.txt"]

    # flow folder
    fd = root / "flow_folder"
    fd.mkdir(exist_ok=True)
    for k in range(4):
        write_flow(fd / f"{k:03d}.flo", _analytic_flow(k))
    s["_flow_folder"] = [fd / f"{k:03d}.flo" for k in range(4)]
    return {k: [str(p) for p in v] for k, v in s.items()}


def _small_config():
    from flowportrait.detect.presets import get_preset

    return get_preset("default").replace(block=4, window=5, stride=5)


# --------------------------------------------------------------------------- mutations
_INTERESTING32 = [0, 1, -1, 2**31 - 1, -(2**31), 2**16, 65535, 100_001, 0x7F7FFFFF]
_INTERESTING_F32 = [float("nan"), float("inf"), -float("inf"), 1e30, -1e30, 1e10, 3.4e38, 0.0, -0.0, 1e-45]


def mutate_bytes(data: bytes, rng: random.Random, *, header: int = 64) -> bytes:
    """One to three random byte-level mutations, biased towards the header."""
    b = bytearray(data)
    header = max(header, 1)
    for _ in range(rng.choice((1, 1, 2, 3))):
        n = len(b)
        op = rng.randrange(10)
        pos = (rng.randrange(min(n, header)) if rng.random() < 0.5 else rng.randrange(n)) if n else 0
        if op == 0 and n:  # bit flips
            for _ in range(rng.randint(1, 8)):
                k = rng.randrange(n)
                b[k] ^= 1 << rng.randrange(8)
        elif op == 1 and n:  # random bytes
            for _ in range(rng.randint(1, 32)):
                b[rng.randrange(n)] = rng.randrange(256)
        elif op == 2:  # truncate
            del b[rng.randrange(n + 1) if n else 0:]
        elif op == 3:  # append junk
            b += bytes(rng.randrange(256) for _ in range(rng.randint(1, 64)))
        elif op == 4 and n >= 4:  # extreme int32
            k = min(pos, n - 4)
            b[k:k + 4] = struct.pack("<i", rng.choice(_INTERESTING32))
        elif op == 5 and n >= 4:  # extreme float32 (NaN, inf, huge)
            k = min(pos, n - 4) & ~3
            for _ in range(rng.randint(1, 16)):
                b[k:k + 4] = struct.pack("<f", rng.choice(_INTERESTING_F32))
                k = rng.randrange(max(n - 4, 1)) & ~3
        elif op == 6 and n > 8:  # delete a chunk
            a = rng.randrange(n)
            del b[a:a + rng.randint(1, min(4096, n))]
        elif op == 7 and n > 8:  # duplicate a chunk
            a = rng.randrange(n)
            chunk = b[a:a + rng.randint(1, 512)]
            k = rng.randrange(n)
            b[k:k] = chunk
        elif op == 8 and n:  # zero a range
            a = rng.randrange(n)
            m = rng.randint(1, 256)
            b[a:a + m] = bytes(len(b[a:a + m]))
        elif op == 9 and n:  # 0xff a range
            a = rng.randrange(n)
            m = rng.randint(1, 64)
            b[a:a + m] = b"\xff" * len(b[a:a + m])
    return bytes(b)


_NPY_TOKENS = ["(", ")", "'", '"', "{", "}", ",", ":", "[", "]", "\\", "\x00", "\n", "1e999", "-1", "0",
               "999999999", "'<f8'", "'<i4'", "'O'", "'|V8'", "True", "None", "lambda", "#", "1+", "((((", "'''",
               "'descr'", "'shape'", "(3,)", "(0, 4, 2)", "(2, 2, 2, 2)", "2**64", "\xff"]


def mutate_npy(data: bytes, rng: random.Random) -> bytes:
    """Damage the text of an ``.npy`` header (where numpy's own parser raises odd errors)."""
    if rng.random() < 0.35:
        return mutate_bytes(data, rng, header=128)
    try:
        hlen = struct.unpack("<H", data[8:10])[0] if data[6] == 1 else struct.unpack("<I", data[8:12])[0]
        start = 10 if data[6] == 1 else 12
    except (IndexError, struct.error):
        return mutate_bytes(data, rng)
    head = bytearray(data[start:start + hlen])
    for _ in range(rng.randint(1, 4)):
        tok = rng.choice(_NPY_TOKENS).encode("latin1")
        k = rng.randrange(len(head) + 1)
        if rng.random() < 0.5:
            head[k:k + rng.randint(0, 6)] = tok
        else:
            head[k:k] = tok
    if rng.random() < 0.7:  # keep the header length field consistent, sometimes
        pad = (-(start + len(head))) % 64
        head = head + b" " * pad
        lenfield = struct.pack("<H", len(head)) if data[6] == 1 and len(head) < 65536 else struct.pack("<I", len(head))
        if data[6] != 1 or len(head) < 65536:
            return data[:8] + lenfield + bytes(head) + data[start + hlen:]
    return data[:start] + bytes(head) + data[start + hlen:]


_TEXT_VALUES = ["", "-1", "0", "1e400", "-1e400", "nan", "NaN", "inf", "99999999999999999999", "1.5", "abc",
                "\x00", "\"", "'", ",", ";", "[", "]", "{", "}", "=", ":", "\\", "\n", "\r", "\ufeff", "é", "\udcff",
                "2147483648", "-2147483649", "1:0", "5:3:1", "0:0:5", "1::", "[]", "{}", "null", "true", "1e-400",
                "9" * 5000, "a" * 300]


def mutate_text(data: bytes, rng: random.Random) -> bytes:
    """Text-aware damage: numbers replaced by extreme ones, punctuation, lines, encodings."""
    if rng.random() < 0.15:
        return mutate_bytes(data, rng, header=len(data))
    text = data.decode("utf-8", "replace")
    import re

    for _ in range(rng.randint(1, 3)):
        op = rng.randrange(7)
        if op == 0:  # a number -> an extreme value
            nums = list(re.finditer(r"-?\d+(\.\d+)?", text))
            if nums:
                m = rng.choice(nums)
                text = text[:m.start()] + rng.choice(_TEXT_VALUES) + text[m.end():]
        elif op == 1:  # insert a token
            k = rng.randrange(len(text) + 1)
            text = text[:k] + rng.choice(_TEXT_VALUES) + text[k:]
        elif op == 2:  # delete a span
            if text:
                k = rng.randrange(len(text))
                text = text[:k] + text[k + rng.randint(1, 20):]
        elif op == 3:  # duplicate / drop / swap lines
            lines = text.splitlines(keepends=True)
            if lines:
                i, j = rng.randrange(len(lines)), rng.randrange(len(lines))
                r = rng.randrange(3)
                if r == 0:
                    lines.insert(i, lines[j])
                elif r == 1:
                    del lines[i]
                else:
                    lines[i], lines[j] = lines[j], lines[i]
                text = "".join(lines)
        elif op == 4:  # truncate
            text = text[:rng.randrange(len(text) + 1)]
        elif op == 5:  # a word -> another one
            words = list(re.finditer(r"[A-Za-z_]+", text))
            if words:
                m = rng.choice(words)
                text = text[:m.start()] + rng.choice(["x", "", "preset", "detector", "thesis", "gt", "TestDataset",
                                                       "frame", "label", "video", "None", "block", "window"]) + text[m.end():]
        else:  # many rows (a long file)
            lines = text.splitlines(keepends=True)
            if lines:
                text = text + "".join(rng.choice(lines) for _ in range(rng.randint(1, 200)))
    out = text.encode("utf-8", "surrogateescape" if rng.random() < 0.5 else "replace") if True else b""
    if rng.random() < 0.05:
        out = out + b"\xff\xfe\x80"
    return out


_OPTION_VALUES = ["", "0", "-1", "1e400", "nan", "inf", "abc", "1,2,3", "1,2,3,4,5", "0,0,0,0", "0,0,1,1",
                  "-5,0,10,10", "0,0,99999,99999", "9999999999,0,1,1", "1x1", "0x10", "10x0", "99999x99999",
                  "64X48", " 32 x 24 ", "x", "1.5x2", "32x24x2", "١٢x٣٤", "window=0", "window=-3", "window=1e9",
                  "block=0", "block=1000", "block=2.5", "window=\"5\"", "nope=1", "=5", "block", "method=xyz",
                  "noise_threshold=nan", "noise_threshold=-1", "average=0", "predict_every=0", "scorer=thesis",
                  "smooth_s=1e308", "reference_s=-0", "confirm_s=inf", "magnitude_ratio=0", "top_fraction=2",
                  "scene_quantile=[1]", "name={}", "flow=\"x\"", "relearn_s=null", "window=true"]


def mutate_option(rng: random.Random, kind: str) -> str:
    v = rng.choice(_OPTION_VALUES)
    if rng.random() < 0.4:
        v = mutate_text(v.encode(), rng).decode("utf-8", "replace")
    if kind == "mask" and rng.random() < 0.3:
        v = ",".join(str(rng.choice([0, 1, -1, 3, 60, 63, 64, 65, 2**31, 10**20])) for _ in range(4))
    if kind == "resize" and rng.random() < 0.3:
        v = f"{rng.choice([1, 2, 7, 64, 65, 4096, 0, 10**9])}x{rng.choice([1, 3, 48, 49, 4096, 0])}"
    return v.replace("\x00", "")


# --------------------------------------------------------------------------- targets
class Ctx:
    """What a target needs: the seeds, a scratch folder, the rng of this input."""

    def __init__(self, seeds: dict, scratch: Path, rng: random.Random):
        self.seeds, self.scratch, self.rng = seeds, scratch, rng
        self.saved: list[str] = []

    def mutated(self, kind: str, *, how=None, name: str | None = None) -> Path:
        src = Path(self.rng.choice(self.seeds[kind]))
        data = src.read_bytes()
        how = how or (mutate_npy if src.suffix == ".npy" else mutate_text if src.suffix in
                      (".csv", ".json", ".toml", ".m", ".txt") else mutate_bytes)
        out = self.scratch / (name or ("input" + src.suffix))
        out.write_bytes(how(data, self.rng))
        self.saved.append(str(out))
        return out


def _use_flow(flow):
    """The public functions on what a reader returned."""
    from flowportrait import fit_field
    from flowportrait.detect.detector import Detector

    if flow.shape[0] * flow.shape[1] > 600_000:  # a huge (valid) field: reading it was the test
        return
    for method, block in (("lsq", 4), ("irls", 2), ("linear", 4)):
        fit_field(flow, method=method, block=block, **({"rng": 0} if method == "linear" else {}))
    det = Detector(_small_config(), flow="file")
    det.zero_frame()
    det.update_flow(flow)
    det.update_flow(flow)


def t_flow_file(kind: str):
    def run(c: Ctx):
        from flowportrait.io.flowfile import read_flow

        _use_flow(read_flow(c.mutated(kind)))
    run.__name__ = f"read_flow[{kind}]"
    return run


def _iterate(src, limit=40):
    n = 0
    for _ in src:
        n += 1
        if n >= limit:
            break
    src.close()


def t_video(c: Ctx):
    from flowportrait.io.video import open_source

    p = c.mutated("video")
    _iterate(open_source(p, resize=c.rng.choice([None, "32x24"])))


def t_real_video(c: Ctx):
    from flowportrait.io.video import open_source

    p = c.mutated("real_video", how=lambda d, r: mutate_bytes(d, r, header=4096))
    _iterate(open_source(p), limit=15)


def _folder_with(c: Ctx, base: str, kind: str, folder: str) -> Path:
    d = c.scratch / folder
    if d.exists():
        shutil.rmtree(d)
    d.mkdir()
    files = [Path(p) for p in c.seeds[base]]
    bad = c.rng.randrange(len(files))
    for k, p in enumerate(files):
        if k == bad:
            src = Path(c.rng.choice(c.seeds[kind])) if kind != base else p
            data = src.read_bytes()
            (d / p.name).write_bytes(mutate_npy(data, c.rng) if src.suffix == ".npy" else mutate_bytes(data, c.rng))
        else:
            os.symlink(p, d / p.name)
    return d


def t_frame_folder(c: Ctx):
    from flowportrait.io.video import open_source

    d = _folder_with(c, "_frame_folder", "frame_image", "frames")
    _iterate(open_source(d))


def t_flow_folder(c: Ctx):
    from flowportrait.io.video import open_source

    d = _folder_with(c, "_flow_folder", "_flow_folder", "flowdir")
    src = open_source(d)
    from flowportrait.detect.detector import Detector

    det = Detector(_small_config(), flow="file")
    det.zero_frame()
    for f in src:
        det.update_flow(f)


def t_config(c: Ctx):
    from flowportrait.cli._config import build_run_config

    p = c.mutated("config")
    build_run_config(config_file=p)


def t_labels(c: Ctx):
    from flowportrait.cli.report import read_labels

    read_labels(c.mutated("labels"))


def _dataset_copy(c: Ctx, seed_kind: str, layout: Path, rel: str) -> Path:
    """A copy of a dataset layout (videos linked) with its table/gt file mutated."""
    d = c.scratch / "ds"
    if d.exists():
        shutil.rmtree(d)
    for p in layout.rglob("*"):
        q = d / p.relative_to(layout)
        if p.is_dir():
            q.mkdir(parents=True, exist_ok=True)
        else:
            q.parent.mkdir(parents=True, exist_ok=True)
            os.symlink(p, q)
    target = d / rel
    target.unlink()
    src = Path(c.rng.choice(c.seeds[seed_kind]))
    target.write_bytes(mutate_text(src.read_bytes(), c.rng))
    c.saved.append(str(target))
    return d


def t_clips(c: Ctx):
    from flowportrait.evaluate.datasets import load_umn

    root = Path(c.seeds["clips"][0]).parent
    d = _dataset_copy(c, "clips", root, "clips.csv")
    load_umn(d, labels=c.rng.choice(["onset", "thirdparty"]))


def t_ucsd(c: Ctx):
    from flowportrait.evaluate.datasets import load_ucsd

    root = Path(c.seeds["ucsd_m"][0]).parents[2]
    d = _dataset_copy(c, "ucsd_m", root, "UCSDped1/Test/UCSDped1.m")
    load_ucsd(d / "UCSDped1")


def t_csv_table(c: Ctx):
    from flowportrait.evaluate.datasets import load_csv

    root = Path(c.seeds["csv_table"][0]).parent
    d = _dataset_copy(c, "csv_table", root, "table.csv")
    load_csv(d / "table.csv")


def _kitti_copy(c: Ctx) -> Path:
    root = Path(c.seeds["kitti_text"][0]).parent
    which = c.rng.choice(["poses.txt", "calib.txt", "times.txt", "image"])
    if which == "image":
        d = _dataset_copy(c, "kitti_text", root, "poses.txt")
        (d / "poses.txt").unlink()
        os.symlink(root / "poses.txt", d / "poses.txt")
        img = d / "image_0" / f"{c.rng.randrange(4):06d}.png"
        data = img.read_bytes()
        img.unlink()
        img.write_bytes(mutate_bytes(data, c.rng))
        return d
    d = c.scratch / "ds"
    if d.exists():
        shutil.rmtree(d)
    shutil.copytree(root, d, symlinks=False)
    p = d / which
    p.write_bytes(mutate_text(p.read_bytes(), c.rng))
    c.saved.append(str(p))
    return d


def t_kitti(c: Ctx):
    try:
        from flowportrait.evaluate.kitti import load_kitti
    except ImportError:  # an installation without the KITTI evaluation
        return
    load_kitti(_kitti_copy(c))


def t_options(c: Ctx):
    from flowportrait.cli._config import build_run_config, parse_assignments
    from flowportrait.io.video import build_mask, parse_mask, parse_resize

    kind = c.rng.choice(["mask", "resize", "set"])
    v = mutate_option(c.rng, kind)
    if kind == "mask":
        build_mask((H, W), [parse_mask(v)])
    elif kind == "resize":
        parse_resize(v)
    else:
        build_run_config(overrides=parse_assignments([v], "--set"))


def _run_dir_copy(c: Ctx) -> Path:
    """A copy of a finished detect run with one of its result files damaged."""
    src = Path(c.seeds["_run_dir"][0])
    d = c.scratch / "run"
    if d.exists():
        shutil.rmtree(d)
    d.mkdir()
    names = [p.name for p in sorted(src.iterdir()) if p.is_file() and p.suffix in (".json", ".csv", ".jsonl")]
    bad = c.rng.choice(names)
    for name in names:
        data = (src / name).read_bytes()
        if name == bad:
            data = mutate_text(data, c.rng) if c.rng.random() < 0.7 else mutate_bytes(data, c.rng)
            c.saved.append(str(d / name))
        (d / name).write_bytes(data)
    return d


def t_report(c: Ctx):
    try:
        from flowportrait.report import write_report
    except ImportError:  # an installation without the report
        return
    d = _run_dir_copy(c)
    write_report(d, d / "report.html")


READER_TARGETS = [t_flow_file("flo"), t_flow_file("npy"), t_flow_file("kitti_png"), t_video, t_real_video,
                  t_frame_folder, t_flow_folder, t_config, t_labels, t_clips, t_ucsd, t_csv_table, t_kitti, t_options, t_report]


# CLI targets: (name, function(ctx) -> argv)
def _out(c: Ctx) -> str:
    return str(c.scratch / "out")


def cli_fit(c):
    kind = c.rng.choice(["flo", "npy", "kitti_png"])
    return ["fit", str(c.mutated(kind)), "--method", c.rng.choice(["lsq", "irls", "linear"]),
            "--block", c.rng.choice(["1", "2", "4"])] + (["--json"] if c.rng.random() < 0.5 else [])


def cli_plot_fit(c):
    return ["plot-fit", str(c.mutated(c.rng.choice(["flo", "npy", "kitti_png"]))), "--out", str(c.scratch / "p.png"),
            "--block", "4"]


_DETECT = ["--quiet", "--no-plots", "--no-report", "--flow", "dis", "--max-frames", "8", "--set", "block=4", "--set", "window=5"]


def cli_detect_video(c):
    return ["detect", str(c.mutated("video")), "--out", _out(c), *_DETECT]


def cli_detect_folder(c):
    return ["detect", str(_folder_with(c, "_frame_folder", "frame_image", "frames")), "--out", _out(c), *_DETECT]


def cli_detect_flows(c):
    return ["detect", str(_folder_with(c, "_flow_folder", "_flow_folder", "flowdir")), "--out", _out(c),
            "--quiet", "--no-plots", "--no-report", "--set", "block=4", "--set", "window=5"]


def cli_detect_config(c):
    return ["detect", c.seeds["video"][0], "--out", _out(c), "--quiet", "--no-plots", "--no-report",
            "--max-frames", "6", "--config", str(c.mutated("config"))]


def cli_detect_labels(c):
    argv = ["detect", c.seeds["video"][0], "--out", _out(c), *_DETECT, "--labels", str(c.mutated("labels")), "--plots"]
    return argv if c.rng.random() < 0.2 else [a for a in argv if a != "--no-report"]


def cli_detect_options(c):
    argv = ["detect", c.seeds["video"][0], "--out", _out(c), "--quiet", "--no-plots", "--no-report", "--flow", "dis",
            "--max-frames", "6"]
    for _ in range(c.rng.randint(1, 3)):
        kind = c.rng.choice(["mask", "resize", "set", "flow-param", "fps", "predict-every", "max-frames"])
        argv += [f"--{kind}", mutate_option(c.rng, kind)]
    return argv


def cli_evaluate(c):
    which = c.rng.choice(["umn", "ucsd", "csv"])
    if which == "umn":
        root = _dataset_copy(c, "clips", Path(c.seeds["clips"][0]).parent, "clips.csv")
    elif which == "ucsd":
        root = _dataset_copy(c, "ucsd_m", Path(c.seeds["ucsd_m"][0]).parents[2], "UCSDped1/Test/UCSDped1.m")
        root = root / "UCSDped1"
    else:
        root = _dataset_copy(c, "csv_table", Path(c.seeds["csv_table"][0]).parent, "table.csv") / "table.csv"
    return ["evaluate", which, str(root), "--out", _out(c), "--no-cache", "--no-plots", "--no-report", "--quiet",
            "--flow", "dis", "--set", "block=4", "--set", "window=5"]


def cli_synth(c):
    opts = {"--frames": "60", "--size": "128x96", "--fps": "30", "--seed": "0", "--codec": "MJPG"}
    odd = {"--frames": ["0", "-1", "abc", "1e9", "59", "61", ""], "--size": ["0x0", "1x1", "8x8", "32x2", "abc", "x", "127x96", "129x97"],
           "--fps": ["0", "-1", "nan", "inf", "1e308", "abc"], "--seed": ["-1", "abc", "99999999999999999999"],
           "--codec": ["FFV1", "XVID", "", "abcd", "\u00e9"]}
    for _ in range(c.rng.randint(1, 2)):
        k = c.rng.choice(sorted(odd))
        opts[k] = c.rng.choice(odd[k])
    if opts["--frames"].isdigit() and int(opts["--frames"]) > 61:
        opts["--frames"] = "61"  # a valid but long run would only cost time
    scene = c.rng.choice(["escape", "uturn", "camera_turn", "escape", "x", ""])
    return ["synth", scene, "--out", _out(c)] + [v for kv in opts.items() for v in kv]


def cli_evaluate_kitti(c):
    return ["evaluate", "kitti", str(_kitti_copy(c)), "--out", _out(c), "--no-plots", "--no-report", "--quiet",
            "--flow", "dis", "--resize", "64x48"]


def cli_report(c):
    d = _run_dir_copy(c)
    return ["report", str(d), "--out", str(d / "r.html")]


CLI_TARGETS = [cli_fit, cli_plot_fit, cli_detect_video, cli_detect_folder, cli_detect_flows, cli_detect_config,
               cli_detect_labels, cli_detect_options, cli_evaluate, cli_evaluate_kitti, cli_synth, cli_report]
_KNOWN_COMMANDS = {"fit", "plot-fit", "detect", "evaluate", "synth", "demo", "report"}


def cli_generic_factory(name: str):
    """Any command added later: its argument given a damaged file of every kind, and --config."""
    def run(c):
        kind = c.rng.choice(["flo", "npy", "kitti_png", "video", "config", "labels"])
        p = str(c.mutated(kind))
        forms = [[name, p], [name, p, "--out", _out(c)], [name, "--config", p], [name, p, p]]
        return c.rng.choice(forms)
    run.__name__ = f"cli_{name}"
    return run


#: How many slots of the round-robin schedule a target gets (the slow ones fewer).
WEIGHTS = {"t_real_video": 2, "cli_plot_fit": 1, "cli_synth": 1, "cli_detect_video": 2, "cli_detect_folder": 2,
           "cli_detect_labels": 1, "cli_evaluate": 2, "cli_detect_flows": 2, "t_report": 1, "cli_report": 1, "cli_evaluate_kitti": 2}


def all_targets() -> list:
    """The schedule: every target, each as many times as its weight (default 3)."""
    from flowportrait.cli import main as m

    m._register_commands()
    extra = [cli_generic_factory(n) for n in sorted(set(m.cli.commands) - _KNOWN_COMMANDS)]
    schedule = []
    for t in READER_TARGETS + CLI_TARGETS + extra:
        schedule += [t] * WEIGHTS.get(t.__name__, 3)
    return schedule


def _is_cli(t) -> bool:
    return t.__name__.startswith("cli_")


# --------------------------------------------------------------------------- worker
class Hang(Exception):
    pass


def _alarm(signum, frame):
    raise Hang("no result after 60 s")


def run_one(i: int, seed: int, seeds: dict, scratch: Path, targets, sub_every: int) -> dict:
    from click.testing import CliRunner

    from flowportrait.errors import FlowPortraitError

    t = targets[i % len(targets)]
    rng = random.Random(seed * 1_000_003 + i)
    case = scratch / f"case{i % 4}"
    if case.exists():
        shutil.rmtree(case)
    case.mkdir(parents=True)
    c = Ctx(seeds, case, rng)
    rec = {"i": i, "target": t.__name__, "outcome": "ok", "detail": ""}
    t0 = time.perf_counter()
    signal.alarm(60)
    try:
        if _is_cli(t):
            argv = t(c)
            rec["argv"] = argv
            as_sub = sub_every > 0 and (i // len(targets)) % sub_every == 0
            if as_sub:
                p = subprocess.run([sys.executable, "-m", "flowportrait", *argv], capture_output=True, text=True,
                                   errors="replace", timeout=120, cwd=str(case))
                code, out, err = p.returncode, p.stdout, p.stderr
                rec["via"] = "subprocess"
                bad_lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith(("error:", "warning:", "Usage:", "Try '", "Error: "))]
                if bad_lines:
                    rec["noise"] = bad_lines[:3]
            else:
                res = CliRunner().invoke(_cli(), argv, catch_exceptions=True)
                code, out, err = res.exit_code, res.output, ""
                if res.exception is not None and not isinstance(res.exception, SystemExit):
                    rec.update(outcome="crash", detail="".join(traceback.format_exception(res.exception))[-1500:])
            text = out + err
            if rec["outcome"] == "ok":
                if "Traceback" in text or "internal error" in text or code not in (0, 2):
                    rec.update(outcome="crash", detail=f"exit {code}: {text[-1500:]}")
                elif code == 2:
                    errs = [ln for ln in text.splitlines() if ln.startswith("error:")]
                    rec["outcome"] = "error"
                    rec["detail"] = (errs or text.splitlines()[-1:] or [""])[-1][:300]
        else:
            try:
                t(c)
            except FlowPortraitError as exc:
                rec.update(outcome="error", detail=str(exc)[:300])
                if "\n" in str(exc):
                    rec.update(outcome="crash", detail="multi-line error message: " + str(exc)[:300])
    except Hang as exc:
        rec.update(outcome="crash", detail=f"hang: {exc}")
    except Exception as exc:  # noqa: BLE001 - what the campaign looks for
        frames = traceback.extract_tb(exc.__traceback__)
        in_package = any("/flowportrait/" in f.filename and "benchmarks" not in f.filename for f in frames)
        rec.update(outcome="crash" if in_package else "harness",
                   detail="".join(traceback.format_exception(exc))[-1500:])
    finally:
        signal.alarm(0)
    rec["s"] = round(time.perf_counter() - t0, 3)
    if rec["outcome"] == "crash":
        keep = scratch / "crashes" / f"{i:06d}"
        keep.mkdir(parents=True, exist_ok=True)
        for p in c.saved:
            if Path(p).is_file():
                shutil.copy(p, keep / Path(p).name)
        rec["saved"] = str(keep)
    return rec


_CLI = {}


def _cli():
    if "cli" not in _CLI:
        from flowportrait.cli import main as m

        m._register_commands()
        _CLI["cli"] = m.cli
    return _CLI["cli"]


def worker(args) -> None:
    import faulthandler
    import warnings

    warnings.simplefilter("ignore")
    scratch = Path(args.scratch)
    seeds = json.loads((scratch / "seeds.json").read_text())
    targets = all_targets()
    signal.signal(signal.SIGALRM, _alarm)
    log = open(args.log, "a", buffering=1)
    errlog = scratch / f"stderr-{args.start}.log"
    fd = os.open(errlog, os.O_WRONLY | os.O_CREAT | os.O_APPEND)
    os.dup2(fd, 2)  # whatever a C library prints lands here: noise, attributed per input below
    faulthandler.enable(file=sys.stderr)
    wscratch = scratch / f"w{args.start}"
    for i in range(args.start, args.end):
        log.write(json.dumps({"i": i, "begin": True}) + "\n")
        before = os.fstat(2).st_size
        rec = run_one(i, args.seed, seeds, wscratch, targets, args.subprocess_every)
        grew = os.fstat(2).st_size - before
        if grew > 0:
            rec.setdefault("noise", [f"{grew} bytes on descriptor 2"])
        log.write(json.dumps(rec) + "\n")
    log.close()


# --------------------------------------------------------------------------- parent
def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("n", type=int, help="number of fuzzed inputs")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--subprocess-every", type=int, default=25,
                    help="run every K-th round of CLI inputs as a real subprocess (0: never)")
    ap.add_argument("--scratch", default=None, help="scratch folder [default: a new temporary one]")
    ap.add_argument("--json", dest="json_out", default=None, help="write the per-input records here (JSON lines)")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--start", type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument("--end", type=int, default=0, help=argparse.SUPPRESS)
    ap.add_argument("--log", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        worker(args)
        return 0
    scratch = Path(args.scratch or tempfile.mkdtemp(prefix="flowportrait-fuzz-"))
    scratch.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    seeds = build_seeds(scratch / "seeds")
    (scratch / "seeds.json").write_text(json.dumps(seeds))
    schedule = [t.__name__ for t in all_targets()]
    names = list(dict.fromkeys(schedule))
    print(f"fuzz: {args.n} inputs over {len(names)} targets, seed {args.seed}, scratch {scratch}")
    print(f"seeds: {sum(len(v) for v in seeds.values())} files "
          f"({sum(1 for v in seeds.values() for p in v if str(p).startswith(str(SHARED)))} real ones from {SHARED})")
    # split the inputs between workers; a worker that dies is restarted after the input it died on
    bounds = np.linspace(0, args.n, args.workers + 1).astype(int)
    records: dict[int, dict] = {}
    pending = [(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]
    running: list = []
    while pending or running:
        while pending and len(running) < args.workers:
            a, b = pending.pop(0)
            log = scratch / f"log-{a}.jsonl"
            cmd = [sys.executable, __file__, "0", "--worker", "--start", str(a), "--end", str(b), "--seed",
                   str(args.seed), "--scratch", str(scratch), "--log", str(log),
                   "--subprocess-every", str(args.subprocess_every)]
            running.append((subprocess.Popen(cmd, stdout=subprocess.DEVNULL), a, b, log))
        time.sleep(0.5)
        for item in list(running):
            p, a, b, log = item
            if p.poll() is None:
                continue
            running.remove(item)
            last_begin = None
            for line in log.read_text().splitlines() if log.exists() else []:
                d = json.loads(line)
                if d.get("begin"):
                    last_begin = d["i"]
                else:
                    records[d["i"]] = d
                    last_begin = None if last_begin == d["i"] else last_begin
            if p.returncode != 0 and last_begin is not None and last_begin not in records:
                records[last_begin] = {"i": last_begin, "target": schedule[last_begin % len(schedule)],
                                       "outcome": "crash",
                                       "detail": f"worker died with status {p.returncode} (signal or abort)"}
                if last_begin + 1 < b:
                    pending.append((last_begin + 1, b))
        done = len(records)
        if done and done % 500 < 50:
            pass
    elapsed = time.perf_counter() - t0
    recs = [records[k] for k in sorted(records)]
    if args.json_out:
        with open(args.json_out, "w") as fh:
            for r in recs:
                fh.write(json.dumps(r) + "\n")
    table: dict[str, dict[str, int]] = {}
    for r in recs:
        row = table.setdefault(r["target"], {"tried": 0, "ok": 0, "error": 0, "crash": 0, "noise": 0, "harness": 0})
        row["tried"] += 1
        row[r["outcome"]] += 1
        row["noise"] += 1 if r.get("noise") else 0
    print(f"\n{'target':<26} {'tried':>6} {'ok':>6} {'error':>6} {'crash':>6} {'noise':>6}")
    for name in names:
        if name in table:
            row = table[name]
            print(f"{name:<26} {row['tried']:>6} {row['ok']:>6} {row['error']:>6} {row['crash']:>6} {row['noise']:>6}")
    tot = {k: sum(r[k] for r in table.values()) for k in ("tried", "ok", "error", "crash", "noise")}
    print(f"{'total':<26} {tot['tried']:>6} {tot['ok']:>6} {tot['error']:>6} {tot['crash']:>6} {tot['noise']:>6}")
    n_sub = sum(1 for r in recs if r.get("via") == "subprocess")
    n_harness = sum(r["harness"] for r in table.values())
    print(f"\ninputs tried: {tot['tried']} (of {args.n} asked; {n_sub} CLI runs as real subprocesses), "
          f"crashes: {tot['crash']}, inputs with library noise on stderr: {tot['noise']}, {elapsed:.0f} s"
          + (f"; {n_harness} input(s) lost to a bug of this script" if n_harness else ""))
    for r in [r for r in recs if r["outcome"] == "crash"][:20]:
        print(f"\nCRASH input {r['i']} {r['target']} {' '.join(r.get('argv', []))}\n  saved: {r.get('saved')}\n"
              + "\n".join("  " + ln for ln in r["detail"].strip().splitlines()[-6:]))
    for r in [r for r in recs if r.get("noise")][:5]:
        print(f"\nNOISE input {r['i']} {r['target']}: {r['noise']}")
    return 1 if tot["crash"] else 0


if __name__ == "__main__":
    sys.exit(main())
