import math

import numpy as np
import pytest

from app.annotation.models import Annotation, Segment
from app.clips import service as clip_service
from app.demo.synthetic import make_clip
from app.stats import measures as stats
from app.stats import records
from app.stats.measures import Bin, SegmentRecord, SentenceRecord
from tests.utils import make_user

URL = "/api/v1/stats"
_ids = iter(range(1, 10_000))


def record(annotator, sentence, time_s=0.0, clip_id=1):
    return SentenceRecord(next(_ids), clip_id, annotator, sentence, time_s)


def segment(segment_id, records, start_s=0.0, end_s=4.0):
    return SegmentRecord(segment_id, records[0].clip_id, start_s, end_s, tuple(records))


# --- pure computation ---------------------------------------------------------------------


def test_histogram_bins_integers_and_caps_the_tail():
    assert stats.histogram([1, 2, 2, 5, 40], lo=1, cap=4) == [
        Bin(1, 1, 1),
        Bin(2, 2, 2),
        Bin(3, 3, 0),
        Bin(4, None, 2),
    ]
    assert stats.histogram([0, 0, 3], lo=0, cap=20) == [
        Bin(0, 0, 2),
        Bin(1, 1, 0),
        Bin(2, 2, 0),
        Bin(3, 3, 1),
    ]
    assert stats.histogram([], lo=1, cap=30) == [Bin(1, 1, 0)]
    with pytest.raises(ValueError, match="lo=3, cap=3"):
        stats.histogram([1], lo=3, cap=3)


def test_summarise_values_and_empty():
    s = stats.summarise([3, 1, 2, 10])
    assert (s.n, s.mean, s.median, s.min, s.max) == (4, 4.0, 2.5, 1.0, 10.0)
    assert stats.summarise([]).mean is None


def test_sentence_agreement_hand_worked():
    a = "a person walks forward".split()
    b = "a person runs forward".split()
    rouge, overlap, bleu = stats.sentence_agreement(a, b)
    # LCS "a person forward" = 3 of 4 both ways: R = P = F = 0.75.
    assert rouge == pytest.approx(0.75)
    assert overlap == pytest.approx(3 / 5)
    # Unigram precision 3/4, bigram 1/3, equal lengths: sqrt(3/4 * 1/3) = 0.5.
    assert bleu == pytest.approx(0.5)
    assert stats.sentence_agreement(a, a) == pytest.approx((1.0, 1.0, 1.0))
    assert stats.sentence_agreement(a, "she bows".split()) == (0.0, 0.0, 0.0)
    assert stats.sentence_agreement([], a) == (0.0, 0.0, 0.0)


def test_pair_agreements_compare_only_different_annotators():
    seg = segment(
        1,
        [
            record("ann", "a person walks", 0.5),
            record("ann", "a person walks again", 1.0),
            record("bob", "a person walks", 2.0),
            record("cy", "someone walks", 0.0),
        ],
    )
    pairs = stats.pair_agreements([seg])
    # ann-bob twice, ann-cy twice, bob-cy once; never ann-ann.
    assert len(pairs) == 5
    assert all(p.annotator_a != p.annotator_b for p in pairs)
    first = pairs[0]
    assert (first.annotator_a, first.annotator_b, first.rouge_l) == ("ann", "bob", 1.0)
    assert first.time_diff_s == pytest.approx(1.5)


def test_leave_one_out_z_hand_worked():
    z = stats.leave_one_out_z({"a": 0.8, "b": 0.6, "c": 0.1}, floor=0.05)
    # c against a, b: mean 0.7, std 0.1 -> (0.1 - 0.7) / 0.1 = -6.
    assert z["c"] == pytest.approx(-6.0)
    assert z["a"] == pytest.approx((0.8 - 0.35) / 0.25)
    # Identical others: the spread is floored instead of dividing by zero.
    assert stats.leave_one_out_z({"a": 0.9, "b": 0.9, "c": 0.8}, floor=0.05)["c"] == pytest.approx(
        -2.0
    )


def crowd(n_segments, rng, *, odd_sentence=None, odd_time=None, n_good=3):
    """Good annotators agree on a wording and a time; the odd one differs as asked."""
    wordings = ["a person walks forward", "someone walks forward slowly", "a man walks ahead"]
    segments, sentences = [], []
    for i in range(n_segments):
        base = wordings[i % len(wordings)]
        records = [
            record(f"good-{k}", base if k else base + " now", 1.0 + 0.1 * rng.random(), clip_id=i)
            for k in range(n_good)
        ]
        records.append(
            record(
                "odd",
                odd_sentence or base,
                odd_time if odd_time is not None else 1.0 + 0.1 * rng.random(),
                clip_id=i,
            )
        )
        segments.append(segment(i + 1, records))
        sentences += records
    return sentences, segments


