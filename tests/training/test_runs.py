"""Training runs: queueing, the train job end to end, failures, incremental refits."""

from __future__ import annotations

import numpy as np
import pytest
from sqlalchemy import func, select

from app.annotation.models import Annotation, Segment
from app.clips.models import Clip
from app.errors import Conflict, InvalidInput
from app.jobs.models import Job
from app.learning.hmm_bank import HMMBank
from app.training import progress as run_progress
from app.training import run_dataset, trained_model
from app.training import runs as run_service
from app.training import versions as version_service
from app.training.models import ModelVersion, TrainingRun
from tests.utils import make_user
from tests.utils.training import SMALL, add_paired_clip, build_dataset, small, train
from worker.jobs import run_place

BANK_ARRAYS = ("startprob", "transmat", "means", "covars", "n_states")


def model_files(settings):
    return sorted(p.name for p in settings.models_dir.iterdir() if p.is_file())


def test_create_training_run_without_pairs_is_409(client, session_factory):
    _, headers = make_user(session_factory, "researcher")
    response = client.post("/api/v1/training-runs", headers=headers)
    assert response.status_code == 409
    assert "no segment has linked sentences" in response.json()["detail"]


def test_create_training_run_queues_run_and_train_job(client, session_factory, settings, rng):
    build_dataset(session_factory, settings, rng, clips_per_action=1)
    _, headers = make_user(session_factory, "researcher")
    response = client.post("/api/v1/training-runs", headers=headers, json={"config": "paper"})
    assert response.status_code == 201, response.text
    body = response.json()
    assert body["status"] == "queued" and body["progress"] == 0.0
    assert body["config"] == "paper" and body["trigger"] == "manual" and body["n_pairs"] == 8
    for name in ("id", "stage", "timings", "metrics", "error", "created_at", "finished_at"):
        assert name in body
    with session_factory() as session:
        job = session.scalar(select(Job).where(Job.kind == "train"))
        assert job is not None and job.payload == {"run_id": body["id"]}
    listed = client.get("/api/v1/training-runs", headers=headers).json()
    assert [r["id"] for r in listed] == [body["id"]]


def test_an_identical_request_while_a_run_is_queued_gets_that_run(
    client, session_factory, settings, rng
):
    """Issue 19, bug 4: double-clicking "Start training" queued two identical runs."""
    build_dataset(session_factory, settings, rng, clips_per_action=1)
    _, headers = make_user(session_factory, "researcher")
    first = client.post("/api/v1/training-runs", headers=headers, json={})
    assert first.status_code == 201
    again = client.post("/api/v1/training-runs", headers=headers, json={"config": "default"})
    assert again.status_code == 200 and again.json()["id"] == first.json()["id"]
    other = client.post("/api/v1/training-runs", headers=headers, json={"config": "paper"})
    assert other.status_code == 201 and other.json()["id"] != first.json()["id"]
    with session_factory() as session:
        trains = select(func.count()).select_from(Job).where(Job.kind == "train")
        assert session.scalar(trains) == 2  # one job a run
        session.get(TrainingRun, first.json()["id"]).status = "running"
        session.commit()
    # Once the first has started, a new request is a new run (it may see newer pairs).
    later = client.post("/api/v1/training-runs", headers=headers, json={})
    assert later.status_code == 201 and later.json()["id"] not in {
        first.json()["id"],
        other.json()["id"],
    }


def test_create_training_run_rejects_unknown_config(client, session_factory, settings, rng):
    build_dataset(session_factory, settings, rng, clips_per_action=1)
    _, headers = make_user(session_factory, "researcher")
    response = client.post("/api/v1/training-runs", headers=headers, json={"config": "best"})
    assert response.status_code == 422
    assert "unknown config 'best'" in response.json()["detail"]


def test_training_routes_require_a_researcher(client, session_factory):
    _, annotator = make_user(session_factory, "annotator")
    assert client.get("/api/v1/training-runs").status_code == 401
    assert client.post("/api/v1/training-runs").status_code == 401
    assert client.get("/api/v1/training-runs", headers=annotator).status_code == 403
    assert client.post("/api/v1/training-runs", headers=annotator).status_code == 403


