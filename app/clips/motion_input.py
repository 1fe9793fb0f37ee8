"""Where the motion core's input errors become the app's: the one translation of a bad motion file.

The core (``app.motion``) raises ``BVHParseError`` for a malformed BVH (its message names the
line), ``PositionsError`` for a joint-position array that cannot be a motion and
``RigMappingError`` for a rig whose key joints cannot be found; all are ValueErrors,
like a bug in the core would raise. Services read motion inside :func:`motion_input`, which turns
exactly those into :class:`~app.errors.InvalidInput` (a 422, a CLI message) and lets anything
else through, so a bug is never reported as bad input.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

from app.errors import InvalidInput
from app.motion.bvh import BVHParseError
from app.motion.positions import PositionsError
from app.motion.skeleton import RigMappingError


def input_error(
    source: str | None, error: BVHParseError | PositionsError | RigMappingError
) -> InvalidInput:
    """The InvalidInput for a core error about ``source`` (a file name; None: no prefix)."""
    prefix = "" if source is None else f"{source}: "
    if isinstance(error, BVHParseError):
        return InvalidInput(f"{prefix}not a valid BVH file: {error}")
    return InvalidInput(f"{prefix}{error}")


@contextmanager
def motion_input(source: str | None = None) -> Iterator[None]:
    """Read or use motion from ``source`` inside: its core input errors raise InvalidInput."""
    try:
        yield
    except (BVHParseError, PositionsError, RigMappingError) as e:
        raise input_error(source, e) from None
