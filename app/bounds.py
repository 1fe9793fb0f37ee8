"""Bounded numbers for request parameters and bodies, so out-of-range input is a 422, not a 500.

The databases store integers in 64 bits: a larger id or offset overflows the SQLite driver
(``OverflowError``), so every integer a request carries is held to that range. Times in seconds
are finite and at most ``MAX_SECONDS``, which no clip comes near, so arithmetic on them (frames
= seconds x fps) stays finite.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import Field

MIN_DB_INT = -(2**63)
MAX_DB_INT = 2**63 - 1
MAX_SECONDS = 1e7  # 116 days

# Any integer a request sends that reaches the database (ids, offsets, counts).
DbInt = Annotated[int, Field(ge=MIN_DB_INT, le=MAX_DB_INT)]
# A time in a clip, in seconds.
Seconds = Annotated[float, Field(ge=0, le=MAX_SECONDS, allow_inf_nan=False)]
