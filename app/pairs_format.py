"""The pairs format (README "The pairs format"): one CSV row per (segment, sentence), the format
that training and evaluation read (`app.training.dataset.read_pairs`) and that the admin
export and the database's pairs are written in (`app.annotation.pair_rows`,
`app.export.service`). Its columns, and the one writer, which neutralises cells a spreadsheet
would run as formulas (`restore_cell` undoes it on reading).
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Iterator, Mapping, Sequence

REQUIRED_COLUMNS = ("clip", "start_s", "end_s", "sentence")
OPTIONAL_COLUMNS = (
    "annotator",
    "subject",
    "time_s",
    "split",
    "label",
    "session",
    "provenance",
    "draft_model",
)
# The learner's columns a database export writes first, in this order.
LEARNER_COLUMNS = (*REQUIRED_COLUMNS, "annotator", "subject", "time_s")

# A cell starting with one of these is run as a formula by spreadsheets (OWASP CSV injection):
# "|" starts a DDE call in older Excel; the full-width forms are read as their ASCII ones.
FORMULA_PREFIXES = ("=", "+", "-", "@", "\t", "\r", "|", "\uff1d", "\uff0b", "\uff0d", "\uff20")


def neutralise_cell(value: str) -> str:
    """``value`` with one ``'`` in front when a spreadsheet would run it as a formula.

    Values made of quotes before such a character get one more quote too, so that
    ``restore_cell(neutralise_cell(v)) == v`` for every string.
    """
    return "'" + value if value.lstrip("'").startswith(FORMULA_PREFIXES) else value


def restore_cell(value: str) -> str:
    """Undo ``neutralise_cell``: drop the one quote it adds; other values are unchanged."""
    if value.startswith("'") and value[1:].lstrip("'").startswith(FORMULA_PREFIXES):
        return value[1:]
    return value


# Cells typed by people: a spreadsheet could run them as formulas (see neutralise_cell).
TEXT_COLUMNS = frozenset({"sentence", "annotator", "subject", "clip_name"})


def pairs_csv(
    records: Iterable[Mapping[str, object]],
    columns: Sequence[str],
    *,
    chunk_rows: int = 500,
    lineterminator: str = "\r\n",
) -> Iterator[str]:
    """The pairs CSV text, header first, in chunks of ``chunk_rows`` rows (for streaming).

    Cells of ``TEXT_COLUMNS`` are neutralised against spreadsheet formulas; ``read_pairs``
    restores them. Keys outside ``columns`` are an error (a typo would drop a column).
    """
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(columns), lineterminator=lineterminator)
    writer.writeheader()
    for n, record in enumerate(records, start=1):
        writer.writerow(
            {
                key: neutralise_cell(str(value)) if key in TEXT_COLUMNS else value
                for key, value in record.items()
            }
        )
        if n % chunk_rows == 0:
            yield buffer.getvalue()
            buffer.seek(0)
            buffer.truncate()
    yield buffer.getvalue()
