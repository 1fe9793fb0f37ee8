"""Loaded by ``schemathesis run`` (SCHEMATHESIS_HOOKS): every request as the admin ``root``,
and the positive cases kept to the rules no JSON schema can state (below).

The fuzzer may revoke the admin's token, deactivate or demote the admin (once it has created a
second admin), or change its password; before each request this puts the admin back and hands
out a valid token, straight in the database (``MOTIONSCRIBE_FUZZ_DATABASE_URL``), so the run
keeps testing as an admin instead of collecting 401s.
"""

from __future__ import annotations

import io
import os
import zipfile
from typing import Any

import numpy as np
import schemathesis
from schemathesis.generation import GenerationMode
from schemathesis.transport.serialization import Binary
from sqlalchemy import create_engine, select, update
from sqlalchemy.orm import sessionmaker

import app.models  # noqa: F401  (every table)
from app.annotation.models import Annotation, Segment
from app.clips.models import Clip
from app.demo.synthetic import make_clip
from app.users import service as user_service
from app.users.models import User

_engine = create_engine(os.environ["MOTIONSCRIBE_FUZZ_DATABASE_URL"])
_sessions = sessionmaker(_engine, expire_on_commit=False)
_token: list[str] = []


def _admin_token() -> str:
    with _sessions() as session:
        session.execute(
            update(User).where(User.name == "root").values(role="admin", is_active=True)
        )
        session.commit()
        if _token and user_service.user_for_token(session=session, token=_token[0]) is not None:
            return _token[0]
        user = user_service.get_by_name(session=session, name="root")
        assert user is not None, "create the admin 'root' first"
        _token[:] = [user_service.issue_token(session=session, user=user, name="fuzz")]
        return _token[0]


@schemathesis.auth(refresh_interval=None)
class AdminToken:
    def get(self, case, ctx):
        return _admin_token()

    def set(self, case, data, ctx):
        case.headers = case.headers or {}
        case.headers["Authorization"] = f"Bearer {data}"


# --- rules no JSON schema can state -------------------------------------------------------------
#
# Run without schemathesis.toml's allowance, positive_data_acceptance expects every schema-valid
# request to be accepted. Where the API's rule depends on more than the request's own shape,
# these hooks make the positive cases keep it, so the check tests everything else as it is:
# an uploaded file is a real BVH; a segment's times lie inside its clip, end after start; the
# annotations a request names exist (for a segment: on its clip). Negative cases are left as
# generated, so the API is still shown refusing what breaks a stated rule.

_REAL_BVH = make_clip("walk", rng=np.random.default_rng(1), duration_s=3.0).encode()
_REAL_BVH_SECONDS = 3.0


def _zip(files: dict[str, str]) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for name, text in files.items():
            archive.writestr(name, text)
    return buffer.getvalue()


# A real file of each import format (its clip need not exist: such rows are refused, 200).
_IMPORT_FILES = {
    "pairs": b"clip,start_s,end_s,sentence\nwalk.bvh,,,a person walks forward\n",
    "kit": _zip({"00001_annotations.json": '["A person walks forward."]', "00001_meta.json": "{}"}),
    "elan": b'<?xml version="1.0" encoding="UTF-8"?><ANNOTATION_DOCUMENT AUTHOR="x" '
    b'DATE="2026-01-01T00:00:00" FORMAT="3.0" VERSION="3.0"><HEADER TIME_UNITS="milliseconds"/>'
    b'<TIME_ORDER/><TIER LINGUISTIC_TYPE_REF="default-lt" TIER_ID="t"/>'
    b'<LINGUISTIC_TYPE LINGUISTIC_TYPE_ID="default-lt" TIME_ALIGNABLE="true"/>'
    b"</ANNOTATION_DOCUMENT>",
    "label-studio": b'[{"id": 1, "data": {"video": "walk.mp4"}, "annotations": []}]',
    "humanml3d": _zip({"texts/000001.txt": "a person walks#a/DET person/NOUN walk/VERB#0.0#0.0\n"}),
}


def _positive(case: Any) -> bool:
    meta = case.meta
    return meta is None or meta.generation.mode == GenerationMode.POSITIVE


def _inside(body: dict[str, Any], duration_s: float, *, fps: float = 30.0) -> None:
    """``start_s`` and ``end_s`` (those present) moved inside [0, duration_s], end after start
    by a frame or more."""
    start = body.get("start_s")
    if isinstance(start, int | float) and not 0 <= start <= duration_s - 2 / fps:
        body["start_s"] = start = 0.0
    end = body.get("end_s")
    low = (start if isinstance(start, int | float) else 0.0) + 1.5 / fps
    if isinstance(end, int | float) and not low <= end <= duration_s:
        body["end_s"] = duration_s


def _existing(ids: Any, clip_id: int | None = None) -> Any:
    """``ids`` kept to annotations that exist (on ``clip_id``, when given); one that does if
    none of ``ids`` does, so a non-empty list stays non-empty; for a clip without any, none."""
    if not isinstance(ids, list) or not ids:
        return ids
    with _sessions() as session:
        query = select(Annotation.id)
        if clip_id is not None:
            query = query.where(Annotation.clip_id == clip_id)
        present = [int(i) for i in session.scalars(query)]
    kept = [i for i in ids if i in present]
    return kept or present[:1] or ([] if clip_id is not None else ids)


