"""The model file: one versioned, checksummed archive of plain arrays and a JSON manifest.

Layout: a ZIP archive (the ``.npz`` container) holding ``manifest.json`` and one ``.npy`` per array.
Arrays are loaded with ``allow_pickle=False`` and the manifest with ``json``, so opening a model
file from a stranger cannot run code. The manifest records a SHA-256 of every array's bytes;
any mismatch, a missing member, a foreign file or a newer format version is refused.

Since version 3 the members are stored uncompressed, each array's bytes starting on a 64-byte
boundary of the file, so that `load_model` can memory-map the large arrays read-only instead of
copying them: every process serving the same model then shares one copy in the page cache
(issue 22: a 15,000-symbol bank is about 1 GB). Version 2 files (compressed) are still read,
into memory.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import struct
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from app.errors import ModelFileError

FORMAT_NAME = "motionscribe-model"
# 2: symbols from words and motion, a discriminant front end, the descriptor model and the
# crowd's phrases per symbol (a version-1 file lacks them: retrain).
# 3: members stored uncompressed and aligned, for memory-mapping (same arrays as 2).
FORMAT_VERSION = 3
OLDEST_READABLE_VERSION = 2
MANIFEST = "manifest.json"
# Arrays at least this large are memory-mapped; smaller ones are read (a mapping per tiny
# array would cost more than it shares).
MAP_FROM_BYTES = 1 << 20
_ALIGN = 64  # numpy's own .npy alignment; also a cache line
_LOCAL_HEADER = struct.Struct("<4s22xHH")  # signature, ..., name length, extra length
_PADDING_FIELD = 0xD935  # the extra-field id Android's zipalign uses for padding
_HASH_CHUNK = 1 << 24


def _contiguous(array: np.ndarray) -> np.ndarray:
    # Not np.ascontiguousarray: it turns 0-d arrays (scalars such as an n-gram order) into 1-d.
    return np.asarray(array, order="C")


def _digest(array: np.ndarray) -> str:
    return hashlib.sha256(_contiguous(array).data.cast("B")).hexdigest()


def save_model(
    path: str | os.PathLike[str], arrays: dict[str, np.ndarray], meta: dict[str, Any]
) -> Path:
    """Write ``arrays`` and ``meta`` atomically (temp file + rename): no half-written file."""
    path = Path(path)
    for name, array in arrays.items():
        if array.dtype == object:
            raise ValueError(f"array {name!r} has dtype object; model files hold plain arrays only")
    manifest = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "meta": meta,
        "arrays": {
            name: {"dtype": str(a.dtype), "shape": list(a.shape), "sha256": _digest(a)}
            for name, a in arrays.items()
        },
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as raw, zipfile.ZipFile(raw, "w", zipfile.ZIP_STORED) as archive:
            archive.writestr(MANIFEST, json.dumps(manifest, indent=1, sort_keys=True))
            for name, array in arrays.items():
                buffer = io.BytesIO()
                np.save(buffer, _contiguous(array), allow_pickle=False)
                _write_aligned(archive, raw.tell(), f"{name}.npy", buffer.getbuffer())
        os.replace(tmp_name, path)
    except BaseException:
        Path(tmp_name).unlink(missing_ok=True)
        raise
    return path


def load_model(
    path: str | os.PathLike[str], *, mmap: bool = True
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read a model file, verifying format, version and every array's checksum.

    With ``mmap`` (the default), arrays of `MAP_FROM_BYTES` or more in an uncompressed member
    are memory-mapped read-only: no copy is made, pages are read when first touched and are
    shared with every other process that maps the same file. Their checksums are computed from
    plain reads of the file, so verifying does not map pages into this process.
    """
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"{path}: no such model file")
    try:
        archive = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as e:
        raise ModelFileError(f"{path}: not a MotionScribe model file ({e})") from None
    with archive, path.open("rb") as raw:
        try:
            manifest = json.loads(archive.read(MANIFEST))
        except KeyError:
            raise ModelFileError(f"{path}: not a MotionScribe model file (no {MANIFEST})") from None
        except (ValueError, zipfile.BadZipFile, OSError) as e:
            raise ModelFileError(f"{path}: corrupt manifest ({e})") from None
        if not isinstance(manifest, dict) or manifest.get("format") != FORMAT_NAME:
            raise ModelFileError(
                f"{path}: not a MotionScribe model file (format is not {FORMAT_NAME})"
            )
        version = manifest.get("version")
        if not isinstance(version, int) or version > FORMAT_VERSION or version < 1:
            raise ModelFileError(
                f"{path}: model format version {version!r} is not supported "
                f"(this MotionScribe reads version {FORMAT_VERSION}); upgrade MotionScribe"
            )
        if version < OLDEST_READABLE_VERSION:
            raise ModelFileError(
                f"{path}: model format version {version} was written by an older MotionScribe "
                f"whose learner this one no longer runs (it reads version {FORMAT_VERSION}); "
                "train the model again"
            )
        arrays = {}
        for name, info in manifest.get("arrays", {}).items():
            try:
                member = archive.getinfo(f"{name}.npy")
            except KeyError:
                raise ModelFileError(f"{path}: array {name!r} is missing") from None
            try:
                mapped = _mapped_array(path, raw, member) if mmap else None
                if mapped is not None:
                    array, digest = mapped
                else:
                    with archive.open(member) as stream:
                        array = np.load(io.BytesIO(stream.read()), allow_pickle=False)
                    digest = _digest(array)
            except (ValueError, OSError, zipfile.BadZipFile, EOFError, struct.error) as e:
                raise ModelFileError(f"{path}: array {name!r} is corrupt ({e})") from None
            if digest != info.get("sha256"):
                raise ModelFileError(
                    f"{path}: checksum mismatch in array {name!r}: file is corrupt"
                )
            arrays[name] = array
    return arrays, manifest.get("meta", {})


