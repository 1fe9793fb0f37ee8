"""Build a pairs.csv for the CMU clips in ../shared/data/cmu from CMU's own descriptions.

CMU describes each trial in a few words ("walk", "basketball - forward dribble", "dance - small
jetes, pirouette"). We turn each description into the sentences annotators would write for the
whole clip: the description's head phrase becomes "<subject> <verb phrase>" in a few phrasings
(RULES below, first match wins); with probability ``--agreement`` an annotator writes the plain
first phrasing with "a person", as crowds mostly do. The CMU wording is kept in a `description`
column. The split
column holds out subject 7 (a subject is one recording session), whose walks are also walked by
subjects 2, 5 and 6. Its slow and brisk walks, which no other subject performs, are left out: in
training they would leak the held-out session (its normal walks were recognised as its own slow
walks), and as tests they could not be right.

    python scripts/build_pairs_cmu.py ../shared/data/cmu -o cmu-pairs.csv
"""

from __future__ import annotations

import argparse
import csv
import re
import sys
from pathlib import Path

import numpy as np

from app.training.dataset import write_pairs

# (pattern on the lower-cased description, phrasings); first match wins.
RULES: tuple[tuple[str, tuple[str, ...]], ...] = (
    (r"^slow walk", ("walks slowly", "is walking slowly", "walks forward slowly")),
    (r"^brisk walk", ("walks briskly", "walks quickly", "walks forward quickly")),
    (
        r"^walk on uneven",
        ("walks on uneven ground", "walks over uneven terrain", "walks carefully"),
    ),
    (r"^walk", ("walks forward", "is walking", "walks straight ahead")),
    (r"^run", ("runs forward", "jogs forward", "is running")),
    (r"^jump", ("jumps and balances", "jumps forward", "jumps and lands")),
    (r"^punch", ("punches", "throws punches", "strikes with the fists")),
    (r"^bend over", ("bends over and picks something up", "bends down and scoops something up")),
    (r"^swordplay", ("plays with a sword", "fights with a sword", "swings a sword")),
    (r"^wash", ("washes himself", "is washing", "washes his body")),
    (r"^dance", ("dances", "is dancing ballet", "dances ballet")),
    (r"^basketball.*backward", ("dribbles a ball backward", "dribbles a basketball backwards")),
    (r"^basketball.*sideways", ("dribbles a ball sideways", "dribbles a basketball to the side")),
    (r"^basketball.*shoot", ("dribbles and shoots a ball", "shoots a basketball")),
    (r"^basketball.*turn", ("dribbles a ball and turns", "dribbles a basketball and turns")),
    (r"^basketball", ("dribbles a ball forward", "dribbles a basketball forward")),
    (r"^playground.*climb", ("climbs on a playground", "climbs on the playground")),
    (r"^playground", ("jumps forward on a playground", "plays on the playground")),
)
SUBJECTS = ("a person", "a person", "he", "someone")
FILE_NAME = re.compile(r"^(?P<subject>\d+)_(?P<trial>\d+)\.bvh$")


def phrases_for(description: str) -> tuple[str, ...]:
    text = description.lower().strip()
    for pattern, phrases in RULES:
        if re.search(pattern, text):
            return phrases
    return (f"performs {text}",)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data_dir", type=Path, help="folder with NNN_MM.bvh and descriptions.csv")
    parser.add_argument("-o", "--out", type=Path, required=True, help="pairs.csv to write")
    parser.add_argument("--annotators", type=int, default=4, help="sentences per clip")
    parser.add_argument("--agreement", type=float, default=0.5, help="share of plain wordings")
    parser.add_argument("--seed", type=int, default=2015)
    args = parser.parse_args(argv)

    descriptions_path = args.data_dir / "descriptions.csv"
    if not descriptions_path.is_file():
        print(f"{descriptions_path} not found", file=sys.stderr)
        return 1
    with descriptions_path.open(newline="") as f:
        descriptions = {
            (int(r["Subject"]), int(r["Trial #"])): r["Motion Description"]
            for r in csv.DictReader(f)
        }
    clips = []
    for path in sorted(args.data_dir.glob("*.bvh")):
        match = FILE_NAME.match(path.name)
        key = (int(match["subject"]), int(match["trial"])) if match else None
        if key is None or key not in descriptions:
            print(f"skipping {path.name}: no description", file=sys.stderr)
            continue
        clips.append((path.name, key[0], descriptions[key], phrases_for(descriptions[key])))

    # Clips of the held-out subject are tested only if another subject performs the same action.
    subjects_by_phrases: dict[tuple[str, ...], set[int]] = {}
    for _, subject, _, phrases in clips:
        subjects_by_phrases.setdefault(phrases, set()).add(subject)
    test_subjects = {7}

    rng = np.random.default_rng(args.seed)
    rows = []
    for name, subject, description, phrases in clips:
        shared = len(subjects_by_phrases[phrases]) > 1
        if subject in test_subjects and not shared:
            continue
        split = "test" if subject in test_subjects else "train"
        for i in range(args.annotators):
            if rng.random() < args.agreement:
                who, sentence = "a person", f"a person {phrases[0]}"
            else:
                who = SUBJECTS[rng.integers(len(SUBJECTS))]
                sentence = f"{who} {phrases[rng.integers(len(phrases))]}"
            rows.append(
                {
                    "clip": name,
                    "start_s": "",
                    "end_s": "",
                    "sentence": sentence[0].upper() + sentence[1:] + ".",
                    "annotator": f"sim-{i + 1}",
                    "subject": who,
                    "time_s": "0.0",
                    "split": split,
                    "label": phrases[0],
                    "description": description,
                }
            )
    write_pairs(args.out, rows)
    print(f"wrote {len(rows)} rows for {len(clips)} clips to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
