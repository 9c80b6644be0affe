"""Dataset loaders: folders of labelled crowd video -> :class:`Sequence` records.

A :class:`Sequence` is one continuous stream to analyse (one or more source
files read back to back), its per-frame binary labels (1 = abnormal) and the
rectangles to mask before computing features. Loaders read only metadata (CSV
tables, ground-truth files, directory listings): they never decode a video, so
listing a dataset is instant.

Loaders share one signature, ``load_<name>(root, labels=None) -> list[Sequence]``,
and are looked up by name with :func:`get_dataset`:

- ``umn``: the UMN unusual-crowd-activity layout (``clips.csv``,
  ``labels_burned_in_per_frame.csv``, the ``train*/test*`` AVI files), label
  conventions ``onset`` (default), ``burned``, ``thirdparty``;
- ``ucsd``: the UCSD Anomaly Dataset layout (``TestNNN/`` frame folders and the
  official ``UCSDped1.m`` / ``UCSDped2.m`` ground-truth file), convention ``gt``;
- ``csv``: any videos plus a ``video,frame,label`` table, convention ``csv``.
"""

from __future__ import annotations

import csv
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FlowPortraitError, InputError

__all__ = [
    "Sequence",
    "load_umn",
    "load_ucsd",
    "load_csv",
    "get_dataset",
    "DATASETS",
    "LABEL_CONVENTIONS",
    "UMN_CAPTION_MASK",
    "IMAGE_SUFFIXES",
]

#: The UMN burned-in caption ("Normal/Abnormal Crowd Activity"), rows 0-32 and
#: columns 0-172, as an ``(x, y, w, h)`` rectangle in frame pixels.
UMN_CAPTION_MASK = (0, 0, 173, 33)

#: File suffixes counted as frames in an image-folder source (case-insensitive).
IMAGE_SUFFIXES = (".tif", ".tiff", ".png", ".jpg", ".jpeg", ".bmp", ".pgm")


# --------------------------------------------------------------------------- Sequence
@dataclass(frozen=True, eq=False)
class Sequence:
    """One labelled stream: sources read back to back, analysed as one video.

    Attributes
    ----------
    name : str
        Identifier, e.g. ``"umn01"`` or ``"Test001"``.
    sources : tuple of Path
        Video files (or image folders) in the order they are read.
    labels : (n_frames,) int8, read-only
        Ground truth per frame of the whole stream: 0 = normal, 1 = abnormal.
    segments : tuple of int
        Frame count of each source; ``sum(segments) == n_frames``.
    masks : tuple of (x, y, w, h)
        Rectangles in frame pixels (x = column, y = row of the top-left corner)
        to mask before computing features.
    scene : str or None
        Scene name where the dataset has one (e.g. ``"lawn"``), for per-scene summaries.

    Notes
    -----
    ``n_frames`` (the total frame count), ``offsets`` (the first stream frame of each
    source) and ``n_positives`` are derived properties, so they cannot disagree
    with ``labels`` and ``segments``.
    """

    name: str
    sources: tuple[Path, ...]
    labels: np.ndarray
    segments: tuple[int, ...]
    masks: tuple[tuple[int, int, int, int], ...] = ()
    scene: str | None = None

    def __post_init__(self):
        sources = tuple(Path(s) for s in self.sources)
        segments = tuple(int(n) for n in self.segments)
        if not sources:
            raise InputError(f"sequence {self.name!r}: `sources` must not be empty")
        if len(segments) != len(sources):
            raise InputError(
                f"sequence {self.name!r}: `segments` must give one frame count per source "
                f"({len(sources)}), got {len(segments)}"
            )
        if any(n < 1 for n in segments):
            raise InputError(
                f"sequence {self.name!r}: every segment must have at least 1 frame, got {segments}"
            )
        labels = np.asarray(self.labels)
        if labels.ndim != 1 or labels.shape[0] != sum(segments):
            raise InputError(
                f"sequence {self.name!r}: `labels` must be 1-D with one value per frame "
                f"({sum(segments)}), got shape {labels.shape}"
            )
        if labels.size and not np.isin(labels, (0, 1)).all():
            raise InputError(f"sequence {self.name!r}: `labels` must be 0/1")
        labels = labels.astype(np.int8, copy=True)
        labels.setflags(write=False)
        masks = []
        for m in self.masks:
            m = tuple(int(v) for v in m)
            if len(m) != 4 or m[2] < 1 or m[3] < 1:
                raise InputError(
                    f"sequence {self.name!r}: a mask must be (x, y, w, h) with w, h >= 1, got {m}"
                )
            masks.append(m)
        object.__setattr__(self, "sources", sources)
        object.__setattr__(self, "segments", segments)
        object.__setattr__(self, "labels", labels)
        object.__setattr__(self, "masks", tuple(masks))

    @property
    def n_frames(self) -> int:
        """Total number of frames in the stream."""
        return int(sum(self.segments))

    @property
    def offsets(self) -> tuple[int, ...]:
        """Stream index of the first frame of each source."""
        return tuple(int(v) for v in np.r_[0, np.cumsum(self.segments)[:-1]])

    @property
    def n_positives(self) -> int:
        """Number of frames labelled abnormal."""
        return int(self.labels.sum())

    def __repr__(self) -> str:
        return (
            f"Sequence(name={self.name!r}, sources={[str(s) for s in self.sources]}, "
            f"n_frames={self.n_frames}, n_positives={self.n_positives}, "
            f"segments={self.segments}, masks={self.masks}, scene={self.scene!r})"
        )


