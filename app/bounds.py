"""Bounded numbers and tame text for request parameters and bodies, so out-of-range input is a
422, not a 500.

Ids are INTEGER columns: 32 bits on PostgreSQL (a larger value fails its bind cast), 64 on
SQLite (a larger one overflows the driver: ``OverflowError``). So every integer a request
carries is held to 32 bits, which every id, offset and count fits.
Times in seconds are finite and within ``MAX_SECONDS``, which no clip comes near, so arithmetic
on them (frames = seconds x fps) stays finite. Both leave the meaning of a value (is the time
inside the clip?) to the services, which say so in their own words.

Text holds no control characters: not NUL (PostgreSQL refuses it in text, SQLite's FTS5 ends a
string at it), nor the other C0 and C1 controls, which no keyboard types and which garble logs
and terminals. ``Text`` keeps tab and line breaks (the services collapse whitespace where a
value is one line); ``Name`` (what a clip or a token is called) refuses them too, and the
bidirectional overrides and isolates that make a name show as other text ("\u202egnp.bvh"
shows as "hvb.png"). Each states its rule in the OpenAPI schema as a ``pattern``.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from typing import Annotated

from annotated_types import Ge, Le
from pydantic import AfterValidator, BeforeValidator, Field, Strict

MIN_DB_INT = -(2**31)
MAX_DB_INT = 2**31 - 1
MAX_SECONDS = 1e7  # 116 days

# Any integer a request sends that reaches the database: in a path or a query (text).
DbInt = Annotated[int, Ge(MIN_DB_INT), Le(MAX_DB_INT)]


def _whole_number(value: object) -> object:
    """A JSON integer: 3, or 3.0 (JSON Schema's "integer" takes a number with no fraction);
    not true, "3" or 3.5."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError("must be a whole number (a JSON number, not a string or true/false)")
    if isinstance(value, float):
        if not value.is_integer():
            raise ValueError(f"must be a whole number (got {value!r})")
        return int(value)
    return value


# The same in a JSON body, where it must be a JSON integer (not true, "3" or 3.5).
BodyInt = Annotated[int, Ge(MIN_DB_INT), Le(MAX_DB_INT), BeforeValidator(_whole_number)]
# A small count in a JSON body (0-100), such as the task strategy's coverage floor.
BodySmallCount = Annotated[int, Ge(0), Le(100), BeforeValidator(_whole_number)]
# A time in seconds in a JSON body: a finite number of a size arithmetic can take.
Seconds = Annotated[float, Strict(), Ge(-MAX_SECONDS), Le(MAX_SECONDS), Field(allow_inf_nan=False)]


_C0_C1_BUT_WHITESPACE = "\\x00-\\x08\\x0b\\x0c\\x0e-\\x1f\\x7f-\\x9f"
_BIDI_CONTROLS = "\\u202a-\\u202e\\u2066-\\u2069"
# The character classes a value may not hold, as regex text both Python and JSON Schema read.
TEXT_FORBIDDEN = f"[{_C0_C1_BUT_WHITESPACE}]"
NAME_FORBIDDEN = f"[\\t\\n\\r{_C0_C1_BUT_WHITESPACE}{_BIDI_CONTROLS}]"


def _allowed_pattern(forbidden: str) -> str:
    return f"^[^{forbidden[1:-1]}]*$"


def refuse(forbidden: str, what: str) -> Callable[[str], str]:
    """A validator: the value unchanged, or a ValueError naming the first forbidden character."""
    found = re.compile(forbidden)

    def check(value: str) -> str:
        bad = found.search(value)
        if bad is not None:
            raise ValueError(
                f"must not contain {what} (U+{ord(bad.group()):04X} at position {bad.start()})"
            )
        return value

    return check


check_text = refuse(TEXT_FORBIDDEN, "control characters")
check_name = refuse(NAME_FORBIDDEN, "control characters or bidirectional overrides")
TEXT_PATTERN = _allowed_pattern(TEXT_FORBIDDEN)
NAME_PATTERN = _allowed_pattern(NAME_FORBIDDEN)

Text = Annotated[
    str, AfterValidator(check_text), Field(json_schema_extra={"pattern": TEXT_PATTERN})
]
Name = Annotated[
    str, AfterValidator(check_name), Field(json_schema_extra={"pattern": NAME_PATTERN})
]

# Text with something in it, not empty nor only whitespace (for the schema; the services say
# "empty" in their own words).
NON_BLANK_PATTERN = (
    f"^[^{TEXT_FORBIDDEN[1:-1]}]*[^\\s{TEXT_FORBIDDEN[1:-1]}][^{TEXT_FORBIDDEN[1:-1]}]*$"
)
