"""The whole learner: motion features in, ranked sentences out.

``fit_describer`` trains every module from (segment features, sentences) pairs; a ``Describer``
recognises the motion symbol(s) of a new segment and searches the k most likely sentences. Two
presets: ``paper`` is the 2015 method (a symbol per segment, bigram without an end token, hard
recognition, the k-best search alone); ``default`` is our best (symbols pooled from agreeing
sentences, normalised features, Kneser-Ney trigram with an end token and length normalisation,
soft recognition, and the training sentences of the recognised symbols as extra candidates).
"""

from __future__ import annotations

import dataclasses
import logging
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.learning.grouping import group_segments
from app.learning.hmm_bank import HMMBank
from app.learning.latent import MotionLanguageModel
from app.learning.ngram import NGramModel
from app.learning.normalise import PoseNormaliser
from app.learning.search import ScoredSentence, k_best_sentences, rerank_candidates
from app.learning.text import Vocabulary, tokenize

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DescriberConfig:
    """Every hyperparameter of the learner; ``PRESETS`` holds the two named ones."""

    name: str = "default"
    # Features ahead of the HMMs.
    remove_sequence_mean: bool = False  # helped the prototype's data, hurt ours (docs/accuracy.md)
    pca_components: int | None = 24
    # Motion symbols.
    grouping: str = "sentences"  # "per-segment" (paper) or "sentences"
    grouping_threshold: float = 0.6
    # HMM bank.
    n_states: int = 20
    n_iter: int = 15
    # Variance floor in whitened units: a broad floor stops states fitted to one session's
    # performances from being overconfident on another session's (docs/accuracy.md).
    min_covar: float = 2.0
    # Motion language module.
    n_latent: int = 30
    latent_iter: int = 200
    # Natural language module.
    ngram_order: int = 3
    smoothing: str = "kneser_ney"
    end_token: bool = True
    # Recognition and generation.
    soft_recognition: bool = True
    n_mix_symbols: int = 3
    posterior_scale: float = 1.0  # weights ~ exp(scale * per-frame log-likelihood gap)
    use_training_sentences: bool = True
    retrieval_weight: float = 1.0
    min_words: int = 0
    max_words: int = 20
    length_normalise: bool = True

    def replace(self, **changes: Any) -> DescriberConfig:
        return dataclasses.replace(self, **changes)


PRESETS: dict[str, DescriberConfig] = {
    "paper": DescriberConfig(
        name="paper",
        remove_sequence_mean=False,
        pca_components=None,
        min_covar=1e-3,
        grouping="per-segment",
        ngram_order=2,
        smoothing="mle",
        end_token=False,
        soft_recognition=False,
        n_mix_symbols=1,
        use_training_sentences=False,
        min_words=3,
        length_normalise=False,
    ),
    "default": DescriberConfig(),
}


@dataclass(frozen=True)
class Description:
    """Result of describing one segment."""

    sentences: list[tuple[str, float]]  # (text, score), best first
    symbols: list[tuple[int, float]]  # (symbol, log-likelihood), best first
    weights: list[float]  # posterior weight of each listed symbol


