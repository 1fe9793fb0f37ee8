"""Generated demo data for people without motion capture at hand: clips and crowd-like sentences."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from app.demo.synthetic import DEMO_SENTENCES, make_clip
from app.training.dataset import write_pairs

SUBJECTS = ("a person", "he", "someone")


def write_demo_dataset(out: Path, *, n_clips_per_action: int = 6, seed: int = 0) -> Path:
    """Write ``out/clips/*.bvh`` and ``out/pairs.csv`` (3 sentences a clip); return the CSV."""
    rng = np.random.default_rng(seed)
    clips_dir = out / "clips"
    clips_dir.mkdir(parents=True, exist_ok=True)
    rows = []
    for action in sorted(DEMO_SENTENCES):
        for take in range(1, n_clips_per_action + 1):
            name = f"{action}_{take:02d}.bvh"
            (clips_dir / name).write_text(make_clip(action, rng=rng))
            phrasings = DEMO_SENTENCES[action]
            for annotator in range(3):
                rows.append(
                    {
                        "clip": name,
                        "start_s": "",
                        "end_s": "",
                        "sentence": phrasings[int(rng.integers(len(phrasings)))],
                        "annotator": f"demo-{annotator + 1}",
                        "subject": "",
                        "time_s": "0.0",
                        "split": "test" if take == n_clips_per_action else "train",
                        "label": action,
                    }
                )
    pairs = out / "pairs.csv"
    write_pairs(pairs, rows)
    return pairs


def write_demo_queries(out: Path, *, seed: int = 1) -> dict[str, Path]:
    """One fresh clip per action, never seen in training, to describe."""
    rng = np.random.default_rng(seed)
    queries = out / "queries"
    queries.mkdir(parents=True, exist_ok=True)
    paths = {}
    for action in sorted(DEMO_SENTENCES):
        path = queries / f"new_{action}.bvh"
        path.write_text(make_clip(action, rng=rng))
        paths[action] = path
    return paths
