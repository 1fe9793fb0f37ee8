"""Importing annotations: match clips, check every sentence, then all of it in one transaction.

``import_annotations`` reads an upload (``app.interchange.formats``) and works out what it would
do: which clips the file's names match (by name, or by the stem of a name: ``walk_01`` matches
the clip ``walk_01.bvh``), which clips it would create from the motion files the archive
carries, which sentences and segments are new and which are already here (the same file
imported twice adds nothing), and every row refused with the reason: no such clip, a span
outside the clip, a sentence the quality checks refuse. With ``commit`` false that summary is
all (the dry run); with ``commit`` true the same work is written in one transaction, or
nothing is.

Imported sentences keep their original annotator ids, namespaced (``kit:3``): each becomes an
inactive user that cannot sign in (``:`` is not allowed in an account's name, so no namespaced
id can ever be a real account). They start ``pending`` and are reviewed like any sentence;
``keep_status`` keeps the status a pairs CSV gives. Each records its source
(``<format>:<file name>``), and so does each segment the import creates.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.annotation.models import REVIEW_STATUSES, Annotation, Segment, segment_annotations
from app.annotation.quality import check_sentence, normalise_subject
from app.clips import service as clip_service
from app.clips.models import Clip
from app.errors import AppError, InvalidInput
from app.interchange import elan, label_studio
from app.interchange.formats import FORMATS, FormatError, ImportedSentence, Refusal, read_import
from app.learning.phrasing import learn_subject_phrases, split_subject
from app.learning.text import tokenize
from app.motion.bvh import NO_LIMITS, BVHLimits
from app.users.models import User

log = logging.getLogger(__name__)

IMPORT_FORMATS = (*FORMATS, "elan", "label-studio")
NAMESPACE_MAX_CHARS = 24
SUBJECT_MAX_CHARS = 64
MAX_LISTED_REFUSALS = 200  # the summary lists this many refused rows (and counts them all)


@dataclass(frozen=True)
class ImportOptions:
    format: str
    namespace: str  # annotator ids become "<namespace>:<id>"
    subject_words: Sequence[str]
    max_chars: int
    min_words: int
    keep_status: bool = False
    limits: BVHLimits = NO_LIMITS
    tiers: tuple[str, ...] | None = None  # ELAN: the tiers to read (default: all but segments)


@dataclass
class ImportSummary:
    format: str
    filename: str
    committed: bool
    clips_matched: list[str] = field(default_factory=list)
    clips_created: list[str] = field(default_factory=list)  # from the archive's motion files
    clips_unmatched: list[str] = field(default_factory=list)
    n_sentences: int = 0  # new sentences
    n_sentences_present: int = 0  # already here: left as they are
    n_segments: int = 0  # new segments
    n_segments_present: int = 0
    n_links: int = 0  # new (segment, sentence) links
    annotators: list[str] = field(default_factory=list)  # the namespaced ids of the new ones
    n_refused: int = 0
    refused: list[Refusal] = field(default_factory=list)

    def refuse(self, where: str, reason: str) -> None:
        self.n_refused += 1
        if len(self.refused) < MAX_LISTED_REFUSALS:
            self.refused.append(Refusal(where, reason))


def check_namespace(namespace: str) -> str:
    text = namespace.strip()
    if not text or len(text) > NAMESPACE_MAX_CHARS or not text.replace("-", "").isalnum():
        raise InvalidInput(
            f"namespace must be 1-{NAMESPACE_MAX_CHARS} letters, digits or '-' (got {namespace!r})"
        )
    return text


# What datasets add to a motion's name for its file kind: KIT's <id>_mmm.xml and <id>_raw.c3d,
# AMASS's (and so HumanML3D's source paths) <name>_poses.npz.
_KIND_SUFFIXES = ("_mmm", "_raw", "_poses")


def _stem(name: str) -> str:
    """A clip name compared loosely: no folder, no extension, no file-kind suffix, any case."""
    stem = PurePosixPath(name).name.split(".")[0].lower()
    for suffix in _KIND_SUFFIXES:
        if stem.endswith(suffix) and len(stem) > len(suffix):
            return stem[: -len(suffix)]
    return stem


class _Clips:
    """The file's clip names matched to clips: by name, else by stem (one clip only)."""

    def __init__(self, session: Session, names: set[str]) -> None:
        self.by_name: dict[str, Clip] = {}
        self.by_stem: dict[str, list[Clip]] = {}
        stems = {_stem(n) for n in names}
        # Names first (a narrow read of every clip), then the matching rows only.
        wanted = [
            int(i)
            for i, name in session.execute(select(Clip.id, Clip.name))
            if name in names or _stem(name) in stems
        ]
        for start in range(0, len(wanted), 500):
            for clip in session.scalars(
                select(Clip).where(Clip.id.in_(wanted[start : start + 500]))
            ):
                self.add(clip)

    def add(self, clip: Clip) -> None:
        self.by_name.setdefault(clip.name, clip)
        self.by_stem.setdefault(_stem(clip.name), []).append(clip)

    def all(self) -> list[Clip]:
        return list({c.id: c for c in self.by_name.values()}.values())

    def find(self, name: str) -> Clip | None:
        if name in self.by_name:
            return self.by_name[name]
        candidates = self.by_stem.get(_stem(name), [])
        return candidates[0] if len(candidates) == 1 else None


