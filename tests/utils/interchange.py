"""Posting files to the import route, as the Clips page and API clients do."""

from __future__ import annotations

IMPORT_URL = "/api/v1/import"


def post_import(client, headers, data: bytes, filename: str, **fields):
    """POST ``data`` as the multipart ``file`` with the form ``fields`` (booleans as true/false)."""
    return client.post(
        IMPORT_URL,
        headers=headers,
        files={"file": (filename, data, "application/octet-stream")},
        data={k: str(v).lower() if isinstance(v, bool) else str(v) for k, v in fields.items()},
    )