def test_annotator_stats_flag_low_agreement(rng):
    sentences, segments = crowd(6, rng, odd_sentence="the sky is blue today")
    result = {
        a.annotator: a
        for a in stats.annotator_stats(sentences, sentences, stats.pair_agreements(segments))
    }
    assert result["odd"].flags == ["low agreement"]
    assert result["odd"].agreement_z < -2
    assert result["odd"].mean_rouge_l == 0.0
    for name in ("good-0", "good-1", "good-2"):
        assert result[name].flags == []
        assert result[name].n_sentences == 6 and result[name].n_pairs == 18


def test_annotator_stats_flag_far_timestamps(rng):
    sentences, segments = crowd(6, rng, odd_time=3.9)
    result = {
        a.annotator: a
        for a in stats.annotator_stats(sentences, sentences, stats.pair_agreements(segments))
    }
    assert result["odd"].flags == ["far timestamps"]
    assert result["odd"].mean_time_diff_s == pytest.approx(2.85, abs=0.1)
    assert all(not result[f"good-{k}"].flags for k in range(3))


def test_annotator_stats_need_three_annotators_to_flag(rng):
    sentences, segments = crowd(4, rng, odd_sentence="the sky is blue today", n_good=1)
    result = stats.annotator_stats(sentences, sentences, stats.pair_agreements(segments))
    assert len(result) == 2
    assert all(a.flags == [] and a.agreement_z is None for a in result)
    assert all(a.mean_rouge_l is not None for a in result)


def test_length_outliers_outside_tukey_fences():
    texts = ["a person walks forward"] * 3 + ["someone is walking slowly now"] * 3
    texts += ["walks", " ".join(["very"] * 30) + " long"]
    sentences = [record("x", t) for t in texts]
    n_words = [len(t.split()) for t in texts]
    fences, outliers = stats.length_outliers(sentences, n_words)
    # Q1 = 4, Q3 = 5, IQR 1: fences 2.5 and 6.5.
    assert fences == pytest.approx((2.5, 6.5))
    assert [(o.kind, o.n_words) for o in outliers] == [("long", 31), ("short", 1)]
    assert stats.length_outliers(sentences[:3], n_words[:3]) == (None, [])


def test_compute_stats_counts_vocabulary_and_histograms(rng):
    sentences, segments = crowd(3, rng, odd_sentence="the sky is blue today")
    unlinked = record("late", "a person bows deeply", clip_id=0)
    result = stats.compute_stats(
        clip_ids=[0, 1, 2, 3],
        n_segments=5,
        sentences=[*sentences, unlinked],
        segments=segments,
    )
    c = result.counts
    assert (c.clips, c.annotated_clips, c.segments, c.segments_with_sentences) == (4, 3, 5, 3)
    assert (c.annotations, c.annotators, c.pairs) == (13, 5, 12)
    words = {w for s in [*sentences, unlinked] for w in s.sentence.split()}
    assert result.vocabulary_size == len(words)
    assert result.top_words[0].word in {"a", "walks", "forward"}
    # Clip 0 has 4 + 1 sentences, clips 1-2 have 4, clip 3 none.
    assert [(b.lo, b.count) for b in result.sentences_per_clip_histogram if b.count] == [
        (0, 1),
        (4, 2),
        (5, 1),
    ]
    assert sum(b.count for b in result.words_per_sentence_histogram) == 13
    assert result.agreement.n_pairs == 3 * 6 and result.agreement.n_segments_compared == 3
    assert result.agreement.time_inside_segment == 1.0
    assert result.flagged_annotators == ["odd"]


def test_compute_stats_on_nothing():
    result = stats.compute_stats(clip_ids=[], n_segments=0, sentences=[], segments=[])
    assert result.counts.annotations == 0 and result.vocabulary_size == 0
    assert result.words_per_sentence.mean is None and result.agreement.rouge_l.n == 0
    assert result.annotators == [] and result.length_fences is None


# --- the endpoint, on both databases ------------------------------------------------------


def test_read_stats_requires_admin(client, session_factory):
    _, annotator = make_user(session_factory, "annotator")
    _, researcher = make_user(session_factory, "researcher")
    assert client.get(URL).status_code == 401
    assert client.get(URL, headers=annotator).status_code == 403
    assert client.get(URL, headers=researcher).status_code == 403


def test_read_stats_empty_database(client, session_factory):
    _, admin = make_user(session_factory, "admin")
    response = client.get(URL, headers=admin)
    assert response.status_code == 200
    body = response.json()
    assert body["counts"] == {
        "clips": 0,
        "annotated_clips": 0,
        "segments": 0,
        "segments_with_sentences": 0,
        "annotations": 0,
        "annotators": 0,
        "pairs": 0,
    }
    assert body["words_per_sentence"]["mean"] is None and body["annotators"] == []


