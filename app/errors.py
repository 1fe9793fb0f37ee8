"""The service-level error hierarchy. Services raise these; the CLI and the web layer map them.

Core modules (app/motion, app/learning) raise ValueError or their own ValueError subclasses; the
motion core's input errors (BVHParseError, RigMappingError) become InvalidInput in one place,
``app.clips.motion_input.motion_input``, which services read motion inside. Other core errors are
turned into these classes on purpose at a service's boundary, so a bug in the core is never
reported as bad input.
"""

from __future__ import annotations


class AppError(Exception):
    """Base class: a problem the user can act on, with a message that says what to do."""

    status_code = 400


class InvalidInput(AppError):
    """The input is malformed: a bad BVH, a pairs.csv without a required column, ...

    ``problems``, when given, lists each problem on its own (the message joins them), so a page
    can show them one a line without splitting the message at punctuation.
    """

    status_code = 422

    def __init__(self, message: str, problems: list[str] | None = None) -> None:
        super().__init__(message)
        self.problems = list(problems or [])


class NotFound(AppError):
    status_code = 404


class Conflict(AppError):
    """The request clashes with the current state (e.g. describing before any model exists)."""

    status_code = 409


class ModelFileError(InvalidInput):
    """A model file is corrupt, foreign or of an unsupported version."""
