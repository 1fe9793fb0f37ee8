"""Reading other tools' annotation files into one shape: sentences with their clip and span.

Each reader takes the bytes of one upload (a file, or a zip archive of a dataset's layout) and
returns a :class:`ParsedImport`: the sentences it found (:class:`ImportedSentence`), the rows it
could not use with the reason (:class:`Refusal`), and the motion files the archive carries, so
that clips can be matched by name or created from them. Nothing here knows the database; the
matching, the quality checks and the one transaction are ``app.interchange.service``'s.

The formats (docs/interchange.md says what maps to what and what is lost):

``pairs``      MotionScribe's pairs CSV (README "The pairs format"; the admin export writes it).
``humanml3d``  HumanML3D's ``texts/<id>.txt`` lines ``caption#tokens#start#end`` (0.0#0.0: the
               whole motion), with ``index.csv`` (``source_path,start_frame,end_frame,new_name``
               at 20 fps) naming each id's source motion when it is there.
``kit``        The KIT Motion-Language dataset's ``<id>_annotations.json`` (a list of sentences)
               with ``<id>_meta.json`` beside it; every sentence covers its whole motion.
"""

from __future__ import annotations

import csv
import io
import json
import math
import posixpath
import re
import zipfile
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import PurePosixPath

from app.motion.positions import HUMANML3D_FPS  # HumanML3D's index.csv frames count 20 fps poses
from app.pairs_format import restore_cell  # the export's formula quote, taken off again

# Motion files an archive may carry beside its annotations (the clip store reads BVH).
MOTION_SUFFIXES = (".bvh",)
# A zip is read whole into memory: bound what it may expand to, and how many members it has.
MAX_ARCHIVE_MEMBERS = 200_000
MAX_EXPANSION = 20  # the archive's members may hold at most this many times its own size
FORMATS = ("pairs", "humanml3d", "kit")


@dataclass(frozen=True)
class ImportedSentence:
    """One sentence of an imported file, on a span of a clip named as the file names it.

    ``start_frame``/``end_frame`` are exact frames at the clip's own rate when the file gives
    them (our exports do); otherwise ``start_s``/``end_s`` in seconds (both None: the whole
    clip). Sentences with the same ``segment_key`` belong to one segment.
    """

    clip: str
    sentence: str
    annotator: str  # as the source names it; the service namespaces it
    where: str  # file and line, for the summary
    start_s: float | None = None
    end_s: float | None = None
    start_frame: int | None = None
    end_frame: int | None = None
    subject: str | None = None
    time_s: float | None = None
    status: str | None = None  # a review status, where the format carries one (pairs)
    segment_key: str | None = None


@dataclass(frozen=True)
class Refusal:
    where: str
    reason: str


@dataclass
class ParsedImport:
    format: str
    filename: str
    sentences: list[ImportedSentence] = field(default_factory=list)
    refused: list[Refusal] = field(default_factory=list)
    motions: dict[str, bytes] = field(default_factory=dict)  # motion file name -> its bytes


class FormatError(ValueError):
    """The upload is not a file of the format named (the whole import is refused)."""


# --- archives ------------------------------------------------------------------------------


def read_members(data: bytes, filename: str) -> dict[str, bytes]:
    """The files of an upload by their path: a zip's members (folders kept, bounded), or the
    one file itself under its own name."""
    if not zipfile.is_zipfile(io.BytesIO(data)):
        return {PurePosixPath(filename).name or "upload": data}
    try:
        archive = zipfile.ZipFile(io.BytesIO(data))
    except zipfile.BadZipFile as e:
        raise FormatError(f"{filename} is not a readable zip archive: {e}") from None
    with archive:
        infos = [i for i in archive.infolist() if not i.is_dir()]
        if len(infos) > MAX_ARCHIVE_MEMBERS:
            raise FormatError(
                f"{filename} holds {len(infos)} files; at most {MAX_ARCHIVE_MEMBERS} are read"
            )
        budget = max(len(data), 1) * MAX_EXPANSION
        if sum(i.file_size for i in infos) > budget:
            raise FormatError(
                f"{filename} expands to more than {MAX_EXPANSION} times its size; "
                "import its parts separately"
            )
        members: dict[str, bytes] = {}
        for info in infos:
            path = posixpath.normpath(info.filename.replace("\\", "/")).lstrip("/")
            if path.startswith("../") or path == "..":
                raise FormatError(f"{filename}: member {info.filename!r} points outside it")
            try:
                members[path] = archive.read(info)
            except (zipfile.BadZipFile, RuntimeError, NotImplementedError) as e:
                raise FormatError(f"{filename}: cannot read {info.filename!r}: {e}") from None
        return members