class Describer:
    """A fitted learner. Build it with ``fit_describer`` or ``Describer.from_arrays``."""

    def __init__(
        self,
        config: DescriberConfig,
        normaliser: PoseNormaliser,
        bank: HMMBank,
        language: MotionLanguageModel,
        ngram: NGramModel,
        vocabulary: Vocabulary,
        symbol_sentences: list[Counter[tuple[int, ...]]],
        symbol_segments: list[list[int]],
    ) -> None:
        self.config = config
        self.normaliser = normaliser
        self.bank = bank
        self.language = language
        self.ngram = ngram
        self.vocabulary = vocabulary
        self.symbol_sentences = symbol_sentences
        self.symbol_segments = symbol_segments
        self._log_word_given_symbol = language.log_word_given_symbol()

    @property
    def n_symbols(self) -> int:
        return len(self.symbol_sentences)

    def symbol_log_likelihoods(self, features: np.ndarray) -> np.ndarray:
        """log P(segment | symbol) for every symbol, shape (n_symbols,)."""
        return self.bank.score(self.normaliser.transform(features))

    def symbol_weights(
        self, log_likelihoods: np.ndarray, n_frames: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """The symbols used for generation and their weights (summing to 1), best first."""
        order = np.argsort(-log_likelihoods, kind="stable")
        if not self.config.soft_recognition:
            return order[:1], np.ones(1)
        top = order[: self.config.n_mix_symbols]
        # HMM log-likelihoods grow with length and are overconfident; compare them per frame.
        gap = (log_likelihoods[top] - log_likelihoods[top[0]]) / max(n_frames, 1)
        weights = np.exp(self.config.posterior_scale * gap)
        return top, weights / weights.sum()

    def describe(self, features: np.ndarray, k: int = 5) -> Description:
        """Top-k sentences for one segment's features, shape (n_frames, n_features)."""
        if k < 1:
            raise ValueError(f"k must be at least 1 (got {k})")
        log_likelihoods = self.symbol_log_likelihoods(features)
        symbols, weights = self.symbol_weights(log_likelihoods, len(features))
        ranked = self.rank_sentences(symbols, weights, k)
        listed = np.argsort(-log_likelihoods, kind="stable")[: max(k, len(symbols))]
        weight_of = dict(zip(symbols.tolist(), weights.tolist(), strict=True))
        return Description(
            sentences=[(" ".join(self.vocabulary.decode(s.ids)), s.score) for s in ranked],
            symbols=[(int(i), float(log_likelihoods[i])) for i in listed],
            weights=[weight_of.get(int(i), 0.0) for i in listed],
        )

    def rank_sentences(
        self, symbols: np.ndarray, weights: np.ndarray, k: int
    ) -> list[ScoredSentence]:
        """Eq. (26) search for the weighted symbols, merged with their training sentences."""
        config = self.config
        # log P(w | mixture) = log sum_l weight_l P(w | l)
        log_p_word = np.log(
            np.maximum(weights @ np.exp(self._log_word_given_symbol[symbols]), 1e-300)
        )
        scoring = {"length_normalise": config.length_normalise}
        generated = k_best_sentences(
            log_p_word,
            self.ngram,
            k,
            max_words=config.max_words,
            min_words=config.min_words,
            **scoring,
        )
        if not config.use_training_sentences:
            return generated[:k]
        # How often the crowd said each sentence for these symbols, mixed by weight.
        frequency: Counter[tuple[int, ...]] = Counter()
        for symbol, weight in zip(symbols.tolist(), weights.tolist(), strict=True):
            table = self.symbol_sentences[symbol]
            total = sum(table.values())
            for ids, count in table.items():
                frequency[ids] += weight * count / total
        candidates = list(frequency)
        rescored = rerank_candidates(candidates, log_p_word, self.ngram, **scoring)
        floor = np.log(1e-3)
        merged: dict[tuple[int, ...], ScoredSentence] = {}
        for s in list(rescored) + list(generated):
            bonus = config.retrieval_weight * max(np.log(frequency.get(s.ids, 0.0) + 1e-12), floor)
            scored = dataclasses.replace(s, score=s.score + bonus)
            if s.ids not in merged or merged[s.ids].score < scored.score:
                merged[s.ids] = scored
        return sorted(merged.values(), key=lambda s: -s.score)[:k]

    # -- serialisation: plain arrays only, see app/training/model_file.py ---------------------
    def to_arrays(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        arrays: dict[str, np.ndarray] = {}
        for prefix, part in (
            ("normaliser", self.normaliser.to_arrays()),
            ("bank", self.bank.to_arrays()),
            ("language", self.language.to_arrays()),
            ("ngram", self.ngram.to_arrays()),
        ):
            arrays.update({f"{prefix}.{name}": value for name, value in part.items()})
        flat_ids, lengths, owners, counts = [], [], [], []
        for symbol, table in enumerate(self.symbol_sentences):
            for ids, count in table.items():
                flat_ids.extend(ids)
                lengths.append(len(ids))
                owners.append(symbol)
                counts.append(count)
        arrays["sentences.ids"] = np.array(flat_ids, dtype=np.int64)
        arrays["sentences.lengths"] = np.array(lengths, dtype=np.int64)
        arrays["sentences.symbol"] = np.array(owners, dtype=np.int64)
        arrays["sentences.count"] = np.array(counts, dtype=np.int64)
        seg_owner = [s for s, members in enumerate(self.symbol_segments) for _ in members]
        arrays["segments.symbol"] = np.array(seg_owner, dtype=np.int64)
        arrays["segments.index"] = np.array(
            [m for members in self.symbol_segments for m in members], dtype=np.int64
        )
        meta = {
            "config": dataclasses.asdict(self.config),
            "vocabulary": list(self.vocabulary.words),
            "n_symbols": self.n_symbols,
        }
        return arrays, meta

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> Describer:
        config = DescriberConfig(**meta["config"])

        def part(prefix: str) -> dict[str, np.ndarray]:
            return {
                k[len(prefix) + 1 :]: v for k, v in arrays.items() if k.startswith(prefix + ".")
            }

        normaliser = PoseNormaliser.from_arrays(
            part("normaliser"),
            remove_sequence_mean=config.remove_sequence_mean,
            n_components=config.pca_components,
        )
        bank = HMMBank.from_arrays(part("bank"))
        language = MotionLanguageModel.from_arrays(part("language"))
        ngram = NGramModel.from_arrays(part("ngram"))
        vocabulary = Vocabulary(tuple(meta["vocabulary"]))
        n_symbols = int(meta["n_symbols"])
        symbol_sentences: list[Counter[tuple[int, ...]]] = [Counter() for _ in range(n_symbols)]
        ids, lengths = arrays["sentences.ids"], arrays["sentences.lengths"]
        starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(int)
        for start, length, symbol, count in zip(
            starts, lengths, arrays["sentences.symbol"], arrays["sentences.count"], strict=True
        ):
            symbol_sentences[int(symbol)][tuple(int(i) for i in ids[start : start + length])] = int(
                count
            )
        symbol_segments: list[list[int]] = [[] for _ in range(n_symbols)]
        for symbol, index in zip(arrays["segments.symbol"], arrays["segments.index"], strict=True):
            symbol_segments[int(symbol)].append(int(index))
        return cls(
            config, normaliser, bank, language, ngram, vocabulary, symbol_sentences, symbol_segments
        )


def fit_describer(
    segment_features: Sequence[np.ndarray],
    segment_sentences: Sequence[Sequence[str]],
    config: DescriberConfig,
    *,
    random_state: int = 0,
    n_jobs: int = 1,
    scheduler_address: str | None = None,
    progress: bool = False,
    bank_reuse: Mapping[str, Mapping[str, np.ndarray]] | None = None,
    on_progress: Callable[[str, float], None] | None = None,
) -> Describer:
    """Train every module from segments and the sentences written for them.

    Parameters
    ----------
    segment_features : per segment, features of shape (n_frames_i, n_features)
    segment_sentences : per segment, its sentences as typed
    bank_reuse : earlier HMM fits by fit key, passed to `HMMBank.fit` as ``reuse``
    on_progress : called with (stage, fraction done): ``"fit HMMs"`` after each symbol,
        ``"language"`` at the start (0) and end (1) of the language modules
    """
    if len(segment_features) != len(segment_sentences):
        raise ValueError(
            f"{len(segment_features)} segments but {len(segment_sentences)} sentence lists"
        )
    if not segment_features:
        raise ValueError("no segments to train on")
    tokens = [[tokenize(s) for s in sentences] for sentences in segment_sentences]
    tokens = [[t for t in sentences if t] for sentences in tokens]
    if any(not sentences for sentences in tokens):
        empty = [i for i, sentences in enumerate(tokens) if not sentences]
        raise ValueError(f"segments {empty[:10]} have no sentence with a word in it")

    symbols = group_segments(
        tokens, method=config.grouping, distance_threshold=config.grouping_threshold
    )
    n_symbols = int(symbols.max()) + 1
    log.info("%d segments grouped into %d motion symbols", len(tokens), n_symbols)

    def symbol_done(n_done: int, n_symbols: int) -> None:
        if on_progress is not None:
            on_progress("fit HMMs", n_done / n_symbols)

    normaliser = PoseNormaliser(config.remove_sequence_mean, config.pca_components)
    normaliser.fit(segment_features)
    sequences = [normaliser.transform(f) for f in segment_features]
    bank = HMMBank(
        config.n_states,
        n_iter=config.n_iter,
        min_covar=config.min_covar,
        n_jobs=n_jobs,
        scheduler_address=scheduler_address,
        random_state=random_state,
        progress=progress,
    ).fit(
        np.concatenate(sequences),
        np.array([len(s) for s in sequences]),
        symbols,
        reuse=bank_reuse,
        on_symbol=symbol_done,
    )
    if on_progress is not None:
        on_progress("language", 0.0)

    vocabulary = Vocabulary.build(s for sentences in tokens for s in sentences)
    encoded = [
        [tuple(int(i) for i in vocabulary.encode(s)) for s in sentences] for sentences in tokens
    ]
    counts = np.zeros((n_symbols, len(vocabulary)))
    symbol_sentences: list[Counter[tuple[int, ...]]] = [Counter() for _ in range(n_symbols)]
    symbol_segments: list[list[int]] = [[] for _ in range(n_symbols)]
    for segment, (symbol, sentences) in enumerate(zip(symbols.tolist(), encoded, strict=True)):
        symbol_segments[symbol].append(segment)
        for ids in sentences:
            symbol_sentences[symbol][ids] += 1
            np.add.at(counts[symbol], list(ids), 1.0)
    language = MotionLanguageModel(
        min(config.n_latent, n_symbols), n_iter=config.latent_iter, random_state=random_state
    ).fit(counts)
    ngram = NGramModel(
        config.ngram_order, smoothing=config.smoothing, end_token=config.end_token
    ).fit([ids for sentences in encoded for ids in sentences], len(vocabulary))
    if on_progress is not None:
        on_progress("language", 1.0)
    return Describer(
        config, normaliser, bank, language, ngram, vocabulary, symbol_sentences, symbol_segments
    )
