"""Model drafts on the annotate and segment pages, and where sentences and segments came from.

The worker stores the active model's timeline of each clip (``Clip.drafts``, written by the
uncertainty job): pieces with their top sentence. The annotate page may offer the piece at the
task's time as a draft, when the admin's ``draft_mode`` says so:

- ``off`` (default): never, for unbiased collection;
- ``after-typing``: once the annotator has written their own sentence, to compare;
- ``always``: before they type.

A stored sentence records its provenance: ``typed`` (its author's own words: no draft seen, or
one seen and not taken), ``draft-accepted`` (the draft as it was) or ``draft-edited`` (the draft,
changed). Training leaves accepted drafts out by default (``app.training.dataset.DRAFT_POLICIES``),
so the model does not learn from its own voice.

The segment page offers the same timeline as proposed segments: a researcher accepts one as it
is (``draft-accepted``), adjusts its bounds first (``draft-adjusted``) or rejects it; segments
marked by hand are ``drawn``. A proposal suggests the clip's sentences written inside it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal, get_args

from app.learning.text import normalise_sentence

DraftMode = Literal["off", "after-typing", "always"]
Provenance = Literal["typed", "draft-accepted", "draft-edited"]
SegmentProvenance = Literal["drawn", "draft-accepted", "draft-adjusted"]
DRAFT_MODES: tuple[DraftMode, ...] = get_args(DraftMode)
PROVENANCES: tuple[Provenance, ...] = get_args(Provenance)
SEGMENT_PROVENANCES: tuple[SegmentProvenance, ...] = get_args(SegmentProvenance)


@dataclass(frozen=True)
class Draft:
    sentence: str
    probability: float
    start_s: float
    end_s: float


def _as_shown(words: str) -> str:
    """The model's lower-case words as a sentence: capital first letter, a full stop."""
    return words[:1].upper() + words[1:] + ("" if words.endswith((".", "!", "?")) else ".")


def draft_at(
    pieces: Sequence[Mapping[str, Any]] | None, time_s: float, subject: str | None
) -> Draft | None:
    """The draft for the motion at ``time_s``: the stored piece that holds it (the last one at the
    clip's very end), its sentence with ``subject`` in front when the sentence has a subject to
    replace; None without drafts or without a sentence there."""
    for i, piece in enumerate(pieces or ()):
        last = i == len(pieces or ()) - 1
        if piece["start_s"] <= time_s < piece["end_s"] or (last and time_s >= piece["start_s"]):
            words = piece.get("sentence")
            if not words:
                return None
            predicate = piece.get("predicate")
            if subject and subject.strip() and predicate:
                words = f"{' '.join(subject.split())} {predicate}"
            return Draft(
                sentence=_as_shown(words),
                probability=float(piece.get("probability", 0.0)),
                start_s=float(piece["start_s"]),
                end_s=float(piece["end_s"]),
            )
    return None


def same_sentence(a: str, b: str) -> bool:
    """The same words, whatever the case, spacing and punctuation."""
    return normalise_sentence(a) == normalise_sentence(b)


def provenance_of(
    sentence: str, *, draft: str | None, started_from_draft: bool, own_sentence: str | None
) -> Provenance:
    """Where a sentence came from, given the draft its author saw (None: none).

    ``started_from_draft``: the sentence box was filled from the draft (accept, edit);
    ``own_sentence``: what the author had written before the draft appeared (after-typing):
    changed after it appeared, the sentence counts as an edited draft. A draft seen but not
    taken leaves the sentence ``typed`` (its ``draft_model`` says a draft was seen).
    """
    if draft is None:
        return "typed"
    if same_sentence(sentence, draft):
        # Their own sentence that the draft then matched is independent agreement.
        if own_sentence is not None and same_sentence(own_sentence, draft):
            return "typed"
        return "draft-accepted"
    if started_from_draft:
        return "draft-edited"
    if own_sentence is not None and not same_sentence(sentence, own_sentence):
        return "draft-edited"
    return "typed"


def provenance_after_edit(provenance: str, before: str, after: str) -> str:
    """An accepted draft that its author later rewrites is an edited draft (else unchanged)."""
    if provenance == "draft-accepted" and not same_sentence(before, after):
        return "draft-edited"
    return provenance


def piece_frames(piece: Mapping[str, Any], fps: float, n_frames: int) -> tuple[int, int]:
    """A stored piece's bounds as frames of the clip's own rate, inside the clip."""
    start = min(n_frames - 1, max(0, round(float(piece["start_s"]) * fps)))
    end = min(n_frames, max(start + 1, round(float(piece["end_s"]) * fps)))
    return start, end


def segment_provenance(
    start_frame: int, end_frame: int, draft: tuple[int, int] | None
) -> SegmentProvenance:
    """``drawn`` without a proposal, else accepted (its very bounds) or adjusted."""
    if draft is None:
        return "drawn"
    return "draft-accepted" if (start_frame, end_frame) == draft else "draft-adjusted"
