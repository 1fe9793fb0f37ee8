"""Task selection: the pure scoring terms on their own, then the choice on both databases."""

from __future__ import annotations

import math
from datetime import UTC, timedelta

import numpy as np
import pytest
from sqlalchemy import select

from app.annotation import task_scoring as scoring
from app.annotation import tasks
from app.annotation.models import Annotation, Segment, TaskSkip
from app.db import utcnow
from app.demo.synthetic import make_clip
from app.learning.ngram import NGramModel
from app.learning.text import Vocabulary, tokenize
from app.training import trained_model
from app.training.dataset import PairsSegment, clip_features
from app.training.serving import TaskScorer
from app.users.models import User
from tests.utils import make_user
from tests.utils.clips import add_clip

SUBJECTS = ["a person", "he", "she"]


# --- pure scoring ------------------------------------------------------------------------------
def fit_ngram(sentences: list[str], **kwargs) -> tuple[NGramModel, Vocabulary]:
    tokens = [tokenize(s) for s in sentences]
    vocabulary = Vocabulary.build(tokens)
    model = NGramModel(**kwargs).fit([vocabulary.encode(t) for t in tokens], len(vocabulary))
    return model, vocabulary


def test_need_score_falls_with_sentences_per_second():
    assert scoring.need_score(0, 5.0) == 1.0
    assert scoring.need_score(5, 5.0) == 0.5
    assert scoring.need_score(2, 5.0) > scoring.need_score(2, 2.0) > scoring.need_score(3, 2.0)
    assert scoring.need_score(1, 0.2) == scoring.need_score(1, 1.0) == 0.5  # at least 1 s
    with pytest.raises(ValueError, match="n_annotations must be >= 0"):
        scoring.need_score(-1, 1.0)


def test_log_perplexity_matches_hand_worked_unigram():
    # Unigram MLE without an end token: P(walk) = 2/4, P(fast) = P(slow) = 1/4.
    model, vocabulary = fit_ngram(
        ["walk fast", "walk slow"], order=1, smoothing="mle", floor=0.0, end_token=False
    )
    got = scoring.log_perplexity(model, vocabulary, ["Walk, fast!"])
    assert got == pytest.approx(-(math.log(0.5) + math.log(0.25)) / 2)
    assert scoring.log_perplexity(model, vocabulary, ["walk", "slow"]) == pytest.approx(
        -(math.log(0.5) + math.log(0.25)) / 2
    )
    assert scoring.log_perplexity(model, vocabulary, ["...", ""]) is None


def test_log_perplexity_higher_for_unusual_sentences():
    model, vocabulary = fit_ngram(
        ["a person walks forward", "someone walks forward", "a person waves a hand"] * 3
    )
    usual = scoring.log_perplexity(model, vocabulary, ["a person walks forward"])
    unusual = scoring.log_perplexity(model, vocabulary, ["the acrobat juggles purple umbrellas"])
    assert usual is not None and unusual is not None and unusual > 2 * usual


def test_perplexing_score_half_at_reference():
    assert scoring.perplexing_score(2.0, 2.0) == 0.5
    assert scoring.perplexing_score(6.0, 2.0) == 0.75
    assert scoring.perplexing_score(None, 2.0) == 0.0
    assert scoring.reference_perplexity([1.0, None, 3.0, 2.0]) == 2.0
    assert scoring.reference_perplexity([None]) == 1.0


def test_word_overlap_and_disagreement():
    assert scoring.word_overlap("a person walks forward", "He walks forward.") == 1.0
    assert scoring.word_overlap("a person walks forward", "someone waves a hand") == 0.0
    assert scoring.word_overlap("walks forward", "walks back") == 0.5
    assert scoring.word_overlap("a person", "the man") == 1.0  # stop words only: no conflict
    assert scoring.disagreement("a person walks forward", ["someone waves", "he walks"]) == (
        pytest.approx(1 - 2 / 3)
    )
    assert scoring.disagreement("a person walks", []) == 0.0


def test_task_score_formula():
    assert scoring.task_score(0.4) == 0.4
    assert scoring.task_score(0.4, 0.5, 1.0, has_model=True) == pytest.approx(
        scoring.W_NEED * 0.4 + scoring.W_PERPLEXITY * 0.5 + scoring.W_DISAGREEMENT * 1.0
    )
    # An unannotated clip beats one of median perplexity that agrees with the model ...
    assert scoring.task_score(1.0, has_model=True) > scoring.task_score(0.5, 0.5, has_model=True)
    # ... and loses to one the model finds far more perplexing and describes differently.
    perplexing_and_disagreeing = scoring.task_score(0.5, 0.8, 0.8, has_model=True)
    assert scoring.task_score(1.0, has_model=True) < perplexing_and_disagreeing


