"""Biovision Hierarchy (BVH) motion capture: a streaming, validating reader and a writer.

A BVH file is a joint tree (``HIERARCHY``) followed by a table of channel values, one row per frame
(``MOTION``). :func:`read_bvh` streams the table in chunks of whole lines straight into one
preallocated ``(n_frames, n_channels)`` float64 array, so a file of hundreds of MB costs little more
than the array itself. Anything malformed raises :class:`BVHParseError` naming the line.

Conventions
-----------
- Joints are kept in depth-first file order (parents before children) with End Sites included;
  an End Site is named ``f"{parent_name}_End"`` (with a numeric suffix if that name is taken).
- Channel names are normalised to the canonical spelling (``"Xposition"``, ``"Zrotation"``, ...),
  any order, 0 to 9 channels per joint (positions, rotations and the rare scale channels).
- ``Frames: 0`` is legal and gives an empty ``(0, n_channels)`` table; a hierarchy with no channels
  at all is rejected, because its data rows could not be told apart from blank lines.
- Blank lines inside the data table are skipped (they still count for line numbers).
"""

from __future__ import annotations

import io
import logging
import math
import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import BinaryIO, Protocol

import numpy as np
import numpy.typing as npt

log = logging.getLogger(__name__)

CHANNEL_NAMES: frozenset[str] = frozenset(
    f"{axis}{kind}" for axis in "XYZ" for kind in ("position", "rotation", "scale")
)
_CANONICAL_CHANNEL = {name.lower(): name for name in CHANNEL_NAMES}

MIN_FRAME_TIME = 1e-5  # seconds: 100 kHz, far above any motion capture system
MAX_FRAME_TIME = 10.0  # seconds: 0.1 fps is not motion capture any more

_CHUNK_BYTES = 1 << 21  # ~2 MiB of whole lines per numpy call: fastest, ~10 MB overhead
_MAX_HEADER_LINE = 1 << 20  # a HIERARCHY line longer than 1 MiB is binary junk
_MAX_DATA_LINE = 1 << 26  # one frame of 64 MiB would be ~5 million channels
_UTF8_BOM = b"\xef\xbb\xbf"
# Strict decimal number (what np.fromstring accepts minus its oddities), used on the slow path
# that explains a failed chunk.
_NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_NON_FINITE = re.compile(r"[+-]?(?:nan|inf|infinity)", re.IGNORECASE)
_FRAMES = re.compile(r"frames\s*:\s*(\S*)\s*(.*)", re.IGNORECASE)
_FRAME_TIME = re.compile(r"frame\s+time\s*:\s*(\S*)\s*(.*)", re.IGNORECASE)


@dataclass(frozen=True)
class BVHLimits:
    """Largest file the reader accepts, checked while parsing, before the costly parts.

    A joint over ``max_joints`` or a channel over ``max_channels`` stops the hierarchy at the
    line that declares it; ``Frames`` over ``max_frames``, ``Frames`` x ``Frame Time`` over
    ``max_duration_s``, or ``Frames`` times the channel count over ``max_values`` stops at the
    motion header, before the data table is read. None: no limit (the default for files from
    the shell).
    """

    max_joints: int | None = None
    max_channels: int | None = None
    max_values: int | None = None
    max_frames: int | None = None
    max_duration_s: float | None = None


NO_LIMITS = BVHLimits()


class BVHParseError(ValueError):
    """Raised for any malformed BVH. str(e) names the line: 'line 137: expected 66 values, got 65'.

    Attributes
    ----------
    line : int or None
        1-based line number in the file, None when not attributable.
    """

    line: int | None

    def __init__(self, message: str, line: int | None = None) -> None:
        self.line = line
        self.message = message
        super().__init__(f"line {line}: {message}" if line is not None else message)

    def __reduce__(self) -> tuple[type[BVHParseError], tuple[str, int | None]]:
        return (type(self), (self.message, self.line))


