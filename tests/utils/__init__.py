"""Plain builder functions for tests (no fixtures hidden inside).

Users, sentences stored as typed and free ports live here; the rest is split by subject:
``clips``, ``annotation``, ``training``, ``motion``, ``media``, ``browser`` and ``databases``.
Test modules import helpers only from this package, never from one another
(tests/test_layout.py checks it).
"""

from __future__ import annotations

import itertools
import socket
from pathlib import Path

from sqlalchemy.orm import Session, sessionmaker

from app.annotation.models import Annotation
from app.users import service as user_service
from app.users.models import User

REPO_ROOT = Path(__file__).resolve().parents[2]

_names = itertools.count(1)


def make_user(
    session_factory: sessionmaker[Session],
    role: str = "annotator",
    *,
    name: str | None = None,
    password: str | None = "correct horse battery",
) -> tuple[User, dict[str, str]]:
    """A user of ``role`` and the Authorization headers of a fresh token for it."""
    with session_factory() as session:
        user = user_service.create(
            session=session, name=name or f"{role}-{next(_names)}", role=role, password=password
        )
        token = user_service.issue_token(session=session, user=user)
    return user, {"Authorization": f"Bearer {token}"}


def add_annotation(
    session_factory: sessionmaker[Session],
    clip_id: int,
    annotator_id: int,
    sentence: str,
    time_s: float = 1.5,
) -> int:
    """An annotation stored as typed, past the quality checks (for markup and edge cases)."""
    with session_factory() as session:
        annotation = Annotation(
            clip_id=clip_id,
            annotator_id=annotator_id,
            time_s=time_s,
            subject="a person",
            sentence=sentence,
        )
        session.add(annotation)
        session.commit()
        return annotation.id


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def written_with_subject(text: str, subject: str) -> bool:
    """A described sentence carries the asked subject, not one of the task's default ones.

    A crowd sentence whose opening the model never learnt as a subject ("the man ...") is
    left as written, so it passes too as long as it does not start with a default subject.
    """
    defaults = ("a person ", "he ", "she ", "someone ")
    return text.startswith(f"{subject} ") or not text.startswith(defaults)