def test_playback_time_avoids_annotated_times():
    assert scoring.playback_time(4.0, []) == 2.0
    later = scoring.playback_time(4.0, [0.2, 0.5, 1.0, 1.5, 2.0])
    assert later > 3.0
    assert 0.0 <= scoring.playback_time(4.0, [3.9, 3.5, 3.0]) < 1.0
    assert scoring.playback_time(0.0, [1.0]) == 0.0
    assert 0 < scoring.playback_time(0.1, [0.05]) <= 0.1


def test_pick_subject_rotates():
    assert [scoring.pick_subject(SUBJECTS, n) for n in range(4)] == [
        "a person",
        "he",
        "she",
        "a person",
    ]
    assert scoring.pick_subject([], 3) == scoring.DEFAULT_SUBJECT


# --- the choice, on both databases -------------------------------------------------------------
def annotate(
    session_factory, clip_id, user_id, n, *, sentence="a person walks forward", ago_s=3600
):
    with session_factory() as session:
        for i in range(n):
            session.add(
                Annotation(
                    clip_id=clip_id,
                    annotator_id=user_id,
                    time_s=0.1 * i,
                    subject="a person",
                    sentence=sentence,
                    created_at=utcnow() - timedelta(seconds=ago_s),
                )
            )
        session.commit()


def choose(session_factory, settings, user, model=None, policy=None):
    """The task chosen with ``model`` ((version, trained model) or None), as the route does."""
    scorer = None
    if model is not None:
        scorer = TaskScorer(version=model[0], model=model[1], media_dir=settings.media_dir)
    with session_factory() as session:
        fresh = session.get(User, user.id)  # as the route's sign-in reads it: its count now
        return tasks.choose_task(
            session=session, user=fresh, subject_words=SUBJECTS, model=scorer, policy=policy
        )


def test_next_task_prefers_under_annotated_clip(client, session_factory, settings):
    clips = [add_clip(session_factory, settings, "walk", seed=s, duration_s=4.0) for s in range(3)]
    other, _ = make_user(session_factory, "annotator")
    annotate(session_factory, clips[0].id, other.id, 3)
    annotate(session_factory, clips[1].id, other.id, 1)
    me, headers = make_user(session_factory, "annotator")
    response = client.get("/api/v1/tasks/next", headers=headers)
    assert response.status_code == 200, response.text
    task = response.json()
    assert task["clip_id"] == clips[2].id and task["clip"]["id"] == clips[2].id
    assert task["subject"] == "a person" and task["time_s"] == 2.0
    assert task["clip"]["video_url"] == f"/api/v1/clips/{clips[2].id}/video"
    assert task["reason"].startswith("score 1.000: need 1.00 (0 sentences in 4.0 s)")

    annotate(session_factory, clips[2].id, other.id, 5)
    assert choose(session_factory, settings, me).clip_id == clips[1].id


def test_next_task_counts_no_rejected_sentence_as_coverage(session_factory, settings):
    clips = [add_clip(session_factory, settings, "walk", seed=s, duration_s=4.0) for s in (20, 21)]
    other, _ = make_user(session_factory, "annotator")
    annotate(session_factory, clips[0].id, other.id, 4)
    annotate(session_factory, clips[1].id, other.id, 2)
    me, _ = make_user(session_factory, "annotator")
    assert choose(session_factory, settings, me).clip_id == clips[1].id
    with session_factory() as session:  # a reviewer rejects all four of clip 0's sentences
        for annotation in session.query(Annotation).filter_by(clip_id=clips[0].id):
            annotation.status = "rejected"
        session.commit()
    task = choose(session_factory, settings, me)
    assert task.clip_id == clips[0].id and "(0 sentences in 4.0 s)" in task.reason


