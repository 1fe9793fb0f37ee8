"""The path a new team walks, for the home page: upload, annotate, pair, train, describe.

Each step says whether it is done and what the data holds, so the step a researcher is missing
(most often pairing: training learns only from sentences linked to a segment) is named as next.
"""

from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.annotation.models import Annotation
from app.clips.models import Clip
from app.training.runs import count_pairs
from app.training.versions import active_version_id


@dataclass(frozen=True)
class Step:
    title: str
    path: str  # the page that does it
    done: bool
    detail: str  # what the data holds, or what to do


def _plural(n: int, one: str, many: str | None = None) -> str:
    return f"{n:,} {one if n == 1 else (many or one + 's')}"


def first_steps(session: Session) -> list[Step]:
    """The five steps in order, each done or not (the first not done is the next one)."""
    n_clips = int(session.scalar(select(func.count()).select_from(Clip)) or 0)
    n_sentences = int(session.scalar(select(func.count()).select_from(Annotation)) or 0)
    n_pairs = count_pairs(session=session)
    model = active_version_id(session)
    return [
        Step(
            "Upload clips",
            "/clips",
            n_clips > 0,
            _plural(n_clips, "clip") if n_clips else "BVH files on the Clips page",
        ),
        Step(
            "Annotate",
            "/annotate",
            n_sentences > 0,
            _plural(n_sentences, "sentence")
            if n_sentences
            else "the crowd describes each clip in sentences",
        ),
        Step(
            "Pair sentences with segments",
            "/clips",
            n_pairs > 0,
            (
                f"{_plural(n_pairs, '(segment, sentence) pair')} to train on"
                if n_pairs
                else "training learns only from sentences linked to a segment: mark segments "
                "on a clip's segment page, or use Bulk pairing on the Clips page"
            ),
        ),
        Step(
            "Train",
            "/models",
            model is not None,
            f"model version {model} is active" if model is not None else "on the Models page",
        ),
        Step(
            "Describe",
            "/describe",
            False,  # never finished: it is what the model is for
            "the model's sentences for any clip" if model is not None else "once a model is active",
        ),
    ]
