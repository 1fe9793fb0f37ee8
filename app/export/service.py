"""Dataset exports for the admin: the learner's pairs CSV, HumanML3D texts, KIT-ML annotations.

Every export is built from ``app.annotation.pair_rows.list_pairs``, the same (segment, sentence)
pairs the worker trains on, so what an admin downloads is what the model learnt from.

- ``dataset_csv``: README's pairs format (``EXPORT_COLUMNS``); ``clip`` is the readable, unique
  ``clips/<clip id>-<name>.bvh`` under which ``dataset_zip`` ships each BVH beside ``pairs.csv``,
  so ``motionscribe train --clips <unzipped> --annotations <unzipped>/pairs.csv`` reads an
  export as it is. Seconds are the frame's time in the BVH (frame x Frame Time) with at most 6
  decimals, ``fps`` the rate the Frame Time stands for (30, not 30.0003); with
  ``include_unlinked`` the sentences no segment links yet follow as whole-clip rows. Free-text
  cells (sentence, annotator, subject, clip name) that a spreadsheet would run as formulas get
  one leading ``'`` (``pairs_format.neutralise_cell``); ``read_pairs`` strips it from the sentence
  again. Numbers, ids, paths and timestamps are written by the service and never start with a
  formula character (times are >= 0), so they stay numbers.
- ``dataset_zip`` / ``dataset_dir``: that CSV as ``pairs.csv`` with the BVHs it names, as an
  archive (the API) or a folder (``motionscribe export --out DIR``, for an admin on the server).
- ``humanml3d_zip``: HumanML3D's layout (Guo et al., CVPR 2022; see ``HUMANML3D_README``):
  ``index.csv`` with its four columns and frames at 20 fps, ``HumanML3D/texts/<6-digit id>.txt``
  with one ``caption#tokens#start#end`` line per sentence (tokens ``word/POS`` from the offline
  tagger in ``_tagger``; HumanML3D used spaCy), train/val/test split files by clip (80/5/15 by
  default), and the BVHs.
- ``kit_zip``: the KIT Motion-Language layout (Plappert et al. 2016): ``<id:05d>_annotations.json``
  (a JSON list of sentences) and ``<id:05d>_meta.json`` per motion (here: per segment), with the
  keys the KIT Motion Annotation Tool's dataset export writes plus a ``motionscribe`` block
  that names the clip as the other exports do (``clips/<id>-<name>.bvh``, shipped beside them;
  KIT's own ``_mmm.xml`` motions we do not have) and its nominal frame rate.
- ``label_studio_zip``: Label Studio's JSON tasks (a video task per clip with a region and
  sentences per segment and annotator, the active model's timeline as predictions) and a
  labeling config (``app.interchange.label_studio``).
- ``elan_zip``: one ELAN ``.eaf`` per clip (``app.interchange.elan``: a tier of segments, a tier
  of sentences per annotator, exact to the frame) with the clip's video and BVH.
"""

from __future__ import annotations

import csv
import functools
import hashlib
import io
import json
import logging
import math
import re
import shutil
import tempfile
import zipfile
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.annotation.pair_rows import (
    EXPORT_COLUMNS,
    PairRow,
    PairSelection,
    as_pairs_record,
    check_annotators,
    export_clip_path,
    list_pairs,
    list_unlinked,
)
from app.clips.models import Clip
from app.errors import InvalidInput, NotFound
from app.export._tagger import humanml3d_tokens
from app.interchange import label_studio
from app.interchange.elan import ElanSegment, ElanSentence, write_eaf
from app.motion.bvh import nominal_fps
from app.pairs_format import neutralise_cell, pairs_csv

log = logging.getLogger(__name__)

CSV_CHUNK_ROWS = 500
FILE_CHUNK_BYTES = 64 * 1024
SPOOL_MAX_BYTES = 16 * 1024 * 1024  # archives larger than this go to a temporary file


def csv_chunks(rows: Iterable[PairRow]) -> Iterator[str]:
    """The CSV text (header first) in chunks of ``CSV_CHUNK_ROWS`` rows."""
    records = (as_pairs_record(row) for row in rows)
    return pairs_csv(records, EXPORT_COLUMNS, chunk_rows=CSV_CHUNK_ROWS)