def motion_files(members: dict[str, bytes]) -> dict[str, bytes]:
    """The motion files among an archive's members, by file name (the clip's name)."""
    out: dict[str, bytes] = {}
    for path, data in members.items():
        name = PurePosixPath(path).name
        if name.lower().endswith(MOTION_SUFFIXES):
            out[export_clip_name(name)] = data
    return out


_EXPORT_CLIP = re.compile(r"^\d+-(.+)$")


def export_clip_name(name: str) -> str:
    """The clip name inside our exports' ``clips/<id>-<name>.bvh``; other names as they are."""
    match = _EXPORT_CLIP.match(name)
    return match.group(1) if match else name


def _text(data: bytes, where: str) -> str:
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise FormatError(f"{where} is not UTF-8 text") from None


def _seconds(value: str | None) -> float | None:
    """A time in seconds; None for empty; ValueError for anything but a finite time >= 0."""
    value = (value or "").strip()
    if not value:
        return None
    t = float(value)
    if not math.isfinite(t) or t < 0:
        raise ValueError(f"{value!r} is not a time >= 0 in seconds")
    return t


def _frame(value: str | None) -> int | None:
    value = (value or "").strip()
    if not value:
        return None
    frame = int(value)
    if frame < 0:
        raise ValueError(f"frame {frame} is negative")
    return frame


# --- pairs CSV -----------------------------------------------------------------------------

PAIRS_REQUIRED = ("clip", "start_s", "end_s", "sentence")


def read_pairs_csv(data: bytes, filename: str) -> ParsedImport:
    """Our pairs CSV, or a folder/zip holding ``pairs.csv`` and the clips it names."""
    members = read_members(data, filename)
    tables = sorted(p for p in members if p.lower().endswith(".csv"))
    if not tables and len(members) == 1:  # one file uploaded, whatever its name: the table
        tables = list(members)
    if not tables:
        raise FormatError(f"{filename} holds no .csv file of pairs")
    table = "pairs.csv" if "pairs.csv" in tables else tables[0]
    parsed = ParsedImport("pairs", filename, motions=motion_files(members))
    reader = csv.DictReader(io.StringIO(_text(members[table], table), newline=""))
    columns = reader.fieldnames or []
    missing = [c for c in PAIRS_REQUIRED if c not in columns]
    if missing:
        raise FormatError(
            f"{table}: missing column(s) {', '.join(missing)} "
            f"(found: {', '.join(columns) or 'none'})"
        )
    try:
        for row in reader:
            where = f"{table} line {reader.line_num}"
            try:
                parsed.sentences.append(_pairs_row(row, where))
            except ValueError as e:
                parsed.refused.append(Refusal(where, str(e)))
    except csv.Error as e:
        raise FormatError(f"{table} line {reader.line_num}: {e}") from None
    return parsed


def _pairs_row(row: dict[str, str], where: str) -> ImportedSentence:
    clip_name = (row.get("clip_name") or "").strip()
    clip = clip_name or PurePosixPath((row.get("clip") or "").strip()).name
    clip = clip if clip_name else export_clip_name(clip)
    if not clip:
        raise ValueError("empty clip")
    sentence = " ".join(restore_cell(row.get("sentence") or "").split())
    if not sentence:
        raise ValueError("empty sentence")
    start_s, end_s = _seconds(row.get("start_s")), _seconds(row.get("end_s"))
    if start_s is not None and end_s is not None and end_s <= start_s:
        raise ValueError(f"end_s {end_s} is not after start_s {start_s}")
    start_frame, end_frame = _frame(row.get("start_frame")), _frame(row.get("end_frame"))
    if (start_frame is None) != (end_frame is None):
        raise ValueError("give both start_frame and end_frame, or neither")
    if start_frame is not None and end_frame is not None and end_frame <= start_frame:
        raise ValueError(f"end_frame {end_frame} is not after start_frame {start_frame}")
    status = (row.get("status") or "").strip() or None
    return ImportedSentence(
        clip=clip,
        sentence=sentence,
        annotator=(restore_cell(row.get("annotator") or "").strip() or "unknown"),
        where=where,
        start_s=start_s,
        end_s=end_s,
        start_frame=start_frame,
        end_frame=end_frame,
        subject=(restore_cell(row.get("subject") or "").strip() or None),
        time_s=_seconds(row.get("time_s")),
        status=status,
    )


