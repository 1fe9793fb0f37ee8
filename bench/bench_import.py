"""Importing annotations: how long a KIT archive's dry run and commit take, against a plain insert.

Builds a fresh SQLite instance (or PostgreSQL with ``--backend postgresql``) with ``--clips``
short synthetic clips, then a KIT Motion-Language zip of ``--sentences`` sentences per clip
(each motion one whole clip, KIT's layout, no motion files: every clip is matched by name), and
times, in this process:

- the dry run (``commit=false``: read, match, check every sentence, roll back);
- the import (``commit=true``, one transaction);
- the same file again (everything already here);
- the baseline: the same rows (annotator users, segments, sentences, links) inserted with plain
  ORM adds and one commit, no reading, matching or checks.

    python bench/bench_import.py [--clips 200] [--sentences 5] [--backend sqlite]
"""

from __future__ import annotations

import argparse
import io
import json
import sys
import tempfile
import time
import zipfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from sqlalchemy import select  # noqa: E402

from app.annotation.models import Annotation, Segment  # noqa: E402
from app.clips import service as clip_service  # noqa: E402
from app.clips.models import Clip  # noqa: E402
from app.config import Settings  # noqa: E402
from app.db import make_engine, make_session_factory  # noqa: E402
from app.demo.synthetic import DEMO_SENTENCES, make_clip  # noqa: E402
from app.interchange import service as import_service  # noqa: E402
from app.migrate import upgrade  # noqa: E402
from app.users.models import User  # noqa: E402

ACTIONS = sorted(DEMO_SENTENCES)
MANNERS = ("", " slowly", " quickly", " again", " calmly", " twice", " carefully", " gently")


def sentence(phrasings: tuple[str, ...] | list[str], j: int) -> str:
    """The j-th distinct sentence of a clip: a phrasing, and a manner once they run out."""
    return phrasings[j % len(phrasings)] + MANNERS[(j // len(phrasings)) % len(MANNERS)]


def kit_zip(names: list[str], per_clip: int) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for i, name in enumerate(names):
            phrasings = DEMO_SENTENCES[ACTIONS[i % len(ACTIONS)]]
            sentences = [sentence(phrasings, j) for j in range(per_clip)]
            motion_id = name.removesuffix(".bvh")
            archive.writestr(f"{motion_id}_annotations.json", json.dumps(sentences))
            archive.writestr(f"{motion_id}_meta.json", json.dumps({"nb_annotations": per_clip}))
    return buffer.getvalue()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clips", type=int, default=200)
    parser.add_argument("--sentences", type=int, default=5, help="per clip")
    parser.add_argument("--backend", choices=("sqlite", "postgresql"), default="sqlite")
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="bench-import-"))
    if args.backend == "postgresql":
        from tests.utils.databases import fresh_postgres_database

        url = fresh_postgres_database()
        assert url, "PostgreSQL is not reachable"
    else:
        url = f"sqlite:///{folder / 'bench.db'}"
    upgrade(url)
    settings = Settings(data_dir=folder, database_url=url)
    engine = make_engine(url)
    factory = make_session_factory(engine)
    rng = np.random.default_rng(1)
    names = [f"{i:05d}.bvh" for i in range(args.clips)]
    with factory() as session:
        for i, name in enumerate(names):
            clip_service.create_from_upload(
                session=session,
                media_dir=settings.media_dir,
                filename=name,
                data=make_clip(ACTIONS[i % len(ACTIONS)], rng=rng, duration_s=1.0).encode(),
                uploaded_by=None,
            )
    data = kit_zip(names, args.sentences)
    n = args.clips * args.sentences
    options = import_service.ImportOptions(
        format="kit",
        namespace="kit",
        subject_words=settings.subject_words,
        max_chars=settings.sentence_max_chars,
        min_words=settings.sentence_min_words,
    )
    times: dict[str, float] = {}

    def timed(label: str, commit: bool) -> import_service.ImportSummary:
        with factory() as session:
            started = time.perf_counter()
            summary = import_service.import_annotations(
                session=session,
                media_dir=settings.media_dir,
                data=data,
                filename="kit.zip",
                options=options,
                commit=commit,
            )
            times[label] = time.perf_counter() - started
        return summary

    dry = timed("dry run", False)
    done = timed("import (commit)", True)
    again = timed("the same file again", True)
    assert dry.n_sentences == done.n_sentences == n and again.n_sentences_present == n, (
        dry.n_sentences,
        done.n_sentences,
        again.n_sentences_present,
    )
    # The baseline: the same rows added plainly, in one transaction, on clips of their own name.
    with factory() as session:
        clips = {c.name: c for c in session.scalars(select(Clip))}
        started = time.perf_counter()
        user = User(name="plain:unknown", role="annotator", is_active=False)
        session.add(user)
        session.flush()
        for i, name in enumerate(names):
            clip = clips[name]
            phrasings = DEMO_SENTENCES[ACTIONS[i % len(ACTIONS)]]
            segment = Segment(clip_id=clip.id, start_frame=0, end_frame=clip.n_frames)
            segment.annotations = [
                Annotation(
                    clip_id=clip.id,
                    annotator_id=user.id,
                    time_s=0.0,
                    subject="a person",
                    sentence=sentence(phrasings, j),
                )
                for j in range(args.sentences)
            ]
            session.add(segment)
        session.commit()
        times["baseline: plain ORM insert of the same rows"] = time.perf_counter() - started
    engine.dispose()
    base = times["baseline: plain ORM insert of the same rows"]
    print(f"{args.backend}: {args.clips} clips, {n} sentences (KIT layout, matched by name)\n")
    print("| step | s | sentences / s | vs baseline |")
    print("|---|---:|---:|---:|")
    for label, seconds in times.items():
        print(f"| {label} | {seconds:.2f} | {n / seconds:,.0f} | {seconds / base:.1f}x |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
