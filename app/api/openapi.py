"""The OpenAPI document as the API really behaves, and an ``Allow`` header that lists every method.

FastAPI's generated document describes 422 bodies as arrays of validation errors and knows
nothing of the errors services raise; this fills in, once, for every operation under
``/api/v1``: the one error body (``{"detail": "...", "problems"?: [...]}``), 401/403 on every
operation that needs a user, 404 where a path names a resource, 413 and 422 where a request
carries input, 409 and 429 where the table below says so, and the two ways to authenticate
(a bearer token, or the session cookie).
"""

from __future__ import annotations

import re
from functools import cache
from typing import Any

from fastapi import FastAPI, Request
from fastapi.openapi.utils import get_openapi
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.auth import SESSION_COOKIE

API_PREFIX = "/api/v1"
# Operations anyone may call (no user needed).
PUBLIC = frozenset({("post", "/api/v1/auth/login"), ("post", "/api/v1/auth/logout")})

# Statuses that depend on what a service does, by operation.
CONFLICT = "The request clashes with the current state"
RATE_LIMITED = "Too many requests; Retry-After says when to come back"
EXTRA_RESPONSES: dict[tuple[str, str], dict[int, str]] = {
    ("post", "/api/v1/auth/login"): {
        401: "Wrong user name or password",
        403: "Sent from another site, or the account is deactivated",
        429: RATE_LIMITED,
    },
    ("post", "/api/v1/users"): {409: "A user of that name exists"},
    ("patch", "/api/v1/users/{user_id}"): {409: "The last active admin cannot lose the role"},
    ("post", "/api/v1/training-runs"): {409: "Nothing to train on yet"},
    ("post", "/api/v1/models/{version_id}/activate"): {409: "The model file is missing"},
    ("post", "/api/v1/describe"): {409: "No model is trained yet", 429: RATE_LIMITED},
    ("get", "/api/v1/clips/{clip_id}/draft"): {409: "Model drafts are off"},
    ("post", "/api/v1/clips/{clip_id}/segment-drafts/rejections"): {
        409: "The active model proposes no such segment (the proposals changed)"
    },
    ("post", "/api/v1/clips/{clip_id}/segments"): {
        409: "It overlaps another segment (send allow_overlap to keep both)"
    },
    ("patch", "/api/v1/segments/{segment_id}"): {
        409: "The new bounds overlap another segment (send allow_overlap to keep both)"
    },
    ("delete", "/api/v1/annotations/{annotation_id}/review"): {
        409: "The sentence has no verdict to undo"
    },
    ("get", "/api/v1/export/summary"): {404: "No user has a name the annotator filter gives"},
    ("get", "/api/v1/export/dataset.csv"): {404: "No user has a name the annotator filter gives"},
    ("get", "/api/v1/export/dataset.zip"): {404: "No user has a name the annotator filter gives"},
    ("get", "/api/v1/export/humanml3d.zip"): {404: "No user has a name the annotator filter gives"},
    ("get", "/api/v1/export/kit.zip"): {404: "No user has a name the annotator filter gives"},
    ("get", "/api/v1/export/elan.zip"): {404: "No user has a name the annotator filter gives"},
    ("get", "/api/v1/export/label-studio.zip"): {
        404: "No user has a name the annotator filter gives"
    },
    ("put", "/api/v1/clips/{clip_id}/gold"): {409: "The clip has no approved sentence yet"},
    ("post", "/api/v1/clips/{clip_id}/annotations"): {429: RATE_LIMITED},
    ("get", "/api/v1/tasks/next"): {
        404: "No clip to annotate (none yet, or only clips you reported broken)"
    },
    ("post", "/api/v1/tasks/skip"): {404: "No such clip"},
    ("post", "/api/v1/pairing"): {404: "A clip of the selection does not exist"},
    ("post", "/api/v1/annotations/bulk-review"): {404: "An annotation or user does not exist"},
}