@dataclass(frozen=True, eq=False)
class Joint:
    """One node of the skeleton tree.

    ``eq=False``: equality of a dataclass holding arrays would be ambiguous; compare fields.

    Attributes
    ----------
    name : str
        Unique joint name; End Sites are named ``f"{parent_name}_End"``.
    parent : int
        Index into ``Motion.joints``; -1 for the root.
    offset : ndarray, shape (3,)
        Float64 offset from the parent, as written in OFFSET (read-only).
    channels : tuple of str
        Canonical channel names in file order; () for End Sites.
    is_end_site : bool
    """

    name: str
    parent: int
    offset: np.ndarray
    channels: tuple[str, ...]
    is_end_site: bool = False

    def __post_init__(self) -> None:
        offset = _readonly_float64(self.offset)
        if offset.shape != (3,) or not np.isfinite(offset).all():
            raise ValueError(
                f"joint {self.name!r}: offset must be 3 finite numbers, got {offset!r}"
            )
        object.__setattr__(self, "offset", offset)
        object.__setattr__(self, "channels", tuple(self.channels))
        bad = [c for c in self.channels if c not in CHANNEL_NAMES]
        if bad:
            raise ValueError(f"joint {self.name!r}: unknown channel names {bad}")
        if len(set(self.channels)) != len(self.channels):
            raise ValueError(f"joint {self.name!r}: repeated channels {self.channels}")
        if self.is_end_site and self.channels:
            raise ValueError(f"End Site {self.name!r} cannot have channels {self.channels}")


@dataclass(frozen=True, eq=False)
class Motion:
    """A skeleton and its per-frame channel values.

    Attributes
    ----------
    joints : tuple of Joint
        Depth-first file order, parents before children, End Sites included.
    frame_time : float
        Seconds per frame (> 0).
    frames : ndarray, shape (n_frames, n_channels)
        Float64 channel values, all finite (read-only view).
    channel_offsets : tuple of int
        Per joint: the first column of its channels in ``frames``.
    """

    joints: tuple[Joint, ...]
    frame_time: float
    frames: np.ndarray
    channel_offsets: tuple[int, ...]

    def __post_init__(self) -> None:
        joints = tuple(self.joints)
        object.__setattr__(self, "joints", joints)
        if not joints:
            raise ValueError("a Motion needs at least one joint")
        names = [j.name for j in joints]
        if len(set(names)) != len(names):
            dupes = sorted({n for n in names if names.count(n) > 1})
            raise ValueError(f"duplicate joint names {dupes}")
        for i, joint in enumerate(joints):
            if (i == 0) != (joint.parent == -1) or joint.parent >= i or joint.parent < -1:
                raise ValueError(
                    f"joint {i} ({joint.name!r}) has parent {joint.parent}: joint 0 must be the "
                    "only root and every parent must come before its children"
                )
            if joint.parent >= 0 and joints[joint.parent].is_end_site:
                raise ValueError(f"joint {joint.name!r} is a child of an End Site")
        expected = tuple(np.cumsum([0] + [len(j.channels) for j in joints[:-1]]).tolist())
        offsets = tuple(int(c) for c in self.channel_offsets)
        if offsets != expected:
            raise ValueError(
                f"channel_offsets {offsets} do not match the joints' channels {expected}"
            )
        object.__setattr__(self, "channel_offsets", offsets)
        n_channels = sum(len(j.channels) for j in joints)
        frames = _readonly_float64(self.frames)
        if frames.ndim != 2 or frames.shape[1] != n_channels:
            raise ValueError(f"frames must have shape (n_frames, {n_channels}), got {frames.shape}")
        if not np.isfinite(frames).all():
            row, col = np.argwhere(~np.isfinite(frames))[0]
            raise ValueError(f"frames must be finite, got {frames[row, col]} at [{row}, {col}]")
        object.__setattr__(self, "frames", frames)
        frame_time = float(self.frame_time)
        if not (np.isfinite(frame_time) and frame_time > 0):
            raise ValueError(f"frame_time must be a positive number of seconds, got {frame_time}")
        object.__setattr__(self, "frame_time", frame_time)

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    @property
    def n_frames(self) -> int:
        return int(self.frames.shape[0])

    @property
    def n_channels(self) -> int:
        return int(self.frames.shape[1])

    @property
    def duration_s(self) -> float:
        return self.n_frames * self.frame_time

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    def joint_index(self, name: str) -> int:
        """Index of the joint called ``name``; KeyError listing the known names otherwise."""
        for i, joint in enumerate(self.joints):
            if joint.name == name:
                return i
        raise KeyError(f"no joint named {name!r}; joints are {list(self.joint_names)}")

    def channel_values(self, joint: int | str, channel: str) -> np.ndarray:
        """Values of one channel of one joint.

        Parameters
        ----------
        joint : int or str
            Joint index (or name).
        channel : str
            Channel name, e.g. ``"Zrotation"`` (case-insensitive).

        Returns
        -------
        ndarray, shape (n_frames,)
            A read-only view into ``frames``.
        """
        index = self.joint_index(joint) if isinstance(joint, str) else int(joint)
        j = self.joints[index]
        canonical = _CANONICAL_CHANNEL.get(channel.lower(), channel)
        if canonical not in j.channels:
            raise KeyError(f"joint {j.name!r} has no channel {channel!r}; it has {j.channels}")
        return self.frames[:, self.channel_offsets[index] + j.channels.index(canonical)]


