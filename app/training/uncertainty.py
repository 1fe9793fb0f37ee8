"""Each clip's uncertainty under the active model, for the ``uncertain`` task strategy.

A clip's uncertainty is ``1 - P(its top sentence describes the motion)``: the calibrated
probability the describer shows beside its best sentence (``app.learning.meanings``), for the
whole clip. The worker computes it in the background (the ``uncertainty`` job, queued when a
model becomes active and when a clip's render is ready), so ``/tasks/next`` only reads an index.
Clips whose file cannot be read keep no uncertainty (NULL) and are offered by the other rules.

The same pass stores the model's timeline of each clip (``Clip.drafts``): the drafts the annotate
page may offer (``app.annotation.drafts``) and the segment page's proposed segments. They keep to
the meanings annotators may see (``min_authors`` different authors, none rejected).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Container, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sqlalchemy import or_, select, update
from sqlalchemy.orm import Session

from app.clips.models import Clip
from app.errors import AppError
from app.training import describing, trained_model
from app.training.dataset import clip_features
from app.training.serving import annotator_meanings
from app.training.versions import load_active_model

log = logging.getLogger(__name__)

BATCH = 50  # clips described per commit


@dataclass(frozen=True)
class ClipScore:
    uncertainty: float  # 1 - P(the top sentence for the whole clip describes it); 1: none
    symbol: int | None  # the motion symbol recognised for the whole clip
    drafts: list[dict[str, Any]]  # the model's timeline: the annotate page's drafts


def clip_score(
    model: trained_model.TrainedModel,
    bvh_file: Path,
    visible: Container[tuple[str, ...]] | None = None,
) -> ClipScore:
    """The model's uncertainty about a clip, the symbol it recognised, and its timeline of the
    clip, each piece with its top sentence among the ``visible`` meanings (None: all) as a draft
    ({start_s, end_s, sentence, predicate, probability}; sentence None where none is visible)."""
    features = clip_features(bvh_file, model.features)
    description = describing.describe_features(model, features, k=1)
    symbol = int(description.symbols[0][0]) if description.symbols else None
    drafts: list[dict[str, Any]] = []
    if len(features) >= 2:
        for entry in describing.timeline_features(model, features, k=1, visible=visible):
            top = entry.description.sentences[0] if entry.description.sentences else None
            drafts.append(
                {
                    "start_s": round(entry.start_s, 3),
                    "end_s": round(entry.end_s, 3),
                    "sentence": None if top is None else top[0],
                    "predicate": None if top is None else model.describer.predicate(top[0]),
                    "probability": None if top is None else round(float(top[1]), 4),
                }
            )
    return ClipScore(description.uncertainty, symbol, drafts)


def refresh_uncertainties(
    *,
    session: Session,
    models_dir: Path,
    media_dir: Path,
    version_id: int,
    clip_ids: Sequence[int] | None = None,
    min_authors: int = 1,
    on_progress: Callable[[int], None] | None = None,
) -> int:
    """Score and draft the rendered clips not yet scored by ``version_id`` (or just
    ``clip_ids``), a batch per commit; how many were scored. Stops early, scoring nothing more,
    when ``version_id`` is no longer the active model (a newer one has its own job)."""
    n_done = 0
    while True:
        try:
            loaded = load_active_model(session=session, models_dir=models_dir)
        except AppError as e:  # the model file gone or changed: tasks go on without it
            log.warning("cannot score clips' uncertainty: %s", e)
            return n_done
        if loaded is None or loaded[0].id != version_id:
            log.info("model version %d is not active: its uncertainties are not needed", version_id)
            return n_done
        version, model = loaded
        # The drafts keep to the meanings describe shows annotators.
        visible = annotator_meanings(
            session=session, version=version, model=model, min_authors=min_authors
        )
        query = select(Clip.id, Clip.bvh_path).where(
            Clip.render_status == "ready",
            or_(Clip.uncertainty_model.is_(None), Clip.uncertainty_model != version_id),
        )
        if clip_ids is not None:
            query = query.where(Clip.id.in_(list(clip_ids)))
        batch = session.execute(query.order_by(Clip.id).limit(BATCH)).all()
        if not batch:
            return n_done
        for clip_id, bvh_path in batch:
            score: ClipScore | None
            try:
                score = clip_score(model, media_dir / bvh_path, visible)
            except Exception as e:  # noqa: BLE001 - one bad clip must not stop the others
                log.warning("no uncertainty for clip %d: %s: %s", clip_id, type(e).__name__, e)
                score = None
            session.execute(
                update(Clip)
                .where(Clip.id == clip_id)
                .values(
                    uncertainty=None if score is None else score.uncertainty,
                    uncertainty_model=version_id,
                    uncertainty_symbol=None if score is None else score.symbol,
                    uncertainty_n=Clip.n_usable_annotations,
                    drafts=None if score is None else score.drafts,
                )
            )
        session.commit()
        n_done += len(batch)
        if on_progress is not None:
            on_progress(n_done)
