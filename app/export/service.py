"""Dataset exports for the admin: the learner's pairs CSV, HumanML3D texts, KIT-ML annotations.

Every export is built from ``app.annotation.pairs.list_pairs``, the same (segment, sentence)
pairs the worker trains on, so what an admin downloads is what the model learnt from.

- ``dataset_csv``: README's pairs format (``EXPORT_COLUMNS``); ``clip`` is the BVH path relative
  to the media directory, so ``motionscribe train --clips <data dir>/media --annotations
  export.csv`` reads it as is. Free-text cells (sentence, annotator, subject, clip name) that a
  spreadsheet would run as formulas get one leading ``'`` (``dataset.neutralise_cell``);
  ``read_pairs`` strips it from the sentence again. Numbers, ids, paths and timestamps are written
  by the service and never start with a formula character (times are >= 0), so they stay numbers.
- ``humanml3d_zip``: HumanML3D's text layout (Guo et al., CVPR 2022): ``texts/<segment id>.txt``
  with one ``caption#tokens#start#end`` line per sentence, tokens ``word/POS`` from the offline
  tagger in ``_tagger`` (HumanML3D used spaCy), ``0.0#0.0`` because each caption covers its whole
  segment; ``index.csv`` maps segment ids to clip and frames, ``all.txt`` lists the ids.
- ``kit_zip``: the KIT Motion-Language layout (Plappert et al. 2016): ``<id:05d>_annotations.json``
  (a JSON list of sentences) and ``<id:05d>_meta.json`` per motion (here: per segment), with the
  keys the KIT Motion Annotation Tool's dataset export writes plus a ``motionscribe`` block.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import tempfile
import zipfile
from collections.abc import Callable, Collection, Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import IO

from sqlalchemy.orm import Session

from app.annotation.models import USABLE_STATUSES
from app.annotation.pairs import EXPORT_COLUMNS, PairRow, as_pairs_record, list_pairs
from app.export._tagger import humanml3d_tokens
from app.training.dataset import neutralise_cell

log = logging.getLogger(__name__)

# Cells typed by people; everything else in EXPORT_COLUMNS is written by the service.
TEXT_COLUMNS = frozenset({"sentence", "annotator", "subject", "clip_name"})
CSV_CHUNK_ROWS = 500
FILE_CHUNK_BYTES = 64 * 1024
SPOOL_MAX_BYTES = 16 * 1024 * 1024  # archives larger than this go to a temporary file


def safe_record(row: PairRow) -> dict[str, str]:
    """One export row, free-text cells neutralised against spreadsheet formulas."""
    record = as_pairs_record(row)
    for column in TEXT_COLUMNS:
        record[column] = neutralise_cell(record[column])
    return record


def csv_chunks(rows: Iterable[PairRow]) -> Iterator[str]:
    """The CSV text (header first) in chunks of ``CSV_CHUNK_ROWS`` rows."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(EXPORT_COLUMNS), lineterminator="\r\n")
    writer.writeheader()
    n = 0
    for row in rows:
        writer.writerow(safe_record(row))
        n += 1
        if n % CSV_CHUNK_ROWS == 0:
            yield buffer.getvalue()
            buffer.seek(0)
            buffer.truncate()
    yield buffer.getvalue()


def dataset_csv(*, session: Session, statuses: Collection[str] = USABLE_STATUSES) -> Iterator[str]:
    """The pairs export as CSV text chunks. The query runs now; the rows are formatted lazily.

    ``statuses``: the review statuses of the sentences exported (default: all but rejected).
    """
    rows = list_pairs(session=session, statuses=statuses)
    log.info("exporting %d (segment, sentence) pairs as CSV", len(rows))
    return csv_chunks(rows)


@dataclass(frozen=True)
class ExportSegment:
    """One segment and its sentences, in the pairs' order (annotation id)."""

    rows: tuple[PairRow, ...]

    @property
    def first(self) -> PairRow:
        return self.rows[0]

    @property
    def segment_id(self) -> int:
        return self.first.segment_id

    @property
    def sentences(self) -> list[str]:
        return [r.sentence for r in self.rows]


def group_segments(rows: Sequence[PairRow]) -> list[ExportSegment]:
    """Pairs grouped by segment, in segment id order (``list_pairs`` sorts by segment)."""
    groups: dict[int, list[PairRow]] = {}
    for row in rows:
        groups.setdefault(row.segment_id, []).append(row)
    return [ExportSegment(tuple(g)) for _, g in sorted(groups.items())]


def humanml3d_caption(sentence: str) -> str:
    """The caption field: ``#`` separates the line's fields, so it cannot stay in the text."""
    return " ".join(sentence.replace("#", " ").split())


def humanml3d_text(segment: ExportSegment) -> str:
    """The segment's ``texts/<id>.txt``: ``caption#tokens#0.0#0.0`` per sentence."""
    lines = []
    for sentence in segment.sentences:
        caption = humanml3d_caption(sentence)
        lines.append(f"{caption}#{humanml3d_tokens(caption)}#0.0#0.0\n")
    return "".join(lines)