def _write_aligned(archive: zipfile.ZipFile, offset: int, name: str, data: memoryview) -> None:
    """Add ``data`` as an uncompressed member whose bytes start on an `_ALIGN` boundary.

    The padding goes in the local header's extra field (one well-formed field, as zipalign
    does), so every ZIP reader still reads the member.
    """
    info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
    info.compress_type = zipfile.ZIP_STORED
    # zipfile adds a 20-byte ZIP64 field to the local header for members near 4 GiB.
    zip64 = 20 if len(data) * 1.05 > zipfile.ZIP64_LIMIT else 0
    header = _LOCAL_HEADER.size + len(name.encode()) + zip64
    pad = (-(offset + header + 4)) % _ALIGN  # 4: the padding field's own id and size
    info.extra = struct.pack("<HH", _PADDING_FIELD, pad) + b"\0" * pad
    archive.writestr(info, bytes(data))


def _mapped_array(
    path: Path, raw: io.BufferedReader, member: zipfile.ZipInfo
) -> tuple[np.ndarray, str] | None:
    """A read-only memory map of an uncompressed member's array and its SHA-256, or None when
    the member is compressed, small, Fortran-ordered or holds no bytes (read it instead)."""
    if member.compress_type != zipfile.ZIP_STORED or member.file_size < MAP_FROM_BYTES:
        return None
    raw.seek(member.header_offset)
    signature, name_length, extra_length = _LOCAL_HEADER.unpack(raw.read(_LOCAL_HEADER.size))
    if signature != b"PK\x03\x04":
        raise ValueError("bad local header")
    member_start = member.header_offset + _LOCAL_HEADER.size + name_length + extra_length
    raw.seek(member_start)
    major, _minor = np.lib.format.read_magic(raw)
    if major == 1:
        shape, fortran_order, dtype = np.lib.format.read_array_header_1_0(raw)
    elif major in (2, 3):
        shape, fortran_order, dtype = np.lib.format.read_array_header_2_0(raw)
    else:
        raise ValueError(f".npy format version {major} is not supported")
    if dtype.hasobject:
        raise ValueError("object arrays are refused")
    offset = raw.tell()
    n_bytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    if offset + n_bytes > member_start + member.file_size:
        raise ValueError("array runs past its member")
    if fortran_order or n_bytes == 0:
        return None
    digest = hashlib.sha256()
    left = n_bytes
    while left:
        chunk = raw.read(min(left, _HASH_CHUNK))
        if not chunk:
            raise EOFError("file ends inside an array")
        digest.update(chunk)
        left -= len(chunk)
    array = np.asarray(np.memmap(path, dtype=dtype, mode="r", offset=offset, shape=shape))
    return array, digest.hexdigest()
