"""Each clip's uncertainty under the active model, for the ``uncertain`` task strategy.

A clip's uncertainty is ``1 - P(its top sentence describes the motion)``: the calibrated
probability the describer shows beside its best sentence (``app.learning.meanings``), for the
whole clip. The worker computes it in the background (the ``uncertainty`` job, queued when a
model becomes active and when a clip's render is ready), so ``/tasks/next`` only reads an index.
Clips whose file cannot be read keep no uncertainty (NULL) and are offered by the other rules.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from pathlib import Path

from sqlalchemy import or_, select, update
from sqlalchemy.orm import Session

from app.clips.models import Clip
from app.errors import AppError
from app.training import pipeline
from app.training.dataset import clip_features
from app.training.versions import load_active_model

log = logging.getLogger(__name__)

BATCH = 50  # clips described per commit


def clip_uncertainty(model: pipeline.TrainedModel, bvh_file: Path) -> tuple[float, int | None]:
    """1 - the probability of the model's top sentence for the whole clip (1 if it has none),
    and the motion symbol it recognised."""
    features = clip_features(bvh_file, model.features)
    description = pipeline.describe_features(model, features, k=1)
    symbol = int(description.symbols[0][0]) if description.symbols else None
    return description.uncertainty, symbol


def refresh_uncertainties(
    *,
    session: Session,
    models_dir: Path,
    media_dir: Path,
    version_id: int,
    clip_ids: Sequence[int] | None = None,
    on_progress: Callable[[int], None] | None = None,
) -> int:
    """Score the rendered clips not yet scored by ``version_id`` (or just ``clip_ids``), a batch
    per commit; how many were scored. Stops early, scoring nothing more, when ``version_id`` is
    no longer the active model (a newer one has its own job)."""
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
        _, model = loaded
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
            value: float | None
            symbol: int | None
            try:
                value, symbol = clip_uncertainty(model, media_dir / bvh_path)
            except Exception as e:  # noqa: BLE001 - one bad clip must not stop the others
                log.warning("no uncertainty for clip %d: %s: %s", clip_id, type(e).__name__, e)
                value = symbol = None
            session.execute(
                update(Clip)
                .where(Clip.id == clip_id)
                .values(
                    uncertainty=value,
                    uncertainty_model=version_id,
                    uncertainty_symbol=symbol,
                    uncertainty_n=Clip.n_usable_annotations,
                )
            )
        session.commit()
        n_done += len(batch)
        if on_progress is not None:
            on_progress(n_done)