def _frames(item: ImportedSentence, clip: Clip) -> tuple[int, int]:
    """The sentence's span as frames of the clip; ValueError saying why it does not fit."""
    if item.start_frame is not None and item.end_frame is not None:
        start, end = item.start_frame, item.end_frame
    else:
        start_s = 0.0 if item.start_s is None else item.start_s
        end_s = clip.duration_s if item.end_s is None else item.end_s
        start = math.floor(start_s * clip.fps + 0.5)
        end = min(math.floor(end_s * clip.fps + 0.5), clip.n_frames)
    if not 0 <= start < end <= clip.n_frames:
        raise ValueError(
            f"frames {start}-{end} are not inside clip {clip.name!r} ({clip.n_frames} frames)"
        )
    return start, end


def _subjects(items: Sequence[ImportedSentence], seeds: Sequence[str]) -> Callable[[str], str]:
    """A sentence's subject: learnt from the import's own openings, seeded by the task's subject
    words (``app.learning.phrasing``); the first subject word when none is found."""
    phrases = learn_subject_phrases((tokenize(i.sentence) for i in items), seeds)
    fallback = seeds[0] if seeds else "a person"

    def subject_of(sentence: str) -> str:
        subject, _ = split_subject(tokenize(sentence), phrases)
        return " ".join(subject) or fallback

    return subject_of


