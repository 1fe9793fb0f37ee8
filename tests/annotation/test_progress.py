from datetime import UTC, datetime, timedelta

import pytest

from app.annotation import progress as progress_service
from app.annotation.models import Annotation
from app.clips import service as clip_service
from app.demo.synthetic import make_clip
from app.users.models import User
from tests.utils import make_user


def _clip_id(session_factory, settings, rng) -> int:
    with session_factory() as session:
        clip, _ = clip_service.create_from_upload(
            session=session,
            media_dir=settings.media_dir,
            filename="walk.bvh",
            data=make_clip("walk", rng=rng, duration_s=2.0).encode(),
            uploaded_by=None,
        )
        return clip.id


def _write(session_factory, clip_id: int, user: User, created_at: datetime, n: int = 1) -> None:
    with session_factory() as session:
        for i in range(n):
            session.add(
                Annotation(
                    clip_id=clip_id,
                    annotator_id=user.id,
                    time_s=0.5,
                    subject="a person",
                    sentence=f"a person walks forward number {i}",
                    created_at=created_at,
                    updated_at=created_at,
                )
            )
        session.commit()


@pytest.mark.parametrize(
    ("total", "expected"),
    [
        (0, (0, 0, 10)),
        (9, (0, 0, 10)),
        (10, (1, 10, 25)),
        (24, (1, 10, 25)),
        (25, (2, 25, 50)),
        (99, (3, 50, 100)),
        (100, (4, 100, 250)),
        (1000, (7, 1000, 2500)),
        (12345, (10, 10000, 25000)),
    ],
)
def test_level_for_counts_thresholds(total, expected):
    assert progress_service.level_for(total) == expected


def test_level_for_rejects_negative_count():
    with pytest.raises(ValueError, match=r"got -1"):
        progress_service.level_for(-1)


def test_thanks_message_only_at_milestones():
    assert progress_service.thanks_message(9) is None
    assert progress_service.thanks_message(11) is None
    message = progress_service.thanks_message(25)
    assert message is not None and "25 sentences" in message and "level 2" in message


@pytest.mark.parametrize(
    ("offset_min", "expected"),
    [
        (0, datetime(2026, 1, 11, 0, 0, tzinfo=UTC)),
        (60, datetime(2026, 1, 10, 23, 0, tzinfo=UTC)),
        (-120, datetime(2026, 1, 10, 2, 0, tzinfo=UTC)),
    ],
)
def test_day_start_utc_follows_offset(offset_min, expected):
    now = datetime(2026, 1, 11, 0, 30, tzinfo=UTC)
    assert progress_service.day_start_utc(now, offset_min) == expected


def test_get_progress_counts_today_in_annotators_time_zone(session_factory, settings, rng):
    user, _ = make_user(session_factory, "annotator")
    clip_id = _clip_id(session_factory, settings, rng)
    now = datetime(2026, 1, 11, 0, 30, tzinfo=UTC)
    _write(session_factory, clip_id, user, datetime(2026, 1, 10, 23, 30, tzinfo=UTC))
    _write(session_factory, clip_id, user, datetime(2026, 1, 9, 12, 0, tzinfo=UTC))
    with session_factory() as session:
        utc = progress_service.get_progress(session=session, user=user, now=now)
        east = progress_service.get_progress(session=session, user=user, now=now, utc_offset_min=60)
        west = progress_service.get_progress(
            session=session, user=user, now=now, utc_offset_min=-120
        )
    assert (utc.today, utc.total) == (0, 2)
    assert (east.today, east.total) == (1, 2)
    assert (west.today, west.total) == (1, 2)


def test_read_progress_reports_counts_level_and_weekly_leaderboard(
    client, session_factory, settings, rng
):
    anna, anna_headers = make_user(session_factory, "annotator", name="anna")
    bert, _ = make_user(session_factory, "annotator", name="bert")
    cleo, _ = make_user(session_factory, "annotator", name="cleo")
    gone, _ = make_user(session_factory, "annotator", name="gone")
    rita, rita_headers = make_user(session_factory, "researcher", name="rita")
    clip_id = _clip_id(session_factory, settings, rng)
    now = datetime.now(UTC)
    _write(session_factory, clip_id, anna, now - timedelta(minutes=1), n=9)
    _write(session_factory, clip_id, anna, now - timedelta(days=30), n=16)  # not this week
    _write(session_factory, clip_id, bert, now - timedelta(days=2), n=12)
    _write(session_factory, clip_id, cleo, now - timedelta(days=3), n=9)
    _write(session_factory, clip_id, gone, now - timedelta(hours=1), n=50)
    with session_factory() as session:
        session.get(User, gone.id).is_active = False
        session.commit()

    response = client.get("/api/v1/progress", headers=anna_headers)
    assert response.status_code == 200, response.text
    body = response.json()
    # 9 today and this week, 25 in all: level 2 reached exactly now, so a thank-you.
    assert (body["today"], body["week"], body["total"]) == (9, 9, 25)
    assert (body["level"], body["level_at"], body["next_level_at"]) == (2, 25, 50)
    assert body["thanks"] and "25 sentences" in body["thanks"]
    # Inactive users are left off; equal counts share a rank; names and counts only.
    assert body["leaderboard"] == [
        {"name": "bert", "count": 12, "rank": 1, "is_you": False},
        {"name": "anna", "count": 9, "rank": 2, "is_you": True},
        {"name": "cleo", "count": 9, "rank": 2, "is_you": False},
    ]
    assert (body["rank"], body["n_ranked"]) == (2, 3)

    researcher = client.get("/api/v1/progress", headers=rita_headers).json()
    assert (researcher["total"], researcher["rank"], researcher["thanks"]) == (0, None, None)
    assert researcher["level"] == 0 and researcher["next_level_at"] == 10


def test_read_progress_leaderboard_keeps_top_five(client, session_factory, settings, rng):
    users = [make_user(session_factory, "annotator", name=f"u{i}")[0] for i in range(7)]
    clip_id = _clip_id(session_factory, settings, rng)
    now = datetime.now(UTC)
    for i, user in enumerate(users):
        _write(session_factory, clip_id, user, now - timedelta(hours=1), n=i + 1)
    _, headers = make_user(session_factory, "annotator", name="newcomer")
    body = client.get("/api/v1/progress", headers=headers).json()
    assert [e["name"] for e in body["leaderboard"]] == ["u6", "u5", "u4", "u3", "u2"]
    assert body["rank"] is None and body["n_ranked"] == 7


def test_read_progress_requires_sign_in(client):
    response = client.get("/api/v1/progress")
    assert response.status_code == 401
    assert "detail" in response.json()


def test_read_progress_rejects_impossible_utc_offset(client, session_factory):
    _, headers = make_user(session_factory, "annotator")
    response = client.get("/api/v1/progress?utc_offset_min=5000", headers=headers)
    assert response.status_code == 422
