"""The model file: one versioned, checksummed archive of plain arrays and a JSON manifest.

Layout: a ZIP archive (the ``.npz`` container) holding ``manifest.json`` and one ``.npy`` per array.
Arrays are loaded with ``allow_pickle=False`` and the manifest with ``json``, so opening a model
file from a stranger cannot run code. The manifest records a SHA-256 of every array's bytes;
any mismatch, a missing member, a foreign file or a newer format version is refused.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from app.errors import ModelFileError

FORMAT_NAME = "motionscribe-model"
# 2: symbols from words and motion, a discriminant front end, the descriptor model and the
# crowd's phrases per symbol (a version-1 file lacks them: retrain).
FORMAT_VERSION = 2
MANIFEST = "manifest.json"


def _contiguous(array: np.ndarray) -> np.ndarray:
    # Not np.ascontiguousarray: it turns 0-d arrays (scalars such as an n-gram order) into 1-d.
    return np.asarray(array, order="C")


def _digest(array: np.ndarray) -> str:
    return hashlib.sha256(_contiguous(array).tobytes()).hexdigest()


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
        with os.fdopen(fd, "wb") as raw, zipfile.ZipFile(raw, "w", zipfile.ZIP_DEFLATED) as archive:
            archive.writestr(MANIFEST, json.dumps(manifest, indent=1, sort_keys=True))
            for name, array in arrays.items():
                buffer = io.BytesIO()
                np.save(buffer, _contiguous(array), allow_pickle=False)
                archive.writestr(f"{name}.npy", buffer.getvalue())
        os.replace(tmp_name, path)
    except BaseException:
        Path(tmp_name).unlink(missing_ok=True)
        raise
    return path


def load_model(path: str | os.PathLike[str]) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read a model file, verifying format, version and every array's checksum."""
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"{path}: no such model file")
    try:
        archive = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as e:
        raise ModelFileError(f"{path}: not a MotionScribe model file ({e})") from None
    with archive:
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
        if version < FORMAT_VERSION:
            raise ModelFileError(
                f"{path}: model format version {version} was written by an older MotionScribe "
                f"whose learner this one no longer runs (it reads version {FORMAT_VERSION}); "
                "train the model again"
            )
        arrays = {}
        for name, info in manifest.get("arrays", {}).items():
            try:
                with archive.open(f"{name}.npy") as member:
                    array = np.load(io.BytesIO(member.read()), allow_pickle=False)
            except KeyError:
                raise ModelFileError(f"{path}: array {name!r} is missing") from None
            except (ValueError, OSError, zipfile.BadZipFile, EOFError) as e:
                raise ModelFileError(f"{path}: array {name!r} is corrupt ({e})") from None
            if _digest(array) != info.get("sha256"):
                raise ModelFileError(
                    f"{path}: checksum mismatch in array {name!r}: file is corrupt"
                )
            arrays[name] = array
    return arrays, manifest.get("meta", {})
