"""Paired clips (sentences linked to whole-clip segments) and training runs executed in-process."""

from __future__ import annotations

import numpy as np

from app.annotation.models import Annotation, Segment
from app.clips import service as clip_service
from app.demo.synthetic import DEMO_SENTENCES, make_clip
from app.training import runs as run_service
from tests.utils import make_user
from worker.jobs import run_place

ACTIONS = ("walk", "wave", "squat", "jump")


# Small HMMs and short EM: the whole file trains a dozen models in seconds.
SMALL = {"n_states": 4, "n_iter": 3, "pca_components": 8, "latent_iter": 20}


def small(settings):
    return settings.model_copy(update={"train_overrides": SMALL})


def add_paired_clip(session, settings, action, rng, *, author_id, annotator_id, n_sentences=2):
    """Upload a synthetic clip of ``action``; one whole-clip segment with its sentences linked."""
    data = make_clip(action, rng=rng, duration_s=2.0).encode()
    clip, _ = clip_service.create_from_upload(
        session=session,
        media_dir=settings.media_dir,
        filename=f"{action}.bvh",
        data=data,
        uploaded_by=author_id,
    )
    offset = int(rng.integers(len(DEMO_SENTENCES[action])))
    annotations = [
        Annotation(
            clip_id=clip.id,
            annotator_id=annotator_id,
            time_s=1.0,
            subject="a person",
            sentence=DEMO_SENTENCES[action][(offset + j) % len(DEMO_SENTENCES[action])],
        )
        for j in range(n_sentences)
    ]
    segment = Segment(clip_id=clip.id, start_frame=0, end_frame=clip.n_frames, author_id=author_id)
    segment.annotations = annotations
    session.add_all([*annotations, segment])
    session.commit()
    return segment


def build_dataset(session_factory, settings, rng, *, actions=ACTIONS, clips_per_action=4):
    """Clips, sentences and segments for ``actions``; returns {segment id: action}."""
    researcher, _ = make_user(session_factory, "researcher")
    annotator, _ = make_user(session_factory, "annotator")
    actions_of = {}
    with session_factory() as session:
        for action in actions:
            for _ in range(clips_per_action):
                segment = add_paired_clip(
                    session,
                    settings,
                    action,
                    rng,
                    author_id=researcher.id,
                    annotator_id=annotator.id,
                )
                actions_of[segment.id] = action
    return actions_of


def train(session_factory, settings, **create):
    """Create a run and execute it as the worker's train job does; returns the run id."""
    with session_factory() as session:
        run = run_service.create_run(session=session, requested_by=None, **create)
        run_id = run.id
    with session_factory() as session:
        run_service.execute_run(session=session, run_id=run_id, place=run_place(small(settings)))
    return run_id


# The pages' data set (models, describe, admin, researcher flow): three actions.
PAGE_ACTIONS = ("walk", "wave", "squat")


def build_training_data(
    session_factory,
    media_dir,
    annotator_id: int,
    *,
    clips_per_action: int = 3,
    extra_sentences: dict[str, str] | None = None,
    seed: int = 0,
) -> list[int]:
    """Synthetic clips, two sentences each, one whole-clip segment linked to both; clip ids.

    ``extra_sentences`` adds one more sentence (stored as typed, past the quality checks) to the
    first clip of an action.
    """
    rng = np.random.default_rng(seed)
    clip_ids = []
    with session_factory() as session:
        for action in PAGE_ACTIONS:
            phrasings = DEMO_SENTENCES[action]
            for take in range(clips_per_action):
                clip, _ = clip_service.create_from_upload(
                    session=session,
                    media_dir=media_dir,
                    filename=f"{action}_{take + 1:02d}.bvh",
                    data=make_clip(action, rng=rng).encode(),
                    uploaded_by=annotator_id,
                )
                texts = [phrasings[take % len(phrasings)], phrasings[(take + 1) % len(phrasings)]]
                if take == 0 and extra_sentences and action in extra_sentences:
                    texts.append(extra_sentences[action])
                annotations = [
                    Annotation(
                        clip_id=clip.id,
                        annotator_id=annotator_id,
                        time_s=0.5 + i,
                        subject="a person",
                        sentence=text,
                    )
                    for i, text in enumerate(texts)
                ]
                segment = Segment(
                    clip_id=clip.id, start_frame=0, end_frame=clip.n_frames, author_id=annotator_id
                )
                segment.annotations = annotations
                session.add_all([*annotations, segment])
                session.commit()
                clip_ids.append(clip.id)
    return clip_ids


def train_now(session_factory, settings, requested_by: int) -> int:
    """Queue a run and execute it in this thread, as the worker's train job does; its id."""
    with session_factory() as session:
        run = run_service.create_run(session=session, requested_by=requested_by)
        run_service.execute_run(session=session, run_id=run.id, place=run_place(settings))
        return run.id