def _readonly_float64(values: npt.ArrayLike) -> np.ndarray:
    """Float64 array that cannot be written through (a view when no conversion was needed)."""
    array = np.asarray(values, dtype=np.float64)
    if array is values:
        array = array.view()
    array.flags.writeable = False
    return array


# ---------------------------------------------------------------------------------------------
# Byte sources: whole lines as bytes from a binary stream, a text stream, or an in-memory str.


class _Source(Protocol):
    def readline(self, limit: int) -> bytes: ...
    def read_lines(self, n_bytes: int) -> bytes: ...
    def remaining(self) -> int | None: ...


class _StreamSource:
    """Lines from a file object (binary, or text which is re-encoded as UTF-8)."""

    def __init__(self, stream: BinaryIO | io.TextIOBase) -> None:
        self._stream = stream

    @staticmethod
    def _as_bytes(data: bytes | str) -> bytes:
        return data.encode("utf-8", "replace") if isinstance(data, str) else bytes(data)

    def readline(self, limit: int) -> bytes:
        return self._as_bytes(self._stream.readline(limit))

    def read_lines(self, n_bytes: int) -> bytes:
        block = self._as_bytes(self._stream.read(n_bytes))
        if block and not block.endswith(b"\n"):
            block += self._as_bytes(self._stream.readline(_MAX_DATA_LINE))
        return block

    def remaining(self) -> int | None:
        stream = self._stream
        if isinstance(stream, io.TextIOBase):
            return None  # text-mode tell() is an opaque cookie
        try:
            here = stream.tell()
            end = stream.seek(0, io.SEEK_END)
            stream.seek(here)
        except (OSError, ValueError, AttributeError):
            return None
        return max(0, end - here)


class _StrSource:
    """Lines from a str without copying it whole (io.StringIO would hold it as UCS-4)."""

    def __init__(self, text: str) -> None:
        self._text = text
        self._pos = 0

    def _take(self, end: int) -> bytes:
        piece = self._text[self._pos : end]
        self._pos = end
        return piece.encode("utf-8", "replace")

    def readline(self, limit: int) -> bytes:
        newline = self._text.find("\n", self._pos, self._pos + limit)
        end = newline + 1 if newline >= 0 else min(len(self._text), self._pos + limit)
        return self._take(end)

    def read_lines(self, n_bytes: int) -> bytes:
        newline = self._text.find("\n", self._pos + n_bytes)
        return self._take(newline + 1 if newline >= 0 else len(self._text))

    def remaining(self) -> int | None:
        # Characters, not bytes; only used as an upper bound on how many rows can follow.
        return len(self._text) - self._pos


# ---------------------------------------------------------------------------------------------
# HIERARCHY