# --- HumanML3D -----------------------------------------------------------------------------


def _stem(path: str) -> str:
    name = PurePosixPath(path.replace("\\", "/")).name
    return name.split(".")[0] if "." in name else name


@dataclass(frozen=True)
class _HumanML3DSource:
    clip: str
    start_frame: int | None = None  # at the clip's own rate (our motionscribe.csv)
    end_frame: int | None = None
    start_s: float | None = None  # from index.csv's 20 fps frames
    end_s: float | None = None


def _humanml3d_sources(members: dict[str, bytes]) -> dict[str, _HumanML3DSource]:
    """Each motion id's clip and span: exact from our ``motionscribe.csv``, else from HumanML3D's
    ``index.csv`` (frames at 20 fps; the id's source motion's file name is the clip)."""
    by_name = {PurePosixPath(p).name: p for p in members}
    sources: dict[str, _HumanML3DSource] = {}
    if "index.csv" in by_name:
        path = by_name["index.csv"]
        for row in csv.DictReader(io.StringIO(_text(members[path], path), newline="")):
            new_name = _stem(row.get("new_name") or "")
            source = (row.get("source_path") or "").strip()
            if not new_name or not source:
                continue
            try:
                start = _frame(row.get("start_frame"))
                end = _frame(row.get("end_frame"))
            except ValueError:
                start = end = None
            sources[new_name] = _HumanML3DSource(
                clip=export_clip_name(PurePosixPath(source.replace("\\", "/")).name),
                start_s=None if start is None else start / HUMANML3D_FPS,
                end_s=None if end is None else end / HUMANML3D_FPS,
            )
    if "motionscribe.csv" in by_name:
        path = by_name["motionscribe.csv"]
        for row in csv.DictReader(io.StringIO(_text(members[path], path), newline="")):
            new_name = _stem(row.get("new_name") or "")
            clip = (row.get("clip_name") or "").strip()
            if new_name and clip:
                sources[new_name] = _HumanML3DSource(
                    clip=clip,
                    start_frame=_frame(row.get("start_frame")),
                    end_frame=_frame(row.get("end_frame")),
                )
    return sources


def read_humanml3d(data: bytes, filename: str) -> ParsedImport:
    """HumanML3D's ``texts/<id>.txt`` files (a zip of the layout, or one text file)."""
    members = read_members(data, filename)
    # texts/<id>.txt, not the split lists (train.txt ...) beside them; or one uploaded text.
    texts = sorted(
        p for p in members if p.lower().endswith(".txt") and PurePosixPath(p).parent.name == "texts"
    )
    if not texts and len(members) == 1 and next(iter(members)).lower().endswith(".txt"):
        texts = list(members)
    if not texts:
        raise FormatError(f"{filename} holds no HumanML3D texts/<id>.txt file")
    parsed = ParsedImport("humanml3d", filename, motions=motion_files(members))
    sources = _humanml3d_sources(members)
    for path in texts:
        motion_id = _stem(path)
        if re.fullmatch(r"M\d+", motion_id):
            parsed.refused.append(
                Refusal(path, "a mirrored motion (HumanML3D's M prefix): its clip is a mirror")
            )
            continue
        source = sources.get(motion_id, _HumanML3DSource(clip=motion_id))
        for number, line in enumerate(_text(members[path], path).splitlines(), start=1):
            if not line.strip():
                continue
            where = f"{path} line {number}"
            try:
                parsed.sentences.append(_humanml3d_line(line, source, motion_id, where))
            except ValueError as e:
                parsed.refused.append(Refusal(where, str(e)))
    return parsed