def dataset_csv(
    *,
    session: Session,
    selection: PairSelection | None = None,
    include_unlinked: bool = False,
    part: str | None = None,
) -> Iterator[str]:
    """The pairs export as CSV text chunks. The query runs now; the rows are formatted lazily.

    ``selection``: which sentences (default: every one not rejected, pending included).
    ``include_unlinked``: also the sentences no segment links yet, as whole-clip rows.
    ``part``: only the clips of that part of the train/val/test split (:func:`clip_split`).
    """
    rows = _rows(session, selection, include_unlinked, part)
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
        segment_id = self.first.segment_id
        assert segment_id is not None, "group_segments takes linked pairs only"
        return segment_id

    @property
    def sentences(self) -> list[str]:
        return [r.sentence for r in self.rows]


def group_segments(rows: Sequence[PairRow]) -> list[ExportSegment]:
    """Pairs grouped by segment, in segment id order (``list_pairs`` sorts by segment)."""
    groups: dict[int, list[PairRow]] = {}
    for row in rows:
        if row.segment_id is None:
            raise ValueError(f"annotation {row.annotation_id} is not linked to a segment")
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


# HumanML3D's index.csv has exactly these columns (pandas and line-splitting readers alike);
# what MotionScribe adds goes into HumanML3D/motionscribe.csv instead.
HUMANML3D_INDEX_COLUMNS = ("source_path", "start_frame", "end_frame", "new_name")
HUMANML3D_FPS = 20  # HumanML3D's motions are resampled to 20 fps; its frame indices count those
HUMANML3D_SPLIT_FILES = ("train", "val", "test")
HUMANML3D_SPLIT = (0.80, 0.05, 0.15)  # HumanML3D's train/val/test shares
SEGMENTS_COLUMNS = (
    "new_name",
    "segment_id",
    "clip_id",
    "clip_name",
    "clip",
    "split",
    "fps",
    "start_frame",
    "end_frame",
    "start_s",
    "end_s",
    "n_texts",
)

HUMANML3D_README = """MotionScribe export in the HumanML3D layout (Guo et al., CVPR 2022).

index.csv                    source_path,start_frame,end_frame,new_name as HumanML3D's: the
                             motion's source (a BVH in clips/ here) and the segment's frames
                             [start_frame, end_frame) at 20 fps (resample the BVH to 20 fps
                             first, as HumanML3D's pose_data are); new_name is <id>.npy.
HumanML3D/texts/<id>.txt     one line per sentence: caption#tokens#start#end; tokens are word/POS
                             (Universal POS; nouns and verbs as lemmas) from MotionScribe's
                             offline tagger, an imitation of HumanML3D's spaCy tagging;
                             start#end is 0.0#0.0: every caption covers its whole segment.
HumanML3D/train.txt val.txt test.txt
                             the ids of each split, one a line (always all three, empty when a
                             split has no clip); train_val.txt is train and val, all.txt all.
                             A clip's segments share a split, chosen from the clip's id alone,
                             so a clip keeps its split in every later export.
HumanML3D/motionscribe.csv   what MotionScribe knows besides: segment and clip ids, the clip's
                             name, its frames and seconds at its own frame rate, the split.
clips/<clip id>-<name>.bvh   the motion capture the segments come from.
<id> is the segment id in six digits (000042), so it stays the same in every export.
Motion features (new_joints/, new_joint_vecs/, Mean.npy, Std.npy) are not included: compute
them from the BVHs with HumanML3D's motion_representation.
"""


def humanml3d_id(segment_id: int) -> str:
    """HumanML3D's six-digit motion id (``000042``), from the stable segment id."""
    return f"{segment_id:06d}"