class _HeaderReader:
    """Tokens of the HIERARCHY section, each with its line number, read one line at a time."""

    def __init__(self, source: _Source) -> None:
        self._source = source
        self.lineno = 0
        self._tokens: list[str] = []
        self._pos = 0

    def _read_line(self) -> str | None:
        raw = self._source.readline(_MAX_HEADER_LINE)
        if not raw:
            return None
        self.lineno += 1
        if self.lineno == 1 and raw.startswith(_UTF8_BOM):
            raw = raw[len(_UTF8_BOM) :]
        if len(raw) >= _MAX_HEADER_LINE and not raw.endswith(b"\n"):
            raise BVHParseError("line too long for a BVH header line (binary data?)", self.lineno)
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise BVHParseError(
                f"not UTF-8 text (binary data?): {exc.reason}", self.lineno
            ) from None
        if "\x00" in text:
            raise BVHParseError("NUL byte in header (binary data?)", self.lineno)
        return text

    def _fill(self) -> bool:
        while self._pos >= len(self._tokens):
            text = self._read_line()
            if text is None:
                return False
            self._tokens = text.split()
            self._pos = 0
        return True

    def next(self, expected: str) -> str:
        """Next token; at end of file, a BVHParseError saying what was ``expected``."""
        if not self._fill():
            raise BVHParseError(f"unexpected end of file, expected {expected}", self.lineno or 1)
        token = self._tokens[self._pos]
        self._pos += 1
        return token

    def rest_of_line(self) -> list[str]:
        """The tokens left on the current line (consumed)."""
        rest = self._tokens[self._pos :]
        self._pos = len(self._tokens)
        return rest

    def expect(self, word: str, context: str) -> None:
        token = self.next(f"{word!r} {context}")
        if token.lower() != word.lower():
            raise BVHParseError(f"expected {word!r} {context}, got {token!r}", self.lineno)

    def number(self, what: str) -> float:
        token = self.next(what)
        if not _NUMBER.fullmatch(token):
            raise BVHParseError(f"expected a number for {what}, got {token!r}", self.lineno)
        value = float(token)
        if not np.isfinite(value):
            raise BVHParseError(f"{what} is not finite: {token!r}", self.lineno)
        return value


@dataclass
class _RawJoint:
    name: str | None  # None for End Sites until named
    parent: int
    line: int
    is_end_site: bool
    offset: tuple[float, float, float] | None = None
    channels: tuple[str, ...] | None = None
    has_children: bool = False


