"""Wall time of `motionscribe describe` from the shell, against floors measured in the same run.

Trains a model on the crowd-kit Bandai pairs (or loads --model), then times, each as a fresh
process with a warm disk cache (one untimed run first), the median over --repeat runs of:

- the floor: the Python interpreter starting and importing numpy;
- ``describe`` of one clip, as shipped (the learner loads without scikit-learn, hmmlearn or
  numba: scoring a small bank runs in numpy);
- the same describe after importing what the learner used to load at start (hmmlearn,
  scikit-learn, numba, scipy.stats), i.e. the cost the lazy imports remove;
- ``describe`` of 10 clips in one call (JSON lines), per clip.

    python bench/bench_describe_cli.py [--data ../shared/data] [--model model.msm] [--repeat 7]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
CLIP = "dataset-1_walk_angry_001.bvh"
EAGER = "import hmmlearn.hmm, sklearn, numba, scipy.stats, scipy.ndimage; "


def timed(command: list[str], repeat: int) -> float:
    subprocess.run(command, check=True, capture_output=True)  # warm the disk cache
    runs = []
    for _ in range(repeat):
        started = time.perf_counter()
        subprocess.run(command, check=True, capture_output=True)
        runs.append(time.perf_counter() - started)
    return statistics.median(runs)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=REPO.parent / "shared" / "data")
    parser.add_argument("--model", type=Path, help="an existing model file (else one is trained)")
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    clips = args.data / "bandai-1"
    python = sys.executable
    with tempfile.TemporaryDirectory() as tmp:
        model = args.model
        if model is None:
            model = Path(tmp) / "crowd.msm"
            subprocess.run(
                [python, "-m", "app.cli", "train", "--clips", str(clips), "--annotations",
                 str(args.data / "crowd-kit" / "bandai-1-pairs.csv"), "--out", str(model), "-q",
                 "--jobs", "2"],
                check=True, cwd=REPO,
            )  # fmt: skip
        one = [str(clips / CLIP)]
        ten = [str(p) for p in sorted(clips.glob("dataset-1_*_angry_001.bvh"))[:10]]
        describe = [python, "-m", "app.cli", "describe", str(model)]
        eager = [
            python, "-c", EAGER + "import sys; from app.cli.main import main; "
            f"sys.exit(main(['describe', {str(model)!r}, {one[0]!r}]))",
        ]  # fmt: skip
        rows = [
            ("interpreter + numpy (floor)", timed([python, "-c", "import numpy"], args.repeat), 1),
            ("describe 1 clip", timed(describe + one, args.repeat), 1),
            ("describe 1 clip, old eager imports", timed(eager, args.repeat), 1),
            (f"describe {len(ten)} clips in one call", timed(describe + ten + ["--json"], 3), 10),
        ]
    floor = rows[0][1]
    print("| run | wall s (median) | per clip s | ratio to floor |")
    print("|---|---|---|---|")
    for name, seconds, n in rows:
        print(f"| {name} | {seconds:.3f} | {seconds / n:.3f} | {seconds / floor:.1f}x |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
