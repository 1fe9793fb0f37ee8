"""Dataset statistics for the admin page: counts, vocabulary, lengths, agreement, outliers.

Pure functions over plain records, so the numbers are tested without a database; the database
side (reading the records, the worker's snapshots) is ``app.stats.service``. Definitions:

- Words are ``app.learning.text.tokenize`` tokens (what the learner sees); the vocabulary is the
  set of distinct tokens.
- Agreement is measured between sentences of *different* annotators linked to the same segment.
  Per pair: ROUGE-L F (Lin 2004, averaged over both directions since it is asymmetric), word
  overlap (Jaccard of the token sets) and sentence BLEU-2 (``corpus_bleu`` on one pair, up to
  bigrams: BLEU-4 is zero for most pairs of short crowd sentences), reusing
  ``app.learning.evaluation``. Temporal agreement: ``|time_s_a - time_s_b|``, the distance
  between the playback times the two sentences were written at, and per annotation whether its
  time falls inside its segment.
- An annotator is flagged ``low agreement`` when their mean ROUGE-L with others is more than
  ``Z_FLAG`` standard deviations below the mean of the *other* annotators' means (leave-one-out,
  so one bad annotator does not hide by inflating the spread; the spread is floored at
  ``MIN_SPREAD`` so three near-identical annotators do not flag a fourth for a tiny gap), and
  ``far timestamps`` likewise when their mean time difference is that far above the others'.
  Needs ``MIN_ANNOTATORS_FOR_FLAGS`` annotators with compared pairs.
- A sentence is a length outlier outside Tukey's fences ``[Q1 - 1.5 IQR, Q3 + 1.5 IQR]`` of
  the words per sentence, IQR floored at 1 word.
"""

from __future__ import annotations

import logging
from collections import Counter, defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from app.learning.evaluation import corpus_bleu, rouge_l
from app.learning.text import tokenize

log = logging.getLogger(__name__)

Z_FLAG = 2.0
MIN_SPREAD = 0.05  # ROUGE-L units; for time differences MIN_SPREAD_S
MIN_SPREAD_S = 0.25
MIN_ANNOTATORS_FOR_FLAGS = 3
TUKEY_K = 1.5
MAX_WORDS_BIN = 30  # words-per-sentence histogram: 1..29 one bin each, then "30 or more"
MAX_SENTENCES_BIN = 20
N_TOP_WORDS = 20
MAX_LISTED_OUTLIERS = 100


@dataclass(frozen=True)
class SentenceRecord:
    annotation_id: int
    clip_id: int
    annotator: str
    sentence: str
    time_s: float
    provenance: str = "typed"  # app.annotation.drafts.PROVENANCES


@dataclass(frozen=True)
class SegmentRecord:
    """A segment and the annotations linked to it."""

    segment_id: int
    clip_id: int
    start_s: float
    end_s: float
    sentences: tuple[SentenceRecord, ...]


@dataclass(frozen=True)
class Bin:
    """Count of values in ``lo..hi`` (inclusive); ``hi`` None = ``lo`` or more."""

    lo: int
    hi: int | None
    count: int


@dataclass(frozen=True)
class Summary:
    n: int
    mean: float | None
    median: float | None
    min: float | None
    max: float | None


@dataclass(frozen=True)
class PairAgreement:
    segment_id: int
    annotation_a: int
    annotation_b: int
    annotator_a: str
    annotator_b: str
    rouge_l: float
    jaccard: float
    bleu2: float
    time_diff_s: float
    # "typed": both its author's own words; else the draft kind one of them came from
    # ("draft-accepted" before "draft-edited"): agreement with the model's voice is not the
    # crowd agreeing.
    provenance: str = "typed"


@dataclass(frozen=True)
class ProvenanceAgreement:
    provenance: str
    n_pairs: int
    rouge_l: Summary
    jaccard: Summary