def test_read_training_run_not_found(client, session_factory):
    _, headers = make_user(session_factory, "researcher")
    response = client.get("/api/v1/training-runs/999", headers=headers)
    assert response.status_code == 404 and response.json() == {
        "detail": "training run 999 not found"
    }


def test_execute_run_trains_evaluates_and_activates_version(client, session_factory, settings, rng):
    actions_of = build_dataset(session_factory, settings, rng)
    run_id = train(session_factory, settings)
    _, headers = make_user(session_factory, "researcher")
    body = client.get(f"/api/v1/training-runs/{run_id}", headers=headers).json()
    assert body["status"] == "succeeded" and body["progress"] == 1.0 and body["error"] is None
    assert body["n_segments"] == 16 and body["n_pairs"] == 32
    assert set(run_progress.STAGE_SPANS) | {"total"} == set(body["timings"])
    metrics = body["metrics"]
    assert metrics["evaluation"] == "held-out clips" and metrics["n_test_segments"] >= 1
    assert len(metrics["accuracy_at_k"]) == 5
    assert metrics["accuracy_at_k"] == sorted(metrics["accuracy_at_k"])  # top-k only grows
    for name in ("bleu4", "rouge_l", "symbol_accuracy"):
        assert 0.0 <= metrics[name] <= 1.0
    # Clean synthetic actions: most held-out segments get a sentence of their own action.
    assert metrics["symbol_accuracy"] >= 0.5
    assert metrics["n_symbols_reused"] == 0 and metrics["reused_from_version"] is None
    with session_factory() as session:
        [version] = session.scalars(select(ModelVersion))
        assert version.is_active and version.run_id == run_id
        path = settings.models_dir / version.path
        assert model_files(settings) == [version.path]
        assert version_service.file_sha256(path) == version.sha256
        members = [i for ids in version.symbol_segments.values() for i in ids]
        assert sorted(members) == sorted(actions_of)
        model = trained_model.load_trained_model(path)
        assert model.describer.n_symbols == version.n_symbols == len(version.symbol_segments)
        assert model.meta["segment_ids"] == sorted(actions_of)


def test_execute_run_reports_progress_while_fitting(session_factory, settings, rng, monkeypatch):
    build_dataset(session_factory, settings, rng, clips_per_action=2)
    monkeypatch.setattr(run_progress, "PROGRESS_COMMIT_S", 0.0)  # commit every update
    seen = []
    with session_factory() as session:
        run_id = run_service.create_run(session=session, requested_by=None).id
    # A second connection reads what the job has committed, as GET /training-runs/{id} does.
    with session_factory() as worker, session_factory() as reader:
        real_commit = worker.commit

        def commit_and_look():
            real_commit()
            run = reader.get(TrainingRun, run_id)
            reader.refresh(run)
            seen.append((run.stage, run.progress))
            reader.rollback()

        monkeypatch.setattr(worker, "commit", commit_and_look)
        run_service.execute_run(session=worker, run_id=run_id, place=run_place(small(settings)))
    stages = [stage for stage, _ in seen]
    for stage in ("features", "evaluate", "fit HMMs", "language", "save", "done"):
        assert stage in stages
    progress = [p for _, p in seen]
    assert progress == sorted(progress) and progress[-1] == 1.0
    assert len({p for s, p in seen if s == "fit HMMs"}) > 2  # moves within the stage


def test_execute_run_failing_keeps_previous_model_and_leaves_no_file(
    session_factory, settings, rng
):
    build_dataset(session_factory, settings, rng, clips_per_action=2)
    first = train(session_factory, settings)
    kept = model_files(settings)
    with session_factory() as session:
        run_id = run_service.create_run(session=session, requested_by=None).id
        lost = session.scalars(select(Clip).order_by(Clip.id)).first()
        (settings.media_dir / lost.bvh_path).unlink()
        with pytest.raises(InvalidInput, match="clip not found"):
            run_service.execute_run(
                session=session, run_id=run_id, place=run_place(small(settings))
            )
    with session_factory() as session:
        run = session.get(TrainingRun, run_id)
        assert run.status == "failed" and "clip not found" in run.error
        assert run.finished_at is not None
        [active] = session.scalars(select(ModelVersion).where(ModelVersion.is_active))
        assert active.run_id == first
        assert session.scalar(select(func.count()).select_from(ModelVersion)) == 1
    assert model_files(settings) == kept


