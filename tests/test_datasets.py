"""Tests for flowportrait.evaluate.datasets on generated folder layouts and the real UMN copy."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from flowportrait.errors import FlowPortraitError, InputError
from flowportrait.evaluate import (
    DATASETS,
    LABEL_CONVENTIONS,
    UMN_CAPTION_MASK,
    Sequence,
    get_dataset,
    load_csv,
    load_ucsd,
    load_umn,
)

# --------------------------------------------------------------------------- fake UMN

UMN_HEADER = (
    "umn_clip,scene,normal_file,normal_frames,onset_file,onset_frames,"
    "burned_label_first,burned_label_last,thirdparty_gt_start,thirdparty_gt_end"
)
# Three "plaza" sequences 9-11, listed out of order: the loader must not assume 1-8.
UMN_ROWS = [
    (11, "plaza", "scene3/train3.avi", 12, "scene3/test3.avi", 5, 1, 3, 10, 16),
    (9, "plaza", "scene3/train1.avi", 10, "scene3/test1.avi", 6, 2, 4, 8, 15),
    (10, "plaza", "scene3/train2.avi", 7, "scene3/test2.avi", 4, 0, 3, 7, 10),
]


def write_umn(root: Path, rows=UMN_ROWS, burned=True) -> Path:
    (root / "scene3").mkdir(parents=True, exist_ok=True)
    lines = [UMN_HEADER] + [",".join(map(str, r)) for r in rows]
    (root / "clips.csv").write_text("\n".join(lines) + "\n")
    out = ["file,frame,abnormal_label_burned_in"]
    for _, _, nf, nn, of, on, bf, bl, _, _ in rows:
        (root / nf).write_bytes(b"")  # placeholders: the loader must not decode
        (root / of).write_bytes(b"")
        out += [f"{nf},{i},0" for i in range(nn)]
        out += [f"{of},{i},{int(bf <= i <= bl)}" for i in range(on)]
    if burned:
        (root / "labels_burned_in_per_frame.csv").write_text("\n".join(out) + "\n")
    return root


@pytest.fixture
def umn_fake(tmp_path) -> Path:
    return write_umn(tmp_path / "umn")


def test_umn_fake_onset(umn_fake):
    seqs = load_umn(umn_fake)
    assert [s.name for s in seqs] == ["umn09", "umn10", "umn11"]
    s = seqs[0]
    assert s.sources == (umn_fake / "scene3/train1.avi", umn_fake / "scene3/test1.avi")
    assert s.segments == (10, 6) and s.n_frames == 16 and s.offsets == (0, 10)
    np.testing.assert_array_equal(s.labels, [0] * 10 + [1] * 6)
    assert s.labels.dtype == np.int8
    assert s.masks == ((0, 0, 173, 33),) == (UMN_CAPTION_MASK,)
    assert s.scene == "plaza"
    assert [x.n_positives for x in seqs] == [6, 4, 5]


def test_umn_fake_burned_and_thirdparty(umn_fake):
    b = {s.name: s for s in load_umn(umn_fake, labels="burned")}
    # seq 9: normal 10 frames, caption on test frames 2..4 -> stream frames 12..14.
    np.testing.assert_array_equal(np.flatnonzero(b["umn09"].labels), [12, 13, 14])
    np.testing.assert_array_equal(np.flatnonzero(b["umn10"].labels), [7, 8, 9, 10])
    t = {s.name: s for s in load_umn(umn_fake, labels="thirdparty")}
    np.testing.assert_array_equal(np.flatnonzero(t["umn09"].labels), np.arange(8, 16))
    np.testing.assert_array_equal(np.flatnonzero(t["umn11"].labels), np.arange(10, 17))


def test_umn_missing_things(tmp_path, umn_fake):
    with pytest.raises(InputError, match="does not exist"):
        load_umn(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no clips.csv"):
        load_umn(tmp_path / "empty")
    (umn_fake / "scene3/test2.avi").unlink()
    with pytest.raises(InputError, match="not found: .*scene3/test2.avi"):
        load_umn(umn_fake)


def test_umn_burned_table_needed_only_for_burned(tmp_path):
    root = write_umn(tmp_path / "u", burned=False)
    assert len(load_umn(root)) == 3
    with pytest.raises(InputError, match="labels_burned_in_per_frame.csv.*does not exist"):
        load_umn(root, labels="burned")


def test_umn_burned_table_disagrees(tmp_path):
    root = write_umn(tmp_path / "u")
    p = root / "labels_burned_in_per_frame.csv"
    lines = p.read_text().splitlines()
    # Drop the last frame of scene3/test2.avi (the last line, seq 10) -> count 3 vs 4.
    p.write_text("\n".join(lines[:-1]) + "\n")
    with pytest.raises(InputError, match="3 frames for 'scene3/test2.avi', clips.csv says 4"):
        load_umn(root, labels="burned")
    # A gap inside a file.
    p.write_text("\n".join(line for line in lines if line != "scene3/test1.avi,2,1") + "\n")
    with pytest.raises(InputError, match="test1.avi' lacks labels for frame.*2"):
        load_umn(root, labels="burned")


def test_umn_bad_tables(tmp_path):
    rows = [UMN_ROWS[0][:8] + (10, 99)]  # thirdparty end past the 17 frames
    root = write_umn(tmp_path / "a", rows=rows)
    with pytest.raises(InputError, match="thirdparty range 10..99.*< 17"):
        load_umn(root, labels="thirdparty")
    root = write_umn(tmp_path / "b")
    with pytest.raises(FlowPortraitError, match="onset, burned, thirdparty"):
        load_umn(root, labels="caption")
    (root / "clips.csv").write_text("umn_clip,normal_file\n1,a.avi\n")
    with pytest.raises(InputError, match="lacks the column.*normal_frames"):
        load_umn(root)
    (root / "clips.csv").write_text(UMN_HEADER + "\n9,plaza,scene3/train1.avi,ten,x,1,,,,\n")
    with pytest.raises(InputError, match="line 2: `normal_frames` must be an integer, got 'ten'"):
        load_umn(root)


# --------------------------------------------------------------------------- real UMN

# The README table of ../shared/data/umn-unusual-crowd (frames actually decoded).
UMN_README = {
    1: ("scene1/train1.avi", 475, "scene1/test1.avi", 147),
    2: ("scene1/train2.avi", 676, "scene1/test2.avi", 150),
    3: ("scene2/2_train1.avi", 317, "scene2/2_test1.avi", 233),
    4: ("scene2/2_train2.avi", 560, "scene2/2_test2.avi", 119),
    5: ("scene2/2_train3.avi", 494, "scene2/2_test3.avi", 271),
    6: ("scene2/2_train4.avi", 457, "scene2/2_test4.avi", 121),
    7: ("scene2/2_train5.avi", 741, "scene2/2_test5.avi", 159),
    8: ("scene2/2_train6.avi", 455, "scene2/2_test6.avi", 202),
}


@pytest.mark.data
def test_umn_real_onset(umn_root):
    seqs = load_umn(umn_root)
    assert [s.name for s in seqs] == [f"umn{i:02d}" for i in range(1, 9)]
    for s, (i, (nf, nn, of, on)) in zip(seqs, UMN_README.items()):
        assert s.sources == (umn_root / nf, umn_root / of)
        assert s.segments == (nn, on)
        assert s.n_frames == nn + on
        assert s.n_positives == on
        assert s.labels[:nn].sum() == 0 and s.labels[nn:].all()
        assert s.masks == ((0, 0, 173, 33),)
        assert s.scene == ("lawn" if i <= 2 else "indoor")
    assert sum(s.n_frames for s in seqs) == 5577  # README: "The 8 sequences here hold 5577 frames"


@pytest.mark.data
def test_umn_real_burned(umn_root):
    # Truth: the per-frame table summed per file with the csv module, and the
    # clips.csv spans (one contiguous span per test clip, none in train clips).
    sums: dict[str, int] = {}
    with open(umn_root / "labels_burned_in_per_frame.csv", newline="") as fh:
        for r in csv.DictReader(fh):
            sums[r["file"]] = sums.get(r["file"], 0) + int(r["abnormal_label_burned_in"])
    with open(umn_root / "clips.csv", newline="") as fh:
        clips = {int(r["umn_clip"]): r for r in csv.DictReader(fh)}
    seqs = load_umn(umn_root, labels="burned")
    for s in seqs:
        r = clips[int(s.name[3:])]
        assert s.n_positives == sums[r["normal_file"]] + sums[r["onset_file"]]
        nn = int(r["normal_frames"])
        expect = np.arange(int(r["burned_label_first"]), int(r["burned_label_last"]) + 1) + nn
        np.testing.assert_array_equal(np.flatnonzero(s.labels), expect)
    assert sum(s.n_positives for s in seqs) == sum(sums.values())


@pytest.mark.data
def test_umn_real_thirdparty(umn_root):
    with open(umn_root / "clips.csv", newline="") as fh:
        clips = {int(r["umn_clip"]): r for r in csv.DictReader(fh)}
    for s in load_umn(umn_root, labels="thirdparty"):
        r = clips[int(s.name[3:])]
        a, b = int(r["thirdparty_gt_start"]), int(r["thirdparty_gt_end"])
        np.testing.assert_array_equal(np.flatnonzero(s.labels), np.arange(a, b + 1))
    # Sequence 1: frames 484..610 of 622.
    s1 = load_umn(umn_root, labels="thirdparty")[0]
    assert s1.n_positives == 610 - 484 + 1


# --------------------------------------------------------------------------- fake UCSD

GT_M = """\
TestDataset = struct('gt',[]);
% comment: TestDataset.gt{9} = [1:2];
TestDataset.gt{1} = [2:4];
TestDataset.gt{2} = [1:3, 6:8];
TestDataset.gt{3} = [5];
"""


def write_ucsd(root: Path, counts=(5, 8, 6), gt=GT_M, name="UCSDped1.m") -> Path:
    root.mkdir(parents=True, exist_ok=True)
    for i, n in enumerate(counts, start=1):
        d = root / f"Test{i:03d}"
        d.mkdir()
        for k in range(1, n + 1):
            (d / f"{k:03d}.tif").write_bytes(b"")
        (d / ".DS_Store").write_bytes(b"")  # not a frame
        (d / "._001.tif").write_bytes(b"")  # macOS resource fork: not a frame
        gtd = root / f"Test{i:03d}_gt"  # pixel masks: skipped
        gtd.mkdir()
        (gtd / "001.bmp").write_bytes(b"")
    (root / name).write_text(gt)
    return root


def test_ucsd_fake(tmp_path):
    root = write_ucsd(tmp_path / "UCSDped1" / "Test")
    for r in (root, root.parent):  # the Test folder or its parent
        seqs = load_ucsd(r)
        assert [s.name for s in seqs] == ["Test001", "Test002", "Test003"]
        assert [s.n_frames for s in seqs] == [5, 8, 6]
        np.testing.assert_array_equal(seqs[0].labels, [0, 1, 1, 1, 0])
        np.testing.assert_array_equal(seqs[1].labels, [1, 1, 1, 0, 0, 1, 1, 1])
        np.testing.assert_array_equal(seqs[2].labels, [0, 0, 0, 0, 1, 0])
        assert seqs[0].sources == (root / "Test001",)
        assert seqs[0].scene == "UCSDped1" and seqs[0].masks == ()


def test_ucsd_unindexed_gt_and_steps(tmp_path):
    gt = "gt_frame = [1:2:5];\ngt_frame = [ 3:4 ];\n"
    seqs = load_ucsd(write_ucsd(tmp_path / "t", counts=(5, 4), gt=gt, name="gt.m"))
    np.testing.assert_array_equal(seqs[0].labels, [1, 0, 1, 0, 1])
    np.testing.assert_array_equal(seqs[1].labels, [0, 0, 1, 1])


def test_ucsd_errors(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        load_ucsd(tmp_path / "none")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no TestNNN folders"):
        load_ucsd(tmp_path / "empty")
    root = write_ucsd(tmp_path / "a", counts=(3, 8, 6))  # gt{1} = [2:4] but 3 frames
    with pytest.raises(InputError, match=r"gt\{1\} range 2:4 .*<= 3"):
        load_ucsd(root)
    root = write_ucsd(tmp_path / "b", counts=(5, 8, 6, 2))
    with pytest.raises(InputError, match=r"no entry gt\{4\} for Test004"):
        load_ucsd(root)
    root = write_ucsd(tmp_path / "c")
    (root / "UCSDped1.m").unlink()
    with pytest.raises(InputError, match="no ground-truth .m file"):
        load_ucsd(root)
    root = write_ucsd(tmp_path / "d")
    (root / "other.m").write_text(GT_M)
    with pytest.raises(InputError, match="several .m files.*gt_file"):
        load_ucsd(root)
    assert len(load_ucsd(root, gt_file=root / "other.m")) == 3
    root = write_ucsd(tmp_path / "e", gt="TestDataset.gt{1} = [2-4];")
    with pytest.raises(InputError, match="cannot read the frame range '2-4'"):
        load_ucsd(root)
    root = write_ucsd(tmp_path / "f", gt="nothing here\n")
    with pytest.raises(InputError, match="holds no ground truth"):
        load_ucsd(root)
    with pytest.raises(FlowPortraitError, match="choose one of: gt"):
        load_ucsd(root, labels="onset")


# --------------------------------------------------------------------------- CSV


def write_csv_set(root: Path, rows, videos=("a.avi", "sub/b.mp4")) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    for v in videos:
        (root / v).parent.mkdir(parents=True, exist_ok=True)
        (root / v).write_bytes(b"")
    p = root / "labels.csv"
    p.write_text("video,frame,label\n" + "".join(f"{v},{f},{l}\n" for v, f, l in rows))
    return p


def test_csv_loader(tmp_path):
    rows = [("sub/b.mp4", 2, 1), ("a.avi", 1, 1), ("a.avi", 0, 0), ("sub/b.mp4", 0, 0)]
    rows += [("sub/b.mp4", 1, 1), ("a.avi", 2, 0), ("sub/b.mp4", 3, 0)]
    p = write_csv_set(tmp_path / "d", rows)
    for r in (p, p.parent):
        seqs = load_csv(r)
        assert [s.name for s in seqs] == ["sub/b", "a"]
        np.testing.assert_array_equal(seqs[0].labels, [0, 1, 1, 0])
        np.testing.assert_array_equal(seqs[1].labels, [0, 1, 0])
        assert seqs[0].sources == (p.parent / "sub/b.mp4",)
        assert seqs[0].segments == (4,) and seqs[1].n_frames == 3


def test_csv_errors(tmp_path):
    p = write_csv_set(tmp_path / "a", [("a.avi", 0, 0), ("a.avi", 2, 1)])
    with pytest.raises(InputError, match="'a.avi' lists frames up to 2 but lacks frame.*1"):
        load_csv(p)
    p = write_csv_set(tmp_path / "b", [("a.avi", 0, 0), ("a.avi", 0, 1)])
    with pytest.raises(InputError, match="frame 0 of 'a.avi' listed twice"):
        load_csv(p)
    p = write_csv_set(tmp_path / "c", [("a.avi", 0, 0), ("gone.avi", 0, 1)])
    with pytest.raises(InputError, match="not found: .*gone.avi"):
        load_csv(p)
    p = write_csv_set(tmp_path / "d", [("a.avi", 0, 2)])
    with pytest.raises(InputError, match="line 2: `label` must be 0 or 1, got 2"):
        load_csv(p)
    p = write_csv_set(tmp_path / "e", [("a.avi", -1, 0)])
    with pytest.raises(InputError, match="`frame` must be >= 0, got -1"):
        load_csv(p)
    p.write_text("video,label\na.avi,0\n")
    with pytest.raises(InputError, match="lacks the column.*frame"):
        load_csv(p)
    with pytest.raises(InputError, match="does not exist"):
        load_csv(tmp_path / "missing.csv")
    (tmp_path / "e" / "second.csv").write_text("video,frame,label\n")
    with pytest.raises(InputError, match="exactly one .csv.*found 2"):
        load_csv(tmp_path / "e")


# --------------------------------------------------------------------------- Sequence, registry


def test_sequence_validates_and_freezes():
    s = Sequence("x", ["a.avi", "b.avi"], [0, 0, 1], segments=[2, 1], masks=[(0, 0, 5, 5)])
    assert s.sources == (Path("a.avi"), Path("b.avi")) and s.n_frames == 3
    with pytest.raises(ValueError):
        s.labels[0] = 1  # read-only
    with pytest.raises(InputError, match="one value per frame \\(3\\), got shape \\(2,\\)"):
        Sequence("x", ["a.avi", "b.avi"], [0, 1], segments=[2, 1])
    with pytest.raises(InputError, match="one frame count per source"):
        Sequence("x", ["a.avi"], [0, 1, 1], segments=[2, 1])
    with pytest.raises(InputError, match="0/1"):
        Sequence("x", ["a.avi"], [0, 2], segments=[2])
    with pytest.raises(InputError, match="w, h >= 1"):
        Sequence("x", ["a.avi"], [0, 1], segments=[2], masks=[(0, 0, 0, 5)])


def test_registry():
    assert set(DATASETS) == set(LABEL_CONVENTIONS) == {"umn", "ucsd", "csv"}
    assert get_dataset("umn") is load_umn
    msg = "unknown dataset 'kth'; choose one of: csv, ucsd, umn"
    with pytest.raises(FlowPortraitError, match=msg):
        get_dataset("kth")
