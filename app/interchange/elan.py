"""ELAN ``.eaf`` files (pympi-ling): a clip's segments and sentences as tiers, exact to the frame.

ELAN (The Language Archive's annotation tool) keeps time-aligned annotations on tiers, times in
milliseconds. An exported file has:

- the tier ``segments``: one annotation per segment over its frames, valued ``segment <id>``;
- one tier per annotator, ``sentences <annotator>`` with PARTICIPANT ``<annotator>``: each of
  their sentences over the segment it describes (a second sentence of theirs on the same segment
  goes to ``sentences <annotator> (2)``, as a tier's annotations do not overlap);
- the timestamped sentences: ``written <annotator>``, each sentence one frame long at the
  moment of the clip it was written for (the annotate page's playback time);
- the header's linked media: the clip's rendered video, and the properties
  ``motionscribe:clip`` (the clip's name) and ``motionscribe:fps`` (its frame rate).

A frame ``f`` of a clip at ``fps`` is written at ``round(1000 f / fps)`` ms and read back as the
nearest frame, so segments come back to the frame at any rate up to 1,000 fps.

Reading, every annotation of the chosen tiers (default: every tier but ``segments`` and the
``written`` ones) becomes a sentence over its span; its annotator is the tier's PARTICIPANT, else
the tier's name; the ``written`` tiers give back when it was written.
"""

from __future__ import annotations

import os
import tempfile
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import PurePosixPath

from pympi import Elan  # type: ignore[import-untyped]

from app.interchange.formats import (
    FormatError,
    ImportedSentence,
    ParsedImport,
    Refusal,
    motion_files,
    read_members,
)

SEGMENT_TIER = "segments"
SENTENCE_TIER = "sentences"
WRITTEN_TIER = "written"
CLIP_PROPERTY = "motionscribe:clip"
FPS_PROPERTY = "motionscribe:fps"
AUTHOR = "MotionScribe"


@dataclass(frozen=True)
class ElanSentence:
    annotator: str
    sentence: str
    time_s: float | None = None  # when in the clip it was written (the "written" tiers)


@dataclass(frozen=True)
class ElanSegment:
    segment_id: int
    start_frame: int
    end_frame: int  # exclusive
    sentences: tuple[ElanSentence, ...]


def frame_to_ms(frame: int, fps: float) -> int:
    return int(round(frame * 1000.0 / fps))


def write_eaf(
    *, clip_name: str, fps: float, segments: Sequence[ElanSegment], media: str | None
) -> bytes:
    """The ``.eaf`` of one clip's segments (see the module's docstring for its tiers)."""
    eaf = Elan.Eaf(author=AUTHOR)
    eaf.remove_tier("default")
    if media is not None:
        eaf.add_linked_file(media, relpath=media, mimetype="video/mp4")
    eaf.add_property(CLIP_PROPERTY, clip_name)
    eaf.add_property(FPS_PROPERTY, repr(float(fps)))
    eaf.add_tier(SEGMENT_TIER)
    tiers: dict[str, list[tuple[int, int]]] = {}
    for segment in sorted(segments, key=lambda s: (s.start_frame, s.end_frame, s.segment_id)):
        start = frame_to_ms(segment.start_frame, fps)
        end = frame_to_ms(segment.end_frame, fps)
        eaf.add_annotation(SEGMENT_TIER, start, end, f"segment {segment.segment_id}")
        for sentence in segment.sentences:
            tier = _free_tier(eaf, tiers, SENTENCE_TIER, sentence.annotator, start, end)
            eaf.add_annotation(tier, start, end, sentence.sentence)
            if sentence.time_s is not None:
                # The moment it was written: one frame long, on the annotator's "written" tier.
                at = int(round(sentence.time_s * 1000.0))
                until = at + max(1, frame_to_ms(1, fps))
                tier = _free_tier(eaf, tiers, WRITTEN_TIER, sentence.annotator, at, until)
                eaf.add_annotation(tier, at, until, sentence.sentence)
    root = Elan.to_adocument(eaf, pretty=True)
    return bytes(Elan.etree.tostring(root, encoding="UTF-8", xml_declaration=True))


def _free_tier(
    eaf: Elan.Eaf,
    tiers: dict[str, list[tuple[int, int]]],
    kind: str,
    annotator: str,
    start: int,
    end: int,
) -> str:
    """The annotator's first ``kind`` tier with room for [start, end), made when needed."""
    n = 1
    while True:
        name = f"{kind} {annotator}" + ("" if n == 1 else f" ({n})")
        spans = tiers.get(name)
        if spans is None:
            eaf.add_tier(name, part=annotator)
            tiers[name] = spans = []
        if all(end <= a or start >= b for a, b in spans):
            spans.append((start, end))
            return name
        n += 1


_SCHEMA_LOCATION = "{http://www.w3.org/2001/XMLSchema-instance}noNamespaceSchemaLocation"