def add_agreement_data(session_factory, settings):
    """Four clips: three with the same sentence by three annotators and an odd one by a fourth,
    one with an empty segment."""
    rng = np.random.default_rng(3)
    good = [make_user(session_factory, "annotator", name=f"good-{k}")[0] for k in range(3)]
    odd, _ = make_user(session_factory, "annotator", name="odd")
    clip_ids = []
    with session_factory() as session:
        for action in ("walk", "wave", "bow", "run"):
            clip, _ = clip_service.create_from_upload(
                session=session,
                media_dir=settings.media_dir,
                filename=f"{action}.bvh",
                data=make_clip(action, rng=rng).encode(),
                uploaded_by=None,
            )
            clip_ids.append((clip.id, clip.n_frames, clip.duration_s))
        for clip_id, n_frames, duration in clip_ids[:3]:
            annotations = [
                Annotation(
                    clip_id=clip_id,
                    annotator_id=u.id,
                    time_s=duration / 2,
                    subject="a person",
                    sentence="a person moves both arms",
                )
                for u in good
            ]
            annotations.append(
                Annotation(
                    clip_id=clip_id,
                    annotator_id=odd.id,
                    time_s=0.0,
                    subject="a person",
                    sentence="purple elephants dance tonight",
                )
            )
            session.add(
                Segment(clip_id=clip_id, start_frame=0, end_frame=n_frames, annotations=annotations)
            )
        session.add(Segment(clip_id=clip_ids[3][0], start_frame=0, end_frame=10))
        session.commit()


def test_read_stats_from_the_database(client, session_factory, settings):
    _, admin = make_user(session_factory, "admin")
    add_agreement_data(session_factory, settings)
    response = client.get(URL, headers=admin)
    assert response.status_code == 200
    body = response.json()
    assert body["counts"] == {
        "clips": 4,
        "annotated_clips": 3,
        "segments": 4,
        "segments_with_sentences": 3,
        "annotations": 12,
        "annotators": 4,
        "pairs": 12,
    }
    assert body["vocabulary_size"] == 9
    assert body["words_per_sentence"]["median"] == 5.0
    assert body["flagged_annotators"] == ["odd"]
    by_name = {a["annotator"]: a for a in body["annotators"]}
    assert by_name["odd"]["flags"] == ["low agreement", "far timestamps"]
    assert by_name["good-0"]["mean_rouge_l"] == pytest.approx(2 / 3)  # 1, 1 and 0
    assert math.isfinite(by_name["odd"]["agreement_z"])
    assert body["agreement"]["n_pairs"] == 3 * 6
    assert [b["count"] for b in body["sentences_per_clip_histogram"]] == [1, 0, 0, 0, 3]


def test_read_stats_of_a_large_dataset_from_the_worker_snapshot(
    client, session_factory, settings, monkeypatch
):
    from app.jobs.models import Job
    from worker import jobs
    from worker.main import Worker

    _, admin = make_user(session_factory, "admin")
    add_agreement_data(session_factory, settings)
    live = client.get(URL, headers=admin).json()
    assert live["as_of"] is None and live["refreshing"] is False
    monkeypatch.setattr(records, "LIVE_LIMIT", 5)  # 12 sentences count as a large dataset

    first = client.get(URL, headers=admin).json()
    assert first["counts"] == live["counts"]  # by index, the same numbers
    assert first["refreshing"] is True and first["as_of"] is None
    assert first["vocabulary_size"] == 0  # nothing computed yet
    client.get(URL, headers=admin)
    with session_factory() as session:
        # Reading the statistics writes nothing: the idle worker queues the snapshot.
        assert session.query(Job).filter_by(kind="stats").count() == 0
    worker = Worker(
        session_factory=session_factory, settings=settings, functions={"stats": jobs.stats}
    )
    worker.when_idle()
    worker.when_idle()  # checked again at once: not due, and one is pending anyway
    with session_factory() as session:
        queued = session.query(Job).filter_by(kind="stats").all()
        assert [j.status for j in queued] == ["queued"]
    assert worker.run_once() and not worker.run_once()
    review = client.get("/api/v1/review/summary", headers=admin).json()
    assert [f["annotator"] for f in review["flagged"]] == ["odd"]

    snap = client.get(URL, headers=admin).json()
    assert snap["refreshing"] is False and snap["as_of"] is not None
    assert {k: v for k, v in snap.items() if k not in ("as_of", "refreshing")} == {
        k: v for k, v in live.items() if k not in ("as_of", "refreshing")
    }