@dataclass(frozen=True)
class AgreementSummary:
    n_segments_compared: int  # segments with sentences by two or more annotators
    n_pairs: int
    rouge_l: Summary
    jaccard: Summary
    bleu2: Summary
    time_diff_s: Summary
    time_inside_segment: float | None  # share of linked annotations timed inside their segment
    # The same figures per pair provenance (PairAgreement.provenance), the kinds that occur.
    by_provenance: list[ProvenanceAgreement] = field(default_factory=list)


@dataclass
class AnnotatorStats:
    annotator: str
    n_sentences: int
    n_linked: int  # (segment, sentence) pairs
    mean_words: float
    n_pairs: int = 0
    mean_rouge_l: float | None = None
    mean_jaccard: float | None = None
    mean_time_diff_s: float | None = None
    agreement_z: float | None = None
    time_z: float | None = None
    flags: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class LengthOutlier:
    annotation_id: int
    annotator: str
    n_words: int
    kind: str  # "short" | "long"
    sentence: str


@dataclass(frozen=True)
class WordCount:
    word: str
    count: int


@dataclass(frozen=True)
class Counts:
    clips: int
    annotated_clips: int
    segments: int
    segments_with_sentences: int
    annotations: int
    annotators: int
    pairs: int


@dataclass(frozen=True)
class DatasetStats:
    counts: Counts
    vocabulary_size: int
    n_words: int
    top_words: list[WordCount]
    words_per_sentence: Summary
    words_per_sentence_histogram: list[Bin]
    sentences_per_clip: Summary
    sentences_per_clip_histogram: list[Bin]
    annotators: list[AnnotatorStats]
    agreement: AgreementSummary
    length_fences: tuple[float, float] | None
    length_outliers: list[LengthOutlier]
    n_length_outliers: int
    flagged_annotators: list[str]


def summarise(values: Sequence[float]) -> Summary:
    if not values:
        return Summary(0, None, None, None, None)
    array = np.asarray(values, dtype=np.float64)
    return Summary(
        n=len(array),
        mean=float(array.mean()),
        median=float(np.median(array)),
        min=float(array.min()),
        max=float(array.max()),
    )


def histogram(values: Sequence[int], *, lo: int, cap: int) -> list[Bin]:
    """One bin per integer ``lo..cap-1``, then ``cap`` or more; empty trailing bins dropped.

    Values below ``lo`` are counted in the first bin.
    """
    if cap <= lo:
        raise ValueError(f"cap must be above lo (got lo={lo}, cap={cap})")
    counts = Counter(min(max(int(v), lo), cap) for v in values)
    top = max(counts, default=lo)
    return [
        Bin(lo=v, hi=None if v == cap else v, count=counts.get(v, 0)) for v in range(lo, top + 1)
    ]


def jaccard(a: Sequence[str], b: Sequence[str]) -> float:
    """Word overlap |A & B| / |A | B| of two token lists (1.0 for two empty lists)."""
    sa, sb = set(a), set(b)
    if not sa and not sb:
        return 1.0
    return len(sa & sb) / len(sa | sb)


def sentence_agreement(a: Sequence[str], b: Sequence[str]) -> tuple[float, float, float]:
    """(ROUGE-L F averaged over both directions, Jaccard, BLEU-2 averaged both ways)."""
    if not a or not b:
        return 0.0, jaccard(a, b), 0.0
    rouge = 0.5 * (rouge_l(a, [b]) + rouge_l(b, [a]))
    bleu = 0.5 * (corpus_bleu([a], [[b]], max_n=2) + corpus_bleu([b], [[a]], max_n=2))
    return rouge, jaccard(a, b), bleu


def pair_provenance(a: str, b: str) -> str:
    """A pair's kind: typed when both are, else the draft kind of either (accepted first)."""
    for kind in ("draft-accepted", "draft-edited"):
        if kind in (a, b):
            return kind
    return "typed"