def _parse_hierarchy(reader: _HeaderReader, limits: BVHLimits = NO_LIMITS) -> list[_RawJoint]:
    """Parse from ``HIERARCHY`` up to and including the ``MOTION`` line."""
    if not reader._fill():
        raise BVHParseError("empty file, expected HIERARCHY", 1)
    first = reader.next("HIERARCHY")
    if first.upper() != "HIERARCHY":
        raise BVHParseError(f"expected HIERARCHY, got {first!r}", reader.lineno)
    token = reader.next("ROOT")
    if token.upper() != "ROOT":
        raise BVHParseError(f"expected ROOT after HIERARCHY, got {token!r}", reader.lineno)

    joints: list[_RawJoint] = []
    names: dict[str, int] = {}  # name -> line of its declaration
    stack: list[int] = []

    n_channels = 0

    def open_joint(is_end_site: bool, keyword: str) -> None:
        line = reader.lineno
        if limits.max_joints is not None and len(joints) >= limits.max_joints:
            raise BVHParseError(
                f"more than {limits.max_joints} joints (End Sites included): the limit for "
                "one file",
                line,
            )
        parent = stack[-1] if stack else -1
        if parent >= 0:
            if joints[parent].is_end_site:
                raise BVHParseError(f"{keyword} inside an End Site", line)
            joints[parent].has_children = True
        name: str | None = None
        if is_end_site:
            reader.expect("Site", "after 'End'")
            rest = reader.rest_of_line()
        else:
            rest = reader.rest_of_line()
            brace = bool(rest) and rest[-1] == "{"
            words = rest[:-1] if brace else rest
            if not words:
                raise BVHParseError(f"{keyword} without a name", line)
            name = " ".join(words)
            if name in names:
                raise BVHParseError(
                    f"duplicate joint name {name!r} (first declared on line {names[name]})", line
                )
            names[name] = line
            rest = ["{"] if brace else []
        if rest == ["{"]:
            pass
        elif rest:
            raise BVHParseError(f"unexpected {' '.join(rest)!r} after {keyword}", line)
        else:
            reader.expect("{", f"to open {keyword} {name or ''}".rstrip())
        joints.append(_RawJoint(name=name, parent=parent, line=line, is_end_site=is_end_site))
        stack.append(len(joints) - 1)

    open_joint(False, "ROOT")
    while stack:
        top = joints[stack[-1]]
        label = "End Site" if top.is_end_site else f"joint {top.name!r}"
        token = reader.next(f"'}}' closing {label} (opened on line {top.line})")
        keyword = token.upper()
        line = reader.lineno
        if keyword == "}":
            if top.offset is None:
                raise BVHParseError(f"{label} (line {top.line}) has no OFFSET", line)
            if top.channels is None:
                top.channels = ()
            stack.pop()
        elif keyword == "OFFSET":
            if top.offset is not None:
                raise BVHParseError(f"second OFFSET in {label}", line)
            if top.has_children:
                raise BVHParseError(f"OFFSET after the child joints of {label}", line)
            x, y, z = (reader.number(f"OFFSET {axis}") for axis in "xyz")
            top.offset = (x, y, z)
            if reader.rest_of_line():
                raise BVHParseError("OFFSET takes exactly 3 numbers", line)
        elif keyword == "CHANNELS":
            top.channels = _parse_channels(reader, top, label, line)
            n_channels += len(top.channels)
            if limits.max_channels is not None and n_channels > limits.max_channels:
                raise BVHParseError(
                    f"more than {limits.max_channels} channels in all: the limit for one file",
                    line,
                )
        elif keyword == "JOINT":
            open_joint(False, "JOINT")
        elif keyword == "END":
            open_joint(True, "End Site")
        elif keyword in ("ROOT", "MOTION", "HIERARCHY"):
            raise BVHParseError(
                f"{token} inside {label} (opened on line {top.line}): missing '}}'?", line
            )
        elif keyword == "{":
            raise BVHParseError(f"unexpected '{{' in {label}", line)
        else:
            raise BVHParseError(f"unknown keyword {token!r} in {label}", line)

    token = reader.next("MOTION")
    if token.upper() == "}":
        raise BVHParseError("unbalanced '}': the ROOT joint is already closed", reader.lineno)
    if token.upper() == "ROOT":
        raise BVHParseError("more than one ROOT hierarchy is not supported", reader.lineno)
    if token.upper() != "MOTION":
        raise BVHParseError(f"expected MOTION after the hierarchy, got {token!r}", reader.lineno)
    if reader.rest_of_line():
        raise BVHParseError("unexpected text after MOTION", reader.lineno)
    return joints


def _parse_channels(
    reader: _HeaderReader, top: _RawJoint, label: str, line: int
) -> tuple[str, ...]:
    if top.channels is not None:
        raise BVHParseError(f"second CHANNELS in {label}", line)
    if top.is_end_site:
        raise BVHParseError("an End Site cannot have CHANNELS", line)
    if top.has_children:
        raise BVHParseError(f"CHANNELS after the child joints of {label}", line)
    count_token = reader.next("the CHANNELS count")
    if not re.fullmatch(r"[0-9]+", count_token):
        raise BVHParseError(f"CHANNELS count must be a whole number, got {count_token!r}", line)
    count = int(count_token)
    names = reader.rest_of_line()
    if len(names) != count:
        raise BVHParseError(
            f"CHANNELS {count} declares {count} channels but lists {len(names)}: {names}", line
        )
    channels = []
    for name in names:
        canonical = _CANONICAL_CHANNEL.get(name.lower())
        if canonical is None:
            raise BVHParseError(
                f"unknown channel {name!r} in {label}; expected one of {sorted(CHANNEL_NAMES)}",
                line,
            )
        if canonical in channels:
            raise BVHParseError(f"channel {canonical} repeated in {label}", line)
        channels.append(canonical)
    return tuple(channels)


def _build_joints(raw: list[_RawJoint]) -> tuple[Joint, ...]:
    taken = {r.name for r in raw if r.name is not None}
    joints = []
    for r in raw:
        name = r.name
        if name is None:
            parent_name = raw[r.parent].name
            base = f"{parent_name}_End"
            name, k = base, 1
            while name in taken:
                k += 1
                name = f"{base}{k}"
            taken.add(name)
            r.name = name
        assert r.offset is not None and r.channels is not None
        joints.append(Joint(name, r.parent, np.array(r.offset), r.channels, r.is_end_site))
    return tuple(joints)