# Three shares, not all zero, or nothing for the default (parse_split's rule, for a schema).
_SHARE = r"\s*[0-9]+(?:\.[0-9]+)?\s*"
_ZERO = r"\s*0+(?:\.0+)?\s*"
_SOME = r"\s*(?:[0-9]*[1-9][0-9]*(?:\.[0-9]+)?|[0-9]+\.[0-9]*[1-9][0-9]*)\s*"
SPLIT_PATTERN = (
    rf"^(?:\s*|{_SOME},{_SHARE},{_SHARE}|{_ZERO},{_SOME},{_SHARE}|{_ZERO},{_ZERO},{_SOME})$"
)


def parse_split(text: str | None) -> tuple[float, float, float]:
    """``?split=80,5,15`` (any scale; shares of train, val, test) -> fractions summing to 1."""
    if text is None or not text.strip():
        return HUMANML3D_SPLIT
    if re.fullmatch(SPLIT_PATTERN, text) is None:
        raise InvalidInput(
            f"split must be three shares >= 0 for train,val,test, e.g. 80,5,15 (got {text!r})"
        )
    try:
        parts = [float(part) for part in text.split(",")]
    except ValueError:
        raise InvalidInput(f"split must be three numbers train,val,test (got {text!r})") from None
    if len(parts) != 3 or any(not math.isfinite(p) or p < 0 for p in parts) or sum(parts) <= 0:
        raise InvalidInput(
            f"split must be three shares >= 0 for train,val,test, e.g. 80,5,15 (got {text!r})"
        )
    total = sum(parts)
    return (parts[0] / total, parts[1] / total, parts[2] / total)


def clip_split(clip_id: int, shares: tuple[float, float, float] = HUMANML3D_SPLIT) -> str:
    """ "train", "val" or "test" for every segment of a clip: a hash of the clip id placed on
    [0, 1), so the split is deterministic and a clip never changes split as the data grows
    (a model trained on an earlier export's train set is never tested on its own clips)."""
    digest = hashlib.sha256(f"motionscribe-split:{clip_id}".encode()).digest()
    u = int.from_bytes(digest[:8], "big") / 2.0**64
    if u < shares[0]:
        return "train"
    return "val" if u < shares[0] + shares[1] else "test"


def _frames_at(frame: int, fps: float, rate: int) -> int:
    return round(frame * rate / fps)


def write_humanml3d(
    rows: Sequence[PairRow],
    out: IO[bytes],
    *,
    media_dir: Path,
    shares: tuple[float, float, float] = HUMANML3D_SPLIT,
) -> int:
    """Write the HumanML3D archive of ``rows`` to ``out``; returns the number of segments."""
    segments = group_segments(rows)
    index = io.StringIO()
    index_writer = csv.writer(index, lineterminator="\n")
    index_writer.writerow(HUMANML3D_INDEX_COLUMNS)
    ours = io.StringIO()
    ours_writer = csv.writer(ours, lineterminator="\n")
    ours_writer.writerow(SEGMENTS_COLUMNS)
    splits: dict[str, list[str]] = {name: [] for name in HUMANML3D_SPLIT_FILES}
    with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for segment in segments:
            first = segment.first
            motion_id = humanml3d_id(segment.segment_id)
            split = clip_split(first.clip_id, shares)
            splits[split].append(motion_id)
            archive.writestr(f"HumanML3D/texts/{motion_id}.txt", humanml3d_text(segment))
            start = _frames_at(first.start_frame, first.fps, HUMANML3D_FPS)
            end = max(start + 1, _frames_at(first.end_frame, first.fps, HUMANML3D_FPS))
            clip = export_clip_path(first.clip_id, first.clip_name)
            index_writer.writerow([f"./{clip}", start, end, f"{motion_id}.npy"])
            record = as_pairs_record(first)
            ours_writer.writerow(
                [
                    motion_id,
                    segment.segment_id,
                    first.clip_id,
                    neutralise_cell(first.clip_name),
                    clip,
                    split,
                    record["fps"],
                    first.start_frame,
                    first.end_frame,
                    record["start_s"],
                    record["end_s"],
                    len(segment.rows),
                ]
            )
        archive.writestr("index.csv", index.getvalue())
        for name, ids in splits.items():
            archive.writestr(f"HumanML3D/{name}.txt", "".join(f"{i}\n" for i in ids))
        train_val = splits["train"] + splits["val"]
        archive.writestr("HumanML3D/train_val.txt", "".join(f"{i}\n" for i in train_val))
        every = [humanml3d_id(s.segment_id) for s in segments]
        archive.writestr("HumanML3D/all.txt", "".join(f"{i}\n" for i in every))
        archive.writestr("HumanML3D/motionscribe.csv", ours.getvalue())
        archive.writestr("README.txt", HUMANML3D_README)
        _write_clips(archive, rows, media_dir)
    return len(segments)


