"""What the import command reads and prints: a file or folder as bytes, a summary as lines."""

from __future__ import annotations

import io
import zipfile
from pathlib import Path

from app.errors import InvalidInput
from app.interchange.service import ImportSummary

MAX_LISTED = 20  # refused rows and unmatched clips printed; the rest are counted


def read_path(path: Path) -> bytes:
    """A file's bytes, or a folder's files as an in-memory zip (the layout kept)."""
    if path.is_file():
        return path.read_bytes()
    if not path.is_dir():
        raise InvalidInput(f"{path} is neither a file nor a folder")
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_STORED) as archive:
        for file in sorted(p for p in path.rglob("*") if p.is_file()):
            archive.write(file, file.relative_to(path).as_posix())
    return buffer.getvalue()


def summary_lines(summary: ImportSummary) -> list[str]:
    """What an import did (or, in a dry run, would do), then the rows it refused."""
    verb = "imported" if summary.committed else "dry run, nothing written"
    lines = [f"{summary.filename} ({summary.format}): {verb}"]
    rows = [
        ("clips matched", len(summary.clips_matched)),
        ("clips created from the archive", len(summary.clips_created)),
        ("clips unmatched", len(summary.clips_unmatched)),
        ("sentences new", summary.n_sentences),
        ("sentences already here", summary.n_sentences_present),
        ("segments new", summary.n_segments),
        ("segments already here", summary.n_segments_present),
        ("links new", summary.n_links),
        ("annotators new", len(summary.annotators)),
        ("rows refused", summary.n_refused),
    ]
    width = max(len(label) for label, _ in rows)
    lines += [f"  {label:<{width}}  {value}" for label, value in rows]
    if summary.clips_unmatched:
        lines.append("unmatched clips: " + ", ".join(summary.clips_unmatched[:MAX_LISTED]))
    lines += [f"  refused {r.where}: {r.reason}" for r in summary.refused[:MAX_LISTED]]
    if summary.n_refused > MAX_LISTED:
        lines.append(f"  ... and {summary.n_refused - MAX_LISTED} more refused rows")
    if not summary.committed:
        lines.append("run again with --commit to import (all of it, in one transaction)")
    return lines