def _any_annotation() -> bool:
    with _sessions() as session:
        return session.scalar(select(Annotation.id).limit(1)) is not None


@schemathesis.hook
def map_body(ctx, body):
    """Multipart bodies at generation, before schemathesis records what it generated (it counts
    a binary body changed later as invalid): the file is a real BVH, the times inside it. Only
    values already of their schema's type change, so a negative case stays negative."""
    operation = ctx.operation
    if operation is None or operation.method.upper() != "POST" or not isinstance(body, dict):
        return body
    if operation.path == "/api/v1/import":
        body = dict(body)
        if isinstance(body.get("file"), bytes | Binary) and body.get("format") in _IMPORT_FILES:
            body["file"] = Binary(_IMPORT_FILES[body["format"]])
        return body
    if operation.path not in ("/api/v1/clips", "/api/v1/describe"):
        return body
    body = dict(body)
    if isinstance(body.get("file"), bytes | Binary):
        body["file"] = Binary(_REAL_BVH)
    times = [body.get(key) for key in ("start_s", "end_s") if key in body]
    if all(isinstance(t, int | float) and 0 <= t <= 1e7 for t in times):
        _inside(body, _REAL_BVH_SECONDS)
    return body


@schemathesis.hook
def filter_case(ctx, case):
    """The coverage phase builds its cases past map_body (with a sample PNG for a binary
    field): a positive upload that is not the real BVH is left out there."""
    if case.operation.path not in ("/api/v1/clips", "/api/v1/describe", "/api/v1/import"):
        return True
    file = case.body.get("file") if isinstance(case.body, dict) else None
    if isinstance(file, Binary):
        data = file.data
    elif isinstance(file, str):
        data = file.encode()
    else:
        data = file if isinstance(file, bytes) else b""
    if case.operation.path == "/api/v1/import":
        return not _positive(case) or file is None or data in _IMPORT_FILES.values()
    return not _positive(case) or file is None or data.startswith(b"HIERARCHY")


def _segment_clip(segment_id: int | None) -> Clip | None:
    with _sessions() as session:
        segment = session.get(Segment, segment_id) if segment_id is not None else None
        return session.get(Clip, segment.clip_id) if segment is not None else None


def _id(value: Any) -> int | None:
    if isinstance(value, int):
        return value
    return int(value) if isinstance(value, str) and value.isdigit() else None


@schemathesis.hook
def before_call(ctx, case, kwargs):
    """Just before the request: the stateful phase fills the ids from earlier responses only
    after a case is generated, so the rules are kept here, on the ids really sent."""
    if not _positive(case) or not isinstance(case.body, dict):
        return
    path, method = case.operation.path, case.method.upper()
    body = dict(case.body)
    params = case.path_parameters or {}
    if method == "POST" and path == "/api/v1/tasks/skip":
        with _sessions() as session:
            clip_id = _id(body.get("clip_id"))
            clip = session.get(Clip, clip_id) if clip_id is not None else None
        if clip is not None and isinstance(body.get("time_s"), int | float):
            if not 0 <= body["time_s"] <= clip.duration_s:
                body["time_s"] = 0.0
    elif method == "POST" and path == "/api/v1/clips/{clip_id}/annotations":
        with _sessions() as session:
            clip_id = _id(params.get("clip_id"))
            clip = session.get(Clip, clip_id) if clip_id is not None else None
        if clip is not None and isinstance(body.get("time_s"), int | float):
            if not 0 <= body["time_s"] <= clip.duration_s:
                body["time_s"] = 0.0
        # The quality rules (words, spelling, length) are the settings', not a schema's.
        body["sentence"] = "a person walks forward slowly"
    elif method == "POST" and path == "/api/v1/clips/{clip_id}/segments":
        with _sessions() as session:
            clip_id = _id(params.get("clip_id"))
            clip = session.get(Clip, clip_id) if clip_id is not None else None
        if clip is not None:
            _inside(body, clip.duration_s, fps=clip.fps)
            body["annotation_ids"] = _existing(body.get("annotation_ids"), clip.id)
    elif method == "PATCH" and path == "/api/v1/segments/{segment_id}":
        clip = _segment_clip(_id(params.get("segment_id")))
        if clip is not None:
            _inside(body, clip.duration_s, fps=clip.fps)
            for key in ("annotation_ids", "add_annotation_ids", "remove_annotation_ids"):
                body[key] = _existing(body.get(key), clip.id)
    elif method == "POST" and path == "/api/v1/annotations/bulk-review":
        ids = body.get("annotation_ids")
        if isinstance(ids, list) and ids:
            if _any_annotation():
                body["annotation_ids"] = _existing(ids)
            else:  # the run deleted them all: choose by a user instead
                body.pop("annotation_ids")
                body["annotator"] = "root"
    else:
        return
    case.body = body