HUMANML3D_INDEX_COLUMNS = (
    "source_path",
    "start_frame",
    "end_frame",
    "new_name",
    "clip_id",
    "clip_name",
    "fps",
    "start_s",
    "end_s",
    "n_texts",
)

HUMANML3D_README = """MotionScribe export in the HumanML3D text layout.

texts/<segment id>.txt  one line per sentence: caption#tokens#start#end
                        tokens are word/POS (Universal POS; nouns and verbs as lemmas) from
                        MotionScribe's offline tagger, an imitation of the spaCy tagging HumanML3D
                        used; start#end is 0.0#0.0: every caption covers its whole segment.
index.csv               source_path (BVH, relative to the service's media directory),
                        start_frame, end_frame (end exclusive, the clip's own frame rate),
                        new_name (= the text file's name without .txt), clip and time columns.
all.txt                 every segment id, one per line (HumanML3D's split files have this form).
Motion features (new_joints/, new_joint_vecs/) are not included: compute them from the BVHs.
"""


def _index_row(segment: ExportSegment) -> list[str]:
    first = segment.first
    record = as_pairs_record(first)
    return [
        first.clip_path,
        str(first.start_frame),
        str(first.end_frame),
        str(segment.segment_id),
        str(first.clip_id),
        neutralise_cell(first.clip_name),
        repr(first.fps),
        record["start_s"],
        record["end_s"],
        str(len(segment.rows)),
    ]


def write_humanml3d(rows: Sequence[PairRow], out: IO[bytes]) -> int:
    """Write the HumanML3D archive of ``rows`` to ``out``; returns the number of segments."""
    segments = group_segments(rows)
    index = io.StringIO()
    writer = csv.writer(index, lineterminator="\n")
    writer.writerow(HUMANML3D_INDEX_COLUMNS)
    with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for segment in segments:
            archive.writestr(f"texts/{segment.segment_id}.txt", humanml3d_text(segment))
            writer.writerow(_index_row(segment))
        archive.writestr("index.csv", index.getvalue())
        archive.writestr("all.txt", "".join(f"{s.segment_id}\n" for s in segments))
        archive.writestr("README.txt", HUMANML3D_README)
    return len(segments)


def kit_meta(segment: ExportSegment) -> dict[str, object]:
    """``<id>_meta.json``: the KIT Motion Annotation Tool's keys, then where the motion is from."""
    first = segment.first
    record = as_pairs_record(first)
    return {
        "motion_annotation_tool": {
            "id": segment.segment_id,
            "annotation_ids": [r.annotation_id for r in segment.rows],
        },
        "source": {
            "institution": {"name": "MotionScribe", "identifier": "motionscribe"},
            "database": {
                "identifier": "motionscribe",
                "motion_id": first.clip_id,
                "motion_file_id": first.clip_id,
            },
        },
        "nb_annotations": len(segment.rows),
        "motionscribe": {
            "segment_id": segment.segment_id,
            "clip_id": first.clip_id,
            "clip_name": first.clip_name,
            "clip_path": first.clip_path,
            "fps": first.fps,
            "start_frame": first.start_frame,
            "end_frame": first.end_frame,
            "start_s": float(record["start_s"]),
            "end_s": float(record["end_s"]),
            "annotators": [r.annotator for r in segment.rows],
            "subjects": [r.subject for r in segment.rows],
            "time_s": [r.time_s for r in segment.rows],
        },
    }


def write_kit(rows: Sequence[PairRow], out: IO[bytes]) -> int:
    """Write the KIT-ML archive of ``rows`` to ``out``; returns the number of motions."""
    segments = group_segments(rows)
    with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for segment in segments:
            prefix = f"{segment.segment_id:05d}"
            archive.writestr(
                f"{prefix}_annotations.json", json.dumps(segment.sentences, ensure_ascii=False)
            )
            archive.writestr(f"{prefix}_meta.json", json.dumps(kit_meta(segment)))
    return len(segments)


def _archive(
    rows: Sequence[PairRow], write: Callable[[Sequence[PairRow], IO[bytes]], int]
) -> IO[bytes]:
    spool: IO[bytes] = tempfile.SpooledTemporaryFile(max_size=SPOOL_MAX_BYTES)
    try:
        n = write(rows, spool)
    except BaseException:
        spool.close()
        raise
    log.info("exported %d segments (%d sentences) with %s", n, len(rows), write.__name__)
    spool.seek(0)
    return spool


def humanml3d_zip(*, session: Session) -> IO[bytes]:
    """The HumanML3D archive as an open binary file at position 0 (the caller closes it)."""
    return _archive(list_pairs(session=session), write_humanml3d)


def kit_zip(*, session: Session) -> IO[bytes]:
    """The KIT-ML archive as an open binary file at position 0 (the caller closes it)."""
    return _archive(list_pairs(session=session), write_kit)


def file_chunks(handle: IO[bytes], chunk_bytes: int = FILE_CHUNK_BYTES) -> Iterator[bytes]:
    """Read ``handle`` to its end in chunks, then close it."""
    try:
        while chunk := handle.read(chunk_bytes):
            yield chunk
    finally:
        handle.close()