# --------------------------------------------------------------------------- helpers
def _existing_dir(root, what: str) -> Path:
    p = Path(root).expanduser()
    if not p.exists():
        raise InputError(f"{what} {str(p)!r} does not exist")
    if not p.is_dir():
        raise InputError(f"{what} {str(p)!r} is not a folder")
    return p


def _is_file(p: Path) -> bool:
    """``p.is_file()``, False for a name the system refuses (too long, NUL byte ...)."""
    try:
        return p.is_file()
    except (OSError, ValueError):
        return False


def _exists(p: Path) -> bool:
    try:
        return p.exists()
    except (OSError, ValueError):
        return False


def _read_table(path: Path, required: tuple[str, ...]) -> tuple[list[dict[str, str]], list[str]]:
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            reader = csv.DictReader(fh)
            header = [h.strip() for h in (reader.fieldnames or [])]
            rows = []
            for r in reader:
                row = {
                    k.strip(): (v or "").strip()
                    for k, v in r.items()
                    if k is not None and not isinstance(v, list)
                }
                rows.append(row)  # blank lines are skipped by csv.DictReader
    except OSError as exc:
        raise InputError(f"cannot read {str(path)!r}: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise InputError(f"{str(path)!r}: not a text CSV table (byte {exc.start} is not UTF-8)") from None
    except csv.Error as exc:
        raise InputError(f"{str(path)!r}: damaged CSV table: {exc}") from None
    missing = [c for c in required if c not in header]
    if missing:
        raise InputError(
            f"{str(path)!r} lacks the column(s) {', '.join(missing)}; "
            f"it has: {', '.join(header) or '(no header)'}"
        )
    return rows, header


#: Largest frame number or count a label table may give (over three days at 30 fps).
MAX_FRAMES = 10_000_000


def _int(value: str, path: Path, line: int, column: str, *, minimum: int | None = None) -> int:
    try:
        f = float(value)
        if not f.is_integer():
            raise ValueError
        v = int(f)
    except (TypeError, ValueError, OverflowError):
        raise InputError(
            f"{str(path)!r} line {line}: `{column}` must be an integer, got {value!r}"[:300]
        ) from None
    if minimum is not None and v < minimum:
        raise InputError(
            f"{str(path)!r} line {line}: `{column}` must be >= {minimum}, got {v}"
        )
    if abs(v) > MAX_FRAMES:
        raise InputError(
            f"{str(path)!r} line {line}: `{column}` must be at most {MAX_FRAMES}, got {v}"
        )
    return v


def _label_convention(dataset: str, labels: str | None) -> str:
    valid = LABEL_CONVENTIONS[dataset]
    if labels is None:
        return valid[0]
    if labels not in valid:
        raise FlowPortraitError(
            f"unknown label convention {labels!r} for dataset {dataset!r}; "
            f"choose one of: {', '.join(valid)}"
        )
    return labels


def _list_missing(paths: list[Path]) -> str:
    shown = ", ".join(repr(str(p)) for p in paths[:5])
    more = f" and {len(paths) - 5} more" if len(paths) > 5 else ""
    return shown + more


# --------------------------------------------------------------------------- UMN
_UMN_COLUMNS = ("umn_clip", "normal_file", "normal_frames", "onset_file", "onset_frames")
_UMN_BURNED_CSV = "labels_burned_in_per_frame.csv"


def load_umn(root, labels: str | None = "onset") -> list[Sequence]:
    """Load the UMN unusual-crowd-activity dataset from its ``clips.csv`` layout.

    One sequence per row of ``root/clips.csv``: its normal file followed by its
    onset (escape) file, analysed as one stream, named ``umnNN`` by the
    ``umn_clip`` number. Frame counts come from the table (``normal_frames``,
    ``onset_frames``); no video is decoded. Any number of rows is accepted (the
    full dataset has 11 sequences, the plaza scene being 9-11). Every sequence
    masks the burned-in caption, :data:`UMN_CAPTION_MASK`.

    Parameters
    ----------
    root : path-like
        The dataset folder holding ``clips.csv`` and the video files named in it
        (paths relative to ``root``).
    labels : {"onset", "burned", "thirdparty"}, optional
        ``"onset"`` (default): every frame of the onset file is abnormal, every
        frame of the normal file normal. ``"burned"``: the per-frame caption
        labels of ``root/labels_burned_in_per_frame.csv`` (columns
        ``file,frame,abnormal_label_burned_in``, every frame of every file
        listed); the thesis's counts match this convention. ``"thirdparty"``:
        frames ``thirdparty_gt_start..thirdparty_gt_end`` (inclusive, 0-based
        over the whole sequence) of ``clips.csv``.

    Returns
    -------
    list of Sequence
        Sorted by ``umn_clip``.

    Raises
    ------
    InputError
        ``root``, ``clips.csv``, a video file or the burned-label table is missing,
        or a table is malformed or disagrees with ``clips.csv``.
    FlowPortraitError
        An unknown label convention.
    """
    convention = _label_convention("umn", labels)
    root = _existing_dir(root, "UMN dataset folder")
    table = root / "clips.csv"
    if not table.is_file():
        raise InputError(f"UMN dataset folder {str(root)!r} has no clips.csv")
    required = _UMN_COLUMNS
    if convention == "thirdparty":
        required = required + ("thirdparty_gt_start", "thirdparty_gt_end")
    rows, header = _read_table(table, required)
    if not rows:
        raise InputError(f"{str(table)!r} lists no sequences")

    entries = []
    seen: set[int] = set()
    missing: list[Path] = []
    for line, row in enumerate(rows, start=2):
        clip = _int(row["umn_clip"], table, line, "umn_clip", minimum=0)
        if clip in seen:
            raise InputError(f"{str(table)!r} line {line}: umn_clip {clip} is listed twice")
        seen.add(clip)
        files = (row["normal_file"], row["onset_file"])
        counts = (
            _int(row["normal_frames"], table, line, "normal_frames", minimum=1),
            _int(row["onset_frames"], table, line, "onset_frames", minimum=1),
        )
        for f in files:
            if not f:
                raise InputError(f"{str(table)!r} line {line}: empty file name")
            if not _is_file(root / f):
                missing.append(root / f)
        entries.append((clip, line, row, files, counts))
    if missing:
        raise InputError(
            f"UMN video file(s) listed in clips.csv not found: {_list_missing(missing)}"
        )

    burned: dict[str, np.ndarray] = {}
    if convention == "burned":
        burned = _read_umn_burned(root / _UMN_BURNED_CSV)

    out = []
    for clip, line, row, files, counts in sorted(entries, key=lambda e: e[0]):
        n_normal, n_onset = counts
        n = n_normal + n_onset
        if convention == "onset":
            lab = np.r_[np.zeros(n_normal, np.int8), np.ones(n_onset, np.int8)]
        elif convention == "burned":
            parts = []
            for f, cnt in zip(files, counts):
                if f not in burned:
                    raise InputError(f"{_UMN_BURNED_CSV} has no rows for {f!r}")
                if burned[f].size != cnt:
                    raise InputError(
                        f"{_UMN_BURNED_CSV} lists {burned[f].size} frames for {f!r}, "
                        f"clips.csv says {cnt}"
                    )
                parts.append(burned[f])
            lab = np.concatenate(parts)
        else:
            a = _int(row["thirdparty_gt_start"], table, line, "thirdparty_gt_start", minimum=0)
            b = _int(row["thirdparty_gt_end"], table, line, "thirdparty_gt_end", minimum=0)
            if not a <= b < n:
                raise InputError(
                    f"{str(table)!r} line {line}: thirdparty range {a}..{b} must satisfy "
                    f"0 <= start <= end < {n} (the sequence's frames)"
                )
            lab = np.zeros(n, np.int8)
            lab[a : b + 1] = 1
        scene = row.get("scene") or None
        out.append(
            Sequence(
                name=f"umn{clip:02d}",
                sources=tuple(root / f for f in files),
                labels=lab,
                segments=counts,
                masks=(UMN_CAPTION_MASK,),
                scene=scene,
            )
        )
    return out


def _read_umn_burned(path: Path) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise InputError(
            f"the 'burned' label convention needs {str(path)!r}, which does not exist"
        )
    rows, _ = _read_table(path, ("file", "frame", "abnormal_label_burned_in"))
    per: dict[str, dict[int, int]] = {}
    for line, row in enumerate(rows, start=2):
        fr = _int(row["frame"], path, line, "frame", minimum=0)
        v = _int(row["abnormal_label_burned_in"], path, line, "abnormal_label_burned_in")
        if v not in (0, 1):
            raise InputError(
                f"{str(path)!r} line {line}: abnormal_label_burned_in must be 0 or 1, got {v}"
            )
        d = per.setdefault(row["file"], {})
        if fr in d:
            raise InputError(
                f"{str(path)!r} line {line}: frame {fr} of {row['file']!r} listed twice"
            )
        d[fr] = v
    out = {}
    for f, d in per.items():
        n = max(d) + 1
        if len(d) != n:
            gaps = sorted(set(range(n)) - set(d))
            raise InputError(
                f"{str(path)!r}: {f!r} lacks labels for frame(s) {gaps[:5]}"
                + (f" and {len(gaps) - 5} more" if len(gaps) > 5 else "")
            )
        arr = np.zeros(n, np.int8)
        arr[list(d)] = list(d.values())
        out[f] = arr
    return out


_TEST_DIR = re.compile(r"^Test(\d+)$")
_RANGE = re.compile(r"^(\d+)(?::(\d+))?(?::(\d+))?$")
#: ``NAME``, ``NAME.field``, ``NAME{index}.field``, ``NAME.gt{index}`` ... = right-hand side.
_ASSIGN = re.compile(r"^([A-Za-z_]\w*(?:\s*\{[^{}]*\}|\s*\.\s*[A-Za-z_]\w*)*)\s*=\s*(.*?)\s*$", re.S)
_BRACES = re.compile(r"\{\s*([^{}]*?)\s*\}")
_INIT = re.compile(r"^(?:\{\s*\}|(?:struct|cell)\s*\(.*\))$", re.S)
_GT_FORMS = "'TestVideoFile{end+1}.gt_frame = [61:180];' or 'TestDataset.gt{1} = [60:152];'"


def _count_images(folder: Path) -> int:
    return sum(
        1
        for p in folder.iterdir()
        if p.is_file() and not p.name.startswith(".") and p.suffix.lower() in IMAGE_SUFFIXES
    )


def _parse_ranges(body: str, where: str, entry: str) -> list[tuple[int, int]]:
    """``"1:100, 120:150"`` -> 1-based inclusive (start, stop) pairs; ``a:s:b`` expands; ``""`` -> none."""
    spans = []
    body = re.sub(r"\s*:\s*", ":", body.strip())
    for tok in re.split(r"[\s,;]+", body):
        if not tok:
            continue
        m = _RANGE.match(tok)
        if not m:
            raise InputError(f"{where}: {entry}: cannot read the frame range {tok!r}")
        if any(g is not None and len(g) > 9 for g in m.groups()):
            raise InputError(f"{where}: {entry}: frame numbers must be at most {MAX_FRAMES} in {tok[:40]!r}")
        a, b, c = (int(g) if g is not None else None for g in m.groups())
        if max(a, b or 0, c or 0) > MAX_FRAMES:
            raise InputError(f"{where}: {entry}: frame numbers must be at most {MAX_FRAMES} in {tok!r}")
        if b is None:
            spans.append((a, a))
        elif c is None:
            spans.append((a, b))
        else:  # MATLAB a:step:stop
            if b < 1:
                raise InputError(f"{where}: {entry}: step must be >= 1 in {tok!r}")
            spans.extend((k, k) for k in range(a, c + 1, b))
    for a, b in spans:
        if a < 1 or b < a:
            raise InputError(f"{where}: {entry}: frame range {a}:{b} must satisfy 1 <= start <= end")
    return spans


def _statements(text: str):
    """``(line, statement)`` of a MATLAB script: comments dropped, ``...`` continuations joined,
    split at ``;`` / ``,`` / newlines outside brackets and braces. Unbalanced brackets raise ValueError."""
    out = []
    buf: list[str] = []
    depth = 0
    start = None
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("%", 1)[0]
        cont = line.rstrip().endswith("...")
        if cont:
            line = line.rstrip()[:-3]
        for ch in line:
            if ch in "[{(":
                depth += 1
            elif ch in "]})":
                depth -= 1
                if depth < 0:
                    raise ValueError(lineno)
            if depth == 0 and ch in ";,":
                stmt = "".join(buf).strip()
                if stmt:
                    out.append((start, stmt))
                buf, start = [], None
                continue
            if start is None and not ch.isspace():
                start = lineno
            buf.append(ch)
        if cont or depth > 0:
            buf.append(" ")
            continue
        stmt = "".join(buf).strip()
        if stmt:
            out.append((start, stmt))
        buf, start = [], None
    if depth != 0 or "".join(buf).strip():
        raise ValueError(start)
    return out


def _parse_ucsd_gt(path: Path) -> dict[int, tuple[list[tuple[int, int]], int]]:
    """Read the frame-level ground truth of a UCSD ``.m`` file: entry (1-based) -> (spans, line).

    Statements understood: ``X = {};`` / ``X = struct(...);`` / ``X = cell(...);``
    (initialisation, ignored), and assignments of a bracketed frame list,
    ``[a:b, c:d]``, ``[a:s:b]``, ``[k]`` or ``[]``, to ``X{end+1}.field`` (a new entry,
    the official ``UCSDped1.m`` / ``UCSDped2.m`` form), ``X{end}.field`` (the last entry),
    ``X{k}.field`` or ``X.gt{k}`` (entry ``k``), or an unindexed ``name`` (entries in
    order). Anything else raises an InputError naming the file and line.
    """
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise InputError(f"cannot read {str(path)!r}: {exc.strerror or exc}") from None
    try:
        stmts = _statements(text)
    except ValueError as exc:
        raise InputError(f"{str(path)!r} line {exc.args[0]}: unbalanced brackets") from None
    gt: dict[int, tuple[list[tuple[int, int]], int]] = {}
    unread: list[tuple[int, str]] = []
    for lineno, stmt in stmts:
        where = f"{str(path)!r} line {lineno}"
        m = _ASSIGN.match(stmt)
        rhs = m.group(2) if m else ""
        if m and _INIT.match(rhs):
            continue
        if not m or not (rhs.startswith("[") and rhs.rstrip("'").endswith("]")):
            unread.append((lineno, stmt))
            continue
        body = rhs.rstrip("'")[1:-1]
        indices = _BRACES.findall(m.group(1))
        last = max(gt, default=0)
        if not indices:
            idx = last + 1  # unindexed lines, numbered in order
        elif len(indices) > 1:
            raise InputError(f"{where}: cannot read the entry {m.group(1)!r} (more than one index)")
        else:
            ix = re.sub(r"\s+", "", indices[0])
            if ix == "end+1":
                idx = last + 1
            elif ix == "end":
                if not gt:
                    raise InputError(f"{where}: {m.group(1)!r} refers to the last entry before any")
                idx = last
            elif ix.isascii() and ix.isdigit() and len(ix) <= 9 and int(ix) >= 1:
                idx = int(ix)
                if idx in gt:
                    raise InputError(f"{where}: entry {idx} is given twice")
            else:
                raise InputError(f"{where}: cannot read the index {{{indices[0]}}} of {m.group(1)!r}")
        gt[idx] = (_parse_ranges(body, where, f"gt{{{idx}}}"), lineno)
    if not gt:
        hint = f"; line {unread[0][0]} reads {unread[0][1][:60]!r}" if unread else ""
        raise InputError(f"{str(path)!r} holds no ground truth of the form {_GT_FORMS}{hint}")
    if unread:
        lineno, stmt = unread[0]
        raise InputError(
            f"{str(path)!r} line {lineno}: cannot read {stmt[:60]!r} "
            f"(expected a frame list such as {_GT_FORMS})"
        )
    return gt


def load_ucsd(root, labels: str | None = "gt", *, gt_file=None) -> list[Sequence]:
    """Load a UCSD-Anomaly-style test set: ``TestNNN/`` frame folders + a ``.m`` ground truth.

    Each ``TestNNN`` folder (``TestNNN_gt`` pixel-mask folders are skipped) is one
    sequence whose single source is the folder; its frame count is the number of
    image files in it (no image is decoded). Its labels come from entry ``NNN``
    of the ground-truth file, in the official form of ``UCSDped1.m`` /
    ``UCSDped2.m``, one line per clip in clip order,
    ``TestVideoFile{end+1}.gt_frame = [61:180];``, or with explicit indices,
    ``TestDataset.gt{18} = [1:68, 87:200];``; a file with unindexed lines
    (``gt_frame = [a:b];``) is read in order. Frame lists are 1-based inclusive
    ranges; several ranges, single frames, ``a:step:b`` and ``[]`` (no abnormal
    frame) are allowed. A line that is none of these (and not an initialisation
    such as ``TestVideoFile = {};``) is an error naming the file and the line.

    Parameters
    ----------
    root : path-like
        The folder holding the ``TestNNN`` folders (or its parent, e.g.
        ``UCSDped1``, when the folders are in ``root/Test``).
    labels : {"gt"}, optional
        The only convention: the frame ranges of the ground-truth file.
    gt_file : path-like, optional
        The ground-truth file; by default the single ``*.m`` file in the test folder
        (or in ``root``).

    Returns
    -------
    list of Sequence
        Sorted by folder number; ``scene`` is the ground-truth file's stem (e.g.
        ``"UCSDped1"``), no masks.

    Raises
    ------
    InputError
        No ``TestNNN`` folder, no (or several) ``.m`` files, an empty folder, a
        folder without a ground-truth entry, or a range outside its frames.
    """
    _label_convention("ucsd", labels)
    root = _existing_dir(root, "UCSD dataset folder")

    def test_dirs(d: Path) -> list[tuple[int, Path]]:
        return sorted(
            (int(m.group(1)), p)
            for p in d.iterdir()
            if p.is_dir() and (m := _TEST_DIR.match(p.name))
        )

    base = root
    dirs = test_dirs(base)
    if not dirs and (root / "Test").is_dir():
        base = root / "Test"
        dirs = test_dirs(base)
    if not dirs:
        raise InputError(f"UCSD dataset folder {str(root)!r} has no TestNNN folders")

    if gt_file is not None:
        gt_path = Path(gt_file).expanduser()
        if not gt_path.is_file():
            raise InputError(f"ground-truth file {str(gt_path)!r} does not exist")
    else:
        cands = sorted(base.glob("*.m")) or sorted(root.glob("*.m"))
        if not cands:
            raise InputError(
                f"no ground-truth .m file (like UCSDped1.m) in {str(base)!r}; pass gt_file="
            )
        if len(cands) > 1:
            raise InputError(
                f"several .m files in {str(cands[0].parent)!r} "
                f"({', '.join(p.name for p in cands)}); pass gt_file= to choose one"
            )
        gt_path = cands[0]
    gt = _parse_ucsd_gt(gt_path)

    out = []
    for num, folder in dirs:
        n = _count_images(folder)
        if n == 0:
            raise InputError(
                f"{str(folder)!r} holds no image frames ({', '.join(IMAGE_SUFFIXES)})"
            )
        if num not in gt:
            raise InputError(f"{str(gt_path)!r} has no entry gt{{{num}}} for {folder.name}")
        lab = np.zeros(n, np.int8)
        spans, lineno = gt[num]
        for a, b in spans:
            if not 1 <= a <= b <= n:
                raise InputError(
                    f"{str(gt_path)!r} line {lineno}: gt{{{num}}} range {a}:{b} must satisfy "
                    f"1 <= start <= end <= {n} (the frames in {folder.name})"
                )
            lab[a - 1 : b] = 1
        out.append(
            Sequence(
                name=folder.name,
                sources=(folder,),
                labels=lab,
                segments=(n,),
                masks=(),
                scene=gt_path.stem,
            )
        )
    return out


# --------------------------------------------------------------------------- CSV
def load_csv(root, labels: str | None = "csv") -> list[Sequence]:
    """Load any videos labelled by a ``video,frame,label`` CSV table.

    Parameters
    ----------
    root : path-like
        The CSV file, or a folder holding exactly one ``.csv`` file. Columns:
        ``video`` (path relative to the CSV's folder: a video file or an image
        folder), ``frame`` (0-based), ``label`` (0 = normal, 1 = abnormal); an
        optional ``scene`` column. Every frame ``0..max`` of a video must be
        listed exactly once; the video's frame count is its largest frame + 1.
    labels : {"csv"}, optional
        The only convention: the table's labels.

    Returns
    -------
    list of Sequence
        One per video, in order of first appearance; named by the video path
        without its suffix.

    Raises
    ------
    InputError
        A missing CSV or video, a missing column, a bad value, a duplicate frame, or
        frames missing from a video's listing (the message names them).
    """
    _label_convention("csv", labels)
    path = Path(root).expanduser()
    if not path.exists():
        raise InputError(f"label table {str(path)!r} does not exist")
    if path.is_dir():
        cands = sorted(path.glob("*.csv"))
        if len(cands) != 1:
            raise InputError(
                f"folder {str(path)!r} must hold exactly one .csv label table, "
                f"found {len(cands)}" + (f" ({', '.join(p.name for p in cands)})" if cands else "")
            )
        path = cands[0]
    rows, header = _read_table(path, ("video", "frame", "label"))
    if not rows:
        raise InputError(f"{str(path)!r} lists no frames")
    base = path.parent
    per: dict[str, dict[int, int]] = {}
    scenes: dict[str, str | None] = {}
    for line, row in enumerate(rows, start=2):
        video = row["video"]
        if not video:
            raise InputError(f"{str(path)!r} line {line}: empty `video`")
        fr = _int(row["frame"], path, line, "frame", minimum=0)
        v = _int(row["label"], path, line, "label")
        if v not in (0, 1):
            raise InputError(f"{str(path)!r} line {line}: `label` must be 0 or 1, got {v}")
        d = per.setdefault(video, {})
        if fr in d:
            raise InputError(f"{str(path)!r} line {line}: frame {fr} of {video!r} listed twice")
        d[fr] = v
        scenes.setdefault(video, row.get("scene") or None)
    missing = [base / v for v in per if not _exists(base / v)]
    if missing:
        raise InputError(f"video(s) listed in {str(path)!r} not found: {_list_missing(missing)}")
    out = []
    for video, d in per.items():
        n = max(d) + 1
        if len(d) != n:
            gaps = sorted(set(range(n)) - set(d))
            raise InputError(
                f"{str(path)!r}: {video!r} lists frames up to {n - 1} but lacks frame(s) "
                f"{gaps[:5]}" + (f" and {len(gaps) - 5} more" if len(gaps) > 5 else "")
            )
        lab = np.zeros(n, np.int8)
        lab[list(d)] = list(d.values())
        out.append(
            Sequence(
                name=Path(video).with_suffix("").as_posix(),
                sources=(base / video,),
                labels=lab,
                segments=(n,),
                scene=scenes[video],
            )
        )
    return out


# --------------------------------------------------------------------------- registry
Loader = Callable[..., list[Sequence]]

#: Dataset name -> loader ``load(root, labels=None) -> list[Sequence]``.
DATASETS: dict[str, Loader] = {"umn": load_umn, "ucsd": load_ucsd, "csv": load_csv}

#: Dataset name -> its label conventions; the first is the default.
LABEL_CONVENTIONS: dict[str, tuple[str, ...]] = {
    "umn": ("onset", "burned", "thirdparty"),
    "ucsd": ("gt",),
    "csv": ("csv",),
}


def get_dataset(name: str) -> Loader:
    """Return the loader registered as ``name`` (see :data:`DATASETS`).

    Raises
    ------
    FlowPortraitError
        For an unknown name; the message lists the valid ones.
    """
    try:
        return DATASETS[name]
    except (KeyError, TypeError):
        raise FlowPortraitError(
            f"unknown dataset {name!r}; choose one of: {', '.join(sorted(DATASETS))}"
        ) from None