def test_execute_run_failing_to_save_keeps_previous_model(session_factory, settings, rng):
    build_dataset(session_factory, settings, rng, clips_per_action=2)
    first = train(session_factory, settings)
    with session_factory() as session:
        run_id = run_service.create_run(session=session, requested_by=None).id
    # The models folder replaced by a file: writing the model file fails at the "save" stage.
    aside = settings.models_dir.with_name("models-aside")
    settings.models_dir.rename(aside)
    settings.models_dir.write_text("not a folder")
    with session_factory() as session, pytest.raises(OSError):
        run_service.execute_run(session=session, run_id=run_id, place=run_place(small(settings)))
    settings.models_dir.unlink()
    aside.rename(settings.models_dir)
    with session_factory() as session:
        run = session.get(TrainingRun, run_id)
        assert run.status == "failed" and run.stage == "save" and run.error
        [active] = session.scalars(select(ModelVersion).where(ModelVersion.is_active))
        assert active.run_id == first
    assert len(model_files(settings)) == 1
    # The job is retried: the same run succeeds now. Too few held-out segments to judge it
    # against the active version, so that one keeps serving and the new one waits.
    with session_factory() as session:
        run_service.execute_run(session=session, run_id=run_id, place=run_place(small(settings)))
        run = session.get(TrainingRun, run_id)
        assert run.status == "succeeded" and run.error is None
        assert run.metrics["activated"] is False
        [active] = session.scalars(select(ModelVersion).where(ModelVersion.is_active))
        assert active.run_id == first
    assert len(model_files(settings)) == 2


def test_execute_run_again_after_success_does_nothing(session_factory, settings, rng):
    build_dataset(session_factory, settings, rng, clips_per_action=1)
    run_id = train(session_factory, settings)
    with session_factory() as session:
        run_service.execute_run(session=session, run_id=run_id, place=run_place(small(settings)))
        assert session.scalar(select(func.count()).select_from(ModelVersion)) == 1


def test_execute_run_with_few_segments_trains_on_all_without_metrics(
    session_factory, settings, rng
):
    build_dataset(session_factory, settings, rng, actions=("walk", "wave"), clips_per_action=1)
    run_id = train(session_factory, settings)
    with session_factory() as session:
        run = session.get(TrainingRun, run_id)
        assert run.status == "succeeded"
        assert (
            run.metrics["evaluation"] == "unavailable"
            and "trained on all" in (run.metrics["reason"])
        )
        assert "accuracy_at_k" not in run.metrics and run.metrics["n_segments"] == 2


def test_incremental_run_reuses_unchanged_symbols_equal_to_full_refit(
    session_factory, settings, rng
):
    build_dataset(session_factory, settings, rng, clips_per_action=2)
    train(session_factory, settings)
    # A new sentence for one existing segment: its symbol's sentences change, no frames do.
    annotator, _ = make_user(session_factory, "annotator")
    with session_factory() as session:
        segment = session.scalars(select(Segment).order_by(Segment.id)).first()
        extra = Annotation(
            clip_id=segment.clip_id,
            annotator_id=annotator.id,
            time_s=0.5,
            subject="he",
            sentence="he walks forward with long steps",
        )
        segment.annotations.append(extra)
        session.commit()
    second = train(session_factory, settings)
    with session_factory() as session:
        run = session.get(TrainingRun, second)
        version = session.scalar(select(ModelVersion).where(ModelVersion.run_id == second))
        data = run_dataset.gather_dataset(session=session, media_dir=settings.media_dir)
    assert 0 < run.metrics["n_symbols_reused"] <= version.n_symbols
    incremental = trained_model.load_trained_model(settings.models_dir / version.path)
    full = trained_model.train_model(
        data.segments,
        data.features,
        run_service.run_config("default", SMALL),
        trained_model.DEFAULT_FEATURES,
        random_state=run_service.SEED,
    )
    assert full.meta["n_symbols_reused"] == 0
    got, _ = incremental.describer.to_arrays()
    want, _ = full.describer.to_arrays()
    assert set(got) == set(want)
    for name in want:
        if name != "bank.fit_seconds":
            np.testing.assert_array_equal(got[name], want[name], err_msg=name)
    assert incremental.meta["symbol_fit_keys"] == full.meta["symbol_fit_keys"]