# ---------------------------------------------------------------------------------------------
# MOTION


def _parse_motion_header(reader: _HeaderReader) -> tuple[int, float, int]:
    """``Frames: n`` and ``Frame Time: t`` (either order); returns (n, t, line of Frames)."""
    n_frames: int | None = None
    frame_time: float | None = None
    frames_line = 0
    while n_frames is None or frame_time is None:
        text = reader._read_line()
        if text is None:
            missing = "Frames: <n>" if n_frames is None else "Frame Time: <seconds>"
            raise BVHParseError(f"unexpected end of file, expected {missing!r}", reader.lineno)
        stripped = text.strip()
        if not stripped:
            continue
        line = reader.lineno
        if match := _FRAMES.fullmatch(stripped):
            if n_frames is not None:
                raise BVHParseError("second 'Frames:' line", line)
            value, rest = match.groups()
            if rest or not re.fullmatch(r"[+-]?[0-9]+", value):
                raise BVHParseError(f"Frames must be a whole number, got {stripped!r}", line)
            n_frames = int(value)
            if n_frames < 0:
                raise BVHParseError(f"Frames must be >= 0, got {n_frames}", line)
            frames_line = line
        elif match := _FRAME_TIME.fullmatch(stripped):
            if frame_time is not None:
                raise BVHParseError("second 'Frame Time:' line", line)
            value, rest = match.groups()
            if rest or not _NUMBER.fullmatch(value):
                raise BVHParseError(
                    f"Frame Time must be a number of seconds, got {stripped!r}", line
                )
            frame_time = float(value)
            if not MIN_FRAME_TIME <= frame_time <= MAX_FRAME_TIME:
                raise BVHParseError(
                    f"Frame Time {value} s is outside [{MIN_FRAME_TIME}, {MAX_FRAME_TIME}] s", line
                )
        else:
            expected = "Frames: <n>" if n_frames is None else "Frame Time: <seconds>"
            raise BVHParseError(f"expected {expected!r}, got {stripped[:60]!r}", line)
    return n_frames, frame_time, frames_line


def _explain_bad_chunk(
    block: bytes,
    first_line: int,
    first_row: int,
    n_frames: int,
    frames_line: int,
    channel_labels: Sequence[str],
) -> BVHParseError:
    """Slow path for a chunk the fast reader refused: the first offending line, in file order.

    Checks each line as the fast path should have: UTF-8, no row beyond ``Frames``, the right
    number of values, each a finite decimal number.
    """
    n_channels = len(channel_labels)
    row = first_row
    for i, raw in enumerate(block.split(b"\n")):
        line = first_line + i
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError:
            return BVHParseError("not UTF-8 text in the MOTION data (binary data?)", line)
        tokens = text.split()
        if not tokens:
            continue
        if row >= n_frames:
            return BVHParseError(
                f"more data rows than 'Frames: {n_frames}' (line {frames_line}) declares", line
            )
        if len(tokens) != n_channels:
            return BVHParseError(f"expected {n_channels} values, got {len(tokens)}", line)
        for column, token in enumerate(tokens):
            label = f"in column {column + 1} ({channel_labels[column]})"
            if _NON_FINITE.fullmatch(token):
                return BVHParseError(f"non-finite value {token!r} {label}", line)
            if not _NUMBER.fullmatch(token):
                return BVHParseError(f"non-numeric value {token[:40]!r} {label}", line)
            if not np.isfinite(float(token)):
                return BVHParseError(f"value {token[:40]!r} {label} overflows float64", line)
        row += 1
    last = first_line + block.count(b"\n") - 1
    return BVHParseError(f"could not read the numbers in lines {first_line}-{last}", first_line)