def import_annotations(
    *,
    session: Session,
    media_dir: Path,
    data: bytes,
    filename: str,
    options: ImportOptions,
    commit: bool,
    imported_by: int | None = None,
    on_links_changed: Callable[[Session], None] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> ImportSummary:
    """Plan (``commit`` false) or do the import of one upload; see the module's docstring.
    ``progress(done, total)`` hears of every hundredth sentence handled, and of the last.

    Raises InvalidInput when the upload is not a file of the format (nothing is written).
    """
    namespace = check_namespace(options.namespace)
    try:
        if options.format == "elan":
            parsed = elan.read_elan(data, filename, options.tiers)
        elif options.format == "label-studio":
            parsed = label_studio.read_label_studio(data, filename)
        else:
            parsed = read_import(options.format, data, filename)
    except FormatError as e:
        raise InvalidInput(str(e)) from None
    summary = ImportSummary(options.format, filename, committed=False)
    for refusal in parsed.refused:
        summary.refuse(refusal.where, refusal.reason)
    source = f"{options.format}:{PurePosixPath(filename).name}"[:200]
    written: list[Path] = []
    try:
        _apply(
            session,
            media_dir,
            parsed.sentences,
            parsed.motions,
            options,
            namespace,
            source,
            summary,
            written,
            imported_by,
            progress,
        )
        if commit:
            session.commit()
            summary.committed = True
        else:
            session.rollback()
            for path in written:
                path.unlink(missing_ok=True)
    except BaseException:
        session.rollback()
        for path in written:
            path.unlink(missing_ok=True)
        raise
    if summary.committed:
        log.info(
            "imported %s: %d sentences, %d segments, %d clips created",
            source,
            summary.n_sentences,
            summary.n_segments,
            len(summary.clips_created),
        )
        if summary.n_links and on_links_changed is not None:
            on_links_changed(session)
    return summary


def _apply(
    session: Session,
    media_dir: Path,
    items: Sequence[ImportedSentence],
    motions: dict[str, bytes],
    options: ImportOptions,
    namespace: str,
    source: str,
    summary: ImportSummary,
    written: list[Path],
    imported_by: int | None,
    progress: Callable[[int, int], None] | None = None,
) -> None:
    """Everything the import does, inside the session's transaction (the caller commits or
    rolls back); ``summary`` says what it did, ``written`` the files it stored."""
    names = {i.clip for i in items}
    clips = _Clips(session, names)
    # Clips the file names and the database lacks, made from the archive's motion files.
    for name in sorted(names):
        if clips.find(name) is not None:
            if name not in summary.clips_matched:
                summary.clips_matched.append(name)
            continue
        data = motions.get(name) or motions.get(f"{name}.bvh")
        if data is None:
            summary.clips_unmatched.append(name)
            continue
        try:
            clip, path = clip_service.stage_clip(
                session=session,
                media_dir=media_dir,
                filename=name if name.lower().endswith(".bvh") else f"{name}.bvh",
                data=data,
                uploaded_by=imported_by,
                limits=options.limits,
            )
        except AppError as e:
            summary.clips_unmatched.append(name)
            summary.refuse(name, f"its motion file was refused: {e}")
            continue
        if path is not None:
            written.append(path)
            summary.clips_created.append(clip.name)
        else:
            summary.clips_matched.append(name)
        clips.add(clip)
        clips.by_name[name] = clip

    subject_of = _subjects(items, options.subject_words)
    users: dict[str, User] = {}
    segments: dict[tuple[int, int, int], Segment] = {}
    # What the matched clips hold already, read once (not a query a sentence): their sentences by
    # (clip, annotator, text) and their links; this import's new ones join them as they come.
    known, linked = _existing(session, [c.id for c in clips.all()])
    new_links: list[tuple[Segment, Annotation]] = []
    linking: set[tuple[int, int]] = set()
    for done, item in enumerate(items, start=1):
        if progress is not None and (done % 100 == 0 or done == len(items)):
            progress(done, len(items))
        found = clips.find(item.clip)
        if found is None:
            summary.refuse(item.where, f"no clip named {item.clip!r} (and no motion file for it)")
            continue
        clip = found
        try:
            start, end = _frames(item, clip)
        except ValueError as e:
            summary.refuse(item.where, str(e))
            continue
        check = check_sentence(
            item.sentence, max_chars=options.max_chars, min_words=options.min_words
        )
        if not check.ok:
            summary.refuse(item.where, "sentence refused: " + "; ".join(check.problems))
            continue
        try:
            subject = normalise_subject(
                item.subject or subject_of(check.sentence), max_chars=SUBJECT_MAX_CHARS
            )
        except AppError as e:
            summary.refuse(item.where, str(e))
            continue
        status = "pending"
        if options.keep_status and item.status:
            if item.status not in REVIEW_STATUSES:
                summary.refuse(item.where, f"status {item.status!r} is not a review status")
                continue
            status = item.status
        user = _annotator(session, users, namespace, item.annotator, summary)
        segment = _segment(session, segments, clip, start, end, source, imported_by, summary)
        time_s = item.time_s if item.time_s is not None else start / clip.fps
        time_s = min(max(time_s, 0.0), clip.duration_s)
        key = (clip.id, user.id, check.sentence)
        annotation = known.get(key)
        if annotation is None:
            annotation = Annotation(
                clip_id=clip.id,
                annotator_id=user.id,
                time_s=time_s,
                subject=subject,
                sentence=check.sentence,
                status=status,
                source=source,
            )
            session.add(annotation)
            known[key] = annotation
            summary.n_sentences += 1
        else:
            summary.n_sentences_present += 1
        stored = annotation.id is not None and (segment.id, annotation.id) in linked
        pair = (id(segment), id(annotation))  # this import's own links, before they have ids
        if not stored and pair not in linking:
            linking.add(pair)
            new_links.append((segment, annotation))
            summary.n_links += 1
    session.flush()  # the new sentences get their ids, then their links go in at once
    if new_links:
        session.execute(
            segment_annotations.insert(),
            [{"segment_id": s.id, "annotation_id": a.id} for s, a in new_links],
        )
    session.flush()


def _existing(
    session: Session, clip_ids: Sequence[int]
) -> tuple[dict[tuple[int, int, str], Annotation], set[tuple[int, int]]]:
    """The clips' sentences by (clip, annotator, text), and their (segment, sentence) links."""
    known: dict[tuple[int, int, str], Annotation] = {}
    linked: set[tuple[int, int]] = set()
    for start in range(0, len(clip_ids), 500):
        chunk = list(clip_ids[start : start + 500])
        for annotation in session.scalars(select(Annotation).where(Annotation.clip_id.in_(chunk))):
            known.setdefault(
                (annotation.clip_id, annotation.annotator_id, annotation.sentence), annotation
            )
        rows = session.execute(
            select(segment_annotations.c.segment_id, segment_annotations.c.annotation_id)
            .join(Annotation, Annotation.id == segment_annotations.c.annotation_id)
            .where(Annotation.clip_id.in_(chunk))
        )
        linked.update((int(seg), int(ann)) for seg, ann in rows)
    return known, linked


def _annotator(
    session: Session,
    users: dict[str, User],
    namespace: str,
    original: str,
    summary: ImportSummary,
) -> User:
    """The inactive user standing for an imported annotator id, made on first sight."""
    name = f"{namespace}:{original}"[:64]
    if name in users:
        return users[name]
    user = session.scalar(select(User).where(User.name == name))
    if user is None:
        user = User(name=name, role="annotator", password_hash=None, is_active=False)
        session.add(user)
        session.flush()
        summary.annotators.append(name)
    users[name] = user
    return user


def _segment(
    session: Session,
    segments: dict[tuple[int, int, int], Segment],
    clip: Clip,
    start: int,
    end: int,
    source: str,
    imported_by: int | None,
    summary: ImportSummary,
) -> Segment:
    """The clip's segment of exactly these frames: one already here, or a new one."""
    key = (clip.id, start, end)
    if key in segments:
        return segments[key]
    segment = session.scalar(
        select(Segment)
        .where(Segment.clip_id == clip.id, Segment.start_frame == start, Segment.end_frame == end)
        .order_by(Segment.id)
        .limit(1)
    )
    if segment is None:
        segment = Segment(
            clip_id=clip.id, start_frame=start, end_frame=end, author_id=imported_by, source=source
        )
        session.add(segment)
        session.flush()
        summary.n_segments += 1
    else:
        summary.n_segments_present += 1
    segments[key] = segment
    return segment
