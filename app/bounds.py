"""Bounded numbers for request parameters and bodies, so out-of-range input is a 422, not a 500.

Ids are INTEGER columns: 32 bits on PostgreSQL (a larger value fails its bind cast), 64 on
SQLite (a larger one overflows the driver: ``OverflowError``). So every integer a request
carries is held to 32 bits, which every id, offset and count fits.
Times in seconds are finite and within ``MAX_SECONDS``, which no clip comes near, so arithmetic
on them (frames = seconds x fps) stays finite. Both leave the meaning of a value (is the time
inside the clip?) to the services, which say so in their own words.
"""

from __future__ import annotations

from typing import Annotated

from annotated_types import Ge, Le
from pydantic import Field, Strict

MIN_DB_INT = -(2**31)
MAX_DB_INT = 2**31 - 1
MAX_SECONDS = 1e7  # 116 days

# Any integer a request sends that reaches the database: in a path or a query (text).
DbInt = Annotated[int, Ge(MIN_DB_INT), Le(MAX_DB_INT)]
# The same in a JSON body, where it must be a JSON integer (not true, "3" or 3.0).
BodyInt = Annotated[int, Strict(), Ge(MIN_DB_INT), Le(MAX_DB_INT)]
# A time in seconds in a JSON body: a finite number of a size arithmetic can take.
Seconds = Annotated[float, Strict(), Ge(-MAX_SECONDS), Le(MAX_SECONDS), Field(allow_inf_nan=False)]