def test_a_rerun_on_unchanged_data_fits_no_hmm_at_all(session_factory, settings, rng):
    """The held-out evaluation's HMMs come from the fit cache too, not only the bank's; the
    cache keeps what the last run used and nothing else."""
    from app.training.fit_cache import FitCache

    build_dataset(session_factory, settings, rng, clips_per_action=2)
    first = train(session_factory, settings)
    cache = settings.models_dir / run_service.FIT_CACHE_DIR
    stray = cache / ("0" * 64 + ".npz")
    stray.write_bytes(b"not used by any run")
    second = train(session_factory, settings)
    with session_factory() as session:
        made = session.get(TrainingRun, first).metrics["hmm_fits_made"]
        metrics = session.get(TrainingRun, second).metrics
    assert made > 0
    assert metrics["hmm_fits_made"] == 0
    assert metrics["hmm_fits_reused"] >= made
    assert not stray.exists(), "prune left an entry no run used"
    assert len(FitCache(cache)) == made


def test_fit_cache_round_trips_and_survives_a_bad_entry_or_folder(tmp_path, rng):
    from app.training.fit_cache import FitCache

    params = {
        "startprob": np.array([1.0, 0.0]),
        "transmat": np.array([[0.5, 0.5], [0.0, 1.0]]),
        "means": rng.normal(size=(2, 3)),
        "covars": np.ones((2, 3)),
    }
    key, other = "a" * 64, "b" * 64
    cache = FitCache(tmp_path / "fits", fallback={other: params})
    assert key not in cache and other in cache and "../etc" not in cache
    cache[key] = params
    again = FitCache(tmp_path / "fits")
    assert key in again
    for name, value in params.items():
        np.testing.assert_array_equal(again[key][name], value)
    np.testing.assert_array_equal(cache[other]["means"], params["means"])  # from the fallback
    assert (tmp_path / "fits" / f"{other}.npz").is_file()  # ... and written through
    (tmp_path / "fits" / f"{key}.npz").write_bytes(b"truncated")
    with pytest.raises(KeyError):
        FitCache(tmp_path / "fits")[key]
    assert not (tmp_path / "fits" / f"{key}.npz").exists()  # a bad entry is dropped: refit
    (tmp_path / "blocked").write_text("a file where the folder should be")
    broken = FitCache(tmp_path / "blocked")
    broken[key] = params  # cannot write: only the reuse is lost
    assert broken.failed_writes == 1 and key not in broken


def test_incremental_run_refits_everything_when_a_segment_is_added(session_factory, settings, rng):
    build_dataset(session_factory, settings, rng, clips_per_action=2)
    train(session_factory, settings)
    researcher, _ = make_user(session_factory, "researcher")
    annotator, _ = make_user(session_factory, "annotator")
    with session_factory() as session:
        add_paired_clip(
            session, settings, "walk", rng, author_id=researcher.id, annotator_id=annotator.id
        )
    second = train(session_factory, settings)
    with session_factory() as session:
        metrics = session.get(TrainingRun, second).metrics
    # The normaliser is fitted on all segments, so every symbol's inputs changed: none is
    # reused, and each starts from the active model's symbol that held most of its segments.
    assert metrics["n_symbols_reused"] == 0
    assert 0 < metrics["n_symbols_warm_started"] <= metrics["n_symbols"]