def test_next_task_skips_clips_annotator_did_recently_or_a_lot(session_factory, settings):
    fresh, busy = (add_clip(session_factory, settings, "walk", seed=s) for s in (10, 11))
    other, _ = make_user(session_factory, "annotator")
    me, _ = make_user(session_factory, "annotator")
    annotate(session_factory, busy.id, other.id, 4)
    annotate(session_factory, fresh.id, me.id, 1, ago_s=10)  # recently
    task = choose(session_factory, settings, me)
    assert task.clip_id == busy.id and task.subject == "he"  # one sentence written: next subject
    annotate(session_factory, busy.id, me.id, 3)  # a lot, long ago
    fallback = choose(session_factory, settings, me)
    assert "all clips count" in fallback.reason


def test_next_task_prefers_rendered_clips(session_factory, settings):
    pending = add_clip(session_factory, settings, "walk", seed=20, render_status="pending")
    ready = add_clip(session_factory, settings, "wave", seed=21)
    other, _ = make_user(session_factory, "annotator")
    me, _ = make_user(session_factory, "annotator")
    annotate(session_factory, ready.id, other.id, 3)
    assert choose(session_factory, settings, me).clip_id == ready.id
    with session_factory() as session:
        session.get(type(ready), ready.id).render_status = "failed"
        session.commit()
    task = choose(session_factory, settings, me)
    assert task.clip_id == pending.id and "no rendered clip" in task.reason


def test_next_task_time_in_segment_lacking_sentences(session_factory, settings):
    clip = add_clip(session_factory, settings, "walk", seed=30, fps=30.0, duration_s=4.0)
    me, _ = make_user(session_factory, "annotator")
    annotate(session_factory, clip.id, me.id, 1, ago_s=3600)  # at 0.0 s
    with session_factory() as session:
        covered = Segment(clip_id=clip.id, start_frame=0, end_frame=30)
        bare = Segment(clip_id=clip.id, start_frame=60, end_frame=90)
        session.add_all([covered, bare])
        session.commit()
        bare_id = bare.id
    task = choose(session_factory, settings, me)
    assert task.segment_id == bare_id and task.time_s == pytest.approx(2.5, abs=1e-3)


def test_next_task_without_clips_not_found(client, session_factory):
    _, headers = make_user(session_factory, "annotator")
    response = client.get("/api/v1/tasks/next", headers=headers)
    assert response.status_code == 404
    assert response.json() == {"detail": "there are no clips to annotate yet: upload a clip first"}


def test_skip_task_offers_other_clips_until_the_rest_are_done(client, session_factory, settings):
    clips = [add_clip(session_factory, settings, "walk", seed=s, duration_s=4.0) for s in (40, 41)]
    _, headers = make_user(session_factory, "annotator")
    seen = []
    for _ in range(2):
        task = client.get("/api/v1/tasks/next", headers=headers).json()
        seen.append(task["clip_id"])
        skipped = client.post(
            "/api/v1/tasks/skip",
            json={"clip_id": task["clip_id"], "time_s": task["time_s"], "reason": "unclear"},
            headers=headers,
        )
        assert skipped.status_code == 201, skipped.text
        assert skipped.json()["reason"] == "unclear"
    # Both clips were offered once each, not the same one twice.
    assert sorted(seen) == sorted(c.id for c in clips)
    # Everything is skipped: the clip skipped longest ago comes back first, and says why.
    again = client.get("/api/v1/tasks/next", headers=headers).json()
    assert again["clip_id"] == seen[0]
    assert "skipped every other clip" in again["reason"]


def test_skip_task_is_per_annotator(client, session_factory, settings):
    clips = [add_clip(session_factory, settings, "walk", seed=s, duration_s=4.0) for s in (42, 43)]
    _, mine = make_user(session_factory, "annotator")
    _, theirs = make_user(session_factory, "annotator")
    first = client.get("/api/v1/tasks/next", headers=theirs).json()["clip_id"]
    client.post("/api/v1/tasks/skip", json={"clip_id": first, "time_s": 1.0}, headers=mine)
    assert client.get("/api/v1/tasks/next", headers=theirs).json()["clip_id"] == first
    assert client.get("/api/v1/tasks/next", headers=mine).json()["clip_id"] != first
    assert {c.id for c in clips} >= {first}


