"""Describe an uploaded BVH clip in sentences with the active model (stores nothing)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Request
from starlette.datastructures import UploadFile
from starlette.types import Message, Receive

from app.api.deps import CurrentUser, SessionDep
from app.errors import AppError, InvalidInput
from app.training import runs as run_service
from app.training.schemas import DescribedSentence, DescribedSymbol, DescriptionPublic

router = APIRouter()

# Room for the multipart framing and the small fields on top of the file itself.
MULTIPART_OVERHEAD_BYTES = 64 * 1024
READ_CHUNK_BYTES = 1024 * 1024
_DESCRIBE_BODY = {
    "required": True,
    "content": {
        "multipart/form-data": {
            "schema": {
                "type": "object",
                "required": ["file"],
                "properties": {
                    "file": {"type": "string", "format": "binary", "description": "a BVH clip"},
                    "start_s": {"type": "number", "minimum": 0, "description": "segment start"},
                    "end_s": {"type": "number", "description": "segment end, after start_s"},
                    "k": {
                        "type": "integer",
                        "minimum": 1,
                        "maximum": run_service.MAX_K,
                        "default": 5,
                        "description": "how many sentences",
                    },
                },
            }
        }
    },
}


class UploadTooLarge(AppError):
    status_code = 413


@dataclass(frozen=True)
class DescribeRequest:
    filename: str
    data: bytes
    start_s: float | None
    end_s: float | None
    k: int


def _too_large(max_bytes: int) -> UploadTooLarge:
    return UploadTooLarge(f"the upload is larger than the limit of {max_bytes} bytes")


def _limited_receive(receive: Receive, max_body: int, max_bytes: int) -> Receive:
    """``receive`` that stops the request once its body passes ``max_body`` bytes."""
    seen = 0

    async def limited() -> Message:
        nonlocal seen
        message = await receive()
        if message["type"] == "http.request":
            seen += len(message.get("body", b""))
            if seen > max_body:
                raise _too_large(max_bytes)
        return message

    return limited


def _number(value: Any, name: str) -> float | None:
    if value is None or (isinstance(value, str) and not value.strip()):
        return None
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise InvalidInput(f"{name} must be a number of seconds (got {value!r})") from None
    if not math.isfinite(number) or number < 0:
        raise InvalidInput(f"{name} must be a finite time >= 0 s (got {value!r})")
    return number


def _count(value: Any) -> int:
    if value is None or (isinstance(value, str) and not value.strip()):
        return 5
    try:
        return int(value)
    except (TypeError, ValueError):
        raise InvalidInput(f"k must be a whole number (got {value!r})") from None


async def read_describe_request(request: Request, _user: CurrentUser) -> DescribeRequest:
    """The multipart ``file`` and fields, the file held to the upload limit as it arrives."""
    max_bytes = request.app.state.settings.upload_max_bytes
    max_body = max_bytes + MULTIPART_OVERHEAD_BYTES
    content_type = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if content_type != "multipart/form-data":
        raise InvalidInput("send the BVH file as the multipart/form-data field 'file'")
    declared = request.headers.get("content-length", "")
    if declared.isdigit() and int(declared) > max_body:
        raise _too_large(max_bytes)
    limited = Request(request.scope, _limited_receive(request.receive, max_body, max_bytes))
    async with limited.form(max_files=1, max_fields=8, max_part_size=64 * 1024) as form:
        upload = form.get("file")
        if not isinstance(upload, UploadFile):
            raise InvalidInput("send the BVH file as the multipart/form-data field 'file'")
        data = bytearray()
        while chunk := await upload.read(READ_CHUNK_BYTES):
            data += chunk
            if len(data) > max_bytes:
                raise _too_large(max_bytes)
        return DescribeRequest(
            filename=upload.filename or "upload.bvh",
            data=bytes(data),
            start_s=_number(form.get("start_s"), "start_s"),
            end_s=_number(form.get("end_s"), "end_s"),
            k=_count(form.get("k")),
        )


@router.post("/describe", openapi_extra={"requestBody": _DESCRIBE_BODY})
def describe(
    body: Annotated[DescribeRequest, Depends(read_describe_request)],
    request: Request,
    session: SessionDep,
) -> DescriptionPublic:
    """Top-k sentences and the recognised motion symbols of a clip, or of [start_s, end_s]."""
    result = run_service.describe_upload(
        session=session,
        models_dir=request.app.state.settings.models_dir,
        filename=body.filename,
        data=body.data,
        start_s=body.start_s,
        end_s=body.end_s,
        k=body.k,
    )
    return DescriptionPublic(
        model_version=result.model_version,
        sentences=[DescribedSentence(text=t, score=s) for t, s in result.sentences],
        symbols=[DescribedSymbol.model_validate(s) for s in result.symbols],
    )