def _clip_files(rows: Iterable[PairRow], media_dir: Path) -> Iterator[tuple[Path, str]]:
    """(stored BVH, ``clips/<id>-<name>.bvh``) for each clip the rows name, once."""
    seen: set[int] = set()
    for row in rows:
        if row.clip_id in seen:
            continue
        seen.add(row.clip_id)
        source = media_dir / row.clip_path
        if not source.is_file():
            raise NotFound(f"clip {row.clip_id}'s BVH is missing from the media directory")
        yield source, export_clip_path(row.clip_id, row.clip_name)


def _write_clips(archive: zipfile.ZipFile, rows: Iterable[PairRow], media_dir: Path) -> None:
    """Each clip the rows name, once, as ``clips/<id>-<name>.bvh``."""
    for source, name in _clip_files(rows, media_dir):
        archive.write(source, name)


DATASET_README = """MotionScribe dataset export: the pairs the learner trains on, and their clips.

pairs.csv                    one row per (segment, sentence) in the pairs format of MotionScribe's
                             README (clip, start_s, end_s, sentence, annotator, subject, time_s,
                             then ids, frames, the clip's frame rate, review status); rows
                             without a segment_id are sentences not linked yet, as whole-clip
                             rows at their time (only with ?include=unlinked or
                             motionscribe export --include-unlinked).
clips/<clip id>-<name>.bvh   the motion capture, under the names the clip column uses.

Train and evaluate on it as it is:
    motionscribe train --clips . --annotations pairs.csv --out model.msm
    motionscribe evaluate --clips . --annotations pairs.csv
"""


def write_dataset(rows: Sequence[PairRow], out: IO[bytes], *, media_dir: Path) -> int:
    """pairs.csv and every clip it names; returns the number of rows."""
    with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("pairs.csv", "".join(csv_chunks(rows)))
        archive.writestr("README.txt", DATASET_README)
        _write_clips(archive, rows, media_dir)
    return len(rows)


def write_dataset_dir(rows: Sequence[PairRow], out: Path, *, media_dir: Path) -> int:
    """The dataset export as a folder: ``out/pairs.csv``, ``out/README.txt`` and
    ``out/clips/<id>-<name>.bvh``, what ``dataset.zip`` holds; returns the number of rows.

    ``out`` must not exist yet, or be an empty folder. Everything is written into a folder
    beside it first and renamed into place at the end, so a failure (a clip's BVH missing from
    the media directory, a full disk) leaves nothing half written.
    """
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise InvalidInput(f"{out} already exists and is not an empty folder")
    if not out.parent.is_dir():
        raise InvalidInput(f"{out.parent} is not a folder")
    partial = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    try:
        with (partial / "pairs.csv").open("w", encoding="utf-8", newline="") as pairs:
            pairs.writelines(csv_chunks(rows))
        (partial / "README.txt").write_text(DATASET_README, encoding="utf-8")
        (partial / "clips").mkdir()
        for source, name in _clip_files(rows, media_dir):
            shutil.copyfile(source, partial / name)
        if out.exists():
            out.rmdir()  # empty (checked above): the rename takes its place
        partial.rename(out)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    log.info("exported %d (segment, sentence) pairs to %s", len(rows), out)
    return len(rows)


