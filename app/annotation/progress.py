"""An annotator's progress: sentences today and in total, a level, a weekly leaderboard, thanks.

The light gamification that kept the KIT Motion Annotation Tool's crowd going. Levels are reached
at 10, 25, 50, 100, 250, 500, 1000, ... sentences (1, 2.5 and 5 times a power of ten), so there is
always a next level and the steps grow with the effort already spent. "Today" is the annotator's
own calendar day when the page sends its UTC offset (``utc_offset_min``), else the UTC day. The
leaderboard counts the sentences written in the last ``LEADERBOARD_DAYS`` days by active users and
shows names and counts only; ties share a rank (1, 2, 2, 4).
"""

from __future__ import annotations

import logging
from datetime import UTC, datetime, timedelta, timezone

from pydantic import BaseModel, Field
from sqlalchemy import case, func, select
from sqlalchemy.orm import Session

from app.annotation.models import Annotation
from app.db import utcnow
from app.errors import InvalidInput
from app.users.models import User

log = logging.getLogger(__name__)

LEADERBOARD_DAYS = 7
LEADERBOARD_SIZE = 5
# Offsets of real time zones lie within UTC-12:00 .. UTC+14:00.
MIN_UTC_OFFSET_MIN = -12 * 60
MAX_UTC_OFFSET_MIN = 14 * 60
LEVEL_TITLES = (
    "Newcomer",
    "Observer",
    "Describer",
    "Storyteller",
    "Wordsmith",
    "Motion poet",
    "Chronicler",
    "Master annotator",
)
_MANTISSAS = (1, 2.5, 5)


class LeaderboardEntry(BaseModel):
    name: str
    count: int = Field(description="Sentences written in the last 7 days")
    rank: int = Field(description="1-based; equal counts share a rank")
    is_you: bool


class ProgressPublic(BaseModel):
    today: int = Field(description="Sentences written today (the annotator's day)")
    week: int = Field(description="Sentences written in the last 7 days")
    total: int
    level: int = Field(description="Levels reached: one at each of 10, 25, 50, 100, 250, ...")
    level_title: str
    level_at: int = Field(description="Sentences at which the current level was reached (0: none)")
    next_level_at: int = Field(description="Sentences needed for the next level")
    leaderboard: list[LeaderboardEntry] = Field(description="Top annotators of the last 7 days")
    rank: int | None = Field(description="Your rank this week; null before your first sentence")
    n_ranked: int = Field(description="Annotators with at least one sentence this week")
    thanks: str | None = Field(description="A thank-you message when `total` is a milestone")


def level_threshold(level: int) -> int:
    """Sentences needed to reach ``level`` (>= 1): 10, 25, 50, 100, 250, 500, 1000, ..."""
    if level < 1:
        raise ValueError(f"levels start at 1 (got {level})")
    decade, index = divmod(level - 1, len(_MANTISSAS))
    return int(_MANTISSAS[index] * 10 ** (decade + 1))


def level_for(total: int) -> tuple[int, int, int]:
    """(level, sentences at which it was reached, sentences for the next level) for ``total``."""
    if total < 0:
        raise ValueError(f"a sentence count cannot be negative (got {total})")
    level = 0
    while level_threshold(level + 1) <= total:
        level += 1
    reached_at = level_threshold(level) if level else 0
    return level, reached_at, level_threshold(level + 1)


def level_title(level: int) -> str:
    return LEVEL_TITLES[min(level, len(LEVEL_TITLES) - 1)]


def thanks_message(total: int) -> str | None:
    """The thank-you shown when ``total`` is exactly a level's threshold, else None."""
    level, reached_at, _next = level_for(total)
    if level == 0 or total != reached_at:
        return None
    return (
        f"Thank you! {total} sentences: you reached level {level}, {level_title(level)}. "
        "Every sentence teaches the model a little more about how people move."
    )


def day_start_utc(now: datetime, utc_offset_min: int) -> datetime:
    """The UTC instant at which the local day containing ``now`` began (offset east of UTC)."""
    if not MIN_UTC_OFFSET_MIN <= utc_offset_min <= MAX_UTC_OFFSET_MIN:
        raise InvalidInput(
            f"utc_offset_min must be between {MIN_UTC_OFFSET_MIN} and {MAX_UTC_OFFSET_MIN} "
            f"minutes (got {utc_offset_min})"
        )
    local_zone = timezone(timedelta(minutes=utc_offset_min))
    local = now.astimezone(local_zone)
    midnight = local.replace(hour=0, minute=0, second=0, microsecond=0)
    return midnight.astimezone(UTC)


def get_progress(
    *,
    session: Session,
    user: User,
    utc_offset_min: int = 0,
    now: datetime | None = None,
    leaderboard_size: int = LEADERBOARD_SIZE,
) -> ProgressPublic:
    """``user``'s counts, level, rank and the leaderboard of the last ``LEADERBOARD_DAYS`` days."""
    now = now or utcnow()
    today_start = day_start_utc(now, utc_offset_min)
    week_start = now - timedelta(days=LEADERBOARD_DAYS)
    total, today = session.execute(
        select(
            func.count(Annotation.id),
            func.coalesce(func.sum(case((Annotation.created_at >= today_start, 1), else_=0)), 0),
        ).where(Annotation.annotator_id == user.id)
    ).one()
    total, today = int(total), int(today)

    week_counts = session.execute(
        select(User.id, User.name, func.count(Annotation.id).label("n"))
        .join(User, User.id == Annotation.annotator_id)
        .where(Annotation.created_at >= week_start, User.is_active.is_(True))
        .group_by(User.id, User.name)
        .order_by(func.count(Annotation.id).desc(), User.name)
    ).all()
    board: list[LeaderboardEntry] = []
    rank = None
    week = 0
    previous_count, previous_rank = None, 0
    for position, (user_id, name, count) in enumerate(week_counts, start=1):
        entry_rank = previous_rank if count == previous_count else position
        previous_count, previous_rank = count, entry_rank
        if user_id == user.id:
            rank, week = entry_rank, int(count)
        if position <= leaderboard_size:
            board.append(
                LeaderboardEntry(
                    name=name, count=int(count), rank=entry_rank, is_you=user_id == user.id
                )
            )
    level, reached_at, next_at = level_for(total)
    return ProgressPublic(
        today=today,
        week=week,
        total=total,
        level=level,
        level_title=level_title(level),
        level_at=reached_at,
        next_level_at=next_at,
        leaderboard=board,
        rank=rank,
        n_ranked=len(week_counts),
        thanks=thanks_message(total),
    )