def pair_agreements(segments: Sequence[SegmentRecord]) -> list[PairAgreement]:
    """Every pair of sentences by different annotators within each segment."""
    out = []
    for segment in segments:
        tokens = [tokenize(s.sentence) for s in segment.sentences]
        for i, a in enumerate(segment.sentences):
            for j in range(i + 1, len(segment.sentences)):
                b = segment.sentences[j]
                if a.annotator == b.annotator:
                    continue
                rouge, overlap, bleu = sentence_agreement(tokens[i], tokens[j])
                out.append(
                    PairAgreement(
                        segment_id=segment.segment_id,
                        annotation_a=a.annotation_id,
                        annotation_b=b.annotation_id,
                        annotator_a=a.annotator,
                        annotator_b=b.annotator,
                        rouge_l=rouge,
                        jaccard=overlap,
                        bleu2=bleu,
                        time_diff_s=abs(a.time_s - b.time_s),
                        provenance=pair_provenance(a.provenance, b.provenance),
                    )
                )
    return out


def leave_one_out_z(values: dict[str, float], floor: float) -> dict[str, float]:
    """(x - mean of the others) / max(std of the others, floor) for each key."""
    out = {}
    for key, x in values.items():
        others = np.array([v for k, v in values.items() if k != key])
        if len(others) == 0:
            continue
        spread = max(float(others.std()), floor)
        out[key] = (x - float(others.mean())) / spread
    return out


def annotator_stats(
    sentences: Sequence[SentenceRecord],
    linked: Sequence[SentenceRecord],
    pairs: Sequence[PairAgreement],
) -> list[AnnotatorStats]:
    """Per annotator: sentence counts, mean agreement with others, z-scores and flags."""
    words: dict[str, list[int]] = defaultdict(list)
    for s in sentences:
        words[s.annotator].append(len(tokenize(s.sentence)))
    n_linked = Counter(s.annotator for s in linked)
    by_annotator: dict[str, list[PairAgreement]] = defaultdict(list)
    for p in pairs:
        by_annotator[p.annotator_a].append(p)
        by_annotator[p.annotator_b].append(p)
    result = {
        name: AnnotatorStats(
            annotator=name,
            n_sentences=len(counts),
            n_linked=n_linked.get(name, 0),
            mean_words=float(np.mean(counts)),
        )
        for name, counts in words.items()
    }
    mean_rouge: dict[str, float] = {}
    mean_time: dict[str, float] = {}
    for name, own in by_annotator.items():
        stats = result.setdefault(name, AnnotatorStats(name, 0, n_linked.get(name, 0), 0.0))
        mean_rouge[name] = float(np.mean([p.rouge_l for p in own]))
        mean_time[name] = float(np.mean([p.time_diff_s for p in own]))
        stats.n_pairs = len(own)
        stats.mean_rouge_l, stats.mean_time_diff_s = mean_rouge[name], mean_time[name]
        stats.mean_jaccard = float(np.mean([p.jaccard for p in own]))
    if len(mean_rouge) >= MIN_ANNOTATORS_FOR_FLAGS:
        rouge_z = leave_one_out_z(mean_rouge, MIN_SPREAD)
        time_z = leave_one_out_z(mean_time, MIN_SPREAD_S)
        for name in mean_rouge:
            stats = result[name]
            stats.agreement_z, stats.time_z = rouge_z[name], time_z[name]
            if rouge_z[name] < -Z_FLAG:
                stats.flags.append("low agreement")
            if time_z[name] > Z_FLAG:
                stats.flags.append("far timestamps")
    return sorted(result.values(), key=lambda s: (-s.n_sentences, s.annotator))


def tukey_fences(values: Sequence[int], k: float = TUKEY_K) -> tuple[float, float] | None:
    """``(Q1 - k IQR, Q3 + k IQR)`` with the IQR floored at 1; None for fewer than 4 values."""
    if len(values) < 4:
        return None
    q1, q3 = np.percentile(np.asarray(values, dtype=np.float64), [25, 75])
    iqr = max(float(q3 - q1), 1.0)
    return float(q1 - k * iqr), float(q3 + k * iqr)