def dataset_dir(
    *,
    session: Session,
    media_dir: Path,
    out: Path,
    selection: PairSelection | None = None,
    include_unlinked: bool = False,
    part: str | None = None,
) -> int:
    """``dataset.zip``'s contents written to the folder ``out`` (``motionscribe export``), so
    ``motionscribe train --clips out --annotations out/pairs.csv`` runs on it as it is."""
    rows = _rows(session, selection, include_unlinked, part)
    return write_dataset_dir(rows, out, media_dir=media_dir)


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
            "clip_path": record["clip"],  # the BVH in this archive, not the store's path
            "fps": nominal_fps(first.fps),
            "start_frame": first.start_frame,
            "end_frame": first.end_frame,
            "start_s": float(record["start_s"]),
            "end_s": float(record["end_s"]),
            "annotators": [r.annotator for r in segment.rows],
            "subjects": [r.subject for r in segment.rows],
            "time_s": [r.time_s for r in segment.rows],
        },
    }


def write_kit(rows: Sequence[PairRow], out: IO[bytes], *, media_dir: Path) -> int:
    """Write the KIT-ML archive of ``rows`` (with the clips' BVHs) to ``out``; returns the
    number of motions."""
    segments = group_segments(rows)
    with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for segment in segments:
            prefix = f"{segment.segment_id:05d}"
            archive.writestr(
                f"{prefix}_annotations.json", json.dumps(segment.sentences, ensure_ascii=False)
            )
            archive.writestr(f"{prefix}_meta.json", json.dumps(kit_meta(segment)))
        _write_clips(archive, rows, media_dir)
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
    name = getattr(write, "__name__", None) or getattr(write, "func", write).__name__
    log.info("exported %d items (%d sentences) with %s", n, len(rows), name)
    spool.seek(0)
    return spool


SPLIT_PARTS = ("train", "val", "test")


def _rows(
    session: Session,
    selection: PairSelection | None,
    include_unlinked: bool = False,
    part: str | None = None,
    shares: tuple[float, float, float] = HUMANML3D_SPLIT,
) -> list[PairRow]:
    """The rows an export writes: ``selection``'s pairs (and unlinked sentences), and with
    ``part`` only the clips ``clip_split`` puts in that part."""
    selection = selection or PairSelection()
    check_annotators(session, selection)
    if part is not None and part not in SPLIT_PARTS:
        raise InvalidInput(f"part must be one of {', '.join(SPLIT_PARTS)} (got {part!r})")
    rows = list_pairs(session=session, selection=selection)
    if include_unlinked:
        rows += list_unlinked(session=session, selection=selection)
    if part is not None:
        rows = [r for r in rows if clip_split(r.clip_id, shares) == part]
    return rows


@dataclass(frozen=True)
class ExportSummary:
    """What an export with these choices holds."""

    sentences: int
    segments: int  # linked segments (unlinked sentences are whole-clip rows, not counted)
    clips: int
    annotators: int


def summary(
    *,
    session: Session,
    selection: PairSelection | None = None,
    include_unlinked: bool = False,
    part: str | None = None,
) -> ExportSummary:
    """The counts of what the pairs export would hold (the Admin page shows them live)."""
    rows = _rows(session, selection, include_unlinked, part)
    return ExportSummary(
        sentences=len(rows),
        segments=len({r.segment_id for r in rows if r.segment_id is not None}),
        clips=len({r.clip_id for r in rows}),
        annotators=len({r.annotator for r in rows}),
    )


def dataset_zip(
    *,
    session: Session,
    media_dir: Path,
    selection: PairSelection | None = None,
    include_unlinked: bool = False,
    part: str | None = None,
) -> IO[bytes]:
    """pairs.csv with its clips as an open binary file at position 0 (the caller closes it)."""
    rows = _rows(session, selection, include_unlinked, part)
    return _archive(rows, functools.partial(write_dataset, media_dir=media_dir))


def humanml3d_zip(
    *,
    session: Session,
    media_dir: Path,
    shares: tuple[float, float, float] = HUMANML3D_SPLIT,
    selection: PairSelection | None = None,
    part: str | None = None,
) -> IO[bytes]:
    """The HumanML3D archive as an open binary file at position 0 (the caller closes it)."""
    write = functools.partial(write_humanml3d, media_dir=media_dir, shares=shares)
    return _archive(_rows(session, selection, part=part, shares=shares), write)