def _parse(data: bytes, where: str) -> Elan.Eaf:
    # pympi reads from a path; the bytes go through a private temporary file. It also needs the
    # schema location ELAN writes on the root: a file without it gets it (it changes nothing).
    try:
        root = Elan.etree.fromstring(data)
    except Elan.etree.ParseError as e:
        raise FormatError(f"{where} is not an ELAN .eaf file: {e}") from None
    if root.tag != "ANNOTATION_DOCUMENT":
        raise FormatError(f"{where} is not an ELAN .eaf file (its root is <{root.tag}>)")
    if _SCHEMA_LOCATION not in root.attrib:
        root.set(_SCHEMA_LOCATION, "http://www.mpi.nl/tools/elan/EAFv3.0.xsd")
        data = Elan.etree.tostring(root, encoding="UTF-8")
    handle, path = tempfile.mkstemp(suffix=".eaf")
    try:
        with os.fdopen(handle, "wb") as out:
            out.write(data)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # ELAN versions pympi does not know still parse
            return Elan.Eaf(path)
    except Exception as e:  # pympi raises bare Exception for XML it cannot read
        raise FormatError(f"{where} is not an ELAN .eaf file: {e}") from None
    finally:
        os.unlink(path)


def _clip_name(eaf: Elan.Eaf, path: str) -> str:
    """Our property, else the first linked media file's name, else the .eaf's own name."""
    for key, value in eaf.get_properties():
        if key == CLIP_PROPERTY and value:
            return str(value)
    for media in eaf.get_linked_files():
        url = media.get("RELATIVE_MEDIA_URL") or media.get("MEDIA_URL") or ""
        name = PurePosixPath(url.replace("\\", "/")).name
        if name:
            return name.split(".")[0]
    return PurePosixPath(path).name.rsplit(".", 1)[0]


def _annotator_of(eaf: Elan.Eaf, tier: str) -> str:
    participant = eaf.get_parameters_for_tier(tier).get("PARTICIPANT") or ""
    return str(participant).strip() or tier


def _written_times(eaf: Elan.Eaf, tiers: Sequence[str]) -> dict[tuple[str, str], int]:
    """(annotator, sentence) -> the ms it was written at, from the "written" tiers."""
    times: dict[tuple[str, str], int] = {}
    for tier in tiers:
        annotator = _annotator_of(eaf, tier)
        for item in eaf.get_annotation_data_for_tier(tier):
            text = " ".join(str(item[2] or "").split())
            times.setdefault((annotator, text), int(item[0]))
    return times


def read_elan(data: bytes, filename: str, tiers: Iterable[str] | None = None) -> ParsedImport:
    """Every ``.eaf`` of the upload (one file, or a zip with the clips' BVHs beside them)."""
    members = read_members(data, filename)
    files = sorted(p for p in members if p.lower().endswith(".eaf"))
    if not files and len(members) == 1:
        files = list(members)
    if not files:
        raise FormatError(f"{filename} holds no ELAN .eaf file")
    wanted = None if tiers is None else {t.strip() for t in tiers if t.strip()}
    parsed = ParsedImport("elan", filename, motions=motion_files(members))
    for path in files:
        eaf = _parse(members[path], path)
        clip = _clip_name(eaf, path)
        names = list(eaf.get_tier_names())
        written = _written_times(eaf, [n for n in names if n.startswith(f"{WRITTEN_TIER} ")])
        default = [n for n in names if n != SEGMENT_TIER and not n.startswith(f"{WRITTEN_TIER} ")]
        chosen = default if wanted is None else [n for n in names if n in wanted]
        if wanted is not None and not chosen:
            parsed.refused.append(
                Refusal(
                    path,
                    f"no tier named {', '.join(sorted(wanted))} (it has: "
                    f"{', '.join(names) or 'none'})",
                )
            )
            continue
        for tier in chosen:
            annotator = _annotator_of(eaf, tier)
            for number, item in enumerate(eaf.get_annotation_data_for_tier(tier), start=1):
                start_ms, end_ms, value = item[0], item[1], item[2]
                where = f"{path} tier {tier!r} annotation {number}"
                text = " ".join(str(value or "").split())
                if not text:
                    parsed.refused.append(Refusal(where, "empty annotation: no sentence"))
                    continue
                if end_ms <= start_ms:
                    parsed.refused.append(Refusal(where, f"ends ({end_ms} ms) before it starts"))
                    continue
                at = written.get((annotator, text))
                parsed.sentences.append(
                    ImportedSentence(
                        clip=clip,
                        sentence=text,
                        annotator=annotator,
                        where=where,
                        start_s=start_ms / 1000.0,
                        end_s=end_ms / 1000.0,
                        time_s=None if at is None else at / 1000.0,
                    )
                )
    return parsed