@pytest.mark.parametrize(
    ("body", "status", "message"),
    [
        ({"clip_id": 999999, "time_s": 1.0}, 404, "clip 999999 not found"),
        ({"time_s": 1.0}, 422, "clip_id"),
        ({"clip_id": None, "time_s": 99.0}, 422, "outside clip"),
        ({"clip_id": None, "time_s": 1.0, "reason": "bored"}, 422, "broken_video"),
    ],
)
def test_skip_task_bad_input(client, session_factory, settings, body, status, message):
    clip = add_clip(session_factory, settings, "walk", seed=44, duration_s=4.0)
    if "clip_id" in body and body["clip_id"] is None:
        body = {**body, "clip_id": clip.id}
    _, headers = make_user(session_factory, "annotator")
    response = client.post("/api/v1/tasks/skip", json=body, headers=headers)
    assert response.status_code == status, response.text
    assert message in response.json()["detail"]
    with session_factory() as session:
        assert session.query(TaskSkip).count() == 0


def test_next_task_needs_sign_in(client):
    assert client.get("/api/v1/tasks/next").status_code == 401


# --- with a model -----------------------------------------------------------------------------
TRAINING = {
    "walk": ["a person walks forward", "someone walks forward slowly"],
    "wave": ["a person waves a hand", "someone waves hello"],
    "squat": ["a person squats down", "someone squats and stands up"],
}


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    """A real describer trained on nine synthetic clips (about a second). Three takes an
    action: with two, the HMMs and the descriptor model split their votes on a 4 s walk
    (posterior 0.49 against 0.49), and these tests are about the task choice, not about a
    recogniser that cannot tell the walk from the wave."""
    folder = tmp_path_factory.mktemp("tiny-model")
    rng = np.random.default_rng(7)
    segments, features = [], []
    for action, sentences in TRAINING.items():
        for take in range(3):
            path = folder / f"{action}{take}.bvh"
            path.write_text(make_clip(action, rng=rng))
            segments.append(PairsSegment(path.name, None, None, list(sentences)))
            features.append(clip_features(path, trained_model.DEFAULT_FEATURES))
    config = trained_model.config_by_name(
        "default", n_states=4, n_iter=3, pca_components=8, latent_iter=20
    )
    model = trained_model.train_model(segments, features, config, trained_model.DEFAULT_FEATURES)
    tasks.clear_caches()
    yield (f"tiny-{id(model)}", model)
    tasks.clear_caches()


def test_next_task_with_model_prefers_perplexing_clip(session_factory, settings, tiny_model):
    usual = add_clip(session_factory, settings, "walk", seed=40, duration_s=4.0)
    odd = add_clip(session_factory, settings, "walk", seed=41, duration_s=4.0)
    other, _ = make_user(session_factory, "annotator")
    me, _ = make_user(session_factory, "annotator")
    annotate(session_factory, usual.id, other.id, 2, sentence="a person walks forward")
    # One sentence more, so without a model the usual clip is the needier one.
    annotate(session_factory, odd.id, other.id, 3, sentence="the acrobat juggles purple umbrellas")
    assert choose(session_factory, settings, me).clip_id == usual.id
    # Perplexity alone (the describer not asked): the odd sentences win.
    alone = choose(
        session_factory, settings, me, model=tiny_model, policy=tasks.TaskPolicy(n_described=0)
    )
    assert alone.clip_id == odd.id, alone.reason
    assert "disagreement 0.00" in alone.reason
    task = choose(session_factory, settings, me, model=tiny_model)
    assert task.clip_id == odd.id, task.reason


def test_next_task_with_model_prefers_clip_where_model_and_crowd_disagree(
    session_factory, settings, tiny_model
):
    walking = add_clip(session_factory, settings, "walk", seed=50, duration_s=4.0)
    waving = add_clip(session_factory, settings, "wave", seed=51, duration_s=4.0)
    other, _ = make_user(session_factory, "annotator")
    me, _ = make_user(session_factory, "annotator")
    # The same sentence on both (same need, same perplexity); it is wrong for the waving clip.
    for clip in (walking, waving):
        annotate(session_factory, clip.id, other.id, 2, sentence="a person walks forward")
    task = choose(session_factory, settings, me, model=tiny_model)
    assert task.clip_id == waving.id, task.reason
    assert "disagreement 1.00" in task.reason


