"""Build a pairs.csv for the Bandai-Namco Research Motion dataset 1 from its file names.

The dataset has no sentences, only file names ``dataset-1_{action}_{style}_{id}.bvh``. We stand in
for a crowd: each clip gets sentences from ``--annotators`` simulated annotators. As crowds do for
short motions, most converge on one plain wording: with probability ``--agreement`` an annotator
writes the action's first phrasing with the subject "a person"; otherwise they pick any subject
word and phrasing, and one time in three add an adverb for the style. The split column holds
out whole styles (a style is one recording session of the actor), which is the validation the
prototype found honest. The
``label`` column (the action) is used only to score symbol recognition, never for training.

    python scripts/build_pairs_bandai.py ../shared/data/bandai-1 -o bandai-pairs.csv
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

import numpy as np

from app.training.dataset import write_pairs

ACTION_PHRASES: dict[str, tuple[str, ...]] = {
    "walk": ("walks forward", "is walking forward", "walks straight ahead"),
    "run": ("runs forward", "is running", "jogs forward"),
    "dash": ("sprints forward", "dashes forward", "runs forward fast"),
    "walk-back": ("walks backward", "is walking backwards", "steps backwards"),
    "walk-left": ("walks to the left", "steps sideways to the left", "walks left"),
    "walk-right": ("walks to the right", "steps sideways to the right", "walks right"),
    "bow": ("bows", "bows politely", "bends forward and bows"),
    "bye": ("waves goodbye", "waves a hand", "waves one hand goodbye"),
    "byebye": ("waves both hands", "waves goodbye with both hands", "waves both arms"),
    "guide": ("points the way", "guides someone with a hand", "shows the way with a hand"),
    "respond": ("responds with a gesture", "answers with a nod", "responds to someone"),
    "call": ("calls someone over", "beckons someone", "waves someone over"),
    "kick": ("kicks", "kicks with the right leg", "kicks forward"),
    "punch": ("punches", "throws a punch", "punches forward"),
    "slash": ("slashes with a sword", "swings a sword", "slashes downward"),
    "dance-short": ("dances", "is dancing", "dances in place"),
    "dance-long": ("dances", "is dancing", "dances for a while"),
}

STYLE_ADVERBS: dict[str, str] = {
    "normal": "",
    "happy": "happily",
    "sad": "sadly",
    "angry": "angrily",
    "proud": "proudly",
    "not-confident": "timidly",
    "masculinity": "in a masculine way",
    "feminine": "in a feminine way",
    "childish": "like a child",
    "old": "like an old person",
    "tired": "wearily",
    "active": "energetically",
    "musical": "like in a musical",
    "giant": "like a giant",
    "chimpira": "like a thug",
}

SUBJECTS = ("a person", "a person", "he", "someone")
TEST_STYLES = ("angry", "old", "childish", "feminine")
FILE_NAME = re.compile(
    r"^dataset-(?P<dataset>\d+)_(?P<action>[a-z-]+)_(?P<style>[a-z-]+)_(?P<take>\d+)\.bvh$"
)


def phrases_of(action: str) -> tuple[str, ...]:
    """The phrasings of an action; an action we have none for is named by its words."""
    if action in ACTION_PHRASES:
        return ACTION_PHRASES[action]
    words = action.replace("-", " ")
    return (f"does a {words} motion", f"performs a {words}")


def adverb_of(style: str) -> str:
    return STYLE_ADVERBS.get(style, f"in a {style.replace('-', ' ')} way")


def sentences_for(
    action: str, style: str, n_annotators: int, agreement: float, rng: np.random.Generator
) -> list[str]:
    phrases = phrases_of(action)
    adverb = adverb_of(style)
    sentences = []
    for _ in range(n_annotators):
        if rng.random() < agreement:
            sentences.append(f"A person {phrases[0]}.")
            continue
        subject = SUBJECTS[rng.integers(len(SUBJECTS))]
        phrase = phrases[rng.integers(len(phrases))]
        sentence = f"{subject} {phrase}"
        if adverb and rng.random() < 1 / 3:
            sentence += f" {adverb}"
        sentences.append(sentence[0].upper() + sentence[1:] + ".")
    return sentences


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data_dir", type=Path, help="folder holding dataset-N_*.bvh")
    parser.add_argument("-o", "--out", type=Path, required=True, help="pairs.csv to write")
    parser.add_argument("--annotators", type=int, default=4, help="sentences per clip")
    parser.add_argument("--agreement", type=float, default=0.5, help="share of plain wordings")
    parser.add_argument("--seed", type=int, default=2015)
    parser.add_argument(
        "--test-styles", default=",".join(TEST_STYLES), help="comma-separated styles to hold out"
    )
    args = parser.parse_args(argv)
    test_styles = {s.strip() for s in args.test_styles.split(",") if s.strip()}

    rng = np.random.default_rng(args.seed)
    rows = []
    for path in sorted(args.data_dir.glob("dataset-*_*.bvh")):
        match = FILE_NAME.match(path.name)
        if not match:
            print(f"skipping {path.name}: unknown name pattern or action", file=sys.stderr)
            continue
        action, style = match["action"], match["style"]
        split = "test" if style in test_styles else "train"
        for i, sentence in enumerate(
            sentences_for(action, style, args.annotators, args.agreement, rng)
        ):
            subject = sentence.split(" ")[0].lower()
            subject = "a person" if subject == "a" else subject
            rows.append(
                {
                    "clip": path.name,
                    "start_s": "",
                    "end_s": "",
                    "sentence": sentence,
                    "annotator": f"sim-{i + 1}",
                    "subject": subject,
                    "time_s": "0.0",
                    "split": split,
                    "label": action,
                }
            )
    if not rows:
        print(f"no dataset-N_*.bvh files in {args.data_dir}", file=sys.stderr)
        return 1
    write_pairs(args.out, rows)
    print(f"wrote {len(rows)} rows for {len(rows) // args.annotators} clips to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
