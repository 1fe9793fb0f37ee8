"""Every hyperparameter of the learner (`DescriberConfig`), the named presets, and their check.

Two presets: ``paper`` is the 2015 method (a symbol per segment, bigram without an end token,
hard recognition, the k-best search alone); ``default`` is our best (symbols pooled from
agreeing sentences, normalised features, Kneser-Ney trigram with an end token and length
normalisation, soft recognition, and the training sentences of the recognised symbols as extra
candidates).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from app.learning.grouping import GROUPINGS
from app.learning.hmm_bank import TOPOLOGIES
from app.learning.phrasing import DEFAULT_SUBJECT_SEEDS
from app.learning.recognition import RECOGNITIONS


@dataclass(frozen=True)
class DescriberConfig:
    """Every hyperparameter of the learner; ``PRESETS`` holds the named ones."""

    name: str = "default"
    # Features ahead of the HMMs.
    remove_sequence_mean: bool = False  # helped the prototype's data, hurt ours (docs/accuracy.md)
    pca_components: int | None = 24
    # "pca": whitened principal directions; "discriminant": the directions that tell the motion
    # symbols apart (normalise.DiscriminantProjection).
    front_end: str = "discriminant"
    discriminant_shrinkage: float = 0.1
    # Append turn and travel since the segment's first frame (motion.descriptors.trajectory).
    trajectory: bool = True
    # Motion symbols (grouping.py): "per-segment" (paper), "sentences", "words-motion".
    grouping: str = "words-motion"
    grouping_threshold: float = 0.6  # "sentences" only
    split_alpha: float = 0.01  # "words-motion": significance of a split
    split_word_share: float = 1.0 / 3.0  # share of a segment's sentences that use the word
    split_min_side: int = 3  # segments each side of a split keeps
    # Moderated motion tests (grouping.py): pseudo degrees of freedom of the usual within-symbol
    # spread; 0 = plain t-tests, which cannot tell two single segments apart.
    split_prior_df: float = 0.0
    # Subject phrases the task uses; the crowd's own are learnt from these (phrasing.py).
    subject_seeds: tuple[str, ...] = DEFAULT_SUBJECT_SEEDS
    # HMM bank: "left-to-right" (the paper's), "left-to-right-skip" or "ergodic".
    topology: str = "left-to-right"
    n_states: int = 10
    n_iter: int = 15
    # Baum-Welch iterations for a symbol warm-started from an earlier model (Describer.fit's
    # warm_start): it starts near where it will end.
    warm_iter: int = 3
    # Variance floor in the front end's units (unit variance over the training frames): a broad
    # floor stops states fitted to a few performances from being overconfident on new ones.
    min_covar: float = 1.0
    # Recognition runs the forward pass only for the symbols the bank's prefilter ranks in the
    # top `shortlist` (HMMBank.prefilter: best emission path over a few frames); the rest are
    # not candidates. Only banks of at least `prefilter_from` symbols (and more than
    # `shortlist`) are prefiltered: below ~2,000 symbols the prefilter and the shortlist's
    # forward pass cost more than scoring every symbol (docs/performance.md). 0 turns it off.
    shortlist: int = 500
    prefilter_from: int = 3000
    # The prefilter merges each symbol's states into this many groups (HMMBank.prefilter's
    # `states`: ~states / n_states of its cost, an approximation of its bound); 0 keeps all.
    # Off: merged states dropped the best symbol of 9-46 of 60 clips played faster or slower
    # than their segment, where every state kept dropped none (docs/performance.md).
    prefilter_states: int = 0
    # Motion language module.
    n_latent: int = 30
    latent_iter: int = 200
    # Natural language module.
    ngram_order: int = 3
    smoothing: str = "kneser_ney"
    end_token: bool = True
    # Recognition (recognition.py): "hmm", "descriptor" or "fused" (rank fusion of both).
    recognition: str = "fused"
    # "fused" only: a third expert, the nearest training segments in MiniRocket's embedding
    # (recognition.RocketExpert), ranked beside the HMMs and the descriptors.
    rocket_expert: bool = False
    # Clip-grouped folds that fit the probability temperature T of softmax(T * fused ranks);
    # 0 keeps T = 1. Folds of the training clips share their recording sessions, so the fitted T
    # trusted the HMMs too much on new sessions: T = 1 was better calibrated on every dev set
    # (docs/accuracy.md), and training is 4x cheaper without the folds.
    calibration_folds: int = 0
    # Sentences: "consensus" ranks what the crowd said for the recognised symbols;
    # "search" is eq. (26) (with the symbols' training sentences as extra candidates when
    # use_training_sentences), the paper's and our previous default.
    sentences: str = "consensus"
    soft_recognition: bool = True
    n_mix_symbols: int = 5
    posterior_scale: float = 1.0  # "search": weights ~ exp(scale * per-frame log-lik. gap)
    use_training_sentences: bool = True
    retrieval_weight: float = 1.0
    min_words: int = 0
    max_words: int = 20
    length_normalise: bool = True
    # Session-grouped folds inside the training set that fit the meaning probabilities
    # (meanings.MeaningCalibration); 0 shows the uncalibrated evidence.
    probability_folds: int = 5
    # Describe says "not sure" when the top sentence is less likely right than this, or when
    # the second contradicts it (another symbol's meaning) and is within this margin of it.
    sure_probability: float = 0.5
    contradiction_margin: float = 0.1
    # "consensus" with the descriptor model: spread each probable symbol's mass over its
    # training segments by closeness to the motion, as sharply as held-out groups say
    # (neighbours.py); off: every segment of a symbol weighs the same.
    within_symbol_neighbours: bool = True
    # With the neighbours and the probability folds: the nearest training segments of any
    # symbol vote on the symbol beside the recognisers, with the share of the posterior
    # (neighbours.ANYWHERE_SHARES) under which the held-out folds' segments' own symbols are
    # likeliest; off (or without folds): the recognisers alone.
    anywhere_vote: bool = True
    # With the neighbours: the meaning calibration also reads how close the motion is to the
    # top symbol's nearest training segment.
    calibration_closeness: bool = False
    # "consensus": rank and write meanings by their usual whole sentence, the chance that a crowd
    # member would write it word for word (meanings.MeaningTable.rank); off: by the chance of
    # the meaning in any wording, written with its most common rest and that rest's subject.
    rank_by_wording: bool = True

    def replace(self, **changes: Any) -> DescriberConfig:
        return dataclasses.replace(self, **changes)


PRESETS: dict[str, DescriberConfig] = {
    "paper": DescriberConfig(
        name="paper",
        remove_sequence_mean=False,
        pca_components=None,
        front_end="pca",
        trajectory=False,
        min_covar=1e-3,
        n_states=20,
        grouping="per-segment",
        ngram_order=2,
        smoothing="mle",
        end_token=False,
        recognition="hmm",
        calibration_folds=0,
        sentences="search",
        soft_recognition=False,
        n_mix_symbols=1,
        use_training_sentences=False,
        min_words=3,
        length_normalise=False,
    ),
    # The default before symbols came from words and motion (2026-12-14): TF-IDF sentence groups
    # cut at 0.6, whitened PCA, HMMs alone, eq. (26) search with the training sentences.
    "sentence-groups": DescriberConfig(
        name="sentence-groups",
        front_end="pca",
        trajectory=False,
        grouping="sentences",
        n_states=20,
        min_covar=2.0,
        recognition="hmm",
        calibration_folds=0,
        sentences="search",
        n_mix_symbols=3,
    ),
    "default": DescriberConfig(),
}
FRONT_ENDS = frozenset({"pca", "discriminant"})
SENTENCE_METHODS = frozenset({"consensus", "search"})


def check_config(config: DescriberConfig) -> None:
    if config.front_end not in FRONT_ENDS:
        raise ValueError(
            f"front_end must be one of {sorted(FRONT_ENDS)} (got {config.front_end!r})"
        )
    if config.recognition not in RECOGNITIONS:
        raise ValueError(
            f"recognition must be one of {sorted(RECOGNITIONS)} (got {config.recognition!r})"
        )
    if config.sentences not in SENTENCE_METHODS:
        raise ValueError(
            f"sentences must be one of {sorted(SENTENCE_METHODS)} (got {config.sentences!r})"
        )
    if config.topology not in TOPOLOGIES:
        raise ValueError(f"topology must be one of {sorted(TOPOLOGIES)} (got {config.topology!r})")
    if config.grouping not in GROUPINGS:
        raise ValueError(f"grouping must be one of {sorted(GROUPINGS)} (got {config.grouping!r})")
    if isinstance(config.shortlist, bool) or not (
        isinstance(config.shortlist, int) and config.shortlist >= 0
    ):
        raise ValueError(f"shortlist must be an int >= 0 (got {config.shortlist!r})")
    if isinstance(config.prefilter_from, bool) or not (
        isinstance(config.prefilter_from, int) and config.prefilter_from >= 0
    ):
        raise ValueError(f"prefilter_from must be an int >= 0 (got {config.prefilter_from!r})")
    if isinstance(config.prefilter_states, bool) or not (
        isinstance(config.prefilter_states, int) and config.prefilter_states >= 0
    ):
        raise ValueError(f"prefilter_states must be an int >= 0 (got {config.prefilter_states!r})")
    if not (isinstance(config.split_prior_df, int | float) and config.split_prior_df >= 0):
        raise ValueError(f"split_prior_df must be a number >= 0 (got {config.split_prior_df!r})")