def test_read_next_task_uses_active_model_version(client, session_factory, settings, tiny_model):
    import hashlib

    from app.training.models import ModelVersion

    path = trained_model.save_trained_model(settings.models_dir / "tiny.msm", tiny_model[1])
    with session_factory() as session:
        session.add(
            ModelVersion(
                path=path.name,
                sha256=hashlib.sha256(path.read_bytes()).hexdigest(),
                n_symbols=tiny_model[1].describer.n_symbols,
                is_active=True,
            )
        )
        session.commit()
    walking = add_clip(session_factory, settings, "walk", seed=60, duration_s=4.0)
    waving = add_clip(session_factory, settings, "wave", seed=61, duration_s=4.0)
    other, _ = make_user(session_factory, "annotator")
    _, headers = make_user(session_factory, "annotator")
    for clip in (walking, waving):
        annotate(session_factory, clip.id, other.id, 2, sentence="a person walks forward")
    task = client.get("/api/v1/tasks/next", headers=headers).json()
    assert task["clip_id"] == waving.id, task["reason"]
    assert "disagreement 1.00" in task["reason"]
    # A changed model file: chosen as if no model were trained, not an error.
    path.write_bytes(b"corrupt")
    from app.training.versions import MODEL_CACHE

    MODEL_CACHE.clear()
    fallback = client.get("/api/v1/tasks/next", headers=headers)
    assert fallback.status_code == 200 and "perplexing" not in fallback.json()["reason"]


# --- the indexed walk against the rules applied to every row -----------------------------------
def reference_choice(session, user, policy, now):
    """The fairness rules over every clip row, as the choice was computed before the index walk."""
    from collections import Counter

    from app.clips.models import Clip

    def aware(t):
        return t.replace(tzinfo=UTC) if t.tzinfo is None else t

    clips = session.execute(select(Clip.id, Clip.render_status, Clip.duration_s, Clip.task_key))
    clips = clips.all()
    rows = session.execute(
        select(
            Annotation.clip_id, Annotation.annotator_id, Annotation.created_at, Annotation.status
        )
    ).all()
    usable = Counter(r.clip_id for r in rows if r.status != "rejected")
    need = {c.id: scoring.need_score(usable[c.id], c.duration_s) for c in clips}
    own = Counter(r.clip_id for r in rows if r.annotator_id == user.id)
    cutoff = now - timedelta(seconds=policy.recent_s)
    recent = {
        r.clip_id for r in rows if r.annotator_id == user.id and aware(r.created_at) >= cutoff
    }
    eligible = [c for c in clips if own[c.id] < policy.max_own_per_clip and c.id not in recent]
    eligible = eligible or clips
    last_skip = {}
    for clip_id, when in session.execute(
        select(TaskSkip.clip_id, TaskSkip.created_at).where(TaskSkip.annotator_id == user.id)
    ):
        last_skip[clip_id] = max(last_skip.get(clip_id, aware(when)), aware(when))
    pool = [c for c in eligible if c.id not in last_skip]
    if not pool:
        pool = [min(eligible, key=lambda c: (last_skip[c.id], c.id))]
    pool = [c for c in pool if c.render_status == "ready"] or pool
    return min(pool, key=lambda c: (-need[c.id], scoring.tie_break(user.id, c.task_key), c.id)).id


def test_next_task_walk_agrees_with_rules_over_every_row(session_factory, settings, rng):
    import hashlib

    from app.clips.models import Clip

    policy = tasks.TaskPolicy(max_own_per_clip=2, recent_s=600)
    users = [make_user(session_factory, "annotator")[0] for _ in range(4)]
    now = utcnow()
    with session_factory() as session:
        for i in range(90):  # few durations (<= 1 s all count as 1 s): many equal needs
            duration = float(rng.choice([0.5, 1.0, 2.0, 4.0]))
            digest = hashlib.sha256(f"walk-{i}".encode()).hexdigest()
            session.add(
                Clip(
                    name=f"c{i}",
                    sha256=digest,
                    rig="other",
                    n_joints=1,
                    fps=10.0,
                    n_frames=int(duration * 10),
                    duration_s=duration,
                    bvh_path=f"{digest}.bvh",
                    render_status=str(rng.choice(["ready"] * 6 + ["pending", "failed"])),
                    task_key=int(rng.integers(0, 40)),  # small range: equal keys happen too
                )  # fmt: skip
            )
        session.commit()
        clip_ids = list(session.scalars(select(Clip.id)))
    for round_ in range(5):
        with session_factory() as session:
            for _ in range(60):
                who = users[int(rng.integers(len(users)))]
                session.add(
                    Annotation(
                        clip_id=int(rng.choice(clip_ids)),
                        annotator_id=who.id,
                        time_s=0.1,
                        subject="he",
                        sentence="he walks",
                        status=str(rng.choice(["pending", "approved", "rejected"])),
                        created_at=now - timedelta(seconds=float(rng.choice([30, 7200]))),
                    )  # fmt: skip
                )
            for _ in range(8):
                who = users[int(rng.integers(len(users)))]
                session.add(
                    TaskSkip(
                        annotator_id=who.id,
                        clip_id=int(rng.choice(clip_ids)),
                        time_s=0.0,
                        created_at=now - timedelta(seconds=float(rng.integers(1, 10_000))),
                    )  # fmt: skip
                )
            session.commit()
            for user in users:
                expected = reference_choice(session, user, policy, now)
                chosen = tasks.choose_task(
                    session=session, user=user, subject_words=SUBJECTS, policy=policy, now=now,
                )  # fmt: skip
                assert chosen.clip_id == expected, (round_, user.id, chosen.reason)
                if rng.random() < 0.5:  # pass on it, as an annotator would
                    session.add(
                        TaskSkip(annotator_id=user.id, clip_id=expected, time_s=0.0, created_at=now)
                    )
            session.commit()