def kit_zip(
    *,
    session: Session,
    media_dir: Path,
    selection: PairSelection | None = None,
    part: str | None = None,
) -> IO[bytes]:
    """The KIT-ML archive as an open binary file at position 0 (the caller closes it)."""
    rows = _rows(session, selection, part=part)
    return _archive(rows, functools.partial(write_kit, media_dir=media_dir))


ELAN_README = """MotionScribe export for ELAN (The Language Archive's annotation tool).

<clip id>-<name>.eaf         one ELAN file per clip: the tier "segments" (one annotation per
                             segment, "segment <id>") and a tier per annotator, "sentences
                             <annotator>" (PARTICIPANT <annotator>), holding each of their
                             sentences over the segment it describes, and "written
                             <annotator>": each sentence at the moment it was written for.
                             Times are the segments' frames in milliseconds; the properties
                             motionscribe:clip and motionscribe:fps name the clip and its
                             frame rate.
videos/<clip id>-<name>.mp4  the clip's rendered video, linked from its .eaf (open the .eaf in
                             ELAN from this folder and it plays beside the tiers).
clips/<clip id>-<name>.bvh   the motion capture.
Import the folder (zipped) back with format "elan"; docs/interchange.md says what maps to what.
"""


@dataclass(frozen=True)
class ClipMedia:
    """What an export needs of a clip beside its pairs: frames, video, the model's timeline."""

    n_frames: int
    video_path: str | None
    drafts: list[dict[str, object]] | None
    model_version: int | None


def _clip_media(session: Session, rows: Sequence[PairRow]) -> dict[int, ClipMedia]:
    ids = sorted({r.clip_id for r in rows})
    out: dict[int, ClipMedia] = {}
    for start in range(0, len(ids), 500):
        query = select(
            Clip.id, Clip.n_frames, Clip.video_path, Clip.drafts, Clip.uncertainty_model
        ).where(Clip.id.in_(ids[start : start + 500]))
        for clip_id, n_frames, video, drafts, version in session.execute(query):
            out[int(clip_id)] = ClipMedia(int(n_frames), video, drafts, version)
    return out


def _by_clip(rows: Sequence[PairRow]) -> list[tuple[int, list[PairRow]]]:
    """The rows of each clip, by clip id."""
    groups: dict[int, list[PairRow]] = {}
    for row in rows:
        groups.setdefault(row.clip_id, []).append(row)
    return sorted(groups.items())


def _export_stem(clip_id: int, clip_name: str) -> str:
    """``<id>-<name>`` of the clip's export path ``clips/<id>-<name>.bvh``, for its other files."""
    return export_clip_path(clip_id, clip_name)[len("clips/") : -len(".bvh")]


def _write_video(
    archive: zipfile.ZipFile, media_dir: Path, clip_id: int, clip_name: str, video: str | None
) -> str | None:
    """The clip's rendered video as ``videos/<id>-<name>.mp4`` in the archive, when it has one;
    its path there."""
    if not video or not (media_dir / video).is_file():
        return None
    member = f"videos/{_export_stem(clip_id, clip_name)}.mp4"
    archive.write(media_dir / video, member)
    return member


def write_elan(
    rows: Sequence[PairRow], out: IO[bytes], *, media_dir: Path, clips: dict[int, ClipMedia]
) -> int:
    """One ``.eaf`` per clip of ``rows`` (with its video, when rendered, and its BVH); returns
    the number of clips."""
    by_clip = _by_clip(rows)
    with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for clip_id, clip_rows in by_clip:
            first = clip_rows[0]
            media = _write_video(
                archive, media_dir, clip_id, first.clip_name, clips[clip_id].video_path
            )
            segments = [
                ElanSegment(
                    segment_id=segment.segment_id,
                    start_frame=segment.first.start_frame,
                    end_frame=segment.first.end_frame,
                    sentences=tuple(
                        ElanSentence(r.annotator, r.sentence, r.time_s) for r in segment.rows
                    ),
                )
                for segment in group_segments(clip_rows)
            ]
            archive.writestr(
                f"{_export_stem(clip_id, first.clip_name)}.eaf",
                write_eaf(
                    clip_name=first.clip_name,
                    fps=nominal_fps(first.fps),
                    segments=segments,
                    media=media,
                ),
            )
        archive.writestr("README.txt", ELAN_README)
        _write_clips(archive, rows, media_dir)
    return len(by_clip)


