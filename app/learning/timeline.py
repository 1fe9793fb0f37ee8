"""A long clip as a timeline of motion primitives, each described.

An uploaded clip often holds several motions ("walks, turns around, walks back"). The clip is
first cut where the motion itself suggests a boundary (``app.motion.boundaries``: deep velocity
minima and change points), then pieces are merged while the learner recognises the same motion
on both sides of a cut:

1. every piece gets its most probable symbol (``Describer.symbol_posterior``);
2. neighbouring pieces with the same symbol are merged, and so is a piece shorter than
   ``min_piece_s`` into the neighbour whose symbol explains it better (its HMM log-likelihood per
   frame); merged pieces are recognised again, as more frames can change the answer;
3. repeat until nothing changes; then each piece is described (k sentences, one per meaning).

The cuts that remain are where the recognised motion changes: boundaries come from the motion,
the decision to keep them from the bank's likelihoods.
"""

from __future__ import annotations

from collections.abc import Callable, Container
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from app.motion.boundaries import suggest_boundaries

if TYPE_CHECKING:
    from app.learning.describer import Describer, Description


class Stopped(Exception):
    """The caller's ``stop`` said so: the work was abandoned part-way (nothing is wrong)."""


@dataclass(frozen=True)
class TimelineEntry:
    start_s: float
    end_s: float
    description: Description


def _pieces(n_frames: int, fps: float, min_gap_s: float, features: np.ndarray) -> list[int]:
    """Cut frames: 0, the suggested boundaries, n_frames."""
    cuts = [round(t * fps) for t in suggest_boundaries(features, fps, min_gap_s=min_gap_s)]
    return [0, *[c for c in cuts if 0 < c < n_frames], n_frames]


def describe_timeline(
    describer: Describer,
    features: np.ndarray,
    *,
    k: int = 3,
    subject: str | None = None,
    visible: Container[tuple[str, ...]] | None = None,
    min_piece_s: float = 0.8,
    min_gap_s: float = 0.5,
    stop: Callable[[], bool] | None = None,
) -> list[TimelineEntry]:
    """The clip's motion primitives, in order, each described.

    Parameters
    ----------
    describer : a fitted Describer (its ``fps`` is the features' rate)
    features : array, shape (n_frames, n_features), the whole clip
    visible : only sentences of these meanings (see ``Describer.describe``)
    stop : asked before each recognition; True abandons the work (``Stopped``): a long clip
        takes many, and the caller may have a deadline or have lost its client
    min_piece_s : pieces shorter than this are merged into a neighbour
    min_gap_s : the closest two suggested boundaries may be

    Returns
    -------
    list of TimelineEntry covering [0, n_frames / fps) without gaps
    """
    features = np.asarray(features, dtype=float)
    n = len(features)
    fps = describer.fps
    if n < 2:
        raise ValueError(f"a timeline needs at least 2 frames (got {n})")
    cuts = _pieces(n, fps, min_gap_s, features)
    min_frames = max(2, int(round(min_piece_s * fps)))
    cache: dict[tuple[int, int], tuple[int, float]] = {}

    def check() -> None:
        if stop is not None and stop():
            raise Stopped("the timeline was stopped part-way")

    def recognise(a: int, b: int) -> tuple[int, float]:
        """(most probable symbol, its HMM log-likelihood per frame) of frames [a, b)."""
        if (a, b) not in cache:
            check()
            log_likelihoods, posterior = describer.symbol_posterior(features[a:b])
            best = int(np.argmax(posterior))
            cache[(a, b)] = (best, float(log_likelihoods[best]) / (b - a))
        return cache[(a, b)]

    changed = True
    while changed and len(cuts) > 2:
        changed = False
        spans = list(zip(cuts[:-1], cuts[1:], strict=True))
        symbols = [recognise(a, b)[0] for a, b in spans]
        # 1. Same motion on both sides of a cut: drop the cut.
        for i in range(len(spans) - 1):
            if symbols[i] == symbols[i + 1]:
                cuts.remove(spans[i][1])
                changed = True
                break
        if changed:
            continue
        # 2. A piece too short to stand alone joins the neighbour that explains it better.
        for i, (a, b) in enumerate(spans):
            if b - a >= min_frames:
                continue
            options = []
            if i > 0:
                options.append((recognise(spans[i - 1][0], b)[1], a))
            if i < len(spans) - 1:
                options.append((recognise(a, spans[i + 1][1])[1], b))
            cuts.remove(max(options)[1])
            changed = True
            break
    entries = []
    for a, b in zip(cuts[:-1], cuts[1:], strict=True):
        check()
        description = describer.describe(features[a:b], k, subject=subject, visible=visible)
        entries.append(TimelineEntry(a / fps, b / fps, description))
    return entries