# --- strategies -------------------------------------------------------------------------------
def set_uncertainty(session_factory, clip_id, value, symbol=None, model_version=1):
    """As the worker's job writes it: scored now, with the clip's sentences of now."""
    from app.clips.models import Clip

    with session_factory() as session:
        clip = session.get(Clip, clip_id)
        clip.uncertainty, clip.uncertainty_model = value, model_version
        clip.uncertainty_symbol, clip.uncertainty_n = symbol, clip.n_usable_annotations
        session.commit()


def test_uncertain_strategy_covers_every_clip_first_then_asks_where_the_model_is_unsure(
    session_factory, settings, tiny_model
):
    clips = [add_clip(session_factory, settings, "walk", seed=s, duration_s=4.0) for s in range(3)]
    other, _ = make_user(session_factory, "annotator")
    me, _ = make_user(session_factory, "annotator")
    annotate(session_factory, clips[0].id, other.id, 2)
    annotate(session_factory, clips[1].id, other.id, 5)
    policy = tasks.TaskPolicy(strategy="uncertain", coverage_floor=2)
    # Clip 2 has no sentence yet: the coverage floor first, however sure the model is of it.
    task = choose(session_factory, settings, me, model=tiny_model, policy=policy)
    assert task.clip_id == clips[2].id, task.reason
    assert "every clip first gets 2 sentences (this one has 0)" in task.reason
    annotate(session_factory, clips[2].id, other.id, 2)
    for clip, value in zip(clips, (0.1, 0.8, 0.4), strict=True):
        set_uncertainty(session_factory, clip.id, value)
    # Every clip has 2: now the one the model is least sure of, though it has the most sentences.
    task = choose(session_factory, settings, me, model=tiny_model, policy=policy)
    assert task.clip_id == clips[1].id, task.reason
    assert "uncertainty 0.80" in task.reason and task.score == pytest.approx(0.8)
    # The fairness rules still hold: what I wrote recently waits.
    annotate(session_factory, clips[1].id, me.id, 1, ago_s=10)
    task = choose(session_factory, settings, me, model=tiny_model, policy=policy)
    assert task.clip_id == clips[2].id, task.reason  # 0.4, the next least sure
    # Sentences since the model scored a clip answer its doubt: 0.4 / (1 + 4) < 0.1.
    annotate(session_factory, clips[2].id, other.id, 4)
    task = choose(session_factory, settings, me, model=tiny_model, policy=policy)
    assert task.clip_id == clips[0].id, task.reason
    # Without a model (or before it scored any clip) the score of least-annotated decides.
    plain = choose(session_factory, settings, me, policy=policy)
    assert plain.reason.startswith("score "), plain.reason


