"""The official UCSD ground-truth format (``UCSDped1.m`` / ``UCSDped2.m``) and its error messages.

Every ``.m`` file here is written by hand and its labels are worked out by hand
from MATLAB's semantics (``a:b`` is 1-based and inclusive; ``{end+1}`` appends a
new clip entry; ``[]`` is the empty list).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from flowportrait.errors import InputError
from flowportrait.evaluate.datasets import load_ucsd

# The layout of the official UCSDped2.m (one line per test clip, in clip order).
OFFICIAL = """\
TestVideoFile = {};
TestVideoFile{end+1}.gt_frame = [4:8];
TestVideoFile{end+1}.gt_frame = [1:2, 6:7];
TestVideoFile{end+1}.gt_frame = [];
TestVideoFile{end+1}.gt_frame = [1:10];
"""


def write_clips(root: Path, counts, gt: str, name: str = "UCSDped2.m") -> Path:
    test = root / "UCSDped2" / "Test"
    for i, n in enumerate(counts, start=1):
        d = test / f"Test{i:03d}"
        d.mkdir(parents=True)
        for k in range(1, n + 1):
            (d / f"{k:03d}.tif").write_bytes(b"")
    (test / name).write_text(gt)
    return root / "UCSDped2"


def test_official_end_plus_one_form(tmp_path):
    root = write_clips(tmp_path, (10, 8, 5, 10), OFFICIAL)
    seqs = load_ucsd(root)
    assert [s.name for s in seqs] == ["Test001", "Test002", "Test003", "Test004"]
    # [4:8] of 10 frames -> 0-based frames 3..7
    assert seqs[0].labels.tolist() == [0, 0, 0, 1, 1, 1, 1, 1, 0, 0]
    # [1:2, 6:7] of 8 -> 0, 1, 5, 6
    assert seqs[1].labels.tolist() == [1, 1, 0, 0, 0, 1, 1, 0]
    # [] -> a clip with no abnormal frame
    assert seqs[2].labels.tolist() == [0] * 5
    assert seqs[3].labels.tolist() == [1] * 10
    assert seqs[0].scene == "UCSDped2"


def test_spacing_comments_and_explicit_indices(tmp_path):
    gt = (
        "% ground truth, hand written\n"
        "TestVideoFile = {};  % initialise\n"
        "TestVideoFile{end+1}.gt_frame = [ 2 : 3 ,5];\n"
        "TestVideoFile{end+1}.gt_frame = [1:2:5]';\n"  # transposed, with a step
        "TestVideoFile{3}.gt_frame = [6];\n"
    )
    seqs = load_ucsd(write_clips(tmp_path, (6, 6, 6), gt))
    assert seqs[0].labels.tolist() == [0, 1, 1, 0, 1, 0]
    assert seqs[1].labels.tolist() == [1, 0, 1, 0, 1, 0]
    assert seqs[2].labels.tolist() == [0, 0, 0, 0, 0, 1]


@pytest.mark.parametrize(
    "gt, line, what",
    [
        ("TestVideoFile = {};\nTestVideoFile{end+1}.gt_frame = [1:4];\nTestVideoFile{end+1}.gt_frame = [61:1\n",
         3, "unbalanced brackets"),
        ("TestVideoFile = {};\nTestVideoFile{end+1}.gt_frame = [1:4];\nthis is not matlab\n"
         "TestVideoFile{end+1}.gt_frame = [1:4];\n", 3, "cannot read 'this is not matlab'"),
        ("TestVideoFile{end+1}.gt_frame = [1:4];\nTestVideoFile{end+1}.gt_frame = [5:3];\n",
         2, "5:3 must satisfy 1 <= start <= end"),
        ("TestVideoFile{end+1}.gt_frame = [1:4];\nTestVideoFile{end+1}.gt_frame = [1-4];\n",
         2, "cannot read the frame range '1-4'"),
        ("TestVideoFile{end+1}.gt_frame = [1:4];\nTestVideoFile{end+1}.gt_frame = [1:40];\n",
         2, r"gt\{2\} range 1:40 must satisfy 1 <= start <= end <= 10"),
        ("TestVideoFile{end}.gt_frame = [1:4];\n", 1, "before any"),
        ("TestVideoFile{1}.gt_frame = [1:4];\nTestVideoFile{1}.gt_frame = [1:4];\n", 2, "given twice"),
    ],
)
def test_damaged_files_name_file_and_line(tmp_path, gt, line, what):
    root = write_clips(tmp_path, (10, 10), gt)
    with pytest.raises(InputError, match=rf"UCSDped2\.m' line {line}: .*{what}") as exc:
        load_ucsd(root)
    assert "\n" not in str(exc.value)


def test_cli_reports_a_damaged_file_in_one_line(tmp_path):
    from flowportrait.cli.main import _register_commands, cli

    _register_commands()
    root = write_clips(tmp_path, (10, 10), "TestVideoFile{end+1}.gt_frame = [1:4];\nTestVideoFile{end+1}.gt_frame = [1:4\n")
    r = CliRunner().invoke(cli, ["evaluate", "ucsd", str(root), "--out", str(tmp_path / "o"), "--quiet"])
    assert r.exit_code == 2
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and "UCSDped2.m' line 2" in lines[0]
    assert "Traceback" not in r.output


def test_clip_without_entry_and_labels_sum(tmp_path):
    root = write_clips(tmp_path, (10, 8, 5, 10, 3), OFFICIAL)
    with pytest.raises(InputError, match=r"no entry gt\{5\} for Test005"):
        load_ucsd(root)
    seqs = load_ucsd(write_clips(tmp_path / "b", (10, 8, 5, 10), OFFICIAL))
    assert sum(s.n_positives for s in seqs) == 5 + 4 + 0 + 10
    assert all(np.isin(s.labels, (0, 1)).all() for s in seqs)