def length_outliers(
    sentences: Sequence[SentenceRecord], n_words: Sequence[int]
) -> tuple[tuple[float, float] | None, list[LengthOutlier]]:
    """The fences and every sentence outside them, longest deviation first."""
    fences = tukey_fences(n_words)
    if fences is None:
        return None, []
    lo, hi = fences
    out = [
        LengthOutlier(s.annotation_id, s.annotator, n, "short" if n < lo else "long", s.sentence)
        for s, n in zip(sentences, n_words, strict=True)
        if n < lo or n > hi
    ]
    out.sort(key=lambda o: -max(lo - o.n_words, o.n_words - hi))
    return fences, out


def by_provenance(pairs: Sequence[PairAgreement]) -> list[ProvenanceAgreement]:
    """Agreement per pair provenance: typed pairs first, then the draft kinds present."""
    out = []
    for kind in ("typed", "draft-edited", "draft-accepted"):
        chosen = [p for p in pairs if p.provenance == kind]
        if chosen:
            out.append(
                ProvenanceAgreement(
                    provenance=kind,
                    n_pairs=len(chosen),
                    rouge_l=summarise([p.rouge_l for p in chosen]),
                    jaccard=summarise([p.jaccard for p in chosen]),
                )
            )
    return out


def compute_stats(
    *,
    clip_ids: Sequence[int],
    n_segments: int,
    sentences: Sequence[SentenceRecord],
    segments: Sequence[SegmentRecord],
) -> DatasetStats:
    """All statistics from plain records (``segments``: those with linked sentences)."""
    tokens = [tokenize(s.sentence) for s in sentences]
    n_words = [len(t) for t in tokens]
    word_counts = Counter(w for t in tokens for w in t)
    per_clip = Counter(s.clip_id for s in sentences)
    sentences_per_clip = [per_clip.get(c, 0) for c in clip_ids]
    linked = [s for seg in segments for s in seg.sentences]
    pairs = pair_agreements(segments)
    inside = [seg.start_s <= s.time_s <= seg.end_s for seg in segments for s in seg.sentences]
    annotators = annotator_stats(sentences, linked, pairs)
    fences, outliers = length_outliers(sentences, n_words)
    return DatasetStats(
        counts=Counts(
            clips=len(clip_ids),
            annotated_clips=sum(1 for c in clip_ids if per_clip.get(c)),
            segments=n_segments,
            segments_with_sentences=len(segments),
            annotations=len(sentences),
            annotators=len({s.annotator for s in sentences}),
            pairs=len(linked),
        ),
        vocabulary_size=len(word_counts),
        n_words=sum(n_words),
        top_words=[WordCount(w, c) for w, c in word_counts.most_common(N_TOP_WORDS)],
        words_per_sentence=summarise(n_words),
        words_per_sentence_histogram=histogram(n_words, lo=1, cap=MAX_WORDS_BIN),
        sentences_per_clip=summarise(sentences_per_clip),
        sentences_per_clip_histogram=histogram(sentences_per_clip, lo=0, cap=MAX_SENTENCES_BIN),
        annotators=annotators,
        agreement=AgreementSummary(
            n_segments_compared=len({p.segment_id for p in pairs}),
            n_pairs=len(pairs),
            rouge_l=summarise([p.rouge_l for p in pairs]),
            jaccard=summarise([p.jaccard for p in pairs]),
            bleu2=summarise([p.bleu2 for p in pairs]),
            time_diff_s=summarise([p.time_diff_s for p in pairs]),
            time_inside_segment=float(np.mean(inside)) if inside else None,
            by_provenance=by_provenance(pairs),
        ),
        length_fences=fences,
        length_outliers=outliers[:MAX_LISTED_OUTLIERS],
        n_length_outliers=len(outliers),
        flagged_annotators=[a.annotator for a in annotators if a.flags],
    )