def test_uncertain_strategy_spreads_an_annotator_over_motions(
    session_factory, settings, tiny_model
):
    done, same, other_motion = (
        add_clip(session_factory, settings, "walk", seed=s, duration_s=4.0) for s in (70, 71, 72)
    )
    crowd, _ = make_user(session_factory, "annotator")
    me, _ = make_user(session_factory, "annotator")
    for clip in (done, same, other_motion):
        annotate(session_factory, clip.id, crowd.id, 2)
    annotate(session_factory, done.id, me.id, 1)  # an hour ago: it no longer waits
    set_uncertainty(session_factory, done.id, 0.1, symbol=7)
    set_uncertainty(session_factory, same.id, 0.6, symbol=7)
    set_uncertainty(session_factory, other_motion.id, 0.5, symbol=8)
    policy = tasks.TaskPolicy(strategy="uncertain", coverage_floor=2)
    task = choose(session_factory, settings, me, model=tiny_model, policy=policy)
    # My last clip was motion 7: the slightly surer clip of another motion comes first.
    assert task.clip_id == other_motion.id, task.reason
    fresh, _ = make_user(session_factory, "annotator")
    task = choose(session_factory, settings, fresh, model=tiny_model, policy=policy)
    assert task.clip_id == same.id, task.reason  # no recent motion to avoid


def test_random_strategy_spreads_over_the_clips(session_factory, settings):
    clips = [add_clip(session_factory, settings, "walk", seed=s, duration_s=4.0) for s in range(4)]
    other, _ = make_user(session_factory, "annotator")
    me, _ = make_user(session_factory, "annotator")
    for i, clip in enumerate(clips):
        annotate(session_factory, clip.id, other.id, i)
    least = {choose(session_factory, settings, me).clip_id for _ in range(10)}
    assert least == {clips[0].id}  # least-annotated: always the same neediest clip
    policy = tasks.TaskPolicy(strategy="random")
    picked = [choose(session_factory, settings, me, policy=policy) for _ in range(40)]
    assert {t.clip_id for t in picked} == {c.id for c in clips}  # 40 draws: each of 4 is seen
    assert all(t.reason.startswith("strategy random") for t in picked)


def test_task_policy_rejects_an_unknown_strategy():
    with pytest.raises(ValueError, match="least-annotated, random, uncertain"):
        tasks.TaskPolicy(strategy="hardest")


def test_the_task_route_follows_the_strategy_setting(client, session_factory, settings):
    clips = [add_clip(session_factory, settings, "walk", seed=s, duration_s=4.0) for s in range(3)]
    other, _ = make_user(session_factory, "annotator")
    _, headers = make_user(session_factory, "annotator")
    for i, clip in enumerate(clips):
        annotate(session_factory, clip.id, other.id, i)
    settings.task_strategy = "random"
    seen = {client.get("/api/v1/tasks/next", headers=headers).json()["clip_id"] for _ in range(30)}
    assert seen == {c.id for c in clips}
    settings.task_strategy = "least-annotated"
    assert client.get("/api/v1/tasks/next", headers=headers).json()["clip_id"] == clips[0].id


def test_task_strategy_endpoint_is_for_admins_and_checks_its_input(client, session_factory):
    _, admin = make_user(session_factory, "admin")
    _, researcher = make_user(session_factory, "researcher")
    shown = client.get("/api/v1/task-strategy", headers=admin).json()
    assert shown["strategy"] == "least-annotated" and shown["is_default"] is True
    assert client.get("/api/v1/task-strategy", headers=researcher).status_code == 403
    body = {"strategy": "uncertain", "coverage_floor": 1}
    assert client.put("/api/v1/task-strategy", json=body, headers=researcher).status_code == 403
    bad = client.put("/api/v1/task-strategy", json={"strategy": "hardest"}, headers=admin)
    assert bad.status_code == 422
    floor = client.put(
        "/api/v1/task-strategy", json={"strategy": "uncertain", "coverage_floor": -1}, headers=admin
    )
    assert floor.status_code == 422
    assert client.get("/api/v1/task-strategy", headers=admin).json()["is_default"] is True
    mode = client.put(
        "/api/v1/task-strategy", json={**body, "draft_mode": "sometimes"}, headers=admin
    )
    assert mode.status_code == 422
    assert shown["draft_mode"] == "off"  # the server's setting (MOTIONSCRIBE_DRAFT_MODE)
    saved = client.put("/api/v1/task-strategy", json=body, headers=admin).json()
    assert saved["strategy"] == "uncertain" and saved["coverage_floor"] == 1
    assert saved["is_default"] is False and saved["updated_by"]
    assert saved["draft_mode"] == "off"
    saved = client.put(
        "/api/v1/task-strategy", json={**body, "draft_mode": "always"}, headers=admin
    ).json()
    assert saved["draft_mode"] == "always"
    # Left out, the draft mode stays as it was.
    saved = client.put("/api/v1/task-strategy", json=body, headers=admin).json()
    assert saved["draft_mode"] == "always"