def elan_zip(
    *,
    session: Session,
    media_dir: Path,
    selection: PairSelection | None = None,
    part: str | None = None,
) -> IO[bytes]:
    """The ELAN archive as an open binary file at position 0 (the caller closes it)."""
    rows = _rows(session, selection, part=part)
    write = functools.partial(write_elan, media_dir=media_dir, clips=_clip_media(session, rows))
    return _archive(rows, write)


LABEL_STUDIO_README = """MotionScribe export for Label Studio (HumanSignal's labelling tool).

label_config.xml             the project's labeling config: each task's video with a timeline
                             ("motion" regions) and a sentence box per region. Paste it into
                             Settings > Labeling Interface.
tasks.json                   one task per clip: data.video (videos/<clip id>-<name>.mp4, below:
                             serve the folder, e.g. as Label Studio's local storage, or rewrite
                             the paths), data.clip, data.fps; an annotation per annotator (their
                             segments as regions, frames counted from 1 and the end frame
                             included, and their sentences); and the active model's timeline of
                             the clip as a prediction, to review in Label Studio.
videos/<clip id>-<name>.mp4  the rendered videos (one video frame per motion frame).
clips/<clip id>-<name>.bvh   the motion capture.
Export the project from Label Studio as JSON and import it back with format "label-studio".
"""


def write_label_studio(
    rows: Sequence[PairRow], out: IO[bytes], *, media_dir: Path, clips: dict[int, ClipMedia]
) -> int:
    """tasks.json (a task per clip of ``rows``), label_config.xml, the videos and BVHs; returns
    the number of tasks."""
    tasks = []
    with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for clip_id, clip_rows in _by_clip(rows):
            first, media = clip_rows[0], clips[clip_id]
            video = _write_video(archive, media_dir, clip_id, first.clip_name, media.video_path)
            regions: dict[str, list[label_studio.Region]] = {}
            for segment in group_segments(clip_rows):
                mine: dict[str, list[str]] = {}
                for r in segment.rows:
                    mine.setdefault(r.annotator, []).append(r.sentence)
                for annotator, sentences in mine.items():
                    regions.setdefault(annotator, []).append(
                        label_studio.Region(
                            region_id=f"segment-{segment.segment_id}",
                            start_frame=segment.first.start_frame,
                            end_frame=segment.first.end_frame,
                            sentences=tuple(sentences),
                        )
                    )
            tasks.append(
                label_studio.task(
                    clip_id=clip_id,
                    clip_name=first.clip_name,
                    fps=nominal_fps(first.fps),
                    n_frames=media.n_frames,
                    video=video,
                    by_annotator=regions,
                    prediction=media.drafts,
                    model_version=media.model_version,
                )
            )
        archive.writestr("tasks.json", label_studio.dumps(tasks))
        archive.writestr("label_config.xml", label_studio.LABEL_CONFIG)
        archive.writestr("README.txt", LABEL_STUDIO_README)
        _write_clips(archive, rows, media_dir)
    return len(tasks)


def label_studio_zip(
    *,
    session: Session,
    media_dir: Path,
    selection: PairSelection | None = None,
    part: str | None = None,
) -> IO[bytes]:
    """The Label Studio archive as an open binary file at position 0 (the caller closes it)."""
    rows = _rows(session, selection, part=part)
    write = functools.partial(
        write_label_studio, media_dir=media_dir, clips=_clip_media(session, rows)
    )
    return _archive(rows, write)


def file_chunks(handle: IO[bytes], chunk_bytes: int = FILE_CHUNK_BYTES) -> Iterator[bytes]:
    """Read ``handle`` to its end in chunks, then close it."""
    try:
        while chunk := handle.read(chunk_bytes):
            yield chunk
    finally:
        handle.close()