def _humanml3d_line(
    line: str, source: _HumanML3DSource, motion_id: str, where: str
) -> ImportedSentence:
    fields = line.rstrip("\r\n").split("#")
    if len(fields) != 4:
        raise ValueError(f"expected caption#tokens#start#end, got {len(fields)} field(s)")
    caption = " ".join(fields[0].split())
    if not caption:
        raise ValueError("empty caption")
    try:
        start, end = float(fields[2] or 0), float(fields[3] or 0)
    except ValueError:
        raise ValueError(f"start#end {fields[2]!r}#{fields[3]!r} are not seconds") from None
    if not (math.isfinite(start) and math.isfinite(end)) or start < 0 or end < 0:
        raise ValueError(f"start#end {fields[2]}#{fields[3]} are not times >= 0")
    whole = start == 0 and end == 0
    if not whole and end <= start:
        raise ValueError(f"end {end} is not after start {start}")
    if whole:  # the whole motion: its span, exact frames where the archive gives them
        return ImportedSentence(
            clip=source.clip,
            sentence=caption,
            annotator="unknown",
            where=where,
            start_frame=source.start_frame,
            end_frame=source.end_frame,
            start_s=source.start_s,
            end_s=source.end_s,
            segment_key=motion_id,
        )
    if source.start_frame is not None:
        raise ValueError("a caption of part of a motion given in frames of its clip: give 0.0#0.0")
    # A caption of part of the motion: its own span, seconds from the motion's start.
    offset = source.start_s or 0.0
    return ImportedSentence(
        clip=source.clip,
        sentence=caption,
        annotator="unknown",
        where=where,
        start_s=offset + start,
        end_s=offset + end,
    )


# --- KIT Motion-Language -------------------------------------------------------------------

_KIT_ANNOTATIONS = re.compile(r"^(.*?)_annotations\.json$")


def read_kit(data: bytes, filename: str) -> ParsedImport:
    """``<id>_annotations.json`` with ``<id>_meta.json`` (a zip of the dataset's folder)."""
    members = read_members(data, filename)
    parsed = ParsedImport("kit", filename, motions=motion_files(members))
    found = 0
    for path in sorted(members):
        match = _KIT_ANNOTATIONS.match(PurePosixPath(path).name)
        if match is None:
            continue
        found += 1
        motion_id = match.group(1)
        meta_path = posixpath.join(posixpath.dirname(path), f"{motion_id}_meta.json")
        try:
            sentences = json.loads(_text(members[path], path))
            meta = json.loads(_text(members[meta_path], meta_path)) if meta_path in members else {}
        except (ValueError, FormatError) as e:
            parsed.refused.append(Refusal(path, f"not JSON: {e}"))
            continue
        if not isinstance(sentences, list) or not isinstance(meta, dict):
            parsed.refused.append(Refusal(path, "expected a list of sentences and a meta object"))
            continue
        parsed.sentences.extend(_kit_motion(motion_id, path, sentences, meta, parsed.refused))
    if not found:
        raise FormatError(f"{filename} holds no KIT <id>_annotations.json file")
    return parsed


def _kit_motion(
    motion_id: str,
    path: str,
    sentences: list[object],
    meta: dict[str, object],
    refused: list[Refusal],
) -> Iterable[ImportedSentence]:
    ours = meta.get("motionscribe")
    start_frame = end_frame = None
    annotators: list[object] = []
    subjects: list[object] = []
    times: list[object] = []
    clip = motion_id
    if isinstance(ours, dict):  # our own KIT export: the clip and exact frames
        clip = str(ours.get("clip_name") or motion_id)
        start, end = ours.get("start_frame"), ours.get("end_frame")
        if isinstance(start, int) and isinstance(end, int):
            start_frame, end_frame = start, end
        annotators = list(ours.get("annotators") or [])
        subjects = list(ours.get("subjects") or [])
        times = list(ours.get("time_s") or [])
    for i, sentence in enumerate(sentences):
        where = f"{path} sentence {i + 1}"
        if not isinstance(sentence, str) or not sentence.strip():
            refused.append(Refusal(where, "not a sentence (a non-empty string)"))
            continue
        time_s = times[i] if i < len(times) else None
        yield ImportedSentence(
            clip=clip,
            sentence=" ".join(sentence.split()),
            annotator=str(annotators[i]) if i < len(annotators) else "unknown",
            where=where,
            start_frame=start_frame,
            end_frame=end_frame,
            subject=str(subjects[i]) if i < len(subjects) else None,
            time_s=float(time_s) if isinstance(time_s, int | float) else None,
            segment_key=f"kit:{motion_id}",
        )


READERS = {"pairs": read_pairs_csv, "humanml3d": read_humanml3d, "kit": read_kit}


def read_import(format: str, data: bytes, filename: str) -> ParsedImport:
    """Read an upload in the named format; FormatError when it is not one."""
    reader = READERS.get(format)
    if reader is None:
        raise FormatError(f"format must be one of {', '.join(FORMATS)} (got {format!r})")
    return reader(data, filename)
