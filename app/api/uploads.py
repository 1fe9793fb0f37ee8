"""Reading a multipart BVH upload under the size limit, shared by clip upload and describe.

The limit holds while the body arrives (whatever Content-Length said), so an oversized upload
is refused with 413 before it is read into memory, and nothing is stored.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from fastapi import Request
from starlette.datastructures import UploadFile
from starlette.types import Message, Receive

from app.errors import AppError, InvalidInput

# Room for the multipart framing and the small fields on top of the file itself.
MULTIPART_OVERHEAD_BYTES = 64 * 1024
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


async def read_file_upload(
    request: Request,
    *,
    max_bytes: int,
    default_name: str,
    fields: frozenset[str] = frozenset(),
) -> Upload:
    """The multipart field ``file`` (and the text ``fields`` beside it), held to ``max_bytes``;
    any other field is refused, as the documented form says."""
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
        unknown = sorted({k for k in form if k != "file"} - fields)
        if unknown:
            raise InvalidInput(f"unknown form field(s) {', '.join(map(repr, unknown))[:200]}")
        texts = {k: v for k, v in form.items() if k != "file" and isinstance(v, str)}
        return Upload(filename=upload.filename or default_name, data=bytes(data), fields=texts)
