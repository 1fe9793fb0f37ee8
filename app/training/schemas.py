"""JSON shapes of training runs, model versions and descriptions."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field, computed_field

from app.clips.schemas import UtcDatetime


class TrainingRunCreate(BaseModel):
    config: str = Field(
        default="default",
        description='learner preset: "default" or "paper"',
        json_schema_extra={"enum": ["default", "paper"]},
    )


class TrainingRunPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    status: str = Field(description="queued, running, succeeded or failed")
    progress: float = Field(description="0..1")
    stage: str
    config: str
    trigger: str = Field(description="manual or auto")
    n_segments: int | None
    n_pairs: int | None
    timings: dict[str, Any] = Field(description="seconds per stage, and total")
    metrics: dict[str, Any]
    error: str | None
    created_at: UtcDatetime
    started_at: UtcDatetime | None
    finished_at: UtcDatetime | None

    @computed_field(description="whether the run's model became the active one (null until done)")
    def activated(self) -> bool | None:
        value = self.metrics.get("activated")
        return bool(value) if value is not None else None

    @computed_field(description="why the model was activated or kept inactive")
    def activation_reason(self) -> str | None:
        reason = self.metrics.get("activation_reason")
        return str(reason) if reason is not None else None


class ModelVersionPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    created_at: UtcDatetime
    is_active: bool
    n_symbols: int
    metrics: dict[str, Any]
    run_id: int | None


class DescribedSentence(BaseModel):
    text: str
    probability: float = Field(
        description="how likely the sentence's meaning describes the motion (calibrated on "
        "held-out data)"
    )


class DescribedSymbol(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    segment_ids: list[int] = Field(description="the training segments behind this symbol")
    log_likelihood: float
    weight: float = Field(description="probability of this symbol for the clip")


class TimelinePiece(BaseModel):
    start_s: float
    end_s: float
    sentences: list[DescribedSentence]
    not_sure: bool


class PreviewPublic(BaseModel):
    token: str
    status: str = Field(description="rendering, ready or failed")
    expires_at: UtcDatetime
    status_url: str = Field(description="GET it until status is ready")
    video_url: str | None = Field(description="The MP4, once ready")
    error: str | None = None


class DescriptionPublic(BaseModel):
    model_version: int
    sentences: list[DescribedSentence] = Field(
        description="in the order the crowd would most likely write them word for word (so a "
        "later sentence may have the higher probability: its meaning is likelier, its wording "
        "rarer)"
    )
    symbols: list[DescribedSymbol]
    not_sure: bool = Field(
        description="the model cannot tell the likely motions apart: the top sentence is "
        "less likely right than the model's sure_probability"
    )
    timeline: list[TimelinePiece] | None = Field(
        default=None, description="with timeline=true: the clip's motion primitives, described"
    )
    preview: PreviewPublic | None = Field(
        default=None,
        description="with preview=true: the upload's preview video, rendered by the worker and "
        "kept for an hour (follow its status_url)",
    )
