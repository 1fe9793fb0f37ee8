"""The dataset statistics response (``GET /api/v1/stats``), read from the service's dataclasses."""

from __future__ import annotations

from datetime import datetime

from pydantic import BaseModel, ConfigDict, Field


class _FromAttributes(BaseModel):
    model_config = ConfigDict(from_attributes=True)


class BinPublic(_FromAttributes):
    lo: int
    hi: int | None = Field(description="Inclusive upper end; null = lo or more")
    count: int


class SummaryPublic(_FromAttributes):
    n: int
    mean: float | None
    median: float | None
    min: float | None
    max: float | None


class CountsPublic(_FromAttributes):
    clips: int
    annotated_clips: int
    segments: int
    segments_with_sentences: int
    annotations: int
    annotators: int = Field(description="Distinct authors of annotations")
    pairs: int = Field(description="(segment, sentence) pairs, the training set's size")


class WordCountPublic(_FromAttributes):
    word: str
    count: int


class AnnotatorStatsPublic(_FromAttributes):
    annotator: str
    n_sentences: int
    n_linked: int = Field(description="Their sentences linked to segments")
    mean_words: float
    n_pairs: int = Field(description="Pairs compared with other annotators' sentences")
    mean_rouge_l: float | None
    mean_jaccard: float | None
    mean_time_diff_s: float | None
    agreement_z: float | None = Field(description="Leave-one-out z-score of mean_rouge_l")
    time_z: float | None = Field(description="Leave-one-out z-score of mean_time_diff_s")
    flags: list[str] = Field(description="'low agreement', 'far timestamps'")


class ProvenanceAgreementPublic(_FromAttributes):
    provenance: str = Field(
        description="typed: both sentences their authors' own words; draft-edited or "
        "draft-accepted: one of them came from a model draft"
    )
    n_pairs: int
    rouge_l: SummaryPublic
    jaccard: SummaryPublic


class AgreementPublic(_FromAttributes):
    n_segments_compared: int
    n_pairs: int
    rouge_l: SummaryPublic
    jaccard: SummaryPublic
    bleu2: SummaryPublic
    time_diff_s: SummaryPublic
    time_inside_segment: float | None
    by_provenance: list[ProvenanceAgreementPublic] = Field(
        default_factory=list,
        description="The agreement split by where the pair's sentences came from (drafts)",
    )


class LengthOutlierPublic(_FromAttributes):
    annotation_id: int
    annotator: str
    n_words: int
    kind: str
    sentence: str


class StatsPublic(_FromAttributes):
    counts: CountsPublic
    vocabulary_size: int
    n_words: int
    top_words: list[WordCountPublic]
    words_per_sentence: SummaryPublic
    words_per_sentence_histogram: list[BinPublic]
    sentences_per_clip: SummaryPublic
    sentences_per_clip_histogram: list[BinPublic]
    annotators: list[AnnotatorStatsPublic]
    agreement: AgreementPublic
    length_fences: tuple[float, float] | None = Field(
        description="Tukey fences of words per sentence; outside = a length outlier"
    )
    length_outliers: list[LengthOutlierPublic] = Field(description="At most 100, worst first")
    n_length_outliers: int
    flagged_annotators: list[str]
    as_of: datetime | None = Field(
        default=None,
        description="When everything but the counts was computed (large datasets: the "
        "worker's latest snapshot); null = just now",
    )
    refreshing: bool = Field(default=False, description="The worker is computing newer statistics")
