"""Reading a multipart BVH upload under the size limit, shared by clip upload and describe.

The route (``@body_limit(UPLOAD)``, app/routing.py) holds the whole body to the upload limit
plus the multipart framing while it arrives, whatever Content-Length said; here the file's own
bytes are held to the limit exactly. An oversized upload is refused with 413 before it is read
whole, and nothing is stored.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from fastapi import Request
from starlette.datastructures import UploadFile

from app.errors import AppError, InvalidInput

READ_CHUNK_BYTES = 1024 * 1024


class UploadTooLarge(AppError):
    status_code = 413


@dataclass(frozen=True)
class Upload:
    filename: str
    data: bytes
    fields: dict[str, str] = field(default_factory=dict)  # the other (text) form fields


def _too_large(max_bytes: int) -> UploadTooLarge:
    return UploadTooLarge(f"the upload is larger than the limit of {max_bytes} bytes")


async def read_file_upload(
    request: Request,
    *,
    max_bytes: int,
    default_name: str,
    fields: frozenset[str] = frozenset(),
) -> Upload:
    """The multipart field ``file`` (and the text ``fields`` beside it), held to ``max_bytes``;
    any other field is refused, as the documented form says."""
    content_type = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if content_type != "multipart/form-data":
        raise InvalidInput("send the BVH file as the multipart/form-data field 'file'")
    async with request.form(max_files=1, max_fields=8, max_part_size=64 * 1024) as form:
        upload = form.get("file")
        if not isinstance(upload, UploadFile):
            raise InvalidInput("send the BVH file as the multipart/form-data field 'file'")
        data = bytearray()
        while chunk := await upload.read(READ_CHUNK_BYTES):
            data += chunk
            if len(data) > max_bytes:
                raise _too_large(max_bytes)
        unknown = sorted({k for k in form if k != "file"} - fields)
        if unknown:
            raise InvalidInput(f"unknown form field(s) {', '.join(map(repr, unknown))[:200]}")
        texts = {k: v for k, v in form.items() if k != "file" and isinstance(v, str)}
        return Upload(filename=upload.filename or default_name, data=bytes(data), fields=texts)


def multipart_body(
    file_description: str,
    fields: dict[str, dict[str, Any]] | None = None,
    *,
    required: tuple[str, ...] = ("file",),
) -> dict[str, Any]:
    """The OpenAPI request body of a multipart upload: the binary ``file`` and text ``fields``,
    nothing else (as ``read_file_upload`` refuses any other field)."""
    properties: dict[str, Any] = {
        "file": {"type": "string", "format": "binary", "description": file_description},
        **(fields or {}),
    }
    return {
        "required": True,
        "content": {
            "multipart/form-data": {
                "schema": {
                    "type": "object",
                    "required": list(required),
                    "properties": properties,
                    "additionalProperties": False,
                }
            }
        },
    }