def test_hmm_bank_fit_with_reuse_equals_refit(rng):
    lengths = rng.integers(20, 40, size=9)
    X = rng.normal(size=(int(lengths.sum()), 3)) + np.repeat(np.arange(9) % 3, lengths)[:, None]
    symbols = np.arange(9) % 3
    before = HMMBank(4, n_iter=5).fit(X, lengths, symbols)
    changed = X.copy()
    changed[: lengths[0]] += 0.5  # the first sequence belongs to symbol 0
    reuse = {key: before.symbol_parameters(k) for k, key in enumerate(before.fit_keys_)}
    calls = []
    incremental = HMMBank(4, n_iter=5).fit(
        changed, lengths, symbols, reuse=reuse, on_symbol=lambda done, n: calls.append(done)
    )
    full = HMMBank(4, n_iter=5).fit(changed, lengths, symbols)
    assert incremental.reused_.tolist() == [False, True, True]
    assert calls == [2, 3]
    assert (
        incremental.fit_keys_ == full.fit_keys_
        and incremental.fit_keys_[1:] == (before.fit_keys_[1:])
    )
    for name in BANK_ARRAYS:
        np.testing.assert_array_equal(
            incremental.to_arrays()[name], full.to_arrays()[name], err_msg=name
        )
    # Different hyperparameters never reuse.
    other = HMMBank(4, n_iter=6).fit(changed, lengths, symbols, reuse=reuse)
    assert not other.reused_.any()


def test_create_run_service_conflict_without_pairs(session_factory):
    with session_factory() as session, pytest.raises(Conflict):
        run_service.create_run(session=session, requested_by=None)


def test_gather_dataset_skips_segments_too_short_to_learn(session_factory, settings, rng):
    build_dataset(session_factory, settings, rng, actions=("walk",), clips_per_action=1)
    with session_factory() as session:
        segment = session.scalars(select(Segment)).one()
        short = Segment(clip_id=segment.clip_id, start_frame=0, end_frame=1)
        short.annotations = list(segment.annotations)
        session.add(short)
        session.commit()
        data = run_dataset.gather_dataset(session=session, media_dir=settings.media_dir)
        assert data.segment_ids == [segment.id] and data.skipped == [short.id]
        assert data.n_pairs == 4


def test_hmm_bank_fit_adds_what_it_fits_to_a_mutable_reuse_mapping(rng):
    lengths = rng.integers(20, 40, size=6)
    X = rng.normal(size=(int(lengths.sum()), 3)) + np.repeat(np.arange(6) % 3, lengths)[:, None]
    symbols = np.arange(6) % 3
    cache: dict = {}
    first = HMMBank(4, n_iter=5).fit(X, lengths, symbols, reuse=cache)
    assert sorted(cache) == sorted(first.fit_keys_)
    second = HMMBank(4, n_iter=5).fit(X, lengths, symbols, reuse=cache)
    assert second.reused_.all()
    for name in BANK_ARRAYS:
        np.testing.assert_array_equal(second.to_arrays()[name], first.to_arrays()[name])
    from types import MappingProxyType

    frozen = {**cache}
    HMMBank(4, n_iter=5).fit(X + 1.0, lengths, symbols, reuse=MappingProxyType(frozen))
    assert len(frozen) == 3, "a read-only mapping is only read"


def test_hmm_bank_warm_start_runs_warm_iter_from_the_start_and_never_beats_reuse(rng):
    lengths = rng.integers(20, 40, size=6)
    X = rng.normal(size=(int(lengths.sum()), 3)) + np.repeat(np.arange(6) % 3, lengths)[:, None]
    symbols = np.arange(6) % 3
    cold = HMMBank(4, n_iter=8, tol=0.0).fit(X, lengths, symbols)
    starts = [cold.symbol_parameters(k) for k in range(3)]
    starts[2] = {**starts[2], "means": starts[2]["means"][:2]}  # wrong shape: starts cold
    warm = HMMBank(4, n_iter=8, warm_iter=2, tol=0.0).fit(X, lengths, symbols, warm_start=starts)
    assert warm.warm_started_.tolist() == [True, True, False]
    assert warm.n_iter_.tolist() == [2, 2, 8]
    assert warm.fit_keys_[:2] != cold.fit_keys_[:2] and warm.fit_keys_[2] == cold.fit_keys_[2]
    # Started where the cold fit ended, two more iterations do not lower the likelihood.
    for k in range(2):
        assert warm.log_likelihoods_[k][0] >= cold.log_likelihoods_[k][-1] - 1e-6
    # A symbol whose cold key is cached is reused, not warm-started.
    cache = {key: cold.symbol_parameters(k) for k, key in enumerate(cold.fit_keys_)}
    again = HMMBank(4, n_iter=8, warm_iter=2, tol=0.0).fit(
        X, lengths, symbols, reuse=cache, warm_start=starts
    )
    assert again.reused_.all() and not again.warm_started_.any()
