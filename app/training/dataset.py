"""The pairs dataset on disk: ``pairs.csv`` rows grouped into segments, and their features.

Format (the admin export writes the same): one row per (segment, sentence).

===========  ========  ==========================================================
column       required  meaning
===========  ========  ==========================================================
clip         yes       BVH path relative to the clips folder (``--clips``)
start_s      yes       segment start in seconds; empty = start of the clip
end_s        yes       segment end in seconds; empty = end of the clip
sentence     yes       one annotator's sentence for the segment
annotator    no        who wrote it
subject      no        the subject word the task gave ("a person", "he")
time_s       no        playback time the sentence was written for
split        no        ``train`` or ``test`` (``evaluate --split-column split``)
label        no        a ground-truth motion label, used only to score recognition
provenance   no        ``typed``, ``draft-accepted`` or ``draft-edited`` (model drafts)
draft_model  no        the model version whose draft the annotator saw
===========  ========  ==========================================================

Rows with the same clip, start_s and end_s are several annotators' sentences for one segment.
Other columns (ids, timestamps) are carried along and ignored. An accepted model draft is not an
annotator's own sentence: training counts it as ``DRAFT_POLICIES`` says (default: not at all).

Spreadsheet safety: the admin export prefixes one ``'`` to a text cell that a spreadsheet would
run as a formula (it starts with ``= + - @``, a tab or a CR, possibly after quotes; OWASP "CSV
injection"). ``read_pairs`` strips that one quote again from ``sentence`` (``restore_cell``), so a
sentence round-trips exactly; a hand-written sentence that itself starts with ``'=`` loses its
quote.
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from app.clips.motion_input import motion_input
from app.errors import InvalidInput
from app.learning.text import normalise_sentence
from app.motion.bvh import read_bvh
from app.motion.features import FeatureConfig, extract_features, slice_segment
from app.pairs_format import (
    REQUIRED_COLUMNS,
    pairs_csv,
    restore_cell,
)

# What training makes of an accepted model draft (provenance ``draft-accepted``): ``exclude``
# leaves it out, so the model never learns from its own voice; ``once`` keeps one copy per
# segment and model version, written by that model as if it were one more annotator; ``include``
# counts every copy as its acceptor's own sentence (the naive choice, kept to measure against).
DRAFT_POLICIES = ("exclude", "once", "include")
DRAFT_ACCEPTED = "draft-accepted"
SPLITS = frozenset({"train", "test"})


def write_pairs(
    path: str | os.PathLike[str],
    records: Sequence[Mapping[str, object]],
    columns: Sequence[str] | None = None,
) -> Path:
    """Write ``records`` as a pairs CSV (columns: the first record's keys unless given)."""
    path = Path(path)
    if columns is None:
        columns = list(records[0]) if records else list(REQUIRED_COLUMNS)
    with path.open("w", newline="", encoding="utf-8") as f:
        for chunk in pairs_csv(records, columns, lineterminator="\n"):
            f.write(chunk)
    return path


@dataclass
class PairsSegment:
    """One motion segment with every sentence written for it."""

    clip: str
    start_s: float | None
    end_s: float | None
    sentences: list[str] = field(default_factory=list)
    # Who wrote each sentence (the ``annotator`` column; "" where the file does not say).
    annotators: list[str] = field(default_factory=list)
    split: str | None = None
    label: str | None = None
    # Recording session (the optional ``session`` column): held-out folds inside training keep
    # a session together, so probabilities are fitted on performances as new as a new clip's.
    session: str | None = None
    line: int = 0  # first line of the CSV that names this segment, for messages

    @property
    def key(self) -> tuple[str, float | None, float | None]:
        return (self.clip, self.start_s, self.end_s)

    def add(self, sentence: str, annotator: str = "") -> None:
        """One more sentence (whitespace collapsed) and who wrote it ("" when unknown)."""
        self.sentences.append(" ".join(sentence.split()))
        self.annotators.append(annotator.strip())

    def add_row(
        self, sentence: str, annotator: str, provenance: str, draft_model: str, drafts: str
    ) -> None:
        """A sentence of the pairs data with its provenance: an accepted model draft counts as
        ``drafts`` says (``DRAFT_POLICIES``), any other sentence as its author's own."""
        if provenance != DRAFT_ACCEPTED or drafts == "include":
            self.add(sentence, annotator)
        elif drafts == "once":
            author = f"model-v{draft_model}" if draft_model else "model"
            words = normalise_sentence(sentence)
            for said, by in zip(self.sentences, self.annotators, strict=True):
                if by == author and normalise_sentence(said) == words:
                    return  # this model's words are in the segment already
            self.add(sentence, author)


def _parse_time(value: str, column: str, line: int) -> float | None:
    value = value.strip()
    if not value:
        return None
    try:
        t = float(value)
    except ValueError:
        raise InvalidInput(f"line {line}: {column} {value!r} is not a number of seconds") from None
    if not math.isfinite(t) or t < 0:
        raise InvalidInput(f"line {line}: {column} must be a finite time >= 0 (got {value!r})")
    return t


def check_draft_policy(policy: str) -> None:
    if policy not in DRAFT_POLICIES:
        raise InvalidInput(f"drafts must be one of {', '.join(DRAFT_POLICIES)} (got {policy!r})")


def read_pairs(
    path: str | os.PathLike[str],
    *,
    split_column: str | None = None,
    drafts: str = "exclude",
) -> list[PairsSegment]:
    """Read ``pairs.csv`` into segments, in order of first appearance; accepted model drafts
    (the ``provenance`` column) count as ``drafts`` says (``DRAFT_POLICIES``), and a segment
    with nothing else is left out when they do not count.

    Raises InvalidInput naming the line for a missing column, a bad time, an empty sentence,
    a segment whose end is not after its start, or a split value other than train/test.
    """
    check_draft_policy(drafts)
    path = Path(path)
    try:
        handle = path.open(newline="", encoding="utf-8-sig")
    except OSError as e:
        raise InvalidInput(f"cannot read {path}: {e.strerror}") from None
    segments: dict[tuple[str, float | None, float | None], PairsSegment] = {}
    with handle:
        try:
            reader = csv.DictReader(handle)
            columns = reader.fieldnames or []
            missing = [c for c in REQUIRED_COLUMNS if c not in columns]
            if missing:
                raise InvalidInput(
                    f"{path}: missing required column(s) {', '.join(missing)} "
                    f"(found: {', '.join(columns) or 'none'})"
                )
            if split_column and split_column not in columns:
                raise InvalidInput(f"{path}: no column {split_column!r} for --split-column")
            for row in reader:
                line = reader.line_num
                clip = (row["clip"] or "").strip()
                sentence = " ".join(restore_cell(row["sentence"] or "").split())
                if not clip:
                    raise InvalidInput(f"line {line}: empty clip")
                if not sentence:
                    raise InvalidInput(f"line {line}: empty sentence")
                start = _parse_time(row["start_s"] or "", "start_s", line)
                end = _parse_time(row["end_s"] or "", "end_s", line)
                if start is not None and end is not None and end <= start:
                    raise InvalidInput(f"line {line}: end_s {end} is not after start_s {start}")
                split = None
                if split_column:
                    split = (row[split_column] or "").strip().lower() or "train"
                    if split not in SPLITS:
                        raise InvalidInput(
                            f"line {line}: {split_column} must be train or test (got {split!r})"
                        )
                segment = segments.setdefault(
                    (clip, start, end), PairsSegment(clip, start, end, split=split, line=line)
                )
                if split is not None and segment.split != split:
                    raise InvalidInput(
                        f"line {line}: segment of {clip} is split {split!r} here but "
                        f"{segment.split!r} on line {segment.line}"
                    )
                label = (row.get("label") or "").strip()
                if label:
                    segment.label = label
                session = (row.get("session") or "").strip()
                if session:
                    segment.session = session
                segment.add_row(
                    sentence,
                    row.get("annotator") or "",
                    (row.get("provenance") or "").strip(),
                    (row.get("draft_model") or "").strip(),
                    drafts,
                )
        except csv.Error as e:
            raise InvalidInput(f"{path}: line {reader.line_num}: {e}") from None
        except UnicodeDecodeError:
            raise InvalidInput(f"{path}: not UTF-8 text") from None
    # A segment whose every sentence was an accepted draft that does not count is not learnt.
    kept = [segment for segment in segments.values() if segment.sentences]
    if not kept:
        raise InvalidInput(f"{path}: no rows")
    return kept


def load_segment_features(
    segments: Sequence[PairsSegment],
    clips_dir: str | os.PathLike[str],
    config: FeatureConfig,
    *,
    progress: bool = False,
) -> list[np.ndarray]:
    """Features of each segment, shape (n_frames_i, n_dims); each clip is parsed once."""
    from tqdm import tqdm

    clips_dir = Path(clips_dir)
    cache: dict[str, np.ndarray] = {}
    out = []
    for segment in tqdm(segments, desc="features", unit="segment", disable=not progress):
        if segment.clip not in cache:
            cache[segment.clip] = clip_features(clips_dir / segment.clip, config)
        piece = segment_features(cache[segment.clip], config.fps, segment.start_s, segment.end_s)
        if piece is None or len(piece) < 2:
            raise InvalidInput(
                f"segment {segment.clip} [{segment.start_s}, {segment.end_s}] (line {segment.line})"
                f" holds {0 if piece is None else len(piece)} frame(s) at {config.fps} fps:"
                " too short, or outside the clip"
            )
        out.append(piece)
    return out


def segment_features(
    features: np.ndarray, fps: float, start_s: float | None, end_s: float | None
) -> np.ndarray | None:
    """The rows of a clip's features inside [start_s, end_s), or None when nothing is inside."""
    try:
        return slice_segment(features, fps, start_s, end_s)
    except ValueError:
        return None


def clip_features(path: Path, config: FeatureConfig) -> np.ndarray:
    """Parse one BVH and extract its features, turning core errors into InvalidInput."""
    if not path.is_file():
        hint = ""
        if path.parent.name == "clips":  # the export's clips/<id>-<name>.bvh
            hint = (
                " (a CSV exported from the service names its clips clips/<id>-<name>.bvh, which"
                " the media folder does not hold: train on dataset.zip or on the folder that"
                " `motionscribe export --out DIR` writes)"
            )
        raise InvalidInput(f"clip not found: {path}{hint}")
    with motion_input(str(path)):
        return extract_features(read_bvh(path), config)