ERROR_SCHEMA: dict[str, Any] = {
    "title": "Error",
    "type": "object",
    "required": ["detail"],
    "properties": {
        "detail": {"type": "string", "description": "What went wrong, and what to do"},
        "problems": {
            "type": "array",
            "items": {"type": "string"},
            "description": "Each problem on its own, when there are several",
        },
    },
}
SECURITY_SCHEMES = {
    "bearerToken": {
        "type": "http",
        "scheme": "bearer",
        "description": "An API token (`motionscribe users token NAME`, or the Admin page)",
    },
    "sessionCookie": {
        "type": "apiKey",
        "in": "cookie",
        "name": SESSION_COOKIE,
        "description": "A browser's session (POST /auth/login); changes need X-CSRF-Token",
    },
}
_DEFAULT_DESCRIPTIONS = {
    400: "The body could not be parsed (not JSON, or a malformed form)",
    401: "Not signed in, or the token or session is no longer valid",
    403: "The user's role does not allow this, or a cookie request lacks its CSRF token",
    404: "No such resource",
    413: "The request body is larger than the limit",
    422: "The input is malformed or out of range",
}


def _error(description: str) -> dict[str, Any]:
    return {
        "description": description,
        "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Error"}}},
    }


def _complete(schema: dict[str, Any]) -> dict[str, Any]:
    components = schema.setdefault("components", {})
    schemas = components.setdefault("schemas", {})
    schemas.pop("HTTPValidationError", None)
    schemas.pop("ValidationError", None)
    schemas["Error"] = ERROR_SCHEMA
    components["securitySchemes"] = SECURITY_SCHEMES
    for path, operations in schema.get("paths", {}).items():
        if not path.startswith(API_PREFIX):
            continue
        for method, operation in operations.items():
            responses = operation.setdefault("responses", {})
            statuses: dict[int, str] = {}
            if (method, path) not in PUBLIC:
                statuses.update({401: _DEFAULT_DESCRIPTIONS[401], 403: _DEFAULT_DESCRIPTIONS[403]})
                operation["security"] = [{"bearerToken": []}, {"sessionCookie": []}]
            if "{" in path:
                statuses[404] = _DEFAULT_DESCRIPTIONS[404]
            if "requestBody" in operation:
                statuses[400] = _DEFAULT_DESCRIPTIONS[400]
                statuses[413] = _DEFAULT_DESCRIPTIONS[413]
            if "requestBody" in operation or operation.get("parameters"):
                statuses[422] = _DEFAULT_DESCRIPTIONS[422]
            statuses.update(EXTRA_RESPONSES.get((method, path), {}))
            for status, description in statuses.items():
                responses[str(status)] = _error(description)
            if "429" in responses:
                responses["429"]["headers"] = {
                    "Retry-After": {"schema": {"type": "integer"}, "description": "seconds"}
                }
    return schema


def install_openapi(app: FastAPI) -> None:
    """Serve the completed document, and answer 405 with every method of the path."""

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            app.openapi_schema = _complete(
                get_openapi(
                    title=app.title,
                    version=app.version,
                    openapi_version=app.openapi_version,
                    description=app.description,
                    routes=app.routes,
                    tags=app.openapi_tags,
                    servers=app.servers,
                )
            )
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]

    @cache
    def methods_by_path() -> list[tuple[re.Pattern[str], str]]:
        found = []
        for path, operations in openapi().get("paths", {}).items():
            pattern = re.compile("^" + re.sub(r"\{[^/]+\}", "[^/]+", path) + "$")
            found.append(
                (path.count("{"), pattern, ", ".join(sorted(m.upper() for m in operations)))
            )
        # A literal path (/annotations/bulk-review) before a template that also matches it.
        return [(pattern, allow) for _, pattern, allow in sorted(found, key=lambda f: f[0])]

    async def method_not_allowed(request: Request, exc: Exception) -> JSONResponse:
        assert isinstance(exc, StarletteHTTPException)
        headers = dict(exc.headers or {})
        for pattern, allow in methods_by_path():
            if pattern.match(request.url.path):
                headers["Allow"] = allow
                break
        return JSONResponse({"detail": "Method Not Allowed"}, status_code=405, headers=headers)

    app.add_exception_handler(405, method_not_allowed)