def _parse_frames(
    source: _Source,
    first_line: int,
    n_frames: int,
    frames_line: int,
    channel_labels: Sequence[str],
) -> np.ndarray:
    """Read the data rows into an (n_frames, n_channels) float64 array, validating every line.

    Fast path: numpy's C text reader on ~8 MiB of whole lines at a time, which already refuses
    ragged rows and non-numbers; any refusal, a wrong width, a row beyond ``Frames`` or a
    non-finite value sends that chunk to :func:`_explain_bad_chunk` for the exact line.
    """
    n_channels = len(channel_labels)
    remaining = source.remaining()
    if remaining is not None:
        # Every value takes at least one character plus a separator: no more rows can follow.
        capacity = min(n_frames, remaining // (2 * n_channels) + 1)
    else:
        capacity = min(n_frames, 4096)
    frames = np.empty((capacity, n_channels), dtype=np.float64)
    row = 0
    line = first_line - 1  # last line consumed
    while True:
        block = source.read_lines(_CHUNK_BYTES)
        if not block:
            break
        if not block.endswith(b"\n"):
            if len(block) >= _MAX_DATA_LINE:
                raise BVHParseError("data line too long", line + 1)
            block += b"\n"
        chunk_first = line + 1
        n_lines = block.count(b"\n")
        line += n_lines
        if block.isspace():
            continue

        explain_args = (block, chunk_first, row, n_frames, frames_line, channel_labels)
        try:
            values = np.loadtxt(
                io.BytesIO(block), dtype=np.float64, comments=None, ndmin=2, encoding="utf-8"
            )
        except ValueError:  # includes UnicodeDecodeError
            raise _explain_bad_chunk(*explain_args) from None
        end = row + values.shape[0]
        if values.shape[1] != n_channels or end > n_frames or not np.isfinite(values).all():
            raise _explain_bad_chunk(*explain_args)
        if end > frames.shape[0]:
            grown = np.empty((min(n_frames, max(end, 2 * frames.shape[0])), n_channels))
            grown[:row] = frames[:row]
            frames = grown
        frames[row:end] = values
        row = end
    if row < n_frames:
        raise BVHParseError(
            f"'Frames: {n_frames}' (line {frames_line}) but the file has only {row} data rows "
            "(truncated?)",
            max(line, 1),
        )
    return frames


# ---------------------------------------------------------------------------------------------
# Public API


def _parse(source: _Source, limits: BVHLimits = NO_LIMITS) -> Motion:
    reader = _HeaderReader(source)
    raw = _parse_hierarchy(reader, limits)
    joints = _build_joints(raw)
    n_channels = sum(len(j.channels) for j in joints)
    if n_channels == 0:
        raise BVHParseError("the hierarchy declares no CHANNELS", reader.lineno)
    n_frames, frame_time, frames_line = _parse_motion_header(reader)
    if limits.max_frames is not None and n_frames > limits.max_frames:
        raise BVHParseError(
            f"Frames: {n_frames} is over the limit of {limits.max_frames} frames for one clip",
            frames_line,
        )
    if limits.max_duration_s is not None and n_frames * frame_time > limits.max_duration_s:
        raise BVHParseError(
            f"{n_frames} frames of {frame_time:g} s last {n_frames * frame_time:.0f} s, over the "
            f"limit of {limits.max_duration_s:g} s for one clip",
            frames_line,
        )
    if limits.max_values is not None and n_frames * n_channels > limits.max_values:
        raise BVHParseError(
            f"Frames: {n_frames} times {n_channels} channels is {n_frames * n_channels} values, "
            f"over the limit of {limits.max_values} for one file",
            frames_line,
        )
    labels = [f"{j.name}.{c}" for j in joints for c in j.channels]
    frames = _parse_frames(source, reader.lineno + 1, n_frames, frames_line, labels)
    offsets = tuple(np.cumsum([0] + [len(j.channels) for j in joints[:-1]]).tolist())
    motion = Motion(joints=joints, frame_time=frame_time, frames=frames, channel_offsets=offsets)
    if n_frames == 0:
        log.info("BVH has 'Frames: 0': empty motion with %d channels", n_channels)
    log.debug("parsed BVH: %d joints, %d channels, %d frames", len(joints), n_channels, n_frames)
    return motion


def read_bvh(source: str | os.PathLike[str] | BinaryIO, limits: BVHLimits = NO_LIMITS) -> Motion:
    """Read a BVH file, streaming its data table.

    Parameters
    ----------
    source : path or binary file object
        A path is opened and closed here; a file object is read from its current position and
        left open (text-mode files work too, re-encoded as UTF-8).
    limits : BVHLimits
        Refuse files larger than these, as early as the parser can tell.

    Returns
    -------
    Motion

    Raises
    ------
    BVHParseError
        For any malformed content, naming the line.
    """
    if isinstance(source, str | os.PathLike):
        with open(source, "rb") as stream:
            return _parse(_StreamSource(stream), limits)
    return _parse(_StreamSource(source), limits)


def parse_bvh(text: str | bytes, limits: BVHLimits = NO_LIMITS) -> Motion:
    """Parse BVH content held in memory (str or UTF-8 bytes); see :func:`read_bvh`."""
    if isinstance(text, str):
        return _parse(_StrSource(text), limits)
    if isinstance(text, bytes | bytearray | memoryview):
        return _parse(_StreamSource(io.BytesIO(text)), limits)
    raise TypeError(f"parse_bvh expects str or bytes, got {type(text).__name__}")


def write_bvh(motion: Motion, *, precision: int = 10) -> str:
    """BVH text for a Motion; ``parse_bvh(write_bvh(m))`` reproduces ``m``.

    Parameters
    ----------
    motion : Motion
    precision : int
        Significant digits of each value (``%.{precision}g``); 17 round-trips float64 exactly.

    Returns
    -------
    str
        With ``\\n`` line endings and a trailing newline.
    """
    out: list[str] = ["HIERARCHY"]
    children: list[list[int]] = [[] for _ in motion.joints]
    for i, joint in enumerate(motion.joints[1:], start=1):
        children[joint.parent].append(i)

    def fmt(x: float) -> str:
        return f"{x:.{precision}g}"

    # Iterative depth-first walk: ("open", i) emits a joint, ("close", depth) its brace.
    todo: list[tuple[str, int, int]] = [("open", 0, 0)]
    while todo:
        action, i, depth = todo.pop()
        pad = "  " * depth
        if action == "close":
            out.append(f"{pad}}}")
            continue
        joint = motion.joints[i]
        if joint.is_end_site:
            out.append(f"{pad}End Site")
        else:
            if not joint.name or any(ch.isspace() for ch in joint.name):
                raise ValueError(f"joint name {joint.name!r} cannot be written to BVH")
            out.append(f"{pad}{'ROOT' if i == 0 else 'JOINT'} {joint.name}")
        out.append(f"{pad}{{")
        out.append(f"{pad}  OFFSET {' '.join(fmt(v) for v in joint.offset)}")
        if not joint.is_end_site:
            out.append(f"{pad}  CHANNELS {len(joint.channels)} {' '.join(joint.channels)}".rstrip())
        todo.append(("close", i, depth))
        todo.extend(("open", c, depth + 1) for c in reversed(children[i]))
    out.append("MOTION")
    out.append(f"Frames: {motion.n_frames}")
    out.append(f"Frame Time: {motion.frame_time:.10g}")
    row_format = " ".join([f"%.{precision}g"] * motion.n_channels)
    out.extend(row_format % tuple(row) for row in motion.frames.tolist())
    return "\n".join(out) + "\n"


def nominal_fps(fps: float) -> float:
    """The frame rate a BVH's ``Frame Time`` stands for: 0.033333 s is 30 fps, not 30.00003.

    A Frame Time is written with a few decimals, so the rate meant lies within half a unit of
    its last digit; of the rates in that interval the one with the fewest decimals is taken
    (0.0333367 s -> 29.97). Rates with no short form come back rounded to 6 decimals.
    """
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps}")
    frame_time = 1.0 / fps
    for decimals in range(1, 18):
        if abs(round(frame_time, decimals) - frame_time) <= 1e-15 * frame_time:
            break
    half_unit = 0.5 * 10.0**-decimals
    low, high = 1.0 / (frame_time + half_unit), 1.0 / max(frame_time - half_unit, 1e-300)
    for places in range(7):
        candidate = round(fps, places)
        if low <= candidate <= high:
            return float(candidate)
    return round(fps, 6)
